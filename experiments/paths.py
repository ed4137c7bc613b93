"""Going somewhere: paths planned through the free-swimming model, swum open loop and followed in
closed loop, in the model and in an engine the model was not fitted to.

Tasks (body lengths L of each robot; the user frame: the robot starts at the origin swimming
toward +x, +y to its left, headings counter-clockwise seen from above):

* ``turn90``: reach (2 L, 2 L) heading 90 deg (a quarter circle to the left);
* ``sidestep``: reach (5 L, 2 L) heading 0 (two body lengths to the left, the same heading);
* ``square``: (4 L, 0), (4 L, 4 L), (0, 4 L), back to the start (a square of 4 L, counter-clockwise).

Per robot and task:

* **planned**: ``diffgait plan`` (``planner.optimise``: Adam through the transient multibody
  run on each segment's bias, m, frequency, envelope scale and duration), the plan rounded to a
  schedule and swum again by ``transient.run(plan, "multibody")``: the misses are that run's
  (what ``plan --json`` reports). The path drawn is that run.
* **open loop elsewhere**: the same plan's servo table played in MuJoCo (``transient.run(plan,
  "mujoco")``, the completed fluid model, as ``plan --json``'s ``mujoco_waypoints``): the
  model's plan on an engine it was not fitted to, no feedback.
* **closed loop**: the waypoints as a route (``diffgait simulate --follow``: line-of-sight
  guidance and a PI heading controller picking cells of the robot's command map every beat,
  the map ``follow.default_map``'s: knifefish8's of its stable gaits alone), in the multibody
  model and in MuJoCo. Headings asked of the plan are not part of a route.

Targets (issue): the planned miss below 0.1 L at every waypoint (multibody); the closed loop in
MuJoCo passes every waypoint of the square within 0.5 L (the route's acceptance radius). The
open-loop MuJoCo misses are reported as they are.

Robots: ``carangiform4`` (a head and four links, 0.40 m) and ``knifefish8`` (a ribbon fin of
eight rays under a hull: ``diffgait.finbody`` in the multibody stages, the hull and the fin's
plates of ``diffgait.mujoco_fin`` in MuJoCo). A stage that cannot run (MuJoCo not installed) is
recorded as skipped with the reason, never as a number.

Each stage is kept in ``parts/`` under a hash of its inputs (a closed-loop stage's include the
source of ``diffgait.follow`` and ``diffgait.commandmap``): a stopped run resumes with the
same command. Writes ``--out`` (default ``results/paths``): ``paths.json``, one figure per
robot (``paths_<robot>.png``), the plans (``<robot>_<task>_plan.toml``), and prints one JSON
line of the headline numbers. ``--quick``: carangiform4, the 90 degree turn, a few Adam steps.

    python experiments/paths.py [--quick] [--robots carangiform4 knifefish8] [--out results/paths]
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import inspect
import io
import json
import math
import sys
import time
import tomllib
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from diffgait import _cache, commandmap, follow, planner, robots, schedule  # noqa: E402
from diffgait._io import atomic_write_bytes, atomic_write_text, finite_json  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _parts import Parts  # noqa: E402

ROBOTS = ("carangiform4", "knifefish8")
TASKS = {  # waypoints (x, y) in body lengths, heading deg or None; gait segments to plan
    "turn90": {"segments": 2, "waypoints": ((2.0, 2.0, 90.0),)},
    "sidestep": {"segments": 3, "waypoints": ((5.0, 2.0, 0.0),)},
    "square": {"segments": 8, "waypoints": ((4.0, 0.0, None), (4.0, 4.0, None), (0.0, 4.0, None), (0.0, 0.0, None)),
               "timed": True, "adam": {"steps": 600, "starts": 1, "learning_rate": 0.03},
               "refine": {"steps": 600, "learning_rate": 0.01}},
}
"""A timed task's waypoints carry ``by_s``: 1 s (the start's ramp) plus the distance along the
route at the robot's nominal speed (``preset.nominal_speed``). The square is timed: its
waypoints in order without times (the closest approach after the one before's) stalled Adam at
misses of 0.4 to 1.0 L on carangiform4 (200 steps, 2 starts), where times make each miss smooth
in the plan (docs/paths.md). A task's ``adam`` replaces the settings' steps and starts and the
planner's learning rate: eight segments need a smaller step and more of them (carangiform4's
timed square: 0.8 L at 200 steps of 0.1, 0.04 L at 600 of 0.03; 600 of 0.1 oscillates). A
task's ``refine``: where the plan's worst miss is over the target, Adam goes on from it
(``planner.optimise(initial=...)``, ``plan --from``) for these steps at this rate, and the
refined plan is the one reported (its first plan's misses kept beside it, ``first``)."""
TARGETS = {"planned_miss_L": 0.1, "closed_loop_mujoco_square_miss_L": 0.5}


@dataclasses.dataclass(frozen=True)
class Settings:
    robots: tuple[str, ...] = ROBOTS
    tasks: tuple[str, ...] = tuple(TASKS)
    steps: int = 200
    starts: int = 2
    seed: int = 0


QUICK = Settings(robots=("carangiform4",), tasks=("turn90",), steps=8, starts=1)


def _decimate(times, x, y, heading, n: int = 400) -> dict:
    k = max(1, int(math.ceil(len(times) / n)))
    idx = np.unique(np.concatenate([np.arange(0, len(times), k), [len(times) - 1]]))
    return {"time_s": np.asarray(times)[idx].tolist(), "x_m": np.asarray(x)[idx].tolist(),
            "y_m": np.asarray(y)[idx].tolist(), "heading_rad": np.asarray(heading)[idx].tolist()}


def task_doc(robot: str, name: str, L: float) -> dict:
    spec = TASKS[name]
    wps = []
    speed = float(robots.get_preset(robot).nominal_speed)
    along, prev = 0.0, (0.0, 0.0)
    for x, y, h in spec["waypoints"]:
        w = {"x_mm": round(1e3 * x * L, 3), "y_mm": round(1e3 * y * L, 3)}
        if h is not None:
            w["heading_deg"] = h
        along += math.hypot(x - prev[0], y - prev[1]) * L
        prev = (x, y)
        if spec.get("timed"):
            w["by_s"] = round(1.0 + along / speed, 1)
        wps.append(w)
    return {"robot": robot, "segments": spec["segments"], "waypoint": wps}


def _misses(misses, L: float) -> list:
    return [{**m.as_json(), "miss_L": m.miss / L} for m in misses]


def adam_of(name: str, settings: Settings) -> dict:
    """The planner's settings for a task: the run's, with the task's ``adam`` over them (not under
    ``--quick``, whose few steps are the point)."""
    base = {"steps": settings.steps, "starts": settings.starts, "learning_rate": 0.1}
    return base if settings == QUICK else {**base, **TASKS[name].get("adam", {})}


def plan_stage(doc: dict, settings: Settings, adam: dict, initial: str | None = None) -> dict:
    """Plan the task (``initial``: a plan's TOML to start from, a refinement)."""
    task = planner.task_from_dict(doc, "task")
    start = None if initial is None else schedule.plan_from_dict(tomllib.loads(initial), "plan")
    t0 = time.time()
    res = planner.optimise(task, seed=settings.seed, initial=start, **adam)
    L = float(task.preset.body_length)
    p = res.path
    return {"plan_toml": planner.plan_toml(res.plan, doc["robot"]), "seconds": time.time() - t0,
            "loss_start": float(res.history[res.best_start, 0]), "loss_final": float(np.nanmin(res.history[res.best_start])),
            "misses": _misses(res.misses, L), "start_misses": _misses(res.start_misses, L),
            "path": _decimate(p.times, p.x, p.y, p.heading), "final_pose": p.final.as_json()}


def open_loop_stage(doc: dict, plan_text: str, engine: str) -> dict:
    task = planner.task_from_dict(doc, "task")
    plan = schedule.plan_from_dict(tomllib.loads(plan_text), "plan")
    t0 = time.time()
    path, misses = planner.verify(task, plan, engine)
    L = float(task.preset.body_length)
    return {"seconds": time.time() - t0, "misses": _misses(misses, L),
            "path": _decimate(path.times, path.x, path.y, path.heading), "final_pose": path.final.as_json()}


def command_map_of(preset):
    return follow.default_map(preset)


def closed_loop_stage(doc: dict, engine: str, cmap) -> dict:
    route = follow.route_from_dict({"robot": doc["robot"],
                                    "waypoint": [{"x_mm": w["x_mm"], "y_mm": w["y_mm"]} for w in doc["waypoint"]]})
    t0 = time.time()
    run = follow.follow_route(route, cmap, engine)
    L = float(run.body_length)
    wps = [{"x_mm": 1e3 * float(p[0]), "y_mm": 1e3 * float(p[1]), "radius_mm": 1e3 * float(r),
            "miss_mm": 1e3 * float(m), "miss_L": float(m) / L,
            "reached_s": None if not math.isfinite(t) else float(t)}
           for p, r, m, t in zip(run.points[1:], run.radii, run.miss, run.reached)]
    return {"seconds": time.time() - t0, "waypoints": wps, "cross_track_rms_mm": 1e3 * run.cross_track_rms,
            "cross_track_rms_L": run.cross_track_rms / L, "clamped": int(run.clamped),
            "path": _decimate(run.times, run.x, run.y, run.heading)}


def _try(what: str, make):
    """A stage's result, or ``{"skipped": reason}`` where the robot cannot be swum there yet (a
    ``ValueError`` or a missing optional engine: said, never a number, and not kept in ``parts/``,
    so the stage runs once the robot can be swum there)."""
    try:
        return make()
    except (ValueError, ImportError) as e:
        print(f"paths: {what}: skipped: {e}", file=sys.stderr)
        return {"skipped": str(e)}


def run_robot(name: str, settings: Settings, parts: Parts, out: Path) -> dict:
    preset = robots.get_preset(name)
    L = float(preset.body_length)
    # the stages' key: this robot's settings alone (a run of one robot and a run of both share them)
    key0 = {"robot": preset.fingerprint, "settings": dataclasses.asdict(dataclasses.replace(settings, robots=(name,)))}
    entry = {"body_length_mm": 1e3 * L, "tasks": {}}
    cmap = None
    for tname in settings.tasks:
        doc = task_doc(name, tname, L)
        key = {**key0, "task": doc}
        adam = adam_of(tname, settings)
        plain = {"steps": settings.steps, "starts": settings.starts, "learning_rate": 0.1}
        t = {"task": doc, "adam": adam}
        planned = _try(f"{name} {tname} plan",
                       lambda: parts.get(f"{name}_{tname}_plan", {**key, **({"adam": adam} if adam != plain else {})},
                                         lambda: plan_stage(doc, settings, adam)))
        refine = TASKS[tname].get("refine") if settings != QUICK else None
        worst = _worst(planned.get("misses", []))
        if refine and worst is not None and worst > TARGETS["planned_miss_L"]:  # short of the target: refine it
            first = planned
            again = {"steps": refine["steps"], "starts": 1, "learning_rate": refine["learning_rate"]}
            planned = _try(f"{name} {tname} plan refined", lambda: parts.get(
                f"{name}_{tname}_refine", {**key, "refine": again, "plan": first["plan_toml"]},
                lambda: plan_stage(doc, settings, again, initial=first["plan_toml"])))
            planned["first"] = {"misses": first["misses"], "seconds": first["seconds"], "adam": adam,
                                "refine": again}
        t["planned"] = planned
        if "plan_toml" in planned:
            atomic_write_text(out / f"{name}_{tname}_plan.toml", planned["plan_toml"])
            t["open_loop_mujoco"] = _try(f"{name} {tname} open loop in MuJoCo", lambda: parts.get(
                f"{name}_{tname}_open_mujoco", {**key, "plan": planned["plan_toml"]},
                lambda: open_loop_stage(doc, planned["plan_toml"], "mujoco")))
        for engine in ("multibody", "mujoco"):
            def make(engine=engine):
                nonlocal cmap
                if cmap is None:
                    cmap = command_map_of(preset)
                return closed_loop_stage(doc, engine, cmap)

            t[f"closed_loop_{engine}"] = _try(f"{name} {tname} closed loop ({engine})",
                                              lambda make=make, engine=engine: parts.get(
                                                  f"{name}_{tname}_closed_{engine}", {**key, "loop": LOOP_SOURCE},
                                                  make))
        entry["tasks"][tname] = t
    return entry


LOOP_SOURCE = hashlib.sha256("".join(inspect.getsource(m) for m in (follow, commandmap)).encode()).hexdigest()
"""The closed-loop stages' key holds the loop's and the map's source: a change to either reruns them."""


def _worst(misses, key="miss_L"):
    vals = [m[key] for m in misses if m.get(key) is not None]
    return max(vals) if vals else None


def summarise(doc: dict) -> dict:
    summary = {}
    for name, entry in doc["robots"].items():
        for tname, t in entry["tasks"].items():
            s = {}
            if "misses" in t["planned"]:
                s["planned_miss_L"] = _worst(t["planned"]["misses"])
            if "misses" in t.get("open_loop_mujoco", {}):
                s["open_loop_mujoco_miss_L"] = _worst(t["open_loop_mujoco"]["misses"])
            for engine in ("multibody", "mujoco"):
                c = t[f"closed_loop_{engine}"]
                if "waypoints" in c:
                    s[f"closed_loop_{engine}_miss_L"] = _worst(c["waypoints"])
                    s[f"closed_loop_{engine}_reached"] = sum(w["reached_s"] is not None for w in c["waypoints"])
            met = {}
            if s.get("planned_miss_L") is not None:
                met["planned_miss"] = s["planned_miss_L"] < TARGETS["planned_miss_L"]
            if tname == "square" and s.get("closed_loop_mujoco_miss_L") is not None:
                met["closed_loop_mujoco_square"] = s["closed_loop_mujoco_miss_L"] <= TARGETS[
                    "closed_loop_mujoco_square_miss_L"]
            t["targets_met"] = met
            summary[f"{name}/{tname}"] = s
    return summary


STYLES = {"planned": ("multibody, open loop (the plan)", "C0", "-"),
          "open_loop_mujoco": ("MuJoCo, open loop", "C3", "-"),
          "closed_loop_multibody": ("multibody, closed loop", "C0", ":"),
          "closed_loop_mujoco": ("MuJoCo, closed loop", "C3", ":")}


ZOOM = 3.0
"""A task's panel gets a second one near its waypoints (1.5 L round them) where its paths span
more than this many times the waypoints' own span (knifefish8's loops in MuJoCo, some 35 L
across round a square of 4)."""


def _span(xy) -> float:
    xy = np.asarray(xy, float).reshape(-1, 2)
    return float(np.max(np.ptp(xy, axis=0))) if len(xy) else 0.0


def _panel(ax, t: dict, paths: list, waypoints: np.ndarray) -> None:
    """One task's paths (body lengths), its start and its waypoints' circles (the targets')."""
    for key, xy in paths:
        label, colour, style = STYLES[key]
        ax.plot(xy[:, 0], xy[:, 1], style, color=colour, lw=1.3, label=label)
    ax.plot([0], [0], "k>", ms=7)
    for x, y in waypoints[1:]:
        ax.add_patch(plt.Circle((x, y), TARGETS["closed_loop_mujoco_square_miss_L"], fill=False, color="0.6", lw=0.8))
        ax.add_patch(plt.Circle((x, y), TARGETS["planned_miss_L"], fill=False, color="k", lw=0.8))
    skipped = [STYLES[k][0] for k in STYLES if "skipped" in t.get(k, {})]
    if skipped:
        ax.text(0.02, 0.02, "not run: " + "; ".join(skipped), transform=ax.transAxes, fontsize=6, va="bottom")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (body lengths, the start's swimming direction)")
    ax.set_ylabel("y (body lengths, to the start's left)")
    ax.grid(alpha=0.3)


def figure(name: str, entry: dict, path: Path) -> None:
    tasks = entry["tasks"]
    L = entry["body_length_mm"] / 1e3

    def waypoints(t):
        return np.array([[0.0, 0.0]] + [[w["x_mm"] / 1e3 / L, w["y_mm"] / 1e3 / L] for w in t["task"]["waypoint"]])

    def paths(t):
        return [(key, np.stack([np.asarray(p["x_m"]) / L, np.asarray(p["y_m"]) / L], -1))
                for key in STYLES if (p := t.get(key, {}).get("path")) is not None]

    zoom = {tname: _span(np.concatenate([xy for _, xy in paths(t)] or [np.zeros((0, 2))]))
            > ZOOM * max(_span(waypoints(t)), 1.0) for tname, t in tasks.items()}
    rows = 2 if any(zoom.values()) else 1
    fig, axes = plt.subplots(rows, len(tasks), figsize=(4.2 * len(tasks), 4.2 * rows), squeeze=False)
    for col, (tname, t) in enumerate(tasks.items()):
        for row in range(rows):
            ax = axes[row][col]
            if row == 1 and not zoom[tname]:
                ax.axis("off")
                continue
            _panel(ax, t, paths(t), waypoints(t))
            ax.set_title(f"{name}: {tname}" + (" (near the waypoints)" if row == 1 else ""), fontsize=9)
            if row == 1:
                w = waypoints(t)
                lo, hi = w.min(axis=0) - 1.5, w.max(axis=0) + 1.5
                ax.set_aspect("equal", adjustable="box")
                ax.set_xlim(lo[0], hi[0])
                ax.set_ylim(lo[1], hi[1])
    axes[0][0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/paths", help="output folder (default results/paths)")
    ap.add_argument("--quick", action="store_true", help="carangiform4, the 90 degree turn, a few steps (tests)")
    ap.add_argument("--robots", nargs="+", choices=ROBOTS, default=None, help="the robots (default both)")
    args = ap.parse_args(argv)
    settings = QUICK if args.quick else Settings()
    if args.robots:
        settings = dataclasses.replace(settings, robots=tuple(args.robots))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    parts = Parts(out / "parts")
    _cache.enable_compilation_cache()  # as the CLI does; $DIFFGAIT_CACHE_DIR=off disables it
    t0 = time.time()
    doc = {"settings": dataclasses.asdict(settings), "targets": TARGETS, "robots": {}}
    try:
        for name in settings.robots:
            doc["robots"][name] = run_robot(name, settings, parts, out)
    except KeyboardInterrupt:
        print(f"paths: interrupted; every finished stage is kept in {parts.folder}: run the same command again "
              "to resume", file=sys.stderr)
        raise SystemExit(130) from None
    doc["summary"] = summarise(doc)
    doc["seconds"] = time.time() - t0
    doc["stage_seconds"] = parts.seconds
    doc = finite_json(doc)
    atomic_write_text(out / "paths.json", json.dumps(doc, indent=1, allow_nan=False) + "\n")
    for name, entry in doc["robots"].items():
        figure(name, entry, out / f"paths_{name}.png")
    print(json.dumps({"experiment": "paths", "seconds": round(doc["seconds"], 1), **doc["summary"]}, allow_nan=False))
    return doc


if __name__ == "__main__":
    main()
