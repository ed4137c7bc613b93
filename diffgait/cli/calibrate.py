"""``diffgait calibrate``: fit a robot's water coefficients to its tank trials; write a calibrated robot file.

``--template`` prints a trials file to fill in (``diffgait.trials``); with ``--trials`` the fit
(``diffgait.calibrate``) runs and ``--out`` gets the robot file with the fitted coefficients in
``[hydro]`` and the fit's record in ``[calibration]``, which every command then uses
(``evaluate`` prints a 95 % prediction interval beside each figure). Units at this edge: the
trials file's (mm, Hz, m/s, rad/s, N, W); the coefficients in their ``[hydro]`` keys' units.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from diffgait import _progress
from diffgait.cli import _common

__all__ = ["register", "run"]


def register(sub) -> None:
    """Add the ``calibrate`` sub-command to an argparse sub-parser set."""
    p = sub.add_parser("calibrate", help="fit the model's water coefficients to tank trials (a calibrated robot file)",
                       description="Fit the robot's hydrodynamic coefficients to measured trials (the posterior's "
                                   "mode under a weak log-normal prior about each default, Levenberg-Marquardt on "
                                   "JAX Jacobians, 95 % profile intervals, leave-one-out error) and write a "
                                   "calibrated robot file. Trials file: docs/calibration.md.")
    _common.add_robot_options(p)
    p.add_argument("--template", action="store_true",
                   help="print a trials file to fill in (a header and three example rows) and exit")
    p.add_argument("--trials", default=None, metavar="FILE.csv", help="the tank trials, one CSV row per trial")
    p.add_argument("--params", default=None, metavar="A,B,...",
                   help="the [hydro] coefficients to fit (default: all of the model's: fin_normal_coefficient, "
                        "fin_tangential_coefficient, drag_area_mm2 for a fin; multibody_normal_drag, "
                        "multibody_tangential_drag, multibody_added_mass, multibody_edge_flux for a serial body)")
    p.add_argument("--prior-width", type=float, default=None, metavar="FACTOR",
                   help="the prior's width: each coefficient log-normal about its uncalibrated default, within this "
                        "factor at one standard deviation (default 3); what the trials do not determine stays at "
                        "the prior and is reported as held by it")
    p.add_argument("--strict", action="store_true",
                   help="refuse unless the trials determine every coefficient (none held by the prior)")
    p.add_argument("--out", default=None, metavar="FILE.toml", help="the calibrated robot file to write")
    p.add_argument("--figure", default=None, metavar="FILE", help="also draw measured against predicted (png, svg, pdf)")
    p.add_argument("--angle", choices=("paper", "exact"), default="paper", help="ray angle form (as the gait commands)")
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    _progress.add_quiet_option(p)
    p.set_defaults(run=run)


def run(args) -> int:
    """Run ``diffgait calibrate``; user errors are ``ValueError`` (one line, exit 2 in ``cli.main``)."""
    if args.template:
        extra = [f for f, v in (("--trials", args.trials), ("--out", args.out), ("--figure", args.figure),
                                ("--params", args.params), ("--prior-width", args.prior_width),
                                ("--strict", args.strict or None)) if v is not None]
        if extra:
            raise _common.UsageError(f"--template prints a trials file to fill in; it takes no {', '.join(extra)}")
        from diffgait import calibrate, trials

        preset = _common.robot_of(args)
        model = calibrate.model_of(preset)
        sys.stdout.write(trials.template(preset, calibrate.PREDICTS[model]))
        return 0
    if args.trials is None:
        raise _common.UsageError("give --trials FILE.csv (the tank trials; --template prints one to fill in)")
    if args.out is None:
        raise _common.UsageError("give --out FILE.toml, the calibrated robot file to write")
    same = [Path(p).resolve() for p in (args.trials, args.robot) if p]
    if Path(args.out).resolve() in same:
        raise _common.UsageError(f"--out {args.out} is an input of this command; write the calibrated robot elsewhere")
    from diffgait import calibrate

    width = calibrate.check_prior_width(calibrate.PRIOR_WIDTH if args.prior_width is None else args.prior_width)
    _common.check_writable(args.out, "--out")
    if Path(args.out).suffix.lower() != ".toml":
        raise _common.UsageError(f"--out {args.out}: a robot file ends in .toml")
    if args.figure is not None:
        from diffgait.plot._base import check_figure_path

        _common.check_writable(args.figure, "--figure")
        check_figure_path(args.figure, "--figure")
        if Path(args.figure).resolve() in same + [Path(args.out).resolve()]:
            raise _common.UsageError(f"--figure {args.figure} is another file of this command")
    from diffgait import calibrate, robots, trials

    preset = _common.robot_of(args)
    model = calibrate.model_of(preset)
    names = calibrate.parameters(model, args.params)
    data = trials.read(args.trials)
    with _progress.Progress("calibrate", quiet=args.quiet) as bar:
        bar(0, None, f"fitting {', '.join(names)} to {len(data.trials)} trials")
        result = calibrate.fit(preset, data, names=names, angle=args.angle, prior_width=width, strict=args.strict)
        out = calibrate.calibrated(preset, result, data, source=Path(args.trials).name)
        text = robots.dump(out)
        robots.loads(text, f"--out {args.out}")  # what is written reads back (and its [calibration] matches)
        doc = _report(preset, result, data, args)
        if args.figure is not None:
            bar(0, None, f"drawing {args.figure}")
            _figure(result, data, args.figure)
    from diffgait._io import atomic_write_text

    atomic_write_text(args.out, text)
    _progress.wrote(args.out, args.figure)
    if args.json:
        sys.stdout.write(json.dumps(_common.finite_json(doc), allow_nan=False) + "\n")
        return 0
    sys.stdout.write(_table(doc))
    return 0


_UNIT = {"speed": "m/s", "heading_rate": "rad/s", "thrust": "N", "power": "W"}
_KEY = {"speed": "speed_m_s", "heading_rate": "heading_rate_rad_s", "thrust": "thrust_n", "power": "power_w"}


def _report(preset, result, data, args) -> dict:
    from diffgait import calibrate

    params = []
    for i, name in enumerate(result.names):
        field, unit = calibrate.FIELDS[name]
        params.append({"name": name, "value": float(result.values[i]), "low": float(result.low[i]),
                       "high": float(result.high[i]), "interval_method": result.method[i],
                       "held_by_prior": name in result.held, "variance_shrink": float(result.shrink[i]),
                       "prior_centre": float(result.prior_centre[i]),
                       "robot_file_value": float(getattr(preset, field)) * unit})
    rows = []
    for i, t in enumerate(data.trials):
        row = {"trial": t.label, "line": t.row}
        if result.heading and result.heading[i] is not None:  # a fin's heading rate: which of the hull's
            row["heading_model"] = result.heading[i]
        for k, q in enumerate(result.quantities):
            if t.value(q) is None:
                continue
            row[_KEY[q]] = {"measured": float(result.measured[i, k]), "predicted": float(result.predicted[i, k]),
                            "leave_one_out": float(result.loo[i, k]), "fitted": bool(result.fitted[i, k])}
        rows.append(row)
    loo = {}
    for q in result.quantities:
        e = result.loo_error(q)
        if e is not None:
            loo[_KEY[q]] = {"median": e[0], "worst": e[1], "unit": "rad/s" if q == "heading_rate" else "percent"}
    return {"robot": preset.name, "model": result.model, "trials_file": str(args.trials), "trials": len(data.trials),
            "parameters": params, "correlation": result.correlation.tolist(),
            "interval": "95 %: the profile posterior's (interval_method profile; laplace: the inverse Gauss-Newton "
                        "Hessian's" + (", residual variance, Student t" if result.estimated else ", the trials' sd")
                        + "); held_by_prior: the trials shrink the prior's variance by less than "
                        f"{100 * calibrate.HELD_SHRINK:.0f} %, so the prior sets the value and the interval",
            "prior": {"width": result.prior_width, "about": "each coefficient log-normal about its uncalibrated "
                      "default (prior_centre), this factor at one standard deviation"},
            "held_by_prior": list(result.held),
            "dof": result.dof, "residual_sd": result.residual_sd, "leave_one_out_error": loo, "rows": rows,
            "iterations": result.iterations, "out": str(args.out)}


def _table(doc) -> str:
    lines = [f"calibrated {doc['robot']} ({doc['model']} model) on {doc['trials']} trials from {doc['trials_file']}",
             f"{'coefficient':<28} {'fitted':>11}  {'95 % interval':<38} {'prior':>9} {'was':>11}"]
    for p in doc["parameters"]:
        how = " held by the prior" if p["held_by_prior"] else ""
        lines.append(f"{p['name']:<28} {p['value']:>11.5g}  [{p['low']:.4g}, {p['high']:.4g}]{how}".ljust(80)
                     + f" {p['prior_centre']:>9.4g} {p['robot_file_value']:>11.5g}")
    said = f"prior: each coefficient log-normal about its default, a factor {doc['prior']['width']:g} at one sd"
    if doc["held_by_prior"]:
        said += (f"; held by the prior (the trials do not determine it, and its value and interval are the "
                 f"prior's): {', '.join(doc['held_by_prior'])}")
    lines.append(said)
    if len(doc["parameters"]) > 1:
        names = [p["name"] for p in doc["parameters"]]
        pairs = [f"{names[i]} ~ {names[j]} {doc['correlation'][i][j]:+.2f}"
                 for i in range(len(names)) for j in range(i + 1, len(names))]
        lines.append("correlation: " + "; ".join(pairs))
    lines.append(f"{'trial':<12} {'quantity':<20} {'measured':>11} {'predicted':>11} {'left out':>11}")
    heading = {}
    for r in doc["rows"]:
        for key, v in r.items():
            if isinstance(v, dict):
                note = "" if v["fitted"] else "  (not fitted: electrical)"
                lines.append(f"{r['trial']:<12} {key:<20} {v['measured']:>11.4g} {v['predicted']:>11.4g} "
                             f"{v['leave_one_out']:>11.4g}{note}")
        if "heading_model" in r:
            heading.setdefault(r["heading_model"], []).append(r["trial"])
    for kind, said in (("periodic", "the hull's periodic state (stable)"),
                       ("as_swum", "the hull swum from rest, beats 6 to 10 (its periodic state unstable)")):
        if kind in heading:
            lines.append(f"heading rate from {said}: {', '.join(heading[kind])}")
    for key, e in doc["leave_one_out_error"].items():
        unit = " rad/s" if e["unit"] == "rad/s" else " %"
        lines.append(f"leave-one-out error, {key}: median {e['median']:.3g}{unit}, worst {e['worst']:.3g}{unit}")
    return "\n".join(lines) + "\n"


def _figure(result, data, path) -> None:
    import numpy as np

    from diffgait.plot._base import _pyplot, save_figure

    plt = _pyplot()
    q = result.quantities
    fig, axes = plt.subplots(1, len(q), figsize=(3.6 * len(q), 3.4), squeeze=False)
    for k, name in enumerate(q):
        ax = axes[0, k]
        ok = np.isfinite(result.measured[:, k])
        m, p, lo = result.measured[ok, k], result.predicted[ok, k], result.loo[ok, k]
        ax.plot(m, p, "o", label="fit")
        ax.plot(m, lo, "x", label="left out")
        span = [float(np.nanmin([m.min(), p.min()])), float(np.nanmax([m.max(), p.max()]))]
        ax.plot(span, span, "k-", lw=0.8)
        ax.set_xlabel(f"measured {name} ({_UNIT[name]})")
        ax.set_ylabel(f"predicted ({_UNIT[name]})")
        ax.legend(fontsize=7)
    fig.suptitle(f"calibration: {result.model} model, {len(data.trials)} trials", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, what="--figure")
    plt.close(fig)
