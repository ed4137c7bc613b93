"""A route followed in closed loop (``diffgait.follow``), seen from above (``route_figure``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from diffgait.plot._base import _pyplot, check_figure_path, save_figure

__all__ = ["route_figure"]


def route_figure(run, path, *, title: str = "") -> Path:
    """A closed-loop run (``follow.follow_route``) in the user frame (mm): the route's polyline from the
    start, each waypoint with its acceptance radius (solid: reached, dashed: missed), the centre
    of mass's path and its position at each beat's end (where a command was chosen)."""
    check_figure_path(path)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 6))
    pts = np.asarray(run.points) * 1e3
    ax.plot(pts[:, 0], pts[:, 1], "--", color="0.5", lw=1, label="route")
    for k, ((x, y), r, t, m) in enumerate(zip(pts[1:], run.radii * 1e3, run.reached, run.miss * 1e3), 1):
        hit = math.isfinite(t)
        ax.add_patch(plt.Circle((x, y), r, fill=False, color="C2" if hit else "C3", ls="-" if hit else "--", lw=1))
        ax.plot(x, y, "x", color="C2" if hit else "C3", ms=6)
        ax.annotate(f"{k}: " + (f"{t:.3g} s" if hit else "missed") + f", {m:.0f} mm", (x, y),
                    textcoords="offset points", xytext=(5, 6), fontsize=8)
    ax.plot(run.x * 1e3, run.y * 1e3, "-", color="C0", lw=1.2, label="centre of mass")
    ax.plot(run.beat_xy[:, 0] * 1e3, run.beat_xy[:, 1] * 1e3, ".", color="C0", ms=3, label="each beat's command")
    ax.plot([0], [0], "k+", ms=10)
    allp = np.concatenate([pts, np.stack([run.x, run.y], -1) * 1e3])
    lo, hi = allp.min(axis=0) - run.radii.max() * 1e3, allp.max(axis=0) + run.radii.max() * 1e3
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]))
    ax.set_aspect("equal", adjustable="box")
    ax.set(xlabel="x (mm; the robot starts swimming toward +x)", ylabel="y (mm; + is its left)")
    ax.set_title((title + "\n" if title else "") + f"{run.engine}: cross-track error {run.cross_track_rms * 1e3:.0f} "
                 f"mm RMS; {run.clamped} beat(s) clamped to the map", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)
