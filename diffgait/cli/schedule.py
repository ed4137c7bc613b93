"""``diffgait schedule``: play a plan of gait segments (forward, turn, hover, backward...) as one
servo table, blended with a continuous phase and checked against every servo limit."""

from __future__ import annotations

import sys

from diffgait import _progress
from diffgait.cli import _common
from diffgait.cli.animate import add_animate_option, check_distinct

__all__ = ["register", "run", "servo_text"]


def register(sub) -> None:
    p = sub.add_parser("schedule", help="play a plan of gait segments as one servo table (README: Gait schedules)",
                       description="A plan (TOML) names a robot and segments, each a duration and gait keys; "
                                   "switches are blended smoothly with a continuous phase.")
    p.add_argument("plan", metavar="PLAN.toml", help="the plan file")
    p.add_argument("--format", choices=("csv", "json", "c-header"), default=None,
                   help="output format (default: from --out's suffix .csv/.json/.h, else csv)")
    p.add_argument("--out", default=None, metavar="FILE", help="write the servo table here (atomically), else stdout")
    p.add_argument("--figure", default=None, metavar="PNG",
                   help="the joint angles over the whole plan (.png, .jpg, .svg or .pdf, by the suffix)")
    p.add_argument("--center-deg", type=float, default=90.0, metavar="DEG", help="servo command at angle 0 (default 90)")
    p.add_argument("--resolution-deg", type=float, default=1.0, metavar="DEG",
                   help="command step in degrees (default 1; 0 = unquantised, csv/json only)")
    p.add_argument("--angle", choices=("paper", "exact"), default="paper", help="ray-angle form of every segment")
    add_animate_option(p, "the whole plan")
    p.set_defaults(run=run)


def servo_text(plan, table, fmt: str, name: str, center_deg: float = 90.0, resolution_deg: float = 1.0) -> str:
    """A played plan's servo table (``schedule.play``) in ``fmt`` (csv, json or c-header), with
    the plan's segments as metadata; ``name`` is the plan's file as the user gave it."""
    from diffgait import chain, export

    preset = plan.preset
    servo = export.servo_table(table.joints, table.time_s, table.angles, table.speeds,
                               chain.preset_joint_limits(preset), preset.speed_limit, rate=plan.rate,
                               center_deg=center_deg, resolution_deg=resolution_deg, limit_mode="error")
    meta = {"preset": preset.name, "plan": name, "duration_s": plan.duration, "transition_s": plan.transition,
            "segments": [{"name": s.name, "duration_s": s.duration, **dict(s.gait)} for s in plan.segments]}
    if fmt == "c-header":
        meta = {k: v for k, v in meta.items() if not isinstance(v, list)}
    return export.render(servo, fmt, meta, loop=False)


def run(args) -> int:
    import numpy as np

    from diffgait import chain, plot, schedule

    if args.figure:
        plot.check_figure_path(args.figure, "--figure")
    if args.animate:
        plot.check_animation_path(args.animate)
    check_distinct(("--out", args.out), ("--figure", args.figure), ("--animate", args.animate))
    _common.check_writable(args.out)
    _common.check_writable(args.figure, "--figure")
    _common.check_writable(args.animate, "--animate")
    plan = schedule.load_plan(args.plan)
    table = schedule.play(plan, angle=args.angle)
    preset = plan.preset
    out = args.out.lower() if args.out else ""
    fmt = args.format or ("json" if out.endswith(".json") else "c-header" if out.endswith(".h") else "csv")
    _common.emit(servo_text(plan, table, fmt, args.plan, args.center_deg, args.resolution_deg), args.out)
    if args.figure:
        plot.schedule_figure(table, plan, args.figure)
    if args.animate:
        plot.animate_table(preset, table.time_s, table.angles, args.animate, title=f"{preset.name}: {args.plan}")
    _progress.wrote(args.out, args.figure, args.animate)
    peak = np.degrees(np.max(np.abs(table.angles)))
    vpeak = np.degrees(np.max(np.abs(table.speeds)))
    print(f"{plan.duration:g} s in {len(plan.segments)} segment(s), {table.time_s.size} samples at {plan.rate:g} Hz; "
          f"peak {peak:.2f} deg, {vpeak:.1f} deg/s (limits {np.degrees(np.min(chain.preset_joint_limits(preset))):.0f} "
          f"deg, {np.degrees(preset.speed_limit):.0f} deg/s)", file=sys.stderr)
    return 0
