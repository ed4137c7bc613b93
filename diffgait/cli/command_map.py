"""``diffgait command-map``: the least-power gait within the servo limits for each (speed, heading
rate) command on a grid, as JSON or as a C header with an on-board gait generator
(``diffgait.commandmap``).

Commands are in m/s and rad/s (counter-clockwise seen from above, to the robot's left, positive),
as the map's JSON keys and the header's lookup take them; gait parameters in the JSON in Hz,
deg and mm.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from diffgait import _progress
from diffgait.cli import _common

__all__ = ["register", "run"]

SUFFIXES = (".json", ".h")
MAX_GRID = 64  # diffgait.commandmap.MAX_GRID (not imported here: building the parser imports no JAX)


def register(sub) -> None:
    """Add the ``command-map`` sub-command to an argparse sub-parser set."""
    p = sub.add_parser("command-map", help="a (speed, turn-rate) command map of least-power gaits within the servo "
                                           "limits, as JSON or a C header with a gait generator",
                       description="Evaluates a family of gaits (frequency x envelope scale x m x joint or ray bias) "
                                   "in the robot's model, keeps those within every servo limit (angle, speed, torque "
                                   "where the model predicts it), and for each command of an N x M grid of speeds and "
                                   "heading rates picks the least-power gait within the cell, with the reachable "
                                   "boundary. --out map.h writes the map and a C99 gait generator (phase accumulator, "
                                   "first-order blending between cells). A fin robot's gaits swim its hull free "
                                   "(diffgait.finbody), m and a ray offset steering it.")
    _common.add_robot_options(p)
    p.add_argument("--speeds", type=int, default=5, metavar="N",
                   help=f"speeds on the grid, 1 to {MAX_GRID} (default 5)")
    p.add_argument("--turn-rates", type=int, default=5, metavar="M",
                   help=f"heading rates on the grid, 1 to {MAX_GRID} (default 5)")
    p.add_argument("--frequencies", type=int, default=None, metavar="K",
                   help="frequency levels of the gait family over the robot's frequency range (default 6)")
    p.add_argument("--stable", action="store_true",
                   help="a fin robot: keep only the gaits whose periodic state is stable (Floquet multiplier below 1), "
                        "so every cell swims what it commands (knifefish8: half the envelope, gentler turns)")
    p.add_argument("--out", required=True, metavar="map.json|map.h",
                   help="write the map here: .json (the map) or .h (a C header with the gait generator)")
    p.add_argument("--blend-s", type=float, default=None, metavar="TAU",
                   help="the header's blend time constant between gaits, s (default: the shortest of 0.25, 0.5, 1, "
                        "2, 4, 8 s whose every blend keeps the servos' speed; 0: switch at once)")
    p.add_argument("--query", default=None, metavar="SPEED_M_S,TURN_RAD_S",
                   help="also say which cell and gait a command picks (clamped to the map, said so)")
    p.add_argument("--json", action="store_true", help="print the map's JSON document on stdout")
    _progress.add_quiet_option(p)
    p.set_defaults(run=run)


def _query(text: str) -> tuple[float, float]:
    import math

    parts = text.split(",")
    try:
        u, r = (float(v) for v in parts)
    except ValueError:
        raise _common.UsageError(f"--query {text!r} must be SPEED_M_S,TURN_RAD_S: two numbers") from None
    if not (math.isfinite(u) and math.isfinite(r)):
        raise _common.UsageError(f"--query {text!r} must be two finite numbers (m/s, rad/s)")
    return u, r


def run(args) -> int:
    """Run ``diffgait command-map``; user errors are ``ValueError`` (one line, exit 2 in ``cli.main``)."""
    import math

    for flag, n in (("--speeds", args.speeds), ("--turn-rates", args.turn_rates)):
        if not 1 <= n <= MAX_GRID:
            raise _common.UsageError(f"{flag} {n} must be a whole number from 1 to {MAX_GRID} (grid points of the "
                                     "command map)")
    if args.frequencies is not None and not 1 <= args.frequencies <= 64:
        raise _common.UsageError(f"--frequencies {args.frequencies} must be a whole number from 1 to 64")
    if args.blend_s is not None and not (math.isfinite(args.blend_s) and 0 <= args.blend_s <= 60):
        raise _common.UsageError(f"--blend-s {args.blend_s:g} must be from 0 to 60 s")
    suffix = Path(args.out).suffix.lower()
    if suffix not in SUFFIXES:
        raise _common.UsageError(f"--out {args.out}: the suffix {suffix or '(none)'!r} is not .json (the map) or .h "
                                 "(a C header with the gait generator)")
    _common.check_writable(args.out, "--out")
    query = None if args.query is None else _query(args.query)
    from diffgait import commandmap

    preset = _common.robot_of(args)
    with _progress.Progress("command-map", quiet=args.quiet) as bar:
        cmap = commandmap.command_map(preset, args.speeds, args.turn_rates, frequencies=args.frequencies,
                                      stable=args.stable, progress=bar)
        bar(0, None, "the blends between cells")
        tau = commandmap.blend_time(cmap) if args.blend_s is None else args.blend_s
        doc = commandmap.to_json(cmap, tau_s=tau)
        text = (json.dumps(doc, allow_nan=False, indent=1) + "\n" if suffix == ".json"
                else commandmap.to_c_header(cmap, tau_s=tau))
    from diffgait._io import atomic_write_text

    atomic_write_text(args.out, text)
    if cmap.note:
        print(f"diffgait: note: {cmap.note}", file=sys.stderr)
    N, M = cmap.shape
    print(f"diffgait: command map of {preset.name}: {N} x {M} commands, {int(cmap.reachable.sum())} reachable; speeds "
          f"{cmap.speeds[0]:.4g} to {cmap.speeds[-1]:.4g} m/s, heading rates {cmap.heading_rates[0]:.4g} to "
          f"{cmap.heading_rates[-1]:.4g} rad/s; {cmap.kept} of {cmap.candidates} candidate gaits within the servo "
          f"limits; blends (tau {tau:g} s) peak at {doc['blend']['peak_joint_speed_deg_s']:.4g} deg/s of the "
          f"servos' {doc['blend']['speed_limit_deg_s']:.4g}", file=sys.stderr)
    _progress.wrote(args.out)
    blend = doc["blend"]
    if not blend["within_speed_limit"]:
        print(f"diffgait: warning: a blend from cell {tuple(blend['from_cell'])} to {tuple(blend['to_cell'])} with "
              f"tau {tau:g} s moves a joint at up to {blend['peak_joint_speed_deg_s']:.4g} deg/s, above the "
              f"servos' {blend['speed_limit_deg_s']:.4g} deg/s" + ("; raise --blend-s" if args.blend_s is not None and
              args.blend_s < commandmap.BLEND_LADDER_S[-1] else " (the longest blend tried)"), file=sys.stderr)
    if query is not None:
        hit = commandmap.lookup(cmap, *query)
        i, j = hit.index
        if hit.clamped:
            print(f"diffgait: warning: --query: {hit.message}", file=sys.stderr)
        f, s, m, b = (float(v) for v in cmap.gait[i, j])
        print(f"diffgait: --query {query[0]:g} m/s, {query[1]:g} rad/s: cell ({i}, {j}): {f:.4g} Hz, envelope "
              f"x{s:.4g}, m {m:.4g}, bias {math.degrees(b):.4g} deg, {cmap.power[i, j]:.4g} W", file=sys.stderr)
        doc["query"] = {"speed_m_s": query[0], "heading_rate_rad_s": query[1], "speed_index": i, "turn_index": j,
                        "clamped": hit.clamped, "message": hit.message}
    if args.json:
        sys.stdout.write(json.dumps(doc, allow_nan=False) + "\n")
    return 0
