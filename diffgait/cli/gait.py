"""``diffgait gait``: a robot's joint-angle table (degrees) over one or more periods."""

from __future__ import annotations

import json

from diffgait import _progress
from diffgait.cli import _common
from diffgait.cli.animate import add_animate_option

__all__ = ["register", "run"]


def register(sub) -> None:
    p = sub.add_parser("gait", help="write a robot's joint-angle table (degrees)")
    _common.add_gait_options(p)
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="samples per second (default 50)")
    p.add_argument("--cycles", type=float, default=1.0, metavar="N", help="periods to cover (default 1)")
    p.add_argument("--format", choices=("csv", "json"), default=None,
                   help="output format (default: from --out's suffix, else csv)")
    p.add_argument("--out", default=None, metavar="FILE", help="write here (atomically) instead of stdout")
    add_animate_option(p, "one period of the gait")
    p.set_defaults(run=run)


def run(args) -> int:
    import numpy as np

    from diffgait import chain

    _common.check_writable(args.out)
    if args.animate:
        from diffgait import plot

        plot.check_animation_path(args.animate)
        _common.check_writable(args.animate, "--animate")
    preset, params, t, joints, angles = _common.gait_table(args)
    fmt = args.format or ("json" if args.out and args.out.lower().endswith(".json") else "csv")
    deg = np.degrees(angles)
    if fmt == "json":
        doc = {
            "time_s": [float(v) for v in t],
            "joints": joints,
            "angles_deg": deg.round(6).tolist(),
            "params": _common.params_json(preset, params, args),
            "positions_mm": [1000.0 * x for x in preset.ray_positions],
            "lengths_mm": [1000.0 * r for r in preset.ray_lengths],
            "limits_deg": np.degrees(chain.preset_joint_limits(preset)).tolist(),
        }
        if preset.chain is not None:  # serial joints play relative angles (Sec. III)
            doc["link_lengths_mm"] = [1000.0 * r for r in preset.chain.link_lengths]
            doc["head_length_mm"] = 1000.0 * preset.chain.head_length
            doc["angles_are"] = "relative"
            doc["chain_joints"] = list(preset.chain.joint_names)
        text = json.dumps(_common.finite_json(doc), allow_nan=False) + "\n"
    else:
        from diffgait._io import angle_table_csv

        text = angle_table_csv(t, joints, angles)
    _common.emit(text, args.out)
    if args.animate:
        plot.animate_gait(preset, params, args.animate, angle=args.angle)
    _progress.wrote(args.out, args.animate)
    return 0
