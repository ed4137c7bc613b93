"""Gaits that transfer: MuJoCo stands in for the robot in the tank, and the loop a user runs
(suggest -> swim the trials -> calibrate -> optimise) is scored on gaits it never saw.

Robots (the model's coefficients are each robot file's, the multibody defaults):

* ``carangiform4``, the preset (head and four links, 0.40 m);
* ``fish4``, the README's four-link fish (``tests/fixtures/robots/fish4.toml``, 0.33 m);
* ``tuna3``, this experiment's own: a deep head of 160 mm and three short links (70, 55,
  45 mm), sections 60 -> 14 mm wide and 70 -> 16 mm deep, 0.9 kg, a thunniform envelope
  (5, 12, 25, 40 mm), stiffer servos (45 deg, 360 deg/s, 0.5 N m). Its file is ``TUNA3`` below.

"The robot" is MuJoCo in two versions (``diffgait.mujoco_sim``): its fluid model as it ships
(``added_mass="mujoco"``) and as diffgait completes it (``"complete"``, the lateral added mass
and added yaw inertia MuJoCo leaves out). Neither is the model calibrated; both are engines
the model was not fitted to. Per robot and engine:

(a) **Prediction.** ``diffgait suggest --n 8`` (the first design: the first 8 playable points
    of its Sobol sequence) is swum in MuJoCo as ``simulate --trials`` does (speed, heading rate,
    the servos' mechanical power), ``diffgait calibrate`` fits the multibody model's four
    coefficients to those 8 trials (every measured column; where the fit names a flat direction
    the named coefficients are dropped and the fit rerun, as its message tells a user to, and
    the JSON says so). The held-out gaits are a second Sobol sequence (seed ``SWEEP_SEED``) of
    playable gaits (the same checks ``suggest`` makes), none of them a trial: the sweep of (b).
    Reported: the median |predicted / measured - 1| of the speed and the Spearman rank
    correlation (``scipy.stats.spearmanr``), before (the robot file's coefficients) and after
    calibration, over the held-out gaits MuJoCo settled on (the unsettled are counted).
(b) **Regret.** ``diffgait optimize`` (speed, ``OPT_STEPS`` steps, ``OPT_STARTS`` starts) on
    the robot file (nominal), on the calibrated file, and with ``--robust --samples
    ROBUST_SAMPLES`` on the calibrated file (its posterior). Each optimum is swum in MuJoCo;
    regret = 1 - U(optimum) / max U(sweep), the sweep's best being the best of the held-out
    gaits (>= 200 in a full run). The optimiser's gait space is wider than the sweep's (the
    envelope's shape is free, the sweep only scales it), so a negative regret means the optimum
    beat every swept gait.
(c) **Coverage.** Synthetic trials made by diffgait at known coefficients (the robot file's
    times ``TRUTH_FACTORS``) on ``COVERAGE_TRIALS`` suggested gaits, speed and power with 5 %
    log-normal noise and the heading rate with 0.01 rad/s, one draw per seed; each calibrated
    as a user's trials are; the fraction of the 95 % intervals that hold the truth, per
    coefficient (target about 0.95; with 100 seeds a binomial 95 % band of 0.91-0.99). Two
    versions: the Laplace intervals over ``COVERAGE_SEEDS`` seeds (``bootstrap=0``: a fit in
    seconds), and the intervals as ``calibrate`` reports them (a parametric bootstrap where the
    Laplace one is poor, 40 refits: a minute a fit on two cores) over the first
    ``bootstrap_seeds``. (c) involves no MuJoCo and runs on ``carangiform4``.

Targets (issue): calibrated median error <= 15 %, Spearman >= 0.85, regret <= 10 %; the JSON's
``targets`` says which were met, per robot and engine.

Writes under ``--out`` (default ``results/transfer``): ``transfer.json``,
``transfer_prediction.png`` (measured against predicted speed, uncalibrated and calibrated, a
panel per robot and engine), ``transfer_regret.png``, ``transfer_coverage.png``, the robot
files (``<robot>.toml``, ``<robot>_<engine>_calibrated.toml``) and the rehearsed trials
(``<robot>_<engine>_trials.csv``). Each stage's result is kept in ``parts/`` under a hash of its
settings, so a run stopped (Ctrl-C) resumes where it stopped when run again with the same
options. Prints one JSON line with the headline figures.

Run: ``python experiments/transfer.py [--quick] [--out DIR] [--workers N]`` (a full run: about
an hour on two cores; ``--quick``: one robot, one engine, small sizes, for the tests: the
numbers check the plumbing, not the models).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.stats import spearmanr  # noqa: E402

from diffgait import _cache, calibrate, chain, design, mujoco_sim, multibody, optimize_job, robots, trials  # noqa: E402
from diffgait._io import atomic_write_bytes, atomic_write_text, finite_json  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _parts import Parts  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TUNA3 = """name = "tuna3"
kind = "chain"
mass_kg = 0.9
[chain]
head_length_mm = 160
link_lengths_mm = [70, 55, 45]
widths_mm  = [60, 50, 30, 14]
heights_mm = [70, 55, 35, 16]
[wave]
envelope_mm = [5, 12, 25, 40]
wavelength_mm = 450
frequency_hz = 1.5
[servo]
angle_limit_deg = 45
speed_deg_s = 360
torque_n_m = 0.5
"""
ROBOTS = ("carangiform4", "fish4", "tuna3")
ENGINES = ("mujoco", "complete")
ENGINE_LABEL = {"mujoco": "MuJoCo as it ships", "complete": "MuJoCo completed"}
TRIALS = 8
SWEEP_SEED = 7
OPT_STEPS, OPT_STARTS, ROBUST_SAMPLES = 100, 2, 8
TRUTH_FACTORS = {"multibody_normal_drag": 1.5, "multibody_tangential_drag": 0.7, "multibody_added_mass": 1.3,
                 "multibody_edge_flux": 0.6}
COVERAGE_TRIALS, COVERAGE_SEEDS = 12, 100
NOISE_LOG, NOISE_RATE = 0.05, 0.01
TARGETS = {"calibrated_median_error": 0.15, "calibrated_spearman": 0.85, "regret": 0.10}


@dataclasses.dataclass(frozen=True)
class Settings:
    robots: tuple[str, ...] = ROBOTS
    engines: tuple[str, ...] = ENGINES
    trials: int = TRIALS
    sweep: int = 200
    opt_steps: int = OPT_STEPS
    opt_starts: int = OPT_STARTS
    robust_samples: int = ROBUST_SAMPLES
    coverage_trials: int = COVERAGE_TRIALS
    coverage_seeds: int = COVERAGE_SEEDS
    coverage_robots: tuple[str, ...] = ("carangiform4",)
    bootstrap_seeds: int = 10
    seconds: float | None = None  # MuJoCo's longest run (None: simulate's default)


QUICK = Settings(robots=("carangiform4",), engines=("complete",), trials=6, sweep=8, opt_steps=5, opt_starts=1,
                 robust_samples=2, coverage_trials=8, coverage_seeds=3, bootstrap_seeds=0, seconds=30.0)


def robot_file(name: str) -> str:
    if name == "tuna3":
        return TUNA3
    if name == "fish4":
        return (ROOT / "tests" / "fixtures" / "robots" / "fish4.toml").read_text()
    return robots.dump(robots.get_preset(name))


def _gait_row(t) -> dict:
    return {"frequency_hz": t.frequency, "wavelength_mm": t.wavelength * 1e3, "m": t.m, "harmonics": t.harmonics,
            "envelope_scale": t.envelope_scale}


def _trial(row: dict, k: int, measured=()) -> trials.Trial:
    return trials.Trial(row=k, label=f"g{k}", frequency=row["frequency_hz"], wavelength=row["wavelength_mm"] / 1e3,
                        m=row["m"], harmonics=row["harmonics"], envelope_scale=row["envelope_scale"],
                        measured=tuple(measured), power_kind="mechanical" if any(q == "power" for q, _ in measured)
                        else None)


def sweep_gaits(preset, count: int) -> list[dict]:
    """The held-out gaits: ``count`` playable points of a Sobol sequence (seed ``SWEEP_SEED``), none
    of them a first-design trial (that sequence has seed 0), within every servo limit."""
    pool = []
    for t in design.candidates(preset, max(4 * count, 32), SWEEP_SEED):
        try:
            pool.append((t, calibrate.gait_of(preset, t)))
        except ValueError:
            continue
    names = calibrate.DEFAULTS["multibody"]
    theta = np.log([getattr(preset, calibrate.FIELDS[n][0]) for n in names])
    speed, _, margin = design._evaluate(preset, "multibody", names, "paper", [g for _, g in pool], theta)
    keep = [t for (t, _), s, mg in zip(pool, speed, margin) if mg >= design.HEADROOM and np.isfinite(s) and s > 0]
    if len(keep) < count:
        raise SystemExit(f"transfer: only {len(keep)} playable sweep gaits for {preset.name}; asked {count}")
    return [_gait_row(t) for t in keep[:count]]


def swim_mujoco(preset, rows: list[dict], engine: str, settings: Settings, workers: int, what: str) -> list[dict]:
    """Each gait swum in MuJoCo: speed, heading rate, power, settled (None where MuJoCo failed)."""
    gaits = [calibrate.gait_of(preset, _trial(r, k)) for k, r in enumerate(rows, 1)]
    runs = [(multibody.gait_harmonics(preset, g), float(g.frequency)) for g in gaits]
    t0 = time.time()

    def progress(i, r):
        if (i + 1) % 25 == 0 or i + 1 == len(runs):
            print(f"transfer: {preset.name} {engine} {what}: {i + 1}/{len(runs)} MuJoCo runs, {time.time() - t0:.0f} s",
                  file=sys.stderr)

    results = mujoco_sim.run_trials(multibody.preset_body(preset), runs, seconds=settings.seconds, workers=workers,
                                    keep_going=True, progress=progress, torque_limit=preset.torque_limit,
                                    added_mass=engine)
    return [None if r is None else {"speed": r.speed, "heading_rate": r.heading_rate, "power": r.power,
                                    "settled": bool(r.converged)} for r in results]


def model_speeds(preset, rows: list[dict], values: dict | None = None) -> np.ndarray:
    """The multibody model's speeds of ``rows``, at the robot's coefficients or ``values``
    (``[hydro]`` key -> value); NaN where its periodic solve did not converge."""
    names = calibrate.DEFAULTS["multibody"]
    v = {n: getattr(preset, calibrate.FIELDS[n][0]) * calibrate.FIELDS[n][1] for n in names}
    v.update(values or {})
    theta = np.log([v[n] / calibrate.FIELDS[n][1] for n in names])
    gaits = [calibrate.gait_of(preset, _trial(r, k)) for k, r in enumerate(rows, 1)]
    return design._evaluate(preset, "multibody", names, "paper", gaits, theta)[0]


def fit_trials(preset, data: trials.Trials):
    """``calibrate.fit`` with every coefficient; a flat direction's named coefficients are
    dropped and the fit rerun (what its message tells a user to do). (fit, notes)."""
    names = list(calibrate.DEFAULTS["multibody"])
    notes = []
    while True:
        try:
            return calibrate.fit(preset, data, names=tuple(names)), notes
        except ValueError as e:
            named = [n for n in names if n in str(e)]
            if not named or len(named) == len(names):
                raise
            notes.append(str(e))
            names = [n for n in names if n not in named]


def metrics(predicted, measured, settled) -> dict:
    predicted, measured = np.asarray(predicted, dtype=float), np.asarray(measured, dtype=float)
    settled = np.asarray(settled, dtype=bool)
    ok = np.isfinite(predicted) & np.isfinite(measured) & settled & (measured > 0)
    if ok.sum() < 3:
        return {"gaits": int(ok.sum()), "median_abs_error": None, "worst_abs_error": None, "spearman": None}
    err = np.abs(predicted[ok] / measured[ok] - 1)
    rho = spearmanr(predicted[ok], measured[ok]).statistic
    return {"gaits": int(ok.sum()), "median_abs_error": float(np.median(err)), "worst_abs_error": float(np.max(err)),
            "spearman": float(rho)}


def optimised(preset, robot_path: Path, settings: Settings, parts: Parts, robust: bool, name: str) -> dict:
    """``diffgait optimize`` for speed on a robot file: its report, the optimised gait's joint
    harmonics (what MuJoCo plays) and frequency. Kept by the robot file's text and the settings,
    so the nominal optimum serves both engines."""
    def make():
        cfg = optimize_job.JobConfig(robot=str(robot_path), objective="speed", steps=settings.opt_steps,
                                     starts=settings.opt_starts, seed=0, robust=robust,
                                     robust_samples=settings.robust_samples if robust else None)
        job = optimize_job.run_job(cfg)
        d = job["json"]
        h = multibody.gait_harmonics(preset, job["final"])
        report = {"predicted_speed": d["optimised"]["objective"], "params": d["optimised"]["params"],
                  "constraints_satisfied": d["constraints"]["satisfied"],
                  "harmonics": {k: np.asarray(v).tolist() for k, v in h._asdict().items()},
                  "frequency": float(job["final"].frequency)}
        if robust:
            report["robust"] = {k: d["robust"][k] for k in ("robust_optimum", "nominal_optimum") if k in d["robust"]}
        return report

    return parts.get(name + "_optimum", {"robot_file": Path(robot_path).read_text(), "robust": robust,
                                         "steps": settings.opt_steps, "starts": settings.opt_starts,
                                         "samples": settings.robust_samples}, make)


def run_robot_engine(preset, robot_path: Path, engine: str, settings: Settings, parts: Parts, out: Path,
                     workers: int, sweep: list[dict], sweep_mj: list) -> dict:
    key = {"robot": preset.fingerprint, "engine": engine, "trials": settings.trials, "seconds": settings.seconds}
    sug = design.suggest(preset, settings.trials)
    plan_text = design.plan_csv(preset, sug, "transfer.py")
    plan = design.parse_plan(plan_text, f"{preset.name} plan")
    plan_rows = [_gait_row(t) for t in plan.trials.trials]
    measured = parts.get(f"{preset.name}_{engine}_trials", key,
                         lambda: swim_mujoco(preset, plan_rows, engine, settings, workers, "trials"))
    triples = [(math.nan, math.nan, math.nan) if r is None else (r["speed"], r["heading_rate"], r["power"])
               for r in measured]
    text, warnings = design.measured_csv(plan, triples, "trials")
    trials_path = out / f"{preset.name}_{engine}_trials.csv"
    atomic_write_text(trials_path, text)
    data = trials.parse(text, str(trials_path))
    def calibrate_trials():
        result, notes = fit_trials(preset, data)
        cal = calibrate.calibrated(preset, result, data, source=str(trials_path))
        return {"names": list(result.names), "values": {n: float(v) for n, v in zip(result.names, result.values)},
                "interval_95": {n: [float(lo), float(hi)] for n, lo, hi in zip(result.names, result.low, result.high)},
                "method": list(result.method), "quantities": list(result.quantities),
                "loo_speed_error_pct": result.loo_error("speed"), "dropped_as_flat": notes,
                "robot_file": robots.dump(cal)}

    fit = parts.get(f"{preset.name}_{engine}_fit", {**key, "trials": text}, calibrate_trials)
    cal_path = out / f"{preset.name}_{engine}_calibrated.toml"
    atomic_write_text(cal_path, fit.pop("robot_file"))
    fitted = fit["values"]
    mj = np.array([np.nan if r is None or r["speed"] is None else r["speed"] for r in sweep_mj], dtype=float)
    settled = np.array([r is not None and r["settled"] for r in sweep_mj])
    before = model_speeds(preset, sweep)
    after = model_speeds(preset, sweep, fitted)
    best = float(np.nanmax(np.where(settled, mj, np.nan)))
    optima = {}
    for label, path, robust in (("nominal", robot_path, False), ("calibrated", cal_path, False),
                                ("robust", cal_path, True)):
        o = optimised(preset, path, settings, parts, robust, f"{preset.name}_{engine if label != 'nominal' else 'file'}"
                      f"_{label}")

        def swim(o=o):
            h = chain.JointHarmonics(*(np.asarray(o["harmonics"][k]) for k in chain.JointHarmonics._fields))
            (r,) = mujoco_sim.run_trials(multibody.preset_body(preset), [(h, o["frequency"])], seconds=settings.seconds,
                                         keep_going=True, torque_limit=preset.torque_limit, added_mass=engine)
            return None if r is None else {"speed": r.speed, "settled": bool(r.converged)}

        swum = parts.get(f"{preset.name}_{engine}_{label}_optimum_mujoco", {**key, "optimum": o}, swim)
        u = swum["speed"] if swum and swum["speed"] is not None else math.nan
        optima[label] = {**{k: o[k] for k in ("predicted_speed", "params", "constraints_satisfied", "robust") if k in o},
                         "mujoco": swum, "regret": 1 - u / best if math.isfinite(u) else None}
    return {
        "engine": engine, "trials": len(data.trials), "rehearsal_warnings": warnings,
        "fit": fit,
        "held_out": {"count": len(sweep), "settled": int(settled.sum()),
                     "uncalibrated": metrics(before, mj, settled), "calibrated": metrics(after, mj, settled)},
        "sweep_best_speed": best, "optima": optima,
        "scatter": {"measured": mj.tolist(), "uncalibrated": before.tolist(), "calibrated": after.tolist(),
                    "settled": settled.tolist()},
    }


def coverage(preset, settings: Settings, parts: Parts) -> dict:
    """(c): the 95 % intervals of fits to synthetic trials at known coefficients."""
    names = calibrate.DEFAULTS["multibody"]
    truth = {n: getattr(preset, calibrate.FIELDS[n][0]) * calibrate.FIELDS[n][1] * TRUTH_FACTORS[n] for n in names}
    key = {"robot": preset.fingerprint, "trials": settings.coverage_trials, "seeds": settings.coverage_seeds,
           "truth": truth, "noise": [NOISE_LOG, NOISE_RATE], "bootstrap_seeds": settings.bootstrap_seeds}

    def make():
        sug = design.suggest(preset, settings.coverage_trials)
        rows = [dataclasses.replace(t, measured=(("speed", 1.0), ("heading_rate", 0.0), ("power", 1.0)),
                                    power_kind="mechanical") for t in sug.trials]
        quantities = ("speed", "heading_rate", "power")
        gaits = calibrate.check_trials(preset, trials.Trials(tuple(rows), "synthetic", ""), "multibody")
        ev = calibrate._evaluator(preset, "multibody", names, quantities, "paper", gaits)
        logs = np.asarray(ev(np.log([truth[n] / calibrate.FIELDS[n][1] for n in names]))[0])
        t = np.array([truth[n] for n in names])
        out = {"truth": truth, "seeds": settings.coverage_seeds, "trials": len(rows)}
        t0 = time.time()
        # Laplace intervals (bootstrap=0) over every seed; the intervals as calibrate reports them
        # (a bootstrap where the Laplace one is poor) over the first bootstrap_seeds
        for label, seeds, profile in (("laplace", settings.coverage_seeds, False),
                                      ("as_reported", settings.bootstrap_seeds, True)):  # the profile intervals
            inside = np.zeros(len(names))
            fits, refused, bootstrapped = 0, [], 0
            for seed in range(seeds):
                rng = np.random.default_rng(seed)
                y = logs + rng.normal(size=logs.shape) * np.array([NOISE_LOG, NOISE_RATE, NOISE_LOG])
                data = [dataclasses.replace(r, measured=(("speed", float(np.exp(y[i, 0]))),
                                                         ("heading_rate", float(y[i, 1])),
                                                         ("power", float(np.exp(y[i, 2])))))
                        for i, r in enumerate(rows)]
                try:
                    f = calibrate.fit(preset, trials.Trials(tuple(data), f"synthetic seed {seed}", "0" * 64),
                                      names=names, leave_one_out=False, profile=profile)
                except ValueError as e:
                    refused.append(f"seed {seed}: {e}")
                    continue
                fits += 1
                bootstrapped += int("profile" in f.method)
                inside += (f.low <= t) & (t <= f.high)
                if (seed + 1) % 10 == 0:
                    print(f"transfer: {preset.name} coverage ({label}): {seed + 1}/{seeds} seeds, "
                          f"{time.time() - t0:.0f} s", file=sys.stderr)
            out[label] = {"seeds": seeds, "fits": fits, "refused": refused, "bootstrapped_fits": bootstrapped,
                          "coverage": {n: (float(inside[i] / fits) if fits else None) for i, n in enumerate(names)}}
        out["fits"], out["coverage"] = out["laplace"]["fits"], out["laplace"]["coverage"]
        return out

    return parts.get(f"{preset.name}_coverage", key, make)


def _save_figure(fig, path: Path):
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def figures(doc: dict, out: Path) -> None:
    cells = [(r, e) for r in doc["robots"] for e in doc["robots"][r]["engines"]]
    fig, axes = plt.subplots(1, len(cells), figsize=(4.2 * len(cells), 4), squeeze=False)
    for ax, (r, e) in zip(axes[0], cells):
        s = doc["robots"][r]["engines"][e]["scatter"]
        mj, ok = np.array(s["measured"], dtype=float), np.array(s["settled"])
        for k, colour in (("uncalibrated", "0.6"), ("calibrated", "C0")):
            p = np.array(s[k], dtype=float)
            m = doc["robots"][r]["engines"][e]["held_out"][k]
            err = m["median_abs_error"]
            ax.loglog(mj[ok], p[ok], "o", ms=3, color=colour,
                      label=f"{k}: median |err| {100 * err:.0f} %, rho {m['spearman']:.2f}" if err is not None else k)
        lo = np.nanmin(np.concatenate([mj[ok], np.array(s["calibrated"], dtype=float)[ok]]))
        hi = np.nanmax(np.concatenate([mj[ok], np.array(s["uncalibrated"], dtype=float)[ok]]))
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax.set_title(f"{r}, {ENGINE_LABEL[e]}", fontsize=9)
        ax.set_xlabel("MuJoCo speed (m/s)")
        ax.set_ylabel("predicted speed (m/s)")
        ax.legend(fontsize=7)
    fig.suptitle("(a) held-out gaits: the multibody model before and after calibration on 8 suggested trials")
    fig.tight_layout()
    _save_figure(fig, out / "transfer_prediction.png")

    fig, ax = plt.subplots(figsize=(max(5, 1.6 * len(cells)), 3.6))
    width = 0.27
    for k, label in enumerate(("nominal", "calibrated", "robust")):
        vals = [doc["robots"][r]["engines"][e]["optima"][label]["regret"] for r, e in cells]
        ax.bar(np.arange(len(cells)) + (k - 1) * width, [np.nan if v is None else 100 * v for v in vals], width,
               label=label)
    ax.axhline(100 * TARGETS["regret"], color="k", ls="--", lw=0.8, label="target 10 %")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xticks(np.arange(len(cells)), [f"{r}\n{e}" for r, e in cells], fontsize=8)
    ax.set_ylabel("regret in MuJoCo (%)")
    ax.set_title("(b) the optimum's speed in MuJoCo against the sweep's best", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    _save_figure(fig, out / "transfer_regret.png")

    fig, ax = plt.subplots(figsize=(6, 3.6))
    names = calibrate.DEFAULTS["multibody"]
    rs = [r for r in doc["robots"] if "coverage" in doc["robots"][r]]
    for k, r in enumerate(rs):
        cov = doc["robots"][r]["coverage"]["coverage"]
        ax.bar(np.arange(len(names)) + (k - (len(rs) - 1) / 2) * 0.8 / len(rs),
               [np.nan if cov[n] is None else cov[n] for n in names], 0.8 / len(rs), label=r)
    seeds = max(doc["robots"][r]["coverage"]["fits"] for r in rs) or 1
    band = 1.96 * math.sqrt(0.95 * 0.05 / seeds)
    ax.axhspan(0.95 - band, min(0.95 + band, 1.0), color="0.85", label=f"95 % +- binomial band ({seeds} fits)")
    ax.axhline(0.95, color="k", lw=0.8)
    ax.set_ylim(0.5, 1.02)
    ax.set_xticks(np.arange(len(names)), [n.replace("multibody_", "") for n in names], fontsize=8)
    ax.set_ylabel("coverage of the 95 % interval")
    ax.set_title("(c) synthetic trials at known coefficients", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    _save_figure(fig, out / "transfer_coverage.png")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/transfer", help="output folder (default results/transfer)")
    ap.add_argument("--quick", action="store_true", help="one robot, one engine, small sizes (tests)")
    ap.add_argument("--workers", type=int, default=2, help="processes for the MuJoCo runs (default 2)")
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error(f"--workers {args.workers} must be >= 1")
    settings = QUICK if args.quick else Settings()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    parts = Parts(out / "parts")
    mujoco_sim.check_available()
    _cache.enable_compilation_cache()  # as the CLI does; $DIFFGAIT_CACHE_DIR=off disables it
    t0 = time.time()
    doc = {"settings": dataclasses.asdict(settings), "targets": TARGETS, "robots": {}}
    try:
        for name in settings.robots:
            path = out / f"{name}.toml"
            atomic_write_text(path, robot_file(name))
            preset = robots.load(path)
            sweep = sweep_gaits(preset, settings.sweep)
            entry = {"sweep_gaits": sweep, "engines": {}}
            for engine in settings.engines:
                sweep_mj = parts.get(f"{name}_{engine}_sweep", {"robot": preset.fingerprint, "engine": engine,
                                                                 "sweep": sweep, "seconds": settings.seconds},
                                     lambda: swim_mujoco(preset, sweep, engine, settings, args.workers, "sweep"))
                entry["engines"][engine] = run_robot_engine(preset, path, engine, settings, parts, out, args.workers,
                                                            sweep, sweep_mj)
            if name in settings.coverage_robots:
                entry["coverage"] = coverage(preset, settings, parts)
            doc["robots"][name] = entry
    except KeyboardInterrupt:
        print(f"transfer: interrupted; every finished stage is kept in {parts.folder}: run the same command again "
              "to resume", file=sys.stderr)
        raise SystemExit(130) from None
    summary = {}
    for name, entry in doc["robots"].items():
        for engine, e in entry["engines"].items():
            cal = e["held_out"]["calibrated"]
            met = {"calibrated_median_error": cal["median_abs_error"] is not None
                   and cal["median_abs_error"] <= TARGETS["calibrated_median_error"],
                   "calibrated_spearman": cal["spearman"] is not None
                   and cal["spearman"] >= TARGETS["calibrated_spearman"]}
            for label, o in e["optima"].items():
                met[f"regret_{label}"] = o["regret"] is not None and o["regret"] <= TARGETS["regret"]
            e["targets_met"] = met
            summary[f"{name}/{engine}"] = {
                "median_err_uncal": e["held_out"]["uncalibrated"]["median_abs_error"],
                "median_err_cal": cal["median_abs_error"], "spearman_uncal": e["held_out"]["uncalibrated"]["spearman"],
                "spearman_cal": cal["spearman"], **{f"regret_{k}": o["regret"] for k, o in e["optima"].items()}}
        if "coverage" in entry:
            summary[f"{name}/coverage"] = entry["coverage"]["coverage"]
    doc["summary"] = summary
    doc["seconds"] = time.time() - t0
    doc["stage_seconds"] = parts.seconds
    doc = finite_json(doc)
    atomic_write_text(out / "transfer.json", json.dumps(doc, indent=1, allow_nan=False) + "\n")
    figures(doc, out)
    print(json.dumps({"experiment": "transfer", "seconds": round(doc["seconds"], 1), **summary}, allow_nan=False))
    return doc


if __name__ == "__main__":
    main()
