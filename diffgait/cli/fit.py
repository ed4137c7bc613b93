"""``diffgait fit``: recording -> fitted wave (JSON, figure) -> optional robot gait table.

mm, degrees and Hz at this edge; SI and body lengths inside (``diffgait.data``, ``diffgait.fit``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from diffgait import _progress
from diffgait.cli import _common
from diffgait.cli.animate import add_animate_option

__all__ = ["register", "run"]

MAX_POINTS = 1000  # arc-length stations: more than any tracking resolves along one body
MAX_HARMONICS = _common.MAX_HARMONICS


def register(sub) -> None:
    """Add the ``fit`` sub-command to an argparse sub-parser collection."""
    from diffgait.data import FORMATS

    p = sub.add_parser("fit", help="fit the paper's wave (eq 10-11) to a recorded fish midline",
                       description="Fit frequency, wavelength, envelope, m and harmonics to tracked midlines; "
                                   "optionally map the wave onto a robot preset's rays.")
    from diffgait import datasets

    p.add_argument("file", help="recording: midline CSV, SLEAP CSV, DeepLabCut CSV/H5, .npy/.npz, tail angles, "
                                f"or a bundled recording: {', '.join(datasets.names())}")
    p.add_argument("--format", choices=FORMATS, default="auto", help="file format (default: auto-detect)")
    p.add_argument("--fps", type=float, default=None, metavar="F",
                   help="frames per second (required where the file stores none)")
    p.add_argument("--scale", type=float, default=None, metavar="MM_PER_PX",
                   help="mm per pixel (or per file unit) for unscaled data; without it lengths stay in body lengths")
    p.add_argument("--keypoints", default=None, metavar="A,B,...",
                   help="midline keypoints head to tail (SLEAP/DLC); A+B is the midpoint of two")
    p.add_argument("--frames", default=None, metavar="START:END",
                   help="frame range (file frame numbers, END excluded); default: the steady stretch, found")
    p.add_argument("--min-score", type=float, default=0.3, metavar="S",
                   help="mask points scored below S (SLEAP score, DLC likelihood; default 0.3)")
    p.add_argument("--fill-gaps", type=int, default=0, metavar="N",
                   help="interpolate gaps of up to N frames (default 0: masked only)")
    p.add_argument("--points", type=int, default=20, metavar="N", help="arc-length stations (default 20)")
    p.add_argument("--harmonics", type=int, default=3, metavar="N", help="terms of eq (10) (default 3)")
    p.add_argument("--phase-degree", type=int, default=1, metavar="D",
                   help="degree of the phase function along the body (1: constant wavelength)")
    p.add_argument("--envelope-degree", type=int, default=2, metavar="D",
                   help="degree of the envelope polynomial in x/L (default 2, quadratic)")
    p.add_argument("--segment-length", type=float, default=None, metavar="MM",
                   help="tail-angle files: segment length in mm")
    p.add_argument("--degrees", action="store_true", help="tail-angle files: angles in degrees (default radians)")
    p.add_argument("--relative", action="store_true", help="tail-angle files: angles relative to the previous segment")
    p.add_argument("--unit", choices=("mm", "m", "px", "unit"), default="unit",
                   help="npy/npz files: coordinate unit (default: unscaled)")
    p.add_argument("--jackknife", action="store_true",
                   help="also estimate parameter errors by deleting one cycle at a time (slower)")
    to = p.add_mutually_exclusive_group()
    to.add_argument("--to-preset", default=None, metavar="P",
                    help="map the fitted wave onto preset P's joints within its servo limits; write its gait table")
    to.add_argument("--to-robot", default=None, metavar="FILE.toml",
                    help="the same onto the robot of a robot file")
    p.add_argument("--angle", choices=("paper", "exact"), default="paper", help="ray-angle form for --to-preset")
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="gait table samples per second")
    p.add_argument("--cycles", type=float, default=1.0, metavar="N", help="gait table periods")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write fit.json, fit.png (and gait_<preset>.csv) here")
    p.add_argument("--json", action="store_true", help="print the JSON report on stdout")
    add_animate_option(p, "the recorded against the fitted midlines")
    _progress.add_quiet_option(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``diffgait fit`` (errors are ``ValueError``: one line, exit 2, via ``cli.main``)."""
    from diffgait import robots

    for name, v, lo, hi in (("--points", args.points, 3, MAX_POINTS), ("--harmonics", args.harmonics, 1, MAX_HARMONICS),
                            ("--phase-degree", args.phase_degree, 1, 8), ("--envelope-degree", args.envelope_degree, 0, 8)):
        if not lo <= v <= hi:
            raise ValueError(f"{name} {v} must be a whole number from {lo} to {hi}")
    if args.fill_gaps < 0:
        raise ValueError(f"--fill-gaps {args.fill_gaps} must be >= 0")
    if not math.isfinite(args.min_score):
        raise ValueError(f"--min-score {args.min_score} must be a finite number")
    preset = None
    if args.to_preset or args.to_robot:
        preset = robots.resolve(args.to_preset, args.to_robot)
    _common.check_writable(args.out, "--out DIR")
    if args.animate:
        from diffgait import plot

        plot.check_animation_path(args.animate)
        _common.check_writable(args.animate, "--animate")
    with _progress.Progress("fit", quiet=args.quiet) as bar:
        return _fitted(args, preset, bar)


def _fitted(args, preset, bar) -> int:
    """The fit, its report and files, ``bar`` told as each stage begins (``diffgait._progress``)."""
    from diffgait import _io, bodyframe, data, fit
    from diffgait._io import atomic_write_text

    bar(0, None, f"reading {args.file}")
    seg = None if args.segment_length is None else args.segment_length * 1e-3
    rec = data.load(args.file, args.format, fps=args.fps, keypoints=args.keypoints, min_score=args.min_score,
                    unit=args.unit, segment_length=seg, degrees=args.degrees, relative=args.relative)
    mid = bodyframe.preprocess(rec, mm_per_unit=args.scale, frames=bodyframe.parse_frames(args.frames),
                          max_gap=args.fill_gaps, n_points=args.points)
    bar(0, None, f"fitting the wave to {mid.t.size} frames")
    res = fit.fit_midlines(mid, harmonics=args.harmonics, phase_degree=args.phase_degree,
                           envelope_degree=args.envelope_degree)
    if args.jackknife:
        bar(0, None, "the jackknife's refits (one cycle left out each)")
    rep = fit.fit_report(res, jackknife=fit.cycle_jackknife(res) if args.jackknife else None)
    attribution = data.attribution_for(args.file)
    if attribution:
        rep["attribution"] = attribution
    gait_text = None
    if preset is not None:
        bar(0, None, f"the wave onto {preset.name}")
        pg = fit.to_preset(res, preset, angle=args.angle, rate=args.rate, cycles=args.cycles)
        gp = pg.params
        if preset.kind == "parallel":
            joint_names, limits = list(preset.ray_names), list(preset.ray_limits)
        else:
            from diffgait import chain

            joint_names, limits = chain.preset_joint_names(preset), list(chain.preset_joint_limits(preset))
        rep["to_preset"] = {
            "preset": preset.name, "angle_form": args.angle,
            "frequency_hz": float(gp.frequency), "wavelength_mm": float(gp.wavelength) * 1e3,
            "m": float(gp.m), "harmonics": gp.harmonics, "direction": "backward" if gp.backward else "forward",
            "amplitude_factor": pg.amplitude_factor, "frequency_factor": pg.frequency_factor,
            "peak_angles_deg": [float(v) for v in (180 / math.pi) * abs(pg.angles).max(axis=0)],
            "joints": joint_names,
            "limits_deg": [math.degrees(v) for v in limits],
            "gait_table": f"gait_{preset.name}.csv" if args.out else None,
            "notes": list(pg.notes),
        }
        gait_text = _io.angle_table_csv(pg.t, joint_names, pg.angles)
    text = json.dumps(_common.finite_json(rep), indent=1, allow_nan=False) + "\n"
    if args.out:
        bar(0, None, f"writing {args.out}")
        out = Path(args.out)
        atomic_write_text(out / "fit.json", text)
        from diffgait import plot

        plot.fit_figure(res, out / "fit.png", title=Path(args.file).name, caption=attribution or "")
        if gait_text is not None:
            atomic_write_text(out / f"gait_{preset.name}.csv", gait_text)
        bar.wrote(out / "fit.json", out / "fit.png", None if gait_text is None else out / f"gait_{preset.name}.csv")
    if args.animate:
        from diffgait import plot

        bar(0, None, f"drawing {args.animate}")
        plot.animate_fit(res, args.animate, title=Path(args.file).name + ":", caption=attribution or "")
        bar.wrote(args.animate)
    bar.close()
    if args.json:
        sys.stdout.write(text)
    else:
        _summary(rep, args.out)
        if gait_text is not None and not args.out:
            sys.stdout.write(gait_text)
    return 0


def _summary(rep, out) -> None:
    def g(v, f="{:.4g}"):
        return "-" if v is None else f.format(v)

    rows = [
        ("source", rep["source"]),
        ("frames used", f"{rep['frames_used']['first']}..{rep['frames_used']['last']} ({rep['frames_used']['count']})"),
        ("frequency", f"{rep['frequency_hz']:.4g} Hz"),
        ("wavelength", f"{rep['wavelength_body_lengths']:.4g} L ({g(rep['wavelength_mm'])} mm)"),
        ("body length", f"{g(rep['body_length_mm'])} mm"),
        ("tail amplitude", f"{rep['tail_amplitude_body_lengths']:.4g} L"),
        ("m", f"{rep['m']:.4g} ({rep['harmonics']} harmonics, {rep['direction']})"),
        ("R^2", f"{rep['r2']:.4f}"),
        ("RMS", f"{rep['rms_body_lengths']:.4g} L ({g(rep['rms_mm'])} mm)"),
    ]
    if "to_preset" in rep:
        tp = rep["to_preset"]
        rows.append(("to preset", f"{tp['preset']}: {tp['frequency_hz']:.4g} Hz, lambda {tp['wavelength_mm']:.4g} mm, "
                                  f"amplitude x{tp['amplitude_factor']:.3g}"))
    w = max(len(r[0]) for r in rows)
    sys.stdout.write("".join(f"{k:<{w}}  {v}\n" for k, v in rows))
