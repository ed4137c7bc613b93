"""``diffgait optimize``: tune a robot's gait by gradient descent, against the paper's analytic gait."""

from __future__ import annotations

import json
import math
import sys

from diffgait.cli import _common
from diffgait.cli.animate import add_animate_option

__all__ = ["register", "run"]


def register(sub) -> None:
    p = sub.add_parser("optimize", help="tune a robot's gait by gradient descent on a surrogate objective, "
                                        "against the paper's analytic gait")
    _common.add_robot_options(p, default="knifefish8")
    p.add_argument("--objective", default=None,
                   help="speed, thrust, efficiency, or a manoeuvre: turn, force, hover (default speed)")
    m = p.add_argument_group("manoeuvres (axes: x head to tail, y the rays' sweep side, z = x cross y)")
    m.add_argument("--turn", choices=("left", "right"), default=None,
                   help="turn: the yaw direction, left = counter-clockwise about +z (default left)")
    m.add_argument("--speed", type=float, default=None, metavar="M_S",
                   help="turn, force: the speed the loads are taken at (default the robot's nominal speed)")
    m.add_argument("--required-thrust", type=float, default=None, metavar="N",
                   help="turn: the thrust kept while turning (default the body's drag at --speed)")
    m.add_argument("--target-thrust", type=float, default=None, metavar="N", help="force: target thrust (-x)")
    m.add_argument("--target-lateral", type=float, default=None, metavar="N", help="force: target side force (+y)")
    m.add_argument("--target-vertical", type=float, default=None, metavar="N",
                   help="force, hover: target vertical force (+z)")
    p.add_argument("--nodal-point-mm", type=float, default=None, metavar="X",
                   help="counter-propagating waves meeting at X mm from the first ray: held there, or the start "
                        "of the tuned nodal point (hover)")
    p.add_argument("--steps", type=int, default=None, metavar="N", help="optimiser steps (default 200)")
    p.add_argument("--starts", type=int, default=None, metavar="K", help="parallel seeded starts (default 4)")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="PRNG seed of the starts (default 0)")
    r = p.add_argument_group("robust (the mean over drawn water coefficients)")
    r.add_argument("--robust", action="store_true", default=None,
                   help="optimise the mean of the objective over coefficient sets drawn from the calibration's "
                        "posterior (uncalibrated: within a factor 2 of the robot file's), starting from the ordinary "
                        "optimum too and never returning a gait below it on those draws; reports the mean, the 10th "
                        "percentile and the spread beside the ordinary optimum's")
    r.add_argument("--samples", type=int, default=None, metavar="K",
                   help="--robust: coefficient sets drawn with --seed (default 16, 2 to 256)")
    p.add_argument("--config", default=None, metavar="FILE.toml", help="job settings (README: config file format)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write result.json, gait.csv (degrees), loss.png and gait.png here")
    p.add_argument("--checkpoint", default=None, metavar="DIR", help="save the run here atomically every chunk")
    p.add_argument("--resume", action="store_true", help="continue the run saved in --checkpoint")
    p.add_argument("--json", action="store_true", help="print the JSON result instead of the table")
    p.add_argument("--quiet", action="store_true", help="no progress bar or heartbeat, no table")
    add_animate_option(p, "the baseline and the optimised gait side by side")
    p.set_defaults(run=run)


FLAGS = {"speed": "--speed", "turn": "--turn", "required_thrust": "--required-thrust",
         "target_thrust": "--target-thrust", "target_lateral": "--target-lateral",
         "target_vertical": "--target-vertical"}
"""``manoeuvre.OPTION_USERS`` names -> this command's flags."""


def check_options(objective: str, args) -> None:
    """Refuse a manoeuvre flag that ``objective`` would silently ignore, naming both (an unknown
    objective is left to the check that names the known ones)."""
    from diffgait import hydro, manoeuvre, sweep

    if objective not in hydro.OBJECTIVES + manoeuvre.MANOEUVRES + tuple(sweep.TABLE_OBJECTIVES) \
            and not objective.startswith("fit:"):
        return
    given = {k: getattr(args, k.replace("-", "_"), None) for k in manoeuvre.OPTION_USERS}
    unused = manoeuvre.unused_options(objective, **given)
    if unused:
        users = manoeuvre.OPTION_USERS[unused[0]]
        raise _common.UsageError(f"--objective {objective} does not use {FLAGS[unused[0]]} (only "
                                 f"{', '.join(users)} do{'es' if len(users) == 1 else ''}): drop one of them")


def config_of(args):
    """The job's ``JobConfig``: the config file, then the command-line flags over it."""
    import dataclasses

    from diffgait import optimize_job

    config = optimize_job.load_config(args.config) if args.config else optimize_job.JobConfig()
    if args.preset is not None or args.robot is not None:  # a robot on the command line replaces the file's
        config = dataclasses.replace(config, preset=args.preset, robot=args.robot)
    check_options(args.objective or config.objective, args)
    robust = args.robust or config.robust
    if args.samples is not None:
        low, high = optimize_job.LIMITS["robust_samples"]
        if not robust:
            raise _common.UsageError(f"--samples {args.samples} needs --robust (it is the number of coefficient sets "
                                     "a robust job draws)")
        if not low <= args.samples <= high:
            raise _common.UsageError(f"--samples {args.samples} must be a whole number from {low} to {high} "
                                     "(coefficient sets drawn for --robust; each is one more objective per step)")
    if args.nodal_point_mm is not None and not math.isfinite(args.nodal_point_mm):
        raise _common.UsageError(f"--nodal-point-mm {args.nodal_point_mm} must be a finite number")
    return config.replace(objective=args.objective, steps=args.steps, starts=args.starts, seed=args.seed,
                          turn=args.turn, speed_m_s=args.speed, required_thrust_n=args.required_thrust,
                          target_thrust_n=args.target_thrust, target_lateral_n=args.target_lateral,
                          target_vertical_n=args.target_vertical, nodal_point_mm=args.nodal_point_mm,
                          robust=args.robust, robust_samples=args.samples)


def run(args) -> int:
    """``diffgait optimize`` (flags override the config file)."""
    from diffgait import optimize_job

    config = config_of(args)
    if args.resume and not args.checkpoint:
        raise _common.UsageError("--resume needs --checkpoint DIR")
    _common.check_writable(args.out, "--out DIR")
    _common.check_writable(args.checkpoint, "--checkpoint DIR")
    if args.animate:
        from diffgait import plot

        plot.check_animation_path(args.animate)
        _common.check_writable(args.animate, "--animate")
    from diffgait import _progress

    with _progress.Progress("optimize", quiet=args.quiet) as bar:
        job = optimize_job.run_job(config, checkpoint=args.checkpoint, resume=args.resume, progress=bar)
        if args.out:
            bar(0, None, f"writing {args.out}")
            bar.wrote(*optimize_job.write_outputs(job, args.out))
        if args.animate:
            bar(0, None, f"drawing {args.animate}")
            doc = job["json"]
            unit = doc["objective_unit"]
            notes = tuple(f"{doc['objective_name']} {d['objective']:.4g} {unit}" for d in (doc["baseline"], doc["optimised"]))
            plot.animate_comparison(job["preset"], job["baseline"], job["final"], args.animate, notes=notes,
                                    angle=doc["config"]["angle"])
            bar.wrote(args.animate)
    if args.json:
        sys.stdout.write(json.dumps(_common.finite_json(job["json"]), indent=2, allow_nan=False) + "\n")
    elif not args.quiet:
        sys.stdout.write(optimize_job.summary_table(job["json"]))
    man = job["json"].get("manoeuvre")
    if man is not None and not man["reached"] and man["name"] == "turn":
        # an unmet ask is a result, not a usage error: the table says which; exit status 1
        unmet = [r for r in man["optimised_loads"]["requirements"] if not r["met"]]
        print("diffgait: turn NOT reached: " + "; ".join(
            f"{r['what']} {r['value']:.4g} {r['unit']}, asked {'at least' if r['required'] else 'above'} "
            f"{r['required']:.4g} {r['unit']}" for r in unmet) + (f" (written to {args.out})" if args.out else ""),
            file=sys.stderr)
        return 1
    if man is not None and not man["reached"]:
        got, want = man["optimised_loads"], man["target_N"]
        asked = ", ".join(f"{k} {v:g} N" for k, v in want.items() if v is not None)
        raise _common.UsageError(
            f"the target force ({asked}) is out of this robot's reach: the closest gait found gives thrust "
            f"{got['thrust_N']:.4g} N, lateral {got['lateral_N']:.4g} N, vertical {got['vertical_N']:.4g} N "
            f"(off by {got['miss_N']:.3g} N)" + (f"; written to {args.out}" if args.out else ""))
    return 0
