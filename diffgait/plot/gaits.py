"""A gait's frames: fin rays from behind and from the side, a chain from above on its body wave;
the still (a frame), one period's animation, and a free-swimming body's path (``animate_swim``).

Views (x from the head toward the tail, y lateral, z = x cross y; mm on every axis):

* fin rays (``kind = "rays"``): each ray turns about the base line (the x axis) by its angle
  theta from its rest direction +z, so its tip sits at ``(x_i, r_i sin theta, r_i cos theta)``;
  the membrane spans neighbouring rays. Left: seen from behind (looking along -x, the y-z
  plane); right: seen from the side and above, an oblique view of the membrane.
* serial chains (``kind = "chain"``): from above (the x-y plane), the body wave (dashed), the
  head and the links at their joints on the wave (segments drawn with their widths).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from diffgait.plot._base import (DPI, FRAME_SIZE, MAX_FRAMES, _pyplot, _render, check_animation_path, check_fps,
                                 check_still_path, save_figure, save_image, write_animation)

__all__ = ["gait_frames", "animate_gait", "gait_still", "animate_swim", "check_frames"]


def _label(preset, params) -> str:
    wave = "sine" if params.m is None else f"m = {float(params.m):.3g}, {params.harmonics} harmonics"
    way = "backward" if params.backward else "forward"
    if params.bias is not None:
        b = np.degrees(np.asarray(params.bias, dtype=float))
        way += f", bias {float(b):.3g} deg" if b.ndim == 0 else ", bias " + "/".join(f"{v:.3g}" for v in b) + " deg"
    return (f"{preset.name}: {float(params.frequency):.3g} Hz, wavelength {float(params.wavelength) * 1e3:.4g} mm, "
            f"{wave}, {way}")


def check_frames(frames) -> int:
    """``frames`` (per period) as an int from 1 to ``MAX_FRAMES``; ``ValueError`` otherwise."""
    if not (isinstance(frames, (int, np.integer)) or (isinstance(frames, float) and frames.is_integer())) \
            or not 1 <= frames <= MAX_FRAMES:
        raise ValueError(f"frames = {frames} must be a whole number from 1 to {MAX_FRAMES}")
    return int(frames)


def gait_frames(preset, params, *, angle: str = "paper", frames: int = 36, cycles: float = 1.0, times=None) -> dict:
    """What every frame of a gait shows, computed at once (numpy, SI): times and geometry.

    Returns ``{"t": (F,), "kind": "rays"|"chain", ...}``: for rays ``"theta"`` (F, n) rad,
    ``"x"``, ``"r"`` (n,) m; for chains ``"joints"`` (F, n + 1, 2) m on the wave (a bias bends them
    off it, from the same first joint), ``"wave_x"``
    (W,) and ``"wave_y"`` (F, W) m, ``"head"`` m, ``"widths"`` (segments,) m or None.
    """
    import jax.numpy as jnp

    from diffgait import chain, waves

    check_frames(frames)
    f = float(params.frequency)
    t = np.arange(int(frames)) * float(cycles) / (f * int(frames)) if times is None else np.asarray(times, float)
    if preset.kind == "serial":
        ch = chain.preset_chain(preset)
        cp = chain.chain_params(preset, params)
        chain.check_chain(ch, cp)
        joints = np.asarray(chain.chain_joints(jnp.asarray(t), ch, cp))
        if cp.bias is not None:  # the joints bent by the bias off the wave, from the same first joint
            q = np.asarray(chain.chain_angles(jnp.asarray(t), ch, cp))
            joints = np.asarray(chain.forward_kinematics(q, np.asarray(ch.link_lengths), joints[:, 0]))
        L = preset.chain.joint_positions[-1]
        wx = np.linspace(0.0, L, 160)
        wy = np.asarray(waves.body_wave(wx[None, :], t[:, None], cp.envelope, cp.wavelength, cp.frequency,
                                        m=cp.m, harmonics=cp.harmonics, backward=cp.backward))
        span = float(np.max(np.abs(waves.envelope_numpy(cp.envelope, wx)))) * (1.0 if cp.m is None else 1.1)
        return {"t": t, "kind": "chain", "joints": joints, "wave_x": wx, "wave_y": wy,
                "head": preset.chain.head_length, "widths": preset.chain.widths, "span": span}
    theta = np.asarray(chain.preset_angles(jnp.asarray(t), preset, params, angle))
    if preset.kind == "hybrid":  # the ray carrying the chain plays undulation + flapping joint 1; draw its base angle
        k = preset.chain_on_ray
        theta = np.concatenate([theta[:, :k + 1], theta[:, k + 2:]], axis=1)
    return {"t": t, "kind": "rays", "theta": theta, "x": np.asarray(preset.ray_positions),
            "r": np.asarray(preset.ray_lengths)}


def _limits(data: dict) -> dict:
    """Fixed axis limits over all frames (mm)."""
    if data["kind"] == "rays":
        r = data["r"].max() * 1e3
        return {"y": (-1.05 * r, 1.05 * r), "z": (-0.15 * r, 1.05 * r), "x": (data["x"].min() * 1e3, data["x"].max() * 1e3)}
    j = data["joints"] * 1e3
    # the same limits for a still and every frame: from the envelope (a property of the gait), not the frames
    span = data["span"] * 1e3 if "span" in data else max(np.abs(j[..., 1]).max(), 1.0)
    w = 0.0 if data["widths"] is None else max(data["widths"]) * 1e3 / 2
    return {"x": (-0.03 * data["wave_x"][-1] * 1e3, data["wave_x"][-1] * 1.03e3), "y": (-1.3 * (span + w), 1.3 * (span + w))}


def _draw_rays(fig, spec, data, k, lim, title):
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    th, x, r = data["theta"][k], data["x"] * 1e3, data["r"] * 1e3
    y, z = r * np.sin(th), r * np.cos(th)
    ax = fig.add_subplot(spec[0])
    for i in range(len(x) - 1):
        ax.fill([0, y[i], y[i + 1]], [0, z[i], z[i + 1]], color="C0", alpha=0.12, lw=0)
    for i in range(len(x)):
        ax.plot([0, y[i]], [0, z[i]], "-", color="C0" if i else "C3", lw=1.6)
    ax.plot(y, z, "o", color="k", ms=2.5)
    ax.set(xlim=lim["y"], ylim=lim["z"], aspect="equal", xlabel="y (mm)", ylabel="z (mm)", title="from behind")
    ax3 = fig.add_subplot(spec[1], projection="3d")
    quads = [[(x[i], 0, 0), (x[i + 1], 0, 0), (x[i + 1], y[i + 1], z[i + 1]), (x[i], y[i], z[i])]
             for i in range(len(x) - 1)]
    ax3.add_collection3d(Poly3DCollection(quads, facecolor="C0", alpha=0.35, edgecolor="C0", lw=0.4))
    for i in range(len(x)):
        ax3.plot([x[i], x[i]], [0, y[i]], [0, z[i]], "-", color="C0" if i else "C3", lw=1.4)
    ax3.plot(x, np.zeros_like(x), np.zeros_like(x), "k-", lw=2)
    ax3.set(xlim=lim["x"], ylim=lim["y"], zlim=lim["z"], xlabel="x (mm)", ylabel="y (mm)", zlabel="z (mm)")
    ax3.set_title("from the side (head at x = 0, red ray)", fontsize=9)
    ax3.view_init(elev=22, azim=-62)
    return ax


def _draw_chain(fig, spec, data, k, lim, title):
    from matplotlib.patches import Ellipse

    ax = fig.add_subplot(spec)
    P = data["joints"][k] * 1e3
    ax.plot(data["wave_x"] * 1e3, data["wave_y"][k] * 1e3, "--", color="0.5", lw=1, label="body wave")
    head = data["head"] * 1e3
    segs = ([np.asarray([[P[0, 0] - head, P[0, 1]], P[0]])] if head > 0 else []) + \
           [P[i:i + 2] for i in range(len(P) - 1)]
    widths = data["widths"]
    for s, seg in enumerate(segs):
        d = seg[1] - seg[0]
        length = float(np.hypot(*d))
        if widths is not None:
            ax.add_patch(Ellipse(tuple(seg.mean(axis=0)), length, widths[s] * 1e3, angle=math.degrees(math.atan2(d[1], d[0])),
                                 facecolor="C3" if (head > 0 and s == 0) else "C0", alpha=0.45, edgecolor="k", lw=0.6))
        ax.plot(seg[:, 0], seg[:, 1], "-", color="k", lw=1.2)
    ax.plot(P[:, 0], P[:, 1], "o", color="k", ms=3)
    ax.set(xlim=lim["x"], ylim=lim["y"], aspect="equal", xlabel="x (mm, from the nose)", ylabel="y (mm)",
           title="from above")
    ax.legend(fontsize=7, loc="upper right")
    return ax


def _draw_gait(fig, data, k, lim, title, subplot=None):
    """One frame of a gait into ``fig`` (cleared unless ``subplot``, a SubplotSpec, is given)."""
    if subplot is None:
        fig.clear()
        grid = fig.add_gridspec(1, 2, width_ratios=[1, 1.5]) if data["kind"] == "rays" else fig.add_gridspec(1, 1)
    else:
        grid = subplot.subgridspec(1, 2, width_ratios=[1, 1.5]) if data["kind"] == "rays" else subplot.subgridspec(1, 1)
    if data["kind"] == "rays":
        ax = _draw_rays(fig, [grid[0, 0], grid[0, 1]], data, k, lim, title)
    else:
        ax = _draw_chain(fig, grid[0, 0], data, k, lim, title)
    return ax


def _frame_title(title, t):
    return f"{title}\nt = {t:.3f} s"


def _draw_frame(fig, data, k, title):
    """Frame ``k`` of a gait into ``fig``: the same drawing for a still and an animation."""
    _draw_gait(fig, data, k, _limits(data), title)
    fig.suptitle(_frame_title(title, data["t"][k]), fontsize=9)
    fig.subplots_adjust(left=0.08, right=0.97, bottom=0.16, top=0.8, wspace=0.25)


def _gait_images(data, title, figsize=FRAME_SIZE):
    plt = _pyplot()
    fig = plt.figure(figsize=figsize, dpi=DPI)
    images = []
    for k in range(len(data["t"])):
        _draw_frame(fig, data, k, title)
        images.append(_render(fig))
    plt.close(fig)
    return images


def animate_gait(preset, params, path, *, angle: str = "paper", frames: int = 36, fps: float = 18.0) -> Path:
    """A looping animation of one period of a robot's gait (module doc for the views)."""
    check_animation_path(path)
    check_fps(fps)
    data = gait_frames(preset, params, angle=angle, frames=frames)
    return write_animation(_gait_images(data, _label(preset, params)), path, fps)


def gait_still(preset, params, path, *, angle: str = "paper", t: float = 0.0) -> Path:
    """The still of a gait at time ``t`` (s): the same drawing as ``animate_gait``'s frames, in the
    format ``path``'s suffix names (``STILL_FORMATS``: png, jpg, gif as the frame's pixels; svg,
    pdf drawn as vectors)."""
    fmt = check_still_path(path)
    data = gait_frames(preset, params, angle=angle, times=[float(t)])
    if fmt in ("png", "jpeg", "gif"):
        return save_image(_gait_images(data, _label(preset, params))[0], path)
    plt = _pyplot()
    fig = plt.figure(figsize=FRAME_SIZE, dpi=DPI)
    _draw_frame(fig, data, 0, _label(preset, params))
    save_figure(fig, path, dpi=DPI, what="still")
    plt.close(fig)
    return Path(path)


def animate_swim(preset, trajectory, path, *, title: str = "", fps: float = 18.0, max_frames: int = 120) -> Path:
    """A free-swimming serial body (``multibody.trajectory``) from above, in the world frame: its
    segments (with their widths), the nose's path and the recoil, frame by frame."""
    from matplotlib.patches import Ellipse

    plt = _pyplot()
    check_animation_path(path)
    check_fps(fps)
    pts = np.asarray(trajectory.points) * 1e3  # (S, N + 1, 2) mm
    t = np.asarray(trajectory.times)
    step = max(1, int(math.ceil(t.size / max_frames)))
    ks = np.arange(0, t.size, step)
    widths = preset.chain.widths if preset.kind == "serial" else None  # a fin's hull: a line, first ray to last
    lo, hi = pts.reshape(-1, 2).min(axis=0), pts.reshape(-1, 2).max(axis=0)
    pad = 0.08 * max(hi - lo)
    fig = plt.figure(figsize=(FRAME_SIZE[0], FRAME_SIZE[1] * 1.3), dpi=DPI)
    images = []
    for k in ks:
        fig.clear()
        ax = fig.add_subplot(1, 1, 1)
        ax.plot(pts[: k + 1, 0, 0], pts[: k + 1, 0, 1], "-", color="0.6", lw=0.8, label="nose path")
        ax.plot(pts[: k + 1, -1, 0], pts[: k + 1, -1, 1], ":", color="C3", lw=0.6, label="tail tip")
        P = pts[k]
        for s in range(P.shape[0] - 1):
            d = P[s + 1] - P[s]
            if widths is not None:
                ax.add_patch(Ellipse(tuple((P[s] + P[s + 1]) / 2), float(np.hypot(*d)), widths[s] * 1e3,
                                     angle=math.degrees(math.atan2(d[1], d[0])), facecolor="C3" if s == 0 else "C0",
                                     alpha=0.5, edgecolor="k", lw=0.6))
        ax.plot(P[:, 0], P[:, 1], "k.-", lw=1, ms=3)
        ax.set(xlim=(lo[0] - pad, hi[0] + pad), ylim=(lo[1] - pad, hi[1] + pad), aspect="equal",
               xlabel="x (mm, world)", ylabel="y (mm, world)")
        ax.set_title(f"{title}\nt = {t[k]:.3f} s (red: the head)", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
        fig.subplots_adjust(left=0.1, right=0.97, bottom=0.12, top=0.86)
        images.append(_render(fig))
    plt.close(fig)
    return write_animation(images, path, fps)
