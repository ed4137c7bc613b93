"""The paper's serial-chain example (Sec. IV, eq 12, Fig. 11): printed numbers against ours.

The chain: links {r_i} = {170, 120} mm, active length R = 300 mm, on
``y = 0.001 x^2 sin(2 pi f t + 2 pi x / 1200)`` (mm; eq 12 as printed, which in diffgait's
coordinates is the ``backward=True`` wave, ``diffgait.waves``). Printed results:
{A^s} = {7.59, 48.59} deg, {phi^s} = {7.53, 21.84} deg, for ``theta_i = A^s_i sin(2 pi f t + phi^s_i)``.

Ours: every joint placed on the wave at 512 instants of a period (``diffgait.chain``),
relative joint angles, first harmonic by the sine series over the period
(``chain.joint_harmonics``). Beside them, the closed-form readings that reproduce each
printed number (found by evaluating the candidate formulas; see README "chain").

Writes under ``--out`` (default ``results/``):

* ``fig11_serial_chain.png``: wave and chain at t = 0, 0.9, 1.8 s (f = 1/3.6 Hz, so 0, T/4,
  T/2): the exact chain, the chain driven by our first harmonics, and driven by the printed
  values.
* ``serial_joint_angles.png``: the two relative joint angles over a period: exact, our
  first-harmonic drive, the printed drive.
* ``paper_serial_example.json``: every number in the table.

Run: ``python experiments/paper_serial_example.py [--quick] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from diffgait import chain as C  # noqa: E402
from diffgait import robots  # noqa: E402
from diffgait._io import atomic_write_text  # noqa: E402

PRINTED = {"A1_deg": 7.59, "A2_deg": 48.59, "phi1_deg": 7.53, "phi2_deg": 21.84}
FIG11_TIMES = (0.0, 0.9, 1.8)


def _wrap_deg(a):
    return float((a + 180.0) % 360.0 - 180.0)


def reconstructions() -> dict:
    """Closed-form readings of the printed numbers (mm, deg), eq (12) as printed at t = 0."""
    r1, r2, R, lam = 170.0, 120.0, 300.0, 1200.0

    def y0(x):  # eq (12) at t = 0, mm
        return 0.001 * x * x * math.sin(2 * math.pi * x / lam)

    def fe(x):
        return 0.001 * x * x

    d = math.degrees
    phi1 = d(math.atan(y0(r1) / r1))
    return {
        "A1_deg": {"value": d(math.asin(y0(r1) / r1)),
                   "formula": "asin(f(r1, 0) / r1): eq (12) at x = r1 = 170 mm, t = 0 (22.46 mm), over r1"},
        "A2_deg": {"value": d(math.asin(fe(R) / r2)),
                   "formula": "asin(f_e(R) / r2) = asin(90 / 120): eq (2) at x = R = 300 mm with the second link's "
                              "length (= asin(f(R, 0) / r2), since sin(2 pi R / lambda) = 1 at k = 0.25)"},
        "phi1_deg": {"value": phi1,
                     "formula": "atan(f(r1, 0) / r1): the direction of the point (170, 22.46) mm from the origin"},
        "phi2_deg": {"value": d(math.atan((y0(R) - y0(r1)) / r2)) - round(phi1, 2),
                     "formula": "atan((f(R, 0) - f(r1, 0)) / r2) - phi1 = 29.37 - 7.53: the turn from the first "
                                "chord to a second chord rising 67.54 mm over a run taken as r2 = 120 mm "
                                "(21.846 with phi1 unrounded)"},
        "eq2_at_link_ends_deg": [d(math.asin(fe(r1) / r1)), d(math.asin(fe(r1 + r2) / r2))],
        "eq2_at_half_and_full_R_deg": [d(math.asin(fe(R / 2) / r1)), d(math.asin(fe(R) / r2))],
        "wave_phase_at_link_ends_deg": [d(2 * math.pi * r1 / lam), d(2 * math.pi * (r1 + r2) / lam)],
    }


def chain_numbers(preset, backward: bool, samples: int) -> dict:
    params = preset.gait_params(backward=backward)
    ch = C.preset_chain(preset)
    h = C.chain_harmonics(ch, params, n_harmonics=5, samples=samples)
    ha = C.chain_harmonics(ch, params, n_harmonics=5, samples=samples, relative=False)
    deg = np.degrees
    return {
        "direction": "backward (eq 12 as printed)" if backward else "forward (diffgait convention)",
        "relative_A_deg": deg(np.asarray(h.amplitude[:, 0])).tolist(),
        "relative_phi_deg": [_wrap_deg(v) for v in deg(np.asarray(h.phase[:, 0]))],
        "absolute_A_deg": deg(np.asarray(ha.amplitude[:, 0])).tolist(),
        "absolute_phi_deg": [_wrap_deg(v) for v in deg(np.asarray(ha.phase[:, 0]))],
        "relative_harmonics_A_deg": deg(np.asarray(h.amplitude)).tolist(),
        "higher_harmonic_variance_share": np.asarray(h.higher_fraction).tolist(),
        "first_harmonic_max_error_deg": deg(np.asarray(h.first_harmonic_error)).tolist(),
        "peak_relative_deg": None,
        "relative_at_t0_deg": None,
    }, params, h


def _on_wave_error(pts, wave, t):
    """Largest lateral distance of the joints from the wave, m: (S, n+1, 2) at times (S,)."""
    return float(np.max(np.abs(pts[..., 1] - np.asarray(wave(pts[..., 0], t[:, None])))))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="coarse sampling, for tests")
    parser.add_argument("--out", default="results", help="output folder")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    samples = 64 if args.quick else 512
    preset = robots.get_preset("paper-serial")
    f = float(preset.frequency)
    ch = C.preset_chain(preset)
    r = np.asarray(ch.link_lengths)

    printed_way, params, h = chain_numbers(preset, True, samples)
    forward, _, _ = chain_numbers(preset, False, samples)
    recon = reconstructions()
    wave = C.chain_wave(params)

    # the three drives over a period: exact, our first harmonic, the printed values
    t = C.cycle_times(f, samples)
    exact = np.asarray(C.chain_angles(jnp.asarray(t), ch, params))
    ours = np.asarray(C.harmonic_drive(jnp.asarray(t), h, f, n_terms=1))
    A_p = np.radians([PRINTED["A1_deg"], PRINTED["A2_deg"]])
    phi_p = np.radians([PRINTED["phi1_deg"], PRINTED["phi2_deg"]])
    printed = A_p * np.sin(2 * np.pi * f * t[:, None] + phi_p)
    printed_way["peak_relative_deg"] = np.degrees(np.max(np.abs(exact), axis=0)).tolist()
    printed_way["relative_at_t0_deg"] = np.degrees(exact[0]).tolist()
    base = np.stack([np.zeros_like(t), np.asarray(wave(jnp.zeros_like(jnp.asarray(t)), jnp.asarray(t)))], -1)
    gaps = {}
    for name, ang in (("exact", exact), ("first_harmonic", ours), ("printed", printed)):
        pts = np.asarray(C.forward_kinematics(ang, r, base))
        gaps[name] = _on_wave_error(pts, wave, t) * 1e3
    printed_way["joint_off_wave_max_mm"] = gaps

    # Fig. 11-like: wave and chain at t = 0, 0.9, 1.8 s
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.6), sharey=True)
    xs = np.linspace(0.0, 0.300, 61 if args.quick else 301)
    tt = jnp.asarray(FIG11_TIMES)
    pts_exact = np.asarray(C.chain_joints(tt, ch, params))
    drive_ours = np.asarray(C.harmonic_drive(tt, h, f, n_terms=1))
    tf = np.asarray(FIG11_TIMES)
    drive_printed = A_p * np.sin(2 * np.pi * f * tf[:, None] + phi_p)
    b3 = np.stack([np.zeros(3), np.asarray(wave(jnp.zeros(3), tt))], -1)
    fk_ours = np.asarray(C.forward_kinematics(drive_ours, r, b3))
    fk_printed = np.asarray(C.forward_kinematics(drive_printed, r, b3))
    fig11 = {}
    for k, ax in enumerate(axes):
        ti = FIG11_TIMES[k]
        ax.plot(xs * 1e3, np.asarray(wave(jnp.asarray(xs), ti)) * 1e3, color="0.6", lw=3, label="wave, eq (12)")
        ax.plot(xs * 1e3, 0.001 * (xs * 1e3) ** 2, ":", color="0.6", lw=1)
        ax.plot(xs * 1e3, -0.001 * (xs * 1e3) ** 2, ":", color="0.6", lw=1, label="envelope +-0.001 x^2")
        ax.plot(pts_exact[k, :, 0] * 1e3, pts_exact[k, :, 1] * 1e3, "o-", color="tab:blue", lw=2,
                label="chain, joints on the wave")
        ax.plot(fk_ours[k, :, 0] * 1e3, fk_ours[k, :, 1] * 1e3, "s--", color="tab:green", ms=4,
                label="first-harmonic drive (ours)")
        ax.plot(fk_printed[k, :, 0] * 1e3, fk_printed[k, :, 1] * 1e3, "^--", color="tab:red", ms=4,
                label="printed A^s, phi^s drive")
        ax.axvline(300, color="k", lw=0.5)
        ax.set(title=f"t = {ti:g} s ({ti * f:.2f} T)", xlabel="x (mm)", xlim=(-10, 320), aspect="equal")
        ax.grid(alpha=0.3)
        fig11[f"{ti:g}"] = {"exact_joints_mm": (pts_exact[k] * 1e3).tolist(),
                            "first_harmonic_joints_mm": (fk_ours[k] * 1e3).tolist(),
                            "printed_drive_joints_mm": (fk_printed[k] * 1e3).tolist()}
    axes[0].set_ylabel("y (mm)")
    axes[0].set_ylim(-150, 150)
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle("Fig. 11-like: links 170 + 120 mm on eq (12), f = 1/3.6 Hz (chosen: 0.9 s = T/4)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "fig11_serial_chain.png", dpi=110, bbox_inches="tight")
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for j, ax in enumerate(axes):
        ax.plot(t, np.degrees(exact[:, j]), color="tab:blue", lw=2, label="joints on the wave (exact)")
        ax.plot(t, np.degrees(ours[:, j]), "--", color="tab:green", label="first harmonic (ours)")
        ax.plot(t, np.degrees(printed[:, j]), "--", color="tab:red", label="printed A^s sin(2 pi f t + phi^s)")
        ax.set(title=f"joint {j + 1} (relative angle)", xlabel="t (s)", ylabel="angle (deg)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "serial_joint_angles.png", dpi=110)
    plt.close(fig)

    result = {
        "frequency_hz": f,
        "fig11_times_s": list(FIG11_TIMES),
        "printed": PRINTED,
        "reconstruction": recon,
        "ours_eq12_as_printed": printed_way,
        "ours_forward": forward,
        "fig11": fig11,
        "samples_per_period": samples,
    }
    atomic_write_text(out / "paper_serial_example.json", json.dumps(result, indent=1) + "\n")

    A, P = printed_way["relative_A_deg"], printed_way["relative_phi_deg"]
    print(f"{'quantity':<8}{'printed':>9}{'reconstructed':>15}{'ours (exact chain)':>20}")
    for i in (1, 2):
        print(f"{f'A{i}':<8}{PRINTED[f'A{i}_deg']:>9.2f}{recon[f'A{i}_deg']['value']:>15.3f}{A[i - 1]:>20.3f}")
    for i in (1, 2):
        print(f"{f'phi{i}':<8}{PRINTED[f'phi{i}_deg']:>9.2f}{recon[f'phi{i}_deg']['value']:>15.3f}{P[i - 1]:>20.3f}")
    print(f"forward-wave phases (diffgait convention): {forward['relative_phi_deg'][0]:.3f}, "
          f"{forward['relative_phi_deg'][1]:.3f} deg")
    print("largest joint distance from the wave, mm: " + ", ".join(f"{k} {v:.2f}" for k, v in gaps.items()))
    return result


if __name__ == "__main__":
    main()
