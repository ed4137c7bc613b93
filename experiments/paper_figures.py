"""Reproduce the paper's waveform figures: Fig. 8, a Fig. 10a-like fin wave, Fig. 12a.

Writes under ``--out`` (default ``results/``):

* ``fig8_half_wave.png``: the cubic half-wave for m < 1, m = 1, m > 1 (derived eq 8), with
  the printed eq (8) beside it (the erratum), and the odd expansion of eq (9).
* ``fig10a_manta_harmonic.png``: harmonic wave with the quadric envelope on the manta's
  three-ray fin at several instants, ray tips marked.
* ``fig12a_knifefish_nonharmonic.png``: the non-harmonic wave (m = 1.5, 3 harmonics) on the
  eight-ray fin at several instants, ray tips marked.
* ``partial_sums.png``: the spline against its 1, 2, 3, 5-harmonic partial sums.
* ``paper_figures.json``: every number behind them, and the paper-vs-exact angle gap.

Run: ``python experiments/paper_figures.py [--quick] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import diffgait as dg  # noqa: E402
from diffgait._io import atomic_write_text  # noqa: E402

M_SHAPES = (0.6, 1.0, 1.8)


def fig8(out: Path, n: int) -> dict:
    t = np.linspace(0.0, 0.5, n)
    full = np.linspace(-0.5, 0.5, 2 * n)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    record = {}
    for m, colour in zip(M_SHAPES, ("tab:blue", "tab:green", "tab:red")):
        y = np.asarray(dg.half_wave(t, m, 1.0))
        tm = float(dg.peak_time(m, 1.0))
        ax1.plot(t, y, color=colour, label=f"m = {m:g} (t_m = {tm:.3f} T)")
        ax1.plot([tm], [1.0], "o", color=colour, ms=4)
        printed = dg.printed_spline_coefficients(m, 1.0)
        yp = sum(float(c) * t ** (3 - k) for k, c in enumerate(printed))
        ax1.plot(t, yp, ":", color=colour, lw=1)
        ax2.plot(full, np.asarray(dg.unit_wave(full, m, 1.0)), color=colour, label=f"m = {m:g}")
        b = [float(c) for c in dg.spline_coefficients(m, 1.0)]
        record[f"{m:g}"] = {"t_m_over_T": tm, "B3_B2_B1_B0_T1": b,
                            "printed_B3_B2_B1_B0_T1": [float(c) for c in printed],
                            "printed_theta_at_t_m": float(sum(c * tm ** (3 - k) for k, c in enumerate(map(float, printed)))),
                            "printed_theta_at_half_T": float(sum(c * 0.5 ** (3 - k) for k, c in enumerate(map(float, printed))))}
    ax1.set(xlabel="t / T", ylabel="theta / A", title="Fig. 8: half-wave (solid: derived eq 8; dotted: as printed)",
            ylim=(-1.6, 1.3))
    ax1.axhline(0, color="k", lw=0.5)
    ax1.legend(fontsize=8, loc="lower left")
    ax2.set(xlabel="t / T", ylabel="theta / A", title="Eq. (9): odd expansion over one period")
    ax2.axhline(0, color="k", lw=0.5)
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig8_half_wave.png", dpi=120)
    plt.close(fig)
    return record


def _fin_figure(out: Path, name: str, preset, params, title: str, n: int, angle: str) -> dict:
    rays = preset.rays()
    x_rays = np.asarray(rays.positions)
    x = np.linspace(x_rays[0], x_rays[-1], n)
    period = 1.0 / float(params.frequency)
    instants = np.arange(4) * period / 4
    fig, ax = plt.subplots(figsize=(9.5, 3.8))
    env = np.asarray(params.envelope(x))
    peak = dg.wave_peak(None if params.m is None else float(params.m), params.harmonics)
    ax.fill_between(x * 1e3, -env * peak * 1e3, env * peak * 1e3, color="0.92", label="envelope x waveform peak")
    theta = np.asarray(dg.ray_angles(instants, rays, params, angle))
    tips = np.asarray(dg.ray_tips(theta, rays))
    for k, (ti, colour) in enumerate(zip(instants, ("tab:blue", "tab:orange", "tab:green", "tab:red"))):
        y = np.asarray(dg.body_wave(x, ti, params.envelope, params.wavelength, params.frequency,
                                    m=params.m, harmonics=params.harmonics, backward=params.backward))
        ax.plot(x * 1e3, y * 1e3, color=colour, label=f"t = {ti:.3f} s")
        ax.plot(x_rays * 1e3, tips[k] * 1e3, "o", color=colour, ms=5)
    ax.set(xlabel="x along the fin base (mm)", ylabel="lateral displacement (mm)", title=title)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(out / name, dpi=120)
    plt.close(fig)
    return {"instants_s": instants.tolist(), "ray_angles_deg": np.degrees(theta).round(4).tolist(),
            "ray_tips_mm": (tips * 1e3).round(4).tolist(), "positions_mm": (x_rays * 1e3).tolist(),
            "angle_form": angle}


def partial_sums(out: Path, m: float, n: int) -> dict:
    phase = np.linspace(0, 2 * np.pi, n)
    spline = np.asarray(dg.unit_wave(phase, m, 2 * np.pi))
    fig, ax = plt.subplots(figsize=(7, 3.8))
    ax.plot(phase / (2 * np.pi), spline, "k", lw=2.5, label="spline (eq 9)")
    errors = {}
    for j in range(1, 11):
        w = np.asarray(dg.fourier_wave(phase, dg.harmonic_coefficients(m, j)))
        errors[j] = float(np.max(np.abs(w - spline)))
        if j in (1, 2, 3, 5):
            ax.plot(phase / (2 * np.pi), w, lw=1.2, label=f"{j} harmonic{'s' if j > 1 else ''}")
    ax.set(xlabel="t / T", ylabel="W", title=f"Partial sums of eq (10), m = {m:g}")
    ax.axhline(0, color="k", lw=0.5)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "partial_sums.png", dpi=120)
    plt.close(fig)
    return {"m": m, "b": [float(v) for v in dg.harmonic_coefficients(m, 10)], "max_error_by_harmonics": errors}


def angle_gap_table() -> dict:
    w = np.linspace(-1, 1, 20001)
    return {f"{a}": float(np.degrees(np.max(np.abs(np.arcsin(np.sin(math.radians(a)) * w) - math.radians(a) * w))))
            for a in (15, 30, 45, 60, 75)}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="coarse sampling, for tests")
    parser.add_argument("--out", default="results", help="output folder")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    n = 101 if args.quick else 801

    knife = dg.get_preset("knifefish8")
    manta = dg.get_preset("manta")
    result = {
        "fig8": fig8(out, n),
        "fig10a_manta": _fin_figure(out, "fig10a_manta_harmonic.png", manta, manta.gait_params(),
                                    "Fig. 10a-like: harmonic wave, quadric envelope, three rays", n, "exact"),
        "fig12a_knifefish": _fin_figure(out, "fig12a_knifefish_nonharmonic.png", knife,
                                        knife.gait_params(m=1.5, harmonics=3),
                                        "Fig. 12a-like: non-harmonic wave (m = 1.5, 3 harmonics), eight rays", n, "exact"),
        "partial_sums": partial_sums(out, 1.5, n),
        "paper_vs_exact_angle_gap_deg_by_peak_deg": angle_gap_table(),
        "harmonics_b1_b2_b3": {f"{m:g}": [float(v) for v in dg.harmonic_coefficients(m, 3)] for m in (0.5,) + M_SHAPES + (2.0,)},
        "M_RANGE": list(dg.M_RANGE),
    }
    atomic_write_text(out / "paper_figures.json", json.dumps(result, indent=1) + "\n")

    print(f"{'m':>5} {'t_m/T':>7} {'B3':>10} {'B2':>10} {'B1':>9} {'b1':>8} {'b2':>8} {'b3':>8}")
    for m in (0.5,) + M_SHAPES + (2.0,):
        b = [float(c) for c in dg.spline_coefficients(m, 1.0)]
        h = result["harmonics_b1_b2_b3"][f"{m:g}"]
        print(f"{m:5.2f} {float(dg.peak_time(m)):7.4f} {b[0]:10.3f} {b[1]:10.3f} {b[2]:9.3f} {h[0]:8.4f} {h[1]:8.4f} {h[2]:8.4f}")
    errs = result["partial_sums"]["max_error_by_harmonics"]
    print("max |partial sum - spline| (m = 1.5):", ", ".join(f"n={k}: {v:.4f}" for k, v in errs.items() if k in (1, 2, 3, 5, 10)))
    print(f"figures and JSON in {out}/")
    return result


if __name__ == "__main__":
    main()
