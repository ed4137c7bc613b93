"""``diffgait suggest``: the next tank trials to run, within the servo limits (``diffgait.design``).

With no trials it proposes a first design spread over wavelength, envelope scale, m and
frequency; with ``--trials`` it picks the gaits that most shrink the uncertainty of the speed
the calibrated model predicts at its optimum, and says the interval expected after them. The
plan is a trials file (Hz, mm) to fill in at the tank, or to rehearse with
``diffgait simulate --trials``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from diffgait import _progress
from diffgait.cli import _common

__all__ = ["register", "run"]


def register(sub) -> None:
    """Add the ``suggest`` sub-command to an argparse sub-parser set."""
    p = sub.add_parser("suggest", help="the next tank trials to run (a first design, or those that most shrink the "
                                       "optimum's speed interval)",
                       description="Proposes trials within every servo limit: with no --trials a first design (a "
                                   "scrambled Sobol sequence over frequency, wavelength, envelope scale and m); with "
                                   "--trials the gaits that most lower the variance of the calibrated model's "
                                   "predicted speed at its optimum (c-optimal, greedy), and the 95 % interval "
                                   "expected after them. Prints the plan as a trials file (docs/rehearse_suggest.md).")
    _common.add_robot_options(p)
    p.add_argument("--trials", default=None, metavar="FILE.csv",
                   help="the trials so far (diffgait calibrate's file); without it a calibrated robot file's own "
                        "[calibration] stands in, else a first design")
    p.add_argument("--n", type=int, default=None, metavar="N",
                   help="trials to propose, 1 to 50 (default 8 for a first design, else 4)")
    p.add_argument("--params", default=None, metavar="A,B,...",
                   help="the [hydro] coefficients the trials are to determine (default: all of the model's, as "
                        "calibrate; a calibrated robot's own)")
    p.add_argument("--seed", type=int, default=0, help="the design's scrambling seed (default 0; same seed, same plan)")
    p.add_argument("--out", default=None, metavar="PLAN.csv", help="write the plan here instead of stdout")
    p.add_argument("--angle", choices=("paper", "exact"), default="paper", help="ray angle form (as the gait commands)")
    p.add_argument("--json", action="store_true", help="print a JSON document instead of the plan")
    _progress.add_quiet_option(p)
    p.set_defaults(run=run)


def _mm_s(v) -> str:
    return f"{1e3 * v:.3g} mm/s"


def run(args) -> int:
    """Run ``diffgait suggest``; user errors are ``ValueError`` (one line, exit 2 in ``cli.main``)."""
    n = args.n if args.n is not None else (8 if args.trials is None else 4)
    from diffgait import design

    if not 1 <= n <= design.MAX_SUGGEST:
        raise _common.UsageError(f"--n {n} must be from 1 to {design.MAX_SUGGEST} (the trials to propose)")
    if not 0 <= args.seed < 2**32:
        raise _common.UsageError(f"--seed {args.seed} must be from 0 to {2**32 - 1}")
    if args.out is not None:
        _common.check_writable(args.out, "--out")
        if args.trials is not None and Path(args.out).resolve() == Path(args.trials).resolve():
            raise _common.UsageError(f"--out {args.out} is the trials file itself; write the plan elsewhere")
    from diffgait import calibrate, trials

    preset = _common.robot_of(args)
    calibrate.parameters(calibrate.model_of(preset), args.params)  # checked before the trials are read
    data = trials.read(args.trials) if args.trials is not None else None
    with _progress.Progress("suggest", quiet=args.quiet) as bar:
        s = design.suggest(preset, n, data, names=args.params, angle=args.angle, seed=args.seed, progress=bar)
    opt = s.optimum
    gait = (f"{opt.frequency:g} Hz, {opt.wavelength * 1e3:g} mm, m {opt.m:g}, envelope x{opt.envelope_scale:g}")

    def interval(iv):
        return None if iv is None else {"low_m_s": iv[0], "high_m_s": iv[1]}

    summary = (f"{len(s.trials)} trial{'s' if len(s.trials) > 1 else ''} for {preset.name} ({s.criterion}, from {s.candidates} candidates within the "
               f"servo limits); predicted optimum {gait}: {_mm_s(s.optimum_speed)}")
    if s.before is not None:
        summary += f", 95 % [{_mm_s(s.before[0])}, {_mm_s(s.before[1])}] now"
    if s.after is not None:
        summary += f", [{_mm_s(s.after[0])}, {_mm_s(s.after[1])}] expected after them"
    if s.before is not None or s.after is not None:
        summary += f" (the coefficients' uncertainty; {100 * s.scatter:.3g} % speed scatter per trial assumed)"
    text = design.plan_csv(preset, s, comment=f"seed {args.seed}")
    if args.out is not None:
        from diffgait._io import atomic_write_text

        atomic_write_text(args.out, text)
    if s.note:
        print(f"diffgait: warning: {s.note}", file=sys.stderr)
    print(f"diffgait: {summary}", file=sys.stderr)
    _progress.wrote(args.out)
    if args.json:
        doc = {"robot": preset.name, "criterion": s.criterion, "coefficients": list(s.names),
               "criterion_why": "the variance of the predicted speed at the model's optimum (c-optimal): the figure "
                                "a user acts on; a first design spreads the trials over the gait space",
               "candidates": s.candidates, "seed": args.seed, "speed_scatter_log": s.scatter,
               "optimum": {"frequency_hz": opt.frequency, "wavelength_mm": opt.wavelength * 1e3, "m": opt.m,
                           "harmonics": opt.harmonics, "envelope_scale": opt.envelope_scale,
                           "speed_m_s": s.optimum_speed, "interval_now": interval(s.before),
                           "interval_after": interval(s.after)},
               "trials": [{"trial": t.label, "frequency_hz": t.frequency, "wavelength_mm": t.wavelength * 1e3, "m": t.m,
                           "harmonics": t.harmonics, "envelope_scale": t.envelope_scale, "backward": t.backward,
                           "predicted_speed_m_s": u} for t, u in zip(s.trials, s.speed)],
               "note": s.note, "out": args.out}
        sys.stdout.write(json.dumps(_common.finite_json(doc), allow_nan=False) + "\n")
    elif args.out is None:
        sys.stdout.write(text)
    return 0
