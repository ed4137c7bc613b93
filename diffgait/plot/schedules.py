"""A gait schedule: its joint angles and speeds over the whole plan (``schedule_figure``) and any
joint table of a robot, animated (``animate_table``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from diffgait.plot._base import _pyplot, check_animation_path, check_fps, check_figure_path, save_figure, write_animation
from diffgait.plot.gaits import _gait_images

__all__ = ["schedule_figure", "animate_table", "path_figure"]


def schedule_figure(table, plan, path) -> Path:
    """The joint angles (deg) over a whole plan (``schedule.play``): segments named, their
    transitions shaded, the joints' angle limits dashed."""
    from diffgait import chain

    check_figure_path(path)
    plt = _pyplot()
    fig, ax = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    t = table.time_s
    for j, name in enumerate(table.joints):
        ax[0].plot(t, np.degrees(table.angles[:, j]), lw=1, label=name, color=f"C{j % 10}")
        ax[1].plot(t, np.degrees(table.speeds[:, j]), lw=0.8, color=f"C{j % 10}")
    lim = np.degrees(np.max(chain.preset_joint_limits(plan.preset)))
    ax[0].axhline(lim, color="k", ls="--", lw=0.8)
    ax[0].axhline(-lim, color="k", ls="--", lw=0.8)
    v = np.degrees(plan.preset.speed_limit)
    for sgn in (1, -1):
        ax[1].axhline(sgn * v, color="k", ls="--", lw=0.8)
    start = 0.0
    for i, seg in enumerate(plan.segments):
        if i > 0 or plan.from_rest:
            for a in ax:
                a.axvspan(start, start + plan.transition, color="0.85", lw=0)
        ax[0].text(start + seg.duration / 2, lim * 1.02, seg.name, ha="center", va="bottom", fontsize=8)
        start += seg.duration
        for a in ax:
            a.axvline(start, color="0.5", lw=0.6)
    if plan.to_rest:
        for a in ax:
            a.axvspan(start - plan.transition, start, color="0.85", lw=0)
    ax[0].set(ylabel="joint angle (deg)", title=f"{plan.preset.name}: gait schedule (grey: transitions; dashed: limits)")
    ax[1].set(xlabel="time (s)", ylabel="angular speed (deg/s)")
    ax[0].legend(fontsize=7, ncol=min(len(table.joints), 8), loc="lower left")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return Path(path)


def animate_table(preset, t, angles, path, *, title: str = "", fps: float = 12.0, max_frames: int = 240) -> Path:
    """An animation of any joint table of a robot (e.g. a schedule): fin rays from behind and the
    side, a chain from above (its joints placed from the relative angles, the head along x)."""
    from diffgait import chain

    check_animation_path(path)
    check_fps(fps)
    t, angles = np.asarray(t), np.asarray(angles)
    step = max(1, int(math.ceil(t.size / max_frames)))
    ks = np.arange(0, t.size, step)
    if preset.kind == "serial":
        ch = preset.chain
        base = np.stack([np.full(ks.size, ch.head_length), np.zeros(ks.size)], axis=-1)
        joints = np.asarray(chain.forward_kinematics(angles[ks], np.asarray(ch.link_lengths), base))
        L = ch.joint_positions[-1]
        data = {"t": t[ks], "kind": "chain", "joints": joints, "wave_x": np.asarray([0.0, L]),
                "wave_y": np.zeros((ks.size, 2)), "head": ch.head_length, "widths": ch.widths}
    else:
        th = angles[ks]
        if preset.kind == "hybrid":
            k = preset.chain_on_ray
            th = np.concatenate([th[:, :k + 1], th[:, k + 2:]], axis=1)
        data = {"t": t[ks], "kind": "rays", "theta": th, "x": np.asarray(preset.ray_positions),
                "r": np.asarray(preset.ray_lengths)}
    return write_animation(_gait_images(data, title or preset.name), path, fps)


def path_figure(path_run, plan, path, *, title: str = "", waypoints=()) -> Path:
    """A transient run's path from above (``transient.run``), user frame (mm): the centre of
    mass's path, the body's outline once per beat, each segment's end marked and named, and
    any ``waypoints`` ((x, y) m, the run's frame) marked and numbered."""
    check_figure_path(path)
    plt = _pyplot()
    pts = np.asarray(path_run.points) * 1e3
    t = np.asarray(path_run.times)
    fig, ax = plt.subplots(figsize=(8, 6))
    ax.plot(path_run.x * 1e3, path_run.y * 1e3, "-", color="C0", lw=1.2, label="centre of mass")
    from diffgait import schedule

    table = schedule.play(plan, check=False)
    psi = np.maximum.accumulate(table.phase)
    ends = np.interp(2 * math.pi * np.arange(1, int(psi[-1] // (2 * math.pi)) + 1), psi, table.time_s)
    for te in np.concatenate([[0.0], ends]):
        k = min(int(np.searchsorted(t, te)), t.size - 1)
        ax.plot(pts[k, :, 0], pts[k, :, 1], "-", color="0.45", lw=0.8)
        ax.plot(pts[k, 0, 0], pts[k, 0, 1], ".", color="C3", ms=3)
    for seg, pose in zip(plan.segments, path_run.segments):
        ax.plot(pose.x * 1e3, pose.y * 1e3, "o", color="C1", ms=5)
        ax.annotate(seg.name, (pose.x * 1e3, pose.y * 1e3), textcoords="offset points", xytext=(4, 6), fontsize=8)
    ax.plot([0], [0], "k+", ms=10)
    marks = np.asarray(waypoints, dtype=float).reshape(-1, 2) * 1e3
    for i, (wx, wy) in enumerate(marks, 1):
        ax.plot(wx, wy, "x", color="C2", ms=8, mew=2, label="waypoint" if i == 1 else None)
        ax.annotate(str(i), (wx, wy), textcoords="offset points", xytext=(5, -10), fontsize=8, color="C2")
    every = np.concatenate([pts.reshape(-1, 2), marks])
    lo, hi = every.min(axis=0), every.max(axis=0)
    span = max(float(np.max(hi - lo)), 1e-3)
    mid = 0.5 * (lo + hi)
    half = 0.5 * np.maximum(hi - lo, 0.35 * span) + 0.05 * span  # a straight path keeps some height
    ax.set(xlim=(mid[0] - half[0], mid[0] + half[0]), ylim=(mid[1] - half[1], mid[1] + half[1]))
    ax.set_aspect("equal", adjustable="box")
    ax.set(xlabel="x (mm; the robot starts swimming toward +x)", ylabel="y (mm; + is its left)")
    fin = path_run.final
    ax.set_title((title + "\n" if title else "") + f"{path_run.engine}: ends at ({fin.x * 1e3:.0f}, {fin.y * 1e3:.0f}) mm, "
                 f"heading {math.degrees(fin.heading):.1f} deg; body outline each beat (red: the nose)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)
