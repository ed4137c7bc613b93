"""The soft harmonic count against the discrete sweep over n (eq 11's number of terms).

The gated gait (``diffgait.optimize``, ``waveform="gated"``) multiplies harmonic j of eq (11)
by a nested gate ``g_j`` in [0, 1] and pays ``c`` per unit of ``sum_{j>=2} g_j``; at the end the
gates are rounded (harmonics with ``g_j >= 1/2`` kept). The discrete alternative optimises one
gait per fixed n = 1..N and picks the n with the best ``score_n - c (n - 1)``. Two problems:

A. **Fit** (a known answer). The target is the exact non-harmonic wave (the spline of eq 9, the
   infinite series) at m = 1.8 on the eight-ray fin at the analytic envelope, wavelength and
   frequency, over one period; the loss is the relative squared ray-angle error. Every extra
   harmonic lowers the truncation error, so the best n grows as c falls.
B. **Efficiency** (the surrogate, ``diffgait optimize`` jobs): Froude efficiency of knifefish8
   under the servo limits, normalised by the analytic gait's, with the default cost.

For each, the JSON records every discrete n's optimum, the soft run's gates, soft count,
rounded n and score, the discrete choice, and the regret of the soft choice (discrete best
score minus the soft run's rounded score, >= 0 up to optimiser noise), also after a short
polish of the rounded gait with its n fixed (``optimize.fixed_count``), which removes what the
partial gates had bent the other parameters to.

Writes under ``--out`` (default ``results/``): ``harmonic_count.json``, ``harmonic_count.png``.

Run: ``python experiments/harmonic_count.py [--quick] [--out DIR]``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _optimise_common as common  # noqa: E402

import diffgait as dg  # noqa: E402
from diffgait import losses, optimize, optimize_job  # noqa: E402
from diffgait._io import atomic_write_text  # noqa: E402

M_TARGET = 1.8


def fit_study(n_max: int, costs, steps: int, starts: int) -> dict:
    """Problem A: fit the exact m = 1.8 wave; discrete n = 1..n_max against the gated count."""
    preset = dg.get_preset("knifefish8")
    target_gait = preset.gait_params(m=M_TARGET, harmonics=None)  # the exact spline (eq 9)
    t = dg.sample_times(float(target_gait.frequency), 64.0, 1.0)
    rays = preset.rays()
    target = dg.ray_angles(t, rays, target_gait)
    fit = optimize.FitTerm(jnp.asarray(t), target)
    start_gait = preset.gait_params()
    discrete = []
    for n in range(1, n_max + 1):
        space = optimize.GaitSpace.from_preset(preset, waveform="nonharmonic", harmonics=n)
        res = optimize.optimise(optimize.Problem(space, fit=fit), space.from_gait(start_gait), steps=steps,
                                starts=starts, seed=0, learning_rate=0.05, chunk=steps)
        discrete.append({"n": n, "fit": res.loss, "m": float(res.params.m)})
    fits = np.array([d["fit"] for d in discrete])
    soft = []
    space = optimize.GaitSpace.from_preset(preset, waveform="gated", harmonics=n_max)
    for c in costs:
        prob = optimize.Problem(space, fit=fit, harmonic_cost=c)
        res = optimize.optimise(prob, space.from_gait(start_gait), steps=steps, starts=starts, seed=0,
                                learning_rate=0.05, chunk=steps)
        rounded = optimize.rounded_gait(space, res.raw)
        n_soft = int(rounded.harmonics)
        fit_rounded = float(losses.waveform_fit_loss(rounded, rays, jnp.asarray(t), target))
        # polish: the rounded gait re-optimised with its n fixed (the gates' partial values are gone)
        fixed = optimize.fixed_count(prob, n_soft)
        pol = optimize.optimise(fixed, fixed.space.from_gait(rounded), steps=steps // 2, starts=1, seed=0,
                                learning_rate=0.02, chunk=steps // 2)
        fit_polished = min(pol.loss, fit_rounded)
        totals = fits + c * (np.arange(1, n_max + 1) - 1)
        n_best = int(np.argmin(totals)) + 1
        soft.append({
            "cost": c, "gates": np.asarray(res.params.gates).round(6).tolist(),
            "soft_count": float(space.soft_count(res.raw)), "rounded_n": n_soft,
            "soft_loss": res.loss, "rounded_fit": fit_rounded, "rounded_total": fit_rounded + c * (n_soft - 1),
            "polished_fit": fit_polished, "polished_total": fit_polished + c * (n_soft - 1),
            "discrete_n": n_best, "discrete_total": float(totals[n_best - 1]),
            "regret": fit_rounded + c * (n_soft - 1) - float(totals[n_best - 1]),
            "regret_polished": fit_polished + c * (n_soft - 1) - float(totals[n_best - 1]),
            "m": float(res.params.m),
        })
    return {"m_target": M_TARGET, "n_max": n_max, "steps": steps, "starts": starts, "discrete": discrete,
            "soft": soft}


def efficiency_study(n_max: int, steps: int, starts: int) -> dict:
    """Problem B: knifefish8 efficiency, discrete n against the gated count at the default cost."""
    base = optimize_job.JobConfig(preset="knifefish8", objective="efficiency", steps=steps, starts=starts)
    discrete = []
    for n in range(1, n_max + 1):
        job = optimize_job.run_job(base.replace(waveform="nonharmonic", harmonics=n))
        d = job["json"]
        discrete.append({"n": n, "objective": d["optimised"]["objective"], "m": d["optimised"]["params"]["m"],
                         "baseline": d["baseline"]["objective"]})
    c = base.harmonic_cost
    ref = abs(discrete[0]["baseline"])
    scores = np.array([d["objective"] / ref - c * (d["n"] - 1) for d in discrete])
    job = optimize_job.run_job(base.replace(waveform="gated", harmonics=n_max))
    d = job["json"]
    n_soft = d["optimised"]["params"]["harmonics"]
    soft_score = d["optimised"]["objective"] / ref - c * (n_soft - 1)
    n_best = int(np.argmax(scores)) + 1
    return {"objective": "efficiency", "cost": c, "n_max": n_max, "steps": steps, "starts": starts,
            "baseline": discrete[0]["baseline"], "discrete": discrete, "discrete_scores": scores.tolist(),
            "discrete_n": n_best,
            "soft": {"gates": d["optimised"]["params"]["gates"], "soft_count": d["optimised"]["params"]["soft_harmonic_count"],
                     "rounded_n": n_soft, "objective": d["optimised"]["objective"],
                     "objective_before_rounding": d["optimised"]["objective_before_rounding"],
                     "m": d["optimised"]["params"]["m"], "score": soft_score},
            "regret": float(scores[n_best - 1] - soft_score)}


def main(argv=None) -> dict:
    args, out = common.parse_args(__doc__, argv, "the fit study only, small (for tests)")
    t0 = time.time()
    if args.quick:
        doc = {"fit": fit_study(2, (1e-4,), steps=120, starts=2)}
    else:
        doc = {"fit": fit_study(6, (1e-5, 1e-4, 1e-3, 1e-2), steps=800, starts=4),
               "efficiency": efficiency_study(5, steps=300, starts=4)}
    doc["elapsed_s"] = time.time() - t0
    atomic_write_text(out / "harmonic_count.json", json.dumps(doc, indent=2) + "\n")
    _figure(out / "harmonic_count.png", doc)
    print(table(doc))
    return doc


def table(doc) -> str:
    f = doc["fit"]
    lines = [f"A. fit to the exact m = {f['m_target']} wave: discrete optimum per n",
             "   n  fit loss      m"]
    lines += [f"  {d['n']:2d}  {d['fit']:.3e}  {d['m']:.3f}" for d in f["discrete"]]
    lines.append("   cost    soft count  rounded n  discrete n  rounded total  polished total  discrete total  "
                 "regret  (polished)")
    lines += [f"  {s['cost']:.0e}  {s['soft_count']:10.3f}  {s['rounded_n']:9d}  {s['discrete_n']:10d}  "
              f"{s['rounded_total']:13.4e}  {s['polished_total']:14.4e}  {s['discrete_total']:14.4e}  "
              f"{s['regret']:+.2e}  ({s['regret_polished']:+.2e})" for s in f["soft"]]
    if "efficiency" in doc:
        e = doc["efficiency"]
        lines.append(f"B. knifefish8 efficiency (baseline {e['baseline']:.4f}), cost {e['cost']} per harmonic")
        lines.append("   n  efficiency  score (eff/base - cost (n-1))")
        lines += [f"  {d['n']:2d}  {d['objective']:.4f}      {s:.4f}" for d, s in zip(e["discrete"], e["discrete_scores"])]
        s = e["soft"]
        lines.append(f"  soft: count {s['soft_count']:.3f} -> n = {s['rounded_n']}, efficiency {s['objective']:.4f} "
                     f"(before rounding {s['objective_before_rounding']:.4f}), score {s['score']:.4f}; "
                     f"discrete best n = {e['discrete_n']}; regret {e['regret']:+.2e}")
    return "\n".join(lines)


def _figure(path: Path, doc) -> None:
    f = doc["fit"]
    panels = 3 if "efficiency" in doc else 2
    fig, axes = plt.subplots(1, panels, figsize=(5 * panels, 3.8))
    n = np.array([d["n"] for d in f["discrete"]])
    fits = np.array([d["fit"] for d in f["discrete"]])
    ax = axes[0]
    ax.semilogy(n, fits, "k.-", label="fit loss of the best n-term gait")
    for k, s in enumerate(f["soft"]):
        c = s["cost"]
        ax.semilogy(n, fits + c * (n - 1), "--", color=f"C{k}", lw=1, label=f"+ cost {c:.0e} (n - 1)")
        ax.semilogy([s["discrete_n"]], [s["discrete_total"]], "o", color=f"C{k}", mfc="none", ms=9)
        ax.semilogy([s["rounded_n"]], [s["rounded_total"]], "x", color=f"C{k}", ms=8)
        ax.semilogy([s["rounded_n"]], [s["polished_total"]], "+", color=f"C{k}", ms=10)
    ax.set(xlabel="harmonics n", ylabel="loss", title=f"A: fit to the exact m = {f['m_target']} wave\n"
           "(o: discrete choice, x: rounded soft count, +: polished)")
    ax.legend(fontsize=7)
    ax = axes[1]
    width = 0.8 / len(f["soft"])
    for k, s in enumerate(f["soft"]):
        j = np.arange(1, len(s["gates"]) + 1)
        ax.bar(j + (k - (len(f["soft"]) - 1) / 2) * width, s["gates"], width, color=f"C{k}",
               label=f"cost {s['cost']:.0e}: count {s['soft_count']:.2f} -> n = {s['rounded_n']}")
    ax.axhline(0.5, color="k", lw=0.8, ls=":")
    ax.set(xlabel="harmonic j", ylabel="gate g_j", title="A: final gates (dotted: rounding threshold)", ylim=(0, 1.5),
           yticks=np.linspace(0, 1, 6))
    ax.legend(fontsize=7, ncol=2, loc="upper center")
    if "efficiency" in doc:
        e = doc["efficiency"]
        ax = axes[2]
        n = np.array([d["n"] for d in e["discrete"]])
        ax.plot(n, [d["objective"] for d in e["discrete"]], "k.-", label="best n-term gait")
        ax.axhline(e["baseline"], color="0.5", ls="--", lw=1, label="analytic baseline")
        s = e["soft"]
        ax.plot([s["rounded_n"]], [s["objective"]], "rx", ms=9, label=f"gated, rounded (count {s['soft_count']:.2f})")
        ax.set(xlabel="harmonics n", ylabel="Froude efficiency", title=f"B: knifefish8 efficiency, cost {e['cost']}")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
