"""``diffgait plan TASK.toml``: gait segments planned through the transient multibody model to reach
waypoints (``diffgait.planner``), verified by a multibody run of the rounded plan (and, with
MuJoCo installed, its open-loop replay there: a chain's links, or a fin robot's hull and plates)."""

from __future__ import annotations

import json
import math
import os
import sys

from diffgait import _progress
from diffgait.cli import _common

__all__ = ["register", "run"]


def register(sub) -> None:
    p = sub.add_parser("plan", help="plan gait segments that reach waypoints, through the transient model "
                                    "(README: Gait schedules, diffgait plan)",
                       description="A TASK (TOML) names a robot, how many segments to plan and [[waypoint]] "
                                   "tables; each segment's bias, m, frequency, envelope scale and duration are "
                                   "tuned by gradient descent through the multibody run from rest.")
    p.add_argument("task", metavar="TASK.toml", help="the task file")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write DIR/plan.toml (a schedule plan), DIR/table.csv (its servo table) and DIR/path.png")
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.add_argument("--steps", type=int, default=200, metavar="N", help="Adam steps per start (default 200)")
    p.add_argument("--starts", type=int, default=2, metavar="N", help="optimiser starts (default 2)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the perturbed starts (default 0)")
    p.add_argument("--learning-rate", type=float, default=0.1, metavar="LR",
                   help="Adam's step (default 0.1; a long plan, or refining one with --from, wants less, 0.01 to 0.03)")
    p.add_argument("--from", dest="start_plan", default=None, metavar="PLAN.toml",
                   help="start from this plan (one 'diffgait plan' wrote: the same robot, segments and transitions): "
                        "refine it, or go on with the one an interrupted run kept in DIR/plan.toml")
    _progress.add_quiet_option(p)
    p.set_defaults(run=run)


def run(args) -> int:
    from diffgait import planner, schedule

    if not 0 <= args.steps <= 100_000:
        raise _common.UsageError(f"--steps {args.steps} must be from 0 to 100000")
    if not 1 <= args.starts <= 16:
        raise _common.UsageError(f"--starts {args.starts} must be from 1 to 16")
    if not (math.isfinite(args.learning_rate) and 0 < args.learning_rate <= 10):
        raise _common.UsageError(f"--learning-rate {args.learning_rate:g} must be in (0, 10]")
    _common.check_writable(args.out, "--out DIR")
    task = planner.load_task(args.task)
    initial = None
    if args.start_plan is not None:
        initial = schedule.load_plan(args.start_plan)
        planner.plan_values(task, initial, f"--from {args.start_plan}")  # checked before any work
    robot = task.robot
    if args.out and robot.lower().endswith(".toml"):
        robot = os.path.relpath(os.path.abspath(robot), os.path.abspath(args.out))
    from diffgait._io import atomic_write_text

    def keep(plan):  # the best plan so far, where an interrupted run goes on from (--from)
        atomic_write_text(os.path.join(args.out, "plan.toml"), planner.plan_toml(plan, robot))
        args.plan_kept = os.path.join(args.out, "plan.toml")  # the Ctrl-C hint names it (this run wrote it)

    per_start, total = args.steps + 1, args.starts * (args.steps + 1)  # the points planner.optimise evaluates
    with _progress.Progress("plan", quiet=args.quiet) as bar:  # then its verification by a multibody run
        res = planner.optimise(task, steps=args.steps, starts=args.starts, seed=args.seed, initial=initial,
                               learning_rate=args.learning_rate, checkpoint=keep if args.out else None,
                               progress=lambda j, i, value: bar(j * per_start + i + 1, total, "optimising the plan"))
    L = float(task.preset.body_length)
    doc = {"task": str(args.task), "robot": task.preset.name,
           "frame": "the task's: +y to the left of +x, heading_deg counter-clockwise seen from above",
           "waypoints": [m.as_json() for m in res.misses],
           "start_waypoints": [m.as_json() for m in res.start_misses],
           "final_pose": _pose(task, res.path.final),
           "segments": [{"name": s.name, "duration_s": s.duration, **dict(s.gait)} for s in res.plan.segments],
           "loss_start": float(res.history[res.best_start, 0]),
           "loss_final": float(min(res.history[res.best_start])), "body_length_mm": 1e3 * L}
    have_mujoco = False
    try:
        from diffgait import mujoco_sim

        mujoco_sim.check_available()
        have_mujoco = True
    except (ImportError, ValueError):
        pass
    if have_mujoco:
        with _progress.Progress("plan", quiet=args.quiet) as bar:
            bar(0, None, "replaying the plan in MuJoCo")
            _, replay = planner.verify(task, res.plan, "mujoco")
        doc["mujoco_waypoints"] = [m.as_json() for m in replay]
    written = []
    if args.out:
        from diffgait import plot
        from diffgait.cli.schedule import servo_text

        plan_path = os.path.join(args.out, "plan.toml")
        atomic_write_text(plan_path, planner.plan_toml(res.plan, robot))
        args.plan_kept = plan_path
        table = schedule.play(res.plan)
        atomic_write_text(os.path.join(args.out, "table.csv"), servo_text(res.plan, table, "csv", plan_path))
        plot.path_figure(res.path, res.plan, os.path.join(args.out, "path.png"),
                         title=f"{task.preset.name}: {args.task} (multibody; x toward the start's heading)",
                         waypoints=[planner._to_run_frame(task, w.x, w.y) for w in task.waypoints])
        written = [plan_path, os.path.join(args.out, "table.csv"), os.path.join(args.out, "path.png")]
        doc["files"] = written
        _progress.wrote(*written)
    if args.json:
        sys.stdout.write(json.dumps(_common.finite_json(doc), allow_nan=False) + "\n")
    else:
        lines = [f"{task.preset.name}: {len(res.plan.segments)} segment(s), {res.plan.duration:g} s (multibody "
                 f"verification; loss {doc['loss_start']:.4g} -> {doc['loss_final']:.4g})"]
        for s in doc["segments"]:
            lines.append(f"  {s['name']}: {s['duration_s']:g} s, {s['frequency_hz']:g} Hz, m {s['m']:g}, "
                         f"envelope x{s['envelope_scale']:g}, bias {s['bias_deg']:g} deg")
        for i, w in enumerate(doc["waypoints"], 1):
            lines.append(f"  waypoint {i} ({w['x_mm']:g}, {w['y_mm']:g}) mm: missed by {w['miss_mm']:.1f} mm at "
                         f"{w['time_s']:.2f} s")
        for i, w in enumerate(doc.get("mujoco_waypoints", []), 1):
            lines.append(f"  waypoint {i}, open-loop replay in MuJoCo: missed by {w['miss_mm']:.1f} mm")
        print("\n".join(lines))
    if res.unreachable:
        i = res.unreachable[0]
        m = res.misses[i]
        more = f" (and {len(res.unreachable) - 1} more)" if len(res.unreachable) > 1 else ""
        files = f"; the files are written to {args.out} all the same" if written else ""
        print(f"diffgait: waypoint {i + 1} ({1e3 * m.x:g}, {1e3 * m.y:g}) mm is out of reach within the servo limits"
              f"{more}: the closest approach is {1e3 * m.miss:.1f} mm away, at ({1e3 * m.closest[0]:.1f}, "
              f"{1e3 * m.closest[1]:.1f}) mm, over {planner.REACH:g} body length ({1e3 * planner.REACH * L:g} mm); "
              f"more --steps or --starts, or more segments, may reach it{files}", file=sys.stderr)
        return 1
    return 0


def _pose(task, pose) -> dict:
    """A run-frame pose in the task's frame (JSON keys in mm, deg)."""
    import math

    from diffgait import planner

    x, y = planner._from_run_frame(task, pose.x, pose.y)
    return {"time_s": pose.time, "x_mm": 1e3 * x, "y_mm": 1e3 * y, "heading_deg": math.degrees(pose.heading + task.start[2])}
