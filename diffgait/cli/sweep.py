"""``diffgait sweep``: the command-line edge of ``diffgait.sweep`` (mm, Hz and user units here)."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from diffgait.cli import _common

__all__ = ["register", "run"]

_AXES = ("m", "wavelength_mm", "frequency_hz", "amplitude_mm", "harmonics", "nodal_point_mm", "bias_deg")  # = sweep.AXES


def register(sub) -> None:
    """The ``diffgait sweep`` sub-command and its options."""
    p = sub.add_parser("sweep", help="score a grid or random sample of gaits; best points and an objective map")
    _common.add_robot_options(p)
    p.add_argument("--grid", action="append", default=[], metavar="NAME=LO:HI:N",
                   help="a swept parameter: NAME=LO:HI:N (N values, ends included) or NAME=V1,V2,...; NAME one of "
                        + ", ".join(_AXES) + "; repeat for more axes")
    p.add_argument("--random", type=int, default=None, metavar="N",
                   help="N seeded random points per harmonic count, uniform within each --grid axis's range")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--objective", default="speed",
                   help="speed, thrust, efficiency (surrogate hydrodynamics), turn, force, hover (manoeuvres), "
                        "rms_angle, servo_margin, or fit:FILE (a gait JSON/CSV as 'diffgait gait' writes); larger is "
                        "better (default speed)")
    p.add_argument("--backward", action="store_true", help="sweep backward-swimming gaits")
    m = p.add_argument_group("manoeuvre objectives (turn, force, hover; as diffgait optimize)")
    m.add_argument("--turn", choices=("left", "right"), default=None, help="turn: the yaw direction (default left)")
    m.add_argument("--speed", type=float, default=None, metavar="M_S", help="turn, force: the speed of the loads")
    m.add_argument("--target-thrust", type=float, default=None, metavar="N")
    m.add_argument("--target-lateral", type=float, default=None, metavar="N")
    m.add_argument("--target-vertical", type=float, default=None, metavar="N")
    p.add_argument("--max-memory", default="1GB", metavar="SIZE",
                   help="memory one compiled chunk may use, e.g. 512MB, 2GiB (default 1GB)")
    p.add_argument("--chunk", type=int, default=None, metavar="N", help="points per chunk (default: from --max-memory)")
    p.add_argument("--out", default="sweep.npz", metavar="FILE",
                   help="results (npz; plus a CSV beside it for small sweeps); default sweep.npz")
    p.add_argument("--figure", default=None, metavar="PNG", help="objective map (default: --out with .png)")
    p.add_argument("--resume", action="store_true", help="keep finished chunks of the same sweep under FILE.parts")
    p.add_argument("--top", type=int, default=5, metavar="K", help="best points to print (default 5)")
    said = p.add_mutually_exclusive_group()
    said.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                      help="progress on stderr: a bar on a terminal, else a heartbeat line every 15 s (the default); "
                           "--no-progress is --quiet")
    said.add_argument("--quiet", action="store_true", help="no progress bar or heartbeat on stderr")
    d = p.add_argument_group("several machines (jax.distributed)")
    d.add_argument("--coordinator", default=None, metavar="HOST:PORT", help="address of process 0")
    d.add_argument("--num-processes", type=int, default=None, metavar="P", help="number of processes")
    d.add_argument("--process-id", type=int, default=None, metavar="I", help="this process, 0..P-1")
    p.set_defaults(run=run)


def run(args) -> int:
    """Run ``diffgait sweep`` from parsed arguments: sweep, print the best points, write the map."""
    import jax
    import numpy as np

    from diffgait.plot import sweep_map
    from diffgait.sweep import AXES, make_objective, make_space
    from diffgait.sweep_run import CSV_LIMIT, _parts_dir, run_sweep

    if args.coordinator is not None or args.num_processes is not None or args.process_id is not None:
        if None in (args.coordinator, args.num_processes, args.process_id):
            raise ValueError("--coordinator, --num-processes and --process-id go together")
        try:
            jax.distributed.initialize(args.coordinator, args.num_processes, args.process_id)
        except RuntimeError as e:  # e.g. the backend was started first, or the coordinator is unreachable
            raise ValueError(f"jax.distributed.initialize({args.coordinator!r}, {args.num_processes}, "
                             f"{args.process_id}) failed: {str(e).splitlines()[0]}") from None
    if args.top < 0:
        raise ValueError(f"--top {args.top} must be >= 0")
    if not args.grid:
        raise ValueError("nothing to sweep: give at least one --grid NAME=... (" + ", ".join(AXES) + ")")
    from diffgait import manoeuvre
    from diffgait.cli.optimize import check_options

    check_options(args.objective, args)
    if args.speed is not None and args.objective not in ("turn", "force"):  # a sweep's thrust is at the nominal speed
        raise ValueError(f"--objective {args.objective} does not use --speed in a sweep (only turn, force do; thrust "
                         "is taken at the robot's nominal speed): drop one of them")
    preset = _common.robot_of(args)
    space = make_space(preset, args.grid, random=args.random, seed=args.seed, backward=args.backward)
    man = None
    if args.objective in manoeuvre.MANOEUVRES:
        man = manoeuvre.Manoeuvre(args.objective, speed=args.speed, turn=args.turn or "left", thrust=args.target_thrust,
                                  lateral=args.target_lateral, vertical=args.target_vertical)
    objective = make_objective(args.objective, preset, man)
    out = Path(args.out)
    if out.suffix.lower() != ".npz":
        raise ValueError(f"--out {args.out!r} must end in .npz")
    _common.check_writable(out)
    _common.check_writable(args.figure, "--figure")
    from diffgait import _progress

    t0 = time.perf_counter()
    with _progress.Progress("sweep", unit="points", quiet=args.quiet or args.progress is False) as bar:
        result = run_sweep(space, objective, out=out, max_memory=args.max_memory, chunk_size=args.chunk,
                           resume=args.resume, progress=bar)
    dt = time.perf_counter() - t0
    if jax.process_index() != 0:
        print(f"process {jax.process_index()}: {len(result.computed)} chunk(s) written under {_parts_dir(out)}")
        return 0
    n = space.n_points
    unit = f" ({objective.unit})" if objective.unit else ""
    devices = len(jax.local_devices())
    print(f"{n} points ({'random, seed ' + str(space.seed) if space.random else 'grid'}), objective "
          f"{objective.name}{unit}, {result.meta['n_chunks']} chunk(s) of {result.meta['chunk_size']}, "
          f"{len(result.computed)} computed now, {devices} device(s), {dt:.2f} s")
    from diffgait.sweep_run import objective_summary

    summary = objective_summary(result, objective.scale)
    if summary["n_missing"]:
        print(f"diffgait: warning: {summary['n_missing']:,} of {n:,} points gave no number (NaN or infinite) for "
              f"{objective.name}: they rank last and are blank in the CSV", file=sys.stderr)
        from diffgait import hydro

        if hydro.default_model(preset) == "multibody" and objective.name in ("speed", "efficiency",
                                                                              "cost_of_transport"):
            print("diffgait: warning: on the multibody model such a point is a gait whose periodic steady state was "
                  "not reached", file=sys.stderr)
    if objective.name == "speed" and summary["high"] is not None:
        from diffgait.cli.evaluate import MAX_BODY_LENGTHS_PER_S

        fast = int(np.count_nonzero(np.abs(result.columns["objective"]) > MAX_BODY_LENGTHS_PER_S * preset.body_length))
        if fast:
            print(f"diffgait: warning: {fast:,} of {n:,} points swim faster than {MAX_BODY_LENGTHS_PER_S:g} body "
                  "lengths per second, far beyond what fish and robots reach: the surrogate is not to be trusted "
                  "there", file=sys.stderr)
    cols = [c for c in result.columns if c != "index"]
    best = [row for row in result.best(args.top) if math.isfinite(row["objective"])]  # no number is no rank
    if summary["flat"]:
        print(f"the objective does not vary beyond round-off over the sweep ({summary['low']:.6g} to "
              f"{summary['high']:.6g}{' ' + objective.unit if objective.unit else ''}): no ranking")
    elif best:
        flags = _servo_flags(preset, best, space)
        widths = [max(len(c), 12) for c in cols]
        print("  ".join(["rank"] + [c.rjust(w) for c, w in zip(cols, widths)] + ["servos"]))
        for r, (row, flag) in enumerate(zip(best, flags), 1):
            print("  ".join([f"{r:4d}"] + [_fmt(row[c]).rjust(w) for c, w in zip(cols, widths)] + [flag]))
        over = flags.count("OVER")
        if over:
            print(f"diffgait: warning: {over} of the {len(best)} best points outrun the servos' "
                  f"{math.degrees(preset.speed_limit):g} deg/s (servos OVER): no servo plays them as planned",
                  file=sys.stderr)
    fig = Path(args.figure) if args.figure else out.with_suffix(".png")
    sweep_map(result, fig)
    _progress.wrote(out, out.with_suffix(".csv") if n <= CSV_LIMIT else None, fig)
    return 0


def _servo_flags(preset, rows, space) -> list[str]:
    """``"ok"`` or ``"OVER"`` per ranked point: whether its peak joint speed stays within the servos'."""
    import jax.numpy as jnp

    from diffgait import chain
    from diffgait.sweep import point_params

    peak = _common.peak_rate_fn(preset, "paper")
    out = []
    for row in rows:
        values = [row[name] for name in space.names]
        h = row.get("harmonics") if space.harmonics is not None else None
        p = point_params(space, jnp.asarray(values, dtype=float), None if h is None else int(h))
        t = jnp.asarray(chain.cycle_times(float(p.frequency), 128))
        out.append("OVER" if float(peak(t, p)) > preset.speed_limit else "ok")
    return out


def _fmt(v) -> str:
    if isinstance(v, int):
        return str(v)
    return f"{v:.6g}"
