"""``diffgait export``: one period of a robot's gait as servo commands (CSV, JSON or a C header)."""

from __future__ import annotations

import sys

from diffgait import _progress
from diffgait.cli import _common

__all__ = ["register", "run"]


def register(sub) -> None:
    p = sub.add_parser("export", help="write one period of a robot's gait as servo commands (csv, json, C header)")
    _common.add_gait_options(p)
    p.add_argument("--format", choices=("csv", "json", "c-header"), default=None,
                   help="output format (default: from --out's suffix .csv/.json/.h, else csv)")
    p.add_argument("--center-deg", type=float, default=90.0, metavar="DEG",
                   help="servo command at angle 0, in [-360, 360] (default 90)")
    p.add_argument("--limits", choices=("clamp", "error"), default="clamp",
                   help="over a joint's angle limit: clamp with a warning (default) or refuse")
    p.add_argument("--resolution-deg", type=float, default=1.0, metavar="DEG",
                   help="command step in degrees, in [0, 90] (default 1; 0 = unquantised, csv/json only)")
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="samples per second (default 50)")
    p.add_argument("--out", default=None, metavar="FILE", help="write here (atomically) instead of stdout")
    p.add_argument("--check", action="store_true",
                   help="print each joint's peak angle and speed (and, for a free-swimming serial robot, its "
                        "torque) against its limits and write nothing (exit 1 if any is over)")
    p.set_defaults(run=run, cycles=1.0)


def run(args) -> int:
    from diffgait import export

    if not args.check:
        _common.check_writable(args.out)
    preset, params = _common.gait_setup(args)
    table = export.preset_export(preset, params, angle=args.angle, rate=args.rate, center_deg=args.center_deg,
                                 resolution_deg=args.resolution_deg,
                                 limit_mode="clamp" if args.check else args.limits)
    if args.check:
        torque = _free_body_torque(preset, params, args.angle)
        sys.stdout.write(export.format_report(table, torque, preset.torque_limit))
        ok = all(r["angle_ok"] and r["speed_ok"] for r in table.report)
        if torque is not None:
            ok = ok and all(v <= preset.torque_limit for v in torque)
        return 0 if ok else 1
    for w in table.warnings:
        print(f"diffgait: warning: {w}", file=sys.stderr)
    out = args.out.lower() if args.out else ""
    fmt = args.format or ("json" if out.endswith(".json") else "c-header" if out.endswith(".h") else "csv")
    meta = _common.params_json(preset, params, args)
    if preset.chain is not None:  # as in ``diffgait gait`` JSON
        meta.update(angles_are="relative", chain_joints=list(preset.chain.joint_names))
    _common.emit(export.render(table, fmt, meta), args.out)
    _progress.wrote(args.out)
    return 0


def _free_body_torque(preset, params, angle):
    """Peak joint torques (N m) in steady free swimming, as ``robot check`` finds them
    (``multibody.swim_gait``), for a robot with a servo torque and a free-swimming model; else ``None``."""
    import numpy as np

    from diffgait import hydro

    if preset.torque_limit is None or hydro.default_model(preset) != "multibody":
        return None
    from diffgait import multibody

    return [float(v) for v in np.asarray(multibody.swim_gait(preset, params, angle).torque_peak, dtype=float)]
