"""The ``diffgait`` command line. Degrees, mm and Hz at this edge; SI inside.

Every error a user can cause (a bad value, an unknown preset, an unreadable file) ends in one
line on stderr, ``diffgait: error: ...``, and exit status 2, with no traceback.
"""

from __future__ import annotations

import argparse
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
    _register_export(sub)
    _register_sweep(sub)
    _register_optimize(sub)
    _register_fit(sub)
    _register_evaluate(sub)
    return parser


def _register_evaluate(sub) -> None:
    """``diffgait evaluate``: options and command in ``diffgait._hydrocli``."""
    from diffgait import _hydrocli

    _hydrocli.register(sub)


def _register_fit(sub) -> None:
    """``diffgait fit``: options and command in ``diffgait._fitcli``."""
    from diffgait import _fitcli

    _fitcli.register(sub)


def _register_optimize(sub) -> None:
    p = sub.add_parser("optimize", help="tune a preset's gait by gradient descent on a surrogate objective, "
                                        "against the paper's analytic gait")
    p.add_argument("--preset", default=None, help="robot preset with parallel rays (default knifefish8)")
    p.add_argument("--objective", default=None, help="speed, thrust or efficiency (default speed)")
    p.add_argument("--steps", type=int, default=None, metavar="N", help="optimiser steps (default 200)")
    p.add_argument("--starts", type=int, default=None, metavar="K", help="parallel seeded starts (default 4)")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="PRNG seed of the starts (default 0)")
    p.add_argument("--config", default=None, metavar="FILE.toml", help="job settings (README: config file format)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write result.json, gait.csv (degrees), loss.png and gait.png here")
    p.add_argument("--checkpoint", default=None, metavar="DIR", help="save the run here atomically every chunk")
    p.add_argument("--resume", action="store_true", help="continue the run saved in --checkpoint")
    p.add_argument("--json", action="store_true", help="print the JSON result instead of the table")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    p.set_defaults(run=_cmd_optimize)


def _cmd_optimize(args) -> int:
    from diffgait import optimize_job

    return optimize_job.command(args)


def _register_gait(sub) -> None:
    p = sub.add_parser("gait", help="write a preset's joint-angle table (degrees)")
    _add_gait_options(p)
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="samples per second (default 50)")
    p.add_argument("--cycles", type=float, default=1.0, metavar="N", help="periods to cover (default 1)")
    p.add_argument("--format", choices=("csv", "json"), default=None,
                   help="output format (default: from --out's suffix, else csv)")
    p.add_argument("--out", default=None, metavar="FILE", help="write here (atomically) instead of stdout")
    p.set_defaults(run=_cmd_gait)


def _register_sweep(sub) -> None:
    from diffgait import _sweep_cli

    p = sub.add_parser("sweep", help="score a grid or random sample of gaits; best points and an objective map")
    _sweep_cli.add_arguments(p)
    p.set_defaults(run=_sweep_cli.run)


def _register_export(sub) -> None:
    p = sub.add_parser("export", help="write one period of a preset's gait as servo commands (csv, json, C header)")
    _add_gait_options(p)
    p.add_argument("--format", choices=("csv", "json", "c-header"), default=None,
                   help="output format (default: from --out's suffix .csv/.json/.h, else csv)")
    p.add_argument("--center-deg", type=float, default=90.0, metavar="DEG",
                   help="servo command at angle 0 (default 90)")
    p.add_argument("--limits", choices=("clamp", "error"), default="clamp",
                   help="over a joint's angle limit: clamp with a warning (default) or refuse")
    p.add_argument("--resolution-deg", type=float, default=1.0, metavar="DEG",
                   help="command step in degrees (default 1; 0 = unquantised, csv/json only)")
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="samples per second (default 50)")
    p.add_argument("--out", default=None, metavar="FILE", help="write here (atomically) instead of stdout")
    p.add_argument("--check", action="store_true",
                   help="print each joint's peak angle and speed against its limits and write nothing "
                        "(exit 1 if any is over)")
    p.set_defaults(run=_cmd_export, cycles=1.0)


def _cmd_export(args) -> int:
    from diffgait import export

    preset, params = _gait_setup(args)
    table = export.preset_export(preset, params, angle=args.angle, rate=args.rate, center_deg=args.center_deg,
                                 resolution_deg=args.resolution_deg,
                                 limit_mode="clamp" if args.check else args.limits)
    if args.check:
        sys.stdout.write(export.format_report(table))
        ok = all(r["angle_ok"] and r["speed_ok"] for r in table.report)
        return 0 if ok else 1
    for w in table.warnings:
        print(f"diffgait: warning: {w}", file=sys.stderr)
    out = args.out.lower() if args.out else ""
    fmt = args.format or ("json" if out.endswith(".json") else "c-header" if out.endswith(".h") else "csv")
    meta = _params_json(preset, params, args)
    if preset.chain is not None:  # as in ``diffgait gait`` JSON
        meta.update(angles_are="relative", chain_joints=list(preset.chain.joint_names))
    _emit(export.render(table, fmt, meta), args.out)
    return 0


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
    if preset.kind != "parallel":  # serial chain or rays with a chain (diffgait.chain)
        from diffgait import chain

        t = gaits.sample_times(float(params.frequency), args.rate, args.cycles)
        angles = np.asarray(chain.preset_angles(t, preset, params, args.angle))
        return preset, params, t, chain.preset_joint_names(preset), angles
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
        if preset.chain is not None:  # serial joints play relative angles (Sec. III)
            doc["link_lengths_mm"] = [1000.0 * r for r in preset.chain.link_lengths]
            doc["angles_are"] = "relative"
            doc["chain_joints"] = list(preset.chain.joint_names)
        text = json.dumps(doc) + "\n"
    else:
        from diffgait._io import angle_table_csv

        text = angle_table_csv(t, joints, angles)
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
    from diffgait._cache import enable_compilation_cache

    enable_compilation_cache()  # persistent XLA cache; $DIFFGAIT_CACHE_DIR overrides, "off" disables
    try:
        return args.run(args)
    except (ValueError, OSError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"diffgait: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
