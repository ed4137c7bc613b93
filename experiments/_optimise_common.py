"""Shared by ``optimise_knifefish.py``, ``optimise_manta.py`` and ``harmonic_count.py``: their
command line; run a preset's objectives over several gait spaces against the analytic baseline,
score every gait on every objective, plot."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from diffgait import hydro, optimize_job  # noqa: E402

UNITS = {"speed": " (m/s)", "thrust": " (N)", "efficiency": ""}
OBJECTIVES = tuple(UNITS)  # the fin robots' three objectives, as these experiments compare them
LABELS = {"analytic": "analytic (eq 4)", "harmonic": "sine-opt", "nonharmonic": "nonharmonic-opt",
          "gated": "gated-opt"}


def parse_args(description: str, argv, quick_help: str) -> tuple[argparse.Namespace, Path]:
    """The experiments' command line, ``[--quick] [--out DIR]``: (args, output folder)."""
    ap = argparse.ArgumentParser(description=description.splitlines()[0])
    ap.add_argument("--out", default="results", help="output folder (default results/)")
    ap.add_argument("--quick", action="store_true", help=quick_help)
    args = ap.parse_args(argv)
    return args, Path(args.out)


def scorers(preset):
    """Jitted ``GaitParams -> value`` for every objective."""
    return {name: jax.jit(lambda p, name=name: hydro.objective(name, preset, p)) for name in OBJECTIVES}


def compare(preset, spaces, *, objectives, steps, starts, harmonics, out: Path, seed: int = 0) -> tuple[dict, dict]:
    """Run ``diffgait optimize`` jobs for every (objective, space); returns (doc, gaits)."""
    score = scorers(preset)
    runs, gaits = {}, {}
    t0 = time.time()
    for name in objectives:
        for space in spaces:
            cfg = optimize_job.JobConfig(preset=preset.name, objective=name, steps=steps, starts=starts, seed=seed,
                                         waveform=space, harmonics=harmonics)
            t1 = time.time()
            job = optimize_job.run_job(cfg)
            optimize_job.write_outputs(job, out / f"{name}_{space}")
            d = job["json"]
            gaits[(name, "analytic")] = job["baseline"]
            gaits[(name, space)] = job["final"]
            runs[f"{name}/{space}"] = {
                "objective": name, "space": space, "baseline": d["baseline"]["objective"],
                "optimised": d["optimised"]["objective"],
                "optimised_before_rounding": d["optimised"]["objective_before_rounding"],
                "relative_improvement": d["improvement"]["relative"], "params": d["optimised"]["params"],
                "baseline_params": d["baseline"]["params"],
                "constraints": d["constraints"], "baseline_constraints": d["baseline"]["constraints"],
                "best_start": d["best_start"], "final_loss_per_start": d["final_loss_per_start"],
                "seconds": time.time() - t1,
            }
    cross = {}
    for name in objectives:
        for kind in ("analytic",) + tuple(spaces):
            cross[f"{name}/{kind}"] = {k: float(f(gaits[(name, kind)])) for k, f in score.items()}
    doc = {"preset": preset.name, "steps": steps, "starts": starts, "seed": seed, "harmonics": harmonics,
           "harmonic_cost": optimize_job.JobConfig().harmonic_cost, "objectives": list(objectives),
           "spaces": list(spaces), "runs": runs, "cross_objectives": cross, "elapsed_s": time.time() - t0}
    return doc, gaits


def table(doc) -> str:
    """Every gait on every objective, with its parameters and the gain on its own objective."""
    lines = [f"{'optimised for':13s} {'gait':16s} {'speed m/s':>10s} {'thrust N':>10s} {'efficiency':>10s} "
             f"{'m':>6s} {'n':>3s} {'f Hz':>6s} {'lam mm':>7s} {'maxA deg':>8s} {'gain':>8s}"]
    for name in doc["objectives"]:
        for kind in ["analytic"] + doc["spaces"]:
            c = doc["cross_objectives"][f"{name}/{kind}"]
            if kind == "analytic":
                p = doc["runs"][f"{name}/{doc['spaces'][0]}"]["baseline_params"]
                extra = (f"{'-':>6s} {'-':>3s} {p['frequency_hz']:6.3f} {p['wavelength_mm']:7.1f} "
                         f"{max(p['ray_amplitudes_deg']):8.2f} {'':>8s}")
            else:
                r = doc["runs"][f"{name}/{kind}"]
                p = r["params"]
                m = "-" if p["m"] is None else f"{p['m']:.3f}"
                n = "-" if p["harmonics"] is None else str(p["harmonics"])
                extra = (f"{m:>6s} {n:>3s} {p['frequency_hz']:6.3f} {p['wavelength_mm']:7.1f} "
                         f"{max(p['ray_amplitudes_deg']):8.2f} {_percent(r['relative_improvement'])}")
            lines.append(f"{name:13s} {LABELS[kind]:16s} {c['speed']:10.4f} {c['thrust']:10.4f} "
                         f"{c['efficiency']:10.4f} {extra}")
    return "\n".join(lines)


def figure(path: Path, doc, gaits, title: str) -> None:
    """Bars: each gait scored on each objective; last panel: the optimised waveforms."""
    names = doc["objectives"]
    kinds = ["analytic"] + doc["spaces"]
    fig, axes = plt.subplots(1, 4, figsize=(17, 3.9))
    width = 0.8 / len(kinds)
    for j, name in enumerate(OBJECTIVES):
        ax = axes[j]
        x = np.arange(len(names))
        for k, kind in enumerate(kinds):
            vals = [doc["cross_objectives"][f"{opt}/{kind}"][name] for opt in names]
            ax.bar(x + (k - (len(kinds) - 1) / 2) * width, vals, width, label=LABELS[kind],
                   color=("0.6", "C0", "C3", "C2")[k])
        ax.set_xticks(x, [f"opt. for\n{n}" for n in names], fontsize=8)
        ax.set(title=f"{name}{UNITS[name]} of each gait", ylabel=name + UNITS[name])
        if j == 0:
            ax.legend(fontsize=7)
    ax = axes[3]
    phase = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.degrees(phase), np.sin(phase), "k--", lw=1, label="analytic (sine)")
    last = doc["spaces"][-1]
    for name, colour in zip(names, ("C3", "C2", "C1")):
        p = gaits[(name, last)]
        tag = "" if p.m is None else f" m={float(p.m):.2f}, n={p.harmonics}"
        ax.plot(np.degrees(phase), np.asarray(p.waveform(jnp.asarray(phase))), color=colour, label=f"{name}:{tag}")
    ax.set(xlabel="phase (deg)", ylabel="unit waveform W", title=f"{LABELS[last]} waveforms")
    ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _percent(relative) -> str:
    """The relative improvement as a percentage, or a dash where the baseline is about zero."""
    return f"{'-':>8s}" if relative is None else f"{100 * relative:+7.1f}%"
