"""An optimisation's figures: the loss history and the gaits (``optimisation_figures``), and the
baseline beside the optimised gait, animated (``animate_comparison``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from diffgait.plot._base import DPI, FRAME_SIZE, _pyplot, _render, check_animation_path, check_fps, save_figure, write_animation
from diffgait.plot.gaits import _draw_gait, _label, _limits, gait_frames

__all__ = ["optimisation_figures", "animate_comparison"]


def animate_comparison(preset, baseline, optimised, path, *, labels=("baseline", "optimised"), notes=("", ""),
                       angle: str = "paper", frames: int = 36, fps: float = 18.0) -> Path:
    """Two gaits of one robot side by side over one period of each (same axes; e.g. an optimisation)."""
    plt = _pyplot()
    check_animation_path(path)
    check_fps(fps)
    datas = [gait_frames(preset, p, angle=angle, frames=frames) for p in (baseline, optimised)]
    lims = [_limits(d) for d in datas]
    lim = {k: (min(a[k][0], b[k][0]), max(a[k][1], b[k][1])) for a, b in [lims] for k in a}
    fig = plt.figure(figsize=(FRAME_SIZE[0] * 1.6, FRAME_SIZE[1] * 1.1), dpi=DPI)
    images = []
    for k in range(int(frames)):
        fig.clear()
        outer = fig.add_gridspec(1, 2, wspace=0.3)
        for side, (d, p, label, note) in enumerate(zip(datas, (baseline, optimised), labels, notes)):
            ax = _draw_gait(fig, d, k, lim, label, subplot=outer[0, side])
            ax.text(0.0, 1.25, f"{label}: {_label(preset, p).split(': ', 1)[1]}\n{note}\nt = {d['t'][k]:.3f} s",
                    transform=ax.transAxes, fontsize=7, va="bottom")
        fig.subplots_adjust(left=0.05, right=0.98, bottom=0.15, top=0.72)
        images.append(_render(fig))
    plt.close(fig)
    return write_animation(images, path, fps)


def optimisation_figures(job: dict, out) -> list[Path]:
    """``loss.png`` (loss and objective per step and start, the baseline's level) and ``gait.png``
    (waveform, the fin or body at t = 0, the joint angles; dashed: the baseline) of an
    ``optimize_job.run_job`` result, into the folder ``out``."""
    import jax.numpy as jnp

    from diffgait import chain, gaits, optimize, waves

    def joint_table(preset, params, angle):
        t = gaits.sample_times(float(params.frequency), 50.0, 1.0)
        return t, chain.preset_joint_names(preset), np.asarray(chain.preset_angles(t, preset, params, angle))

    plt = _pyplot()
    out = Path(out)

    doc, preset, result = job["json"], job["preset"], job["result"]
    angle = doc["config"]["angle"]
    h = result.history
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    steps = np.arange(1, h["loss"].shape[0] + 1)
    for k in range(h["loss"].shape[1]):
        best = k == result.start
        kw = dict(lw=1.8 if best else 0.9, alpha=1.0 if best else 0.5, label=f"start {k}" + (" (best)" if best else ""))
        ax[0].plot(steps, h["loss"][:, k], **kw)
        ax[1].plot(steps, h["objective"][:, k], **kw)
    ax[1].axhline(doc["baseline"]["objective"], color="k", ls="--", lw=1, label="analytic baseline")
    ax[1].axhline(doc["optimised"]["objective"], color="C3", ls=":", lw=1.2, label="final (rounded, projected)")
    ax[0].set(xlabel="step", ylabel="loss (penalised, normalised)", title="loss")
    unit = doc["objective_unit"]
    ax[1].set(xlabel="step", ylabel=f"{doc['objective_name']}{f' ({unit})' if unit else ''}", title="objective")
    ax[1].legend(fontsize=7)
    fig.suptitle(f"{preset.name}: optimise {doc['objective_name']}")
    fig.tight_layout()
    loss_png = out / "loss.png"
    save_figure(fig, loss_png)
    plt.close(fig)

    base, final = job["baseline"], job["final"]
    fig, ax = plt.subplots(1, 3, figsize=(14, 3.8))
    phase = np.linspace(0, 2 * np.pi, 400)
    ax[0].plot(np.degrees(phase), np.asarray(base.waveform(jnp.asarray(phase))), "k--", label="baseline (sine)")
    lab = "optimised" + ("" if final.m is None else f" (m = {float(final.m):.2f}, n = {final.harmonics})")
    ax[0].plot(np.degrees(phase), np.asarray(final.waveform(jnp.asarray(phase))), "C3", label=lab)
    ax[0].set(xlabel="phase (deg)", ylabel="unit waveform W", title="waveform over one cycle")
    ax[0].legend(fontsize=8)
    x = np.asarray(optimize.envelope_knots(preset)[0])
    xs = np.linspace(x.min(), x.max(), 200)
    serial = preset.kind == "serial"
    for p, style, label in ((base, "k--", "baseline"), (final, "C3", "optimised")):
        y = np.asarray(waves.body_wave(xs, 0.0, p.envelope, p.wavelength, p.frequency, m=p.m,
                                       harmonics=p.harmonics, backward=p.backward))
        ax[1].plot(xs * 1000, y * 1000, style, label=f"{label} wave at t = 0")
        if serial:
            pts = np.asarray(chain.chain_joints(np.zeros(1), chain.preset_chain(preset), p))[0]
            ax[1].plot(pts[:, 0] * 1000, pts[:, 1] * 1000, "o-", color="k" if label == "baseline" else "C3", ms=4, lw=0.8)
        else:
            tips = np.asarray(gaits.ray_tips(gaits.ray_angles(0.0, preset.rays(), p, angle), preset.rays()))
            ax[1].plot(x * 1000, tips * 1000, "o", color=style[0] if style[0] != "C" else "C3", ms=4)
    what = "body (dots: the chain's joints)" if serial else "fin (dots: ray tips)"
    ax[1].set(xlabel=f"x along the {'body' if serial else 'fin'} (mm)", ylabel="lateral displacement (mm)",
              title=f"{what} at t = 0\noptimised envelope: linear between the knots")
    ax[1].legend(fontsize=8)
    for p, style, label in ((base, "--", "baseline"), (final, "-", "optimised")):
        t, names, a = joint_table(preset, p, angle)
        for j in range(a.shape[1]):
            ax[2].plot(t * float(p.frequency), np.degrees(a[:, j]), style, color=f"C{j % 10}", lw=1,
                       label=names[j] if label == "optimised" else None)
    ax[2].set(xlabel="time (periods)", ylabel="joint angle (deg)", title="joint angles (dashed: baseline)")
    ax[2].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    gait_png = out / "gait.png"
    save_figure(fig, gait_png)
    plt.close(fig)
    return [loss_png, gait_png]
