"""A fitted recording: the three-panel figure (``fit_figure``) and its animation (``animate_fit``).

``fit_figure``'s panels:

(a) recorded (dots) against fitted (lines) midlines at several instants over one period, in
    the body frame (x / L, y / L; each instant offset vertically);
(b) envelope and phase along the body: the per-station amplitude and phase of the recorded
    and of the fitted motion, both measured by the same least-squares sinusoid at the fitted
    frequency (``fit.phase_slope_estimate``), and the fitted envelope E(X) times b_1;
(c) residual map, fitted minus recorded, over time and arc length (mm for scaled data, else
    body lengths).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from diffgait.plot._base import DPI, FRAME_SIZE, _pyplot, _render, check_animation_path, check_fps, check_figure_path, save_figure, write_animation

__all__ = ["fit_figure", "animate_fit"]


def animate_fit(res, path, *, title: str = "", caption: str = "", fps: float = 18.0, max_frames: int = 120) -> Path:
    """The recorded midline (dots) against the fitted wave (line), frame by frame over the fit's stretch."""
    from diffgait import fit

    plt = _pyplot()
    check_animation_path(path)
    check_fps(fps)
    mid, p = res.midlines, res.params
    step = max(1, int(math.ceil(mid.t.size / max_frames)))
    ks = np.arange(0, mid.t.size, step)
    xs = np.linspace(0, 1, 120)
    model = np.asarray(fit.wave_model(p, xs[None, :], mid.t[ks][:, None]))
    Y = np.where(mid.mask, mid.y, np.nan)
    span = float(np.nanmax(np.abs(np.concatenate([Y[ks].ravel(), model.ravel()])))) * 1.2 or 0.1
    fig = plt.figure(figsize=FRAME_SIZE, dpi=DPI)
    images = []
    for n, k in enumerate(ks):
        fig.clear()
        ax = fig.add_subplot(1, 1, 1)
        ax.plot(mid.x[k], Y[k], "o", ms=4, color="C0", label="recorded")
        ax.plot(xs, model[n], "-", color="C3", lw=1.6, label="fitted (eq 10-11)")
        ax.set(xlim=(-0.02, 1.02), ylim=(-span, span), xlabel="x / L (from the head)", ylabel="y / L")
        ax.legend(fontsize=7, loc="upper left")
        ax.set_title(f"{title} f = {float(p.frequency):.3g} Hz, wavelength {float(p.wavelength):.3g} L, "
                     f"m = {float(p.m):.3g}\nframe {int(mid.frame[k])}, t = {mid.t[k]:.3f} s", fontsize=9)
        if caption:
            fig.text(0.01, 0.01, caption[:150], fontsize=5)
        fig.subplots_adjust(left=0.1, right=0.97, bottom=0.18, top=0.84)
        images.append(_render(fig))
    plt.close(fig)
    return write_animation(images, path, fps)


def fit_figure(res, path, *, title: str = "", caption: str = "", instants: int = 6):
    """Write the three-panel figure of a ``fit.FitResult`` to ``path`` (png, jpg, svg or pdf by its suffix; atomically)."""
    from diffgait import fit, nonharmonic

    check_figure_path(path)
    plt = _pyplot()

    mid, p, st = res.midlines, res.params, res.stats
    M = mid.mask
    Y = np.where(M, mid.y, np.nan)
    f = float(p.frequency)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), gridspec_kw=dict(width_ratios=[1.1, 1, 1.1]))

    ax = axes[0]
    period_frames = max(1, int(round(mid.fps / f)))
    good = np.flatnonzero(M.mean(axis=1) >= 0.8)
    start = int(good[0]) if good.size else 0
    picks = [min(start + int(round(i * period_frames / instants)), M.shape[0] - 1) for i in range(instants)]
    amp = np.nanmax(np.abs(Y - np.nanmean(Y))) if np.isfinite(Y).any() else 0.1
    gap = 2.2 * amp
    Xd = np.linspace(0, 1, 200)
    for i, k in enumerate(picks):
        c = plt.cm.viridis(i / max(instants - 1, 1))
        off = -i * gap
        ax.plot(mid.x[k], Y[k] + off, "o", ms=3.5, color=c)
        xs = np.linspace(np.nanmin(mid.x[k]) if np.isfinite(mid.x[k]).any() else 0, np.nanmax(mid.x[k]) if
                         np.isfinite(mid.x[k]).any() else 1, 200)
        ax.plot(xs, np.asarray(fit.wave_model(p, xs, mid.t[k])) + off, "-", lw=1.4, color=c,
                label=f"t = {mid.t[k]:.3f} s")
    ax.set_xlabel("x / L (from the head)")
    ax.set_ylabel("y / L (instants offset)")
    ax.set_title("(a) recorded (dots) and fitted (lines)")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3)
    ax.set_xlim(-0.05, 1.1)

    ax = axes[1]
    Xbar = np.nanmean(np.where(M, mid.x, np.nan), axis=0)
    Y0 = np.where(M, mid.y, 0.0)
    P0 = np.where(M, st["prediction"], 0.0)
    _, _, A_d, ph_d, _ = fit.phase_slope_estimate(Y0, M, mid.t, Xbar, f)
    _, _, A_m, ph_m, _ = fit.phase_slope_estimate(P0, M, mid.t, Xbar, f)
    b1 = float(nonharmonic.harmonic_coefficients(float(p.m), p.harmonics)[0])
    ax.plot(Xbar, A_d, "o", color="C0", label="recorded amplitude")
    ax.plot(Xbar, A_m, "x", color="C1", label="fitted amplitude")
    ax.plot(Xd, np.abs(np.asarray(p.gait_envelope()(Xd))) * b1, "-", color="C1", lw=1, label="|E(x)| b_1")
    ax.set_xlabel("x / L")
    ax.set_ylabel("first-harmonic amplitude / L")
    ax.set_title("(b) envelope and phase along the body")
    ax2 = ax.twinx()
    shift = ph_d[np.nanargmax(A_d)] - ph_m[np.nanargmax(A_d)]
    ph_m = ph_m + 2 * math.pi * np.round(shift / (2 * math.pi))
    ax2.plot(Xbar, ph_d / (2 * math.pi), "s", ms=4, mfc="none", color="C2", label="recorded phase")
    ax2.plot(Xbar, ph_m / (2 * math.pi), "-", color="C3", lw=1, label="fitted phase")
    ax2.set_ylabel("phase / 2 pi (cycles)")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3)

    ax = axes[2]
    scale, unit = (mid.length * 1e3, "mm") if mid.unit == "m" else (1.0, "L")
    R = st["residuals"] * scale
    lim = np.nanpercentile(np.abs(R), 99) if np.isfinite(R).any() else 1.0
    im = ax.imshow(R.T, aspect="auto", origin="lower", cmap="RdBu_r", vmin=-lim, vmax=lim,
                   extent=[mid.t[0], mid.t[-1], mid.s[0], mid.s[-1]], interpolation="nearest")
    fig.colorbar(im, ax=ax, label=f"fitted - recorded ({unit})")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("arc length s / L")
    ax.set_title(f"(c) residuals: R^2 = {st['r2']:.3f}")

    lam = float(p.wavelength)
    fig.suptitle(f"{title}  f = {f:.3g} Hz, wavelength = {lam:.3g} L, m = {float(p.m):.3g}, "
                 f"{p.harmonics} harmonics, {'backward' if p.backward else 'forward'}", fontsize=11)
    if caption:
        fig.text(0.5, 0.01, caption, ha="center", va="bottom", fontsize=7, wrap=True)
    fig.tight_layout(rect=(0, 0.05 if caption else 0, 1, 0.95))
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return Path(path)
