"""The ``diffgait`` command line. Degrees, mm and Hz at this edge; SI inside.

Every error a user can cause (a bad value, an unknown preset, an unreadable file) ends in one
line on stderr, ``diffgait: error: ...``, and exit status 2, with no traceback.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys

import numpy as np

__all__ = ["main", "build_parser"]


class UsageError(ValueError):
    """A user error to be shown in one line with exit status 2."""


def _add_gait_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("gait")
    g.add_argument("--preset", required=True, help="robot preset (knifefish8, manta, paper-serial)")
    g.add_argument("--m", type=float, default=None,
                   help="non-harmonic shape parameter m in [0.5, 2] (eq 5); omit for the harmonic gait of eq 4")
    g.add_argument("--harmonics", type=int, default=None,
                   help="terms of the non-harmonic series (eq 11); default 3 when --m is given (implies m = 1 if alone)")
    g.add_argument("--frequency", type=float, default=None, metavar="HZ", help="oscillation frequency, Hz")
    g.add_argument("--wavelength", type=float, default=None, metavar="MM", help="body wavelength, mm")
    g.add_argument("--backward", action="store_true", help="swim backward (the wave travels toward the head)")
    g.add_argument("--angle", choices=("paper", "exact"), default="paper",
                   help="ray angle: paper = A_i W(phase) (eq 2, 4, 11), exact = arcsin(f(x_i, t) / r_i)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="diffgait", description="Gait planning for multi-joint robotic fish.")
    sub = parser.add_subparsers(dest="command", required=True)
    _register_gait(sub)
    return parser


def _register_gait(sub) -> None:
    p = sub.add_parser("gait", help="write a preset's joint-angle table (degrees)")
    _add_gait_options(p)
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="samples per second (default 50)")
    p.add_argument("--cycles", type=float, default=1.0, metavar="N", help="periods to cover (default 1)")
    p.add_argument("--format", choices=("csv", "json"), default=None,
                   help="output format (default: from --out's suffix, else csv)")
    p.add_argument("--out", default=None, metavar="FILE", help="write here (atomically) instead of stdout")
    p.set_defaults(run=_cmd_gait)


def _gait_setup(args):
    """Preset and GaitParams from the shared gait options (validated)."""
    from diffgait import robots

    preset = robots.get_preset(args.preset)
    harmonics = args.harmonics
    m = args.m
    if harmonics is not None and m is None:
        m = 1.0
    if m is not None and harmonics is None:
        harmonics = 3
    if harmonics is not None and harmonics < 1:
        raise UsageError(f"--harmonics {harmonics} must be >= 1")
    for name, value in (("--frequency", args.frequency), ("--wavelength", args.wavelength)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise UsageError(f"{name} {value:g} must be a finite number > 0")
    if preset.kind != "parallel":
        raise UsageError(
            f"preset {preset.name!r} has a serial chain ({preset.kind}), which this version does not solve yet; "
            f"parallel-ray presets: {', '.join(n for n, p in robots.PRESETS.items() if p.kind == 'parallel')}"
        )
    params = preset.gait_params(
        frequency=args.frequency,
        wavelength=None if args.wavelength is None else args.wavelength / 1000.0,
        m=m, harmonics=harmonics, backward=args.backward,
    )
    return preset, params


def gait_table(args):
    """Times (s), joint names and angles (rad) for the gait options in ``args``."""
    from diffgait import gaits

    preset, params = _gait_setup(args)
    rays = preset.rays()
    gaits.check_gait(rays, params, args.angle)
    t = gaits.sample_times(float(params.frequency), args.rate, args.cycles)
    angles = np.asarray(gaits.ray_angles(t, rays, params, args.angle))
    return preset, params, t, list(preset.ray_names), angles


def _params_json(preset, params, args) -> dict:
    from diffgait import waves

    return {
        "preset": preset.name,
        "waveform": "harmonic" if params.m is None else "nonharmonic",
        "m": None if params.m is None else float(params.m),
        "harmonics": params.harmonics,
        "frequency_hz": float(params.frequency),
        "period_s": 1.0 / float(params.frequency),
        "wavelength_mm": float(params.wavelength) * 1000.0,
        "direction": "backward" if params.backward else "forward",
        "angle_form": args.angle,
        "rate_hz": args.rate,
        "cycles": args.cycles,
        "envelope": waves.describe_envelope(params.envelope),
    }


def _cmd_gait(args) -> int:
    preset, params, t, joints, angles = gait_table(args)
    fmt = args.format or ("json" if args.out and args.out.lower().endswith(".json") else "csv")
    deg = np.degrees(angles)
    if fmt == "json":
        doc = {
            "time_s": [float(v) for v in t],
            "joints": joints,
            "angles_deg": deg.round(6).tolist(),
            "params": _params_json(preset, params, args),
            "positions_mm": [1000.0 * x for x in preset.ray_positions],
            "lengths_mm": [1000.0 * r for r in preset.ray_lengths],
        }
        text = json.dumps(doc) + "\n"
    else:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["time_s"] + [f"{j}_deg" for j in joints])
        for ti, row in zip(t, deg):
            w.writerow([f"{ti:.6f}"] + [f"{v:.6f}" for v in row])
        text = buf.getvalue()
    _emit(text, args.out)
    return 0


def _emit(text: str, out) -> None:
    if out is None:
        sys.stdout.write(text)
    else:
        from diffgait._io import atomic_write_text

        atomic_write_text(out, text)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    try:
        return args.run(args)
    except (ValueError, OSError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"diffgait: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
