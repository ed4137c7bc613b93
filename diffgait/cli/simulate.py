"""``diffgait simulate``: a robot swimming in an independent engine (MuJoCo), playing a gait: a
serial robot's head and links (``diffgait.mujoco_sim``), or a fin robot's hull and fin plates
(``diffgait.mujoco_fin``).

With ``--trials plan.csv --out trials.csv`` it rehearses a plan of tank trials: each row's gait
swum in MuJoCo, the measured columns (speed, heading rate, mechanical power) written into a
trials file that ``diffgait calibrate --trials`` reads (``diffgait.design``)."""

from __future__ import annotations

import json
import sys

from diffgait import _progress
from diffgait.cli import _common
from diffgait.cli.animate import add_animate_option, check_distinct

__all__ = ["register", "run"]

ENGINES = ("mujoco", "multibody")


def register(sub) -> None:
    p = sub.add_parser("simulate", help="a robot swimming in MuJoCo (or diffgait's multibody model), "
                                        "its servos playing the gait",
                       description="Builds an MJCF model of the robot (ellipsoid segments in MuJoCo's fluid model, "
                                   "position servos on the joints; a fin robot's hull with one thin plate per panel "
                                   "of its fin, diffgait.mujoco_fin), plays the gait's joint table and reports what "
                                   "the simulation measured. Needs pip install 'diffgait[mujoco]'.")
    _common.add_robot_options(p, required=False)  # --schedule: the plan names the robot
    _common.add_gait_options(p, robot=False)
    p.add_argument("--engine", choices=ENGINES, default="mujoco",
                   help="mujoco (default; the independent check) or multibody (diffgait's own model; for a fin "
                        "robot its hull swimming free under the fin, diffgait.finbody)")
    p.add_argument("--mjcf", default=None, metavar="FILE.xml", help="also write the MJCF model (MuJoCo's viewer opens it)")
    p.add_argument("--seconds", type=float, default=None, metavar="S",
                   help="the most simulated time (default the longer of 60 s and 40 periods; stops once settled)")
    p.add_argument("--strict", action="store_true",
                   help="a servo that cannot track the table, or a run that does not settle, is an error")
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.add_argument("--trials", default=None, metavar="PLAN.csv",
                   help="rehearse a plan: swim each row's gait (a trials file's gait columns; 'diffgait suggest' "
                        "writes one) and write the measured columns to --out (MuJoCo only)")
    p.add_argument("--out", default=None, metavar="TRIALS.csv",
                   help="with --trials: the trials file to write (speed_m_s, heading_rate_rad_s, power_w filled in)")
    p.add_argument("--schedule", default=None, metavar="PLAN.toml",
                   help="swim a gait schedule ('diffgait schedule' plans) from rest and report its path: the pose "
                        "(x, y mm; heading deg, counter-clockwise from the start's swimming direction) at each "
                        "segment's end, the final pose and the distance swum")
    p.add_argument("--follow", default=None, metavar="ROUTE.toml",
                   help="follow a route of waypoints in closed loop (line-of-sight guidance and a PI heading "
                        "controller picking commands from the robot's command map every beat) and report each "
                        "waypoint's miss and time, and the cross-track error")
    p.add_argument("--map", default=None, metavar="MAP.json",
                   help="with --follow: the command map ('diffgait command-map --out MAP.json'; default: built for "
                        "the route's robot on a 5 x 7 grid)")
    p.add_argument("--figure", default=None, metavar="PATH.png",
                   help="with --schedule: draw the path, the body's outline each beat; with --follow: the route, "
                        "the path and the waypoints' radii")
    add_animate_option(p, "the robot swimming (multibody engine: its path and recoil)")
    _progress.add_quiet_option(p)
    p.set_defaults(run=run)


def run(args) -> int:
    with _progress.Progress("simulate", quiet=args.quiet) as bar:
        return _run(args, bar)


def _run(args, bar) -> int:
    import numpy as np

    from diffgait import multibody

    if args.trials is not None or args.out is not None:
        return _rehearse(args, bar)
    if args.follow is not None:
        return _follow(args, bar)
    if args.map is not None:
        raise _common.UsageError("--map is the command map a route is followed with: give --follow ROUTE.toml too")
    if args.schedule is not None:
        return _schedule(args, bar)
    if args.figure is not None:
        raise _common.UsageError("--figure draws a schedule's path (or a route's): give --schedule PLAN.toml or "
                                 "--follow ROUTE.toml too")
    _common.check_writable(args.mjcf, "--mjcf")
    if args.animate:
        from diffgait import plot

        plot.check_animation_path(args.animate)
        _common.check_writable(args.animate, "--animate")
    check_distinct(("--mjcf", args.mjcf), ("--animate", args.animate))
    preset, params = _common.gait_setup(args)
    fin = preset.kind != "serial"
    if args.engine == "mujoco" and fin:  # the run's size, before any work
        from diffgait import mujoco_fin

        mujoco_fin.check_size(preset, float(params.frequency), args.seconds)
    elif args.engine == "mujoco" and preset.chain is not None:
        from diffgait import mujoco_sim

        mujoco_sim.check_size(float(params.frequency), args.seconds, len(preset.chain.link_lengths))
    _common.check_gait(preset, params, args.angle)
    if args.engine == "multibody" and args.seconds is not None:
        raise _common.UsageError(f"--seconds {args.seconds:g} bounds MuJoCo's run; the multibody engine solves the "
                                 "periodic swimming itself and takes no --seconds")
    if fin:
        return _fin(args, preset, params, bar) if args.engine == "multibody" else _fin_mujoco(args, preset, params, bar)
    body = multibody.preset_body(preset)
    harmonics = multibody.gait_harmonics(preset, params, args.angle)
    meta = _common.params_json(preset, params, args)
    if args.engine == "multibody":
        if args.mjcf:
            raise _common.UsageError("--mjcf writes the MuJoCo model: give --engine mujoco")
        bar(0, None, "the periodic swimming (multibody)")
        res = multibody.swim(body, harmonics, params.frequency, wavelength=params.wavelength,
                             fluid=multibody.preset_fluid(preset))  # the robot file's water (calibrated or not)
        doc = {"engine": "multibody", "speed_m_s": float(res.speed), "heading_rate_rad_s": float(res.heading_rate),
               "joint_torque_peak_n_m": np.asarray(res.torque_peak).tolist(),
               "joint_torque_rms_n_m": np.asarray(res.torque_rms).tolist(), "power_w": float(res.power),
               "lateral_recoil_mm": 1e3 * float(res.lateral_recoil), "yaw_recoil_deg": float(np.degrees(res.yaw_recoil)),
               "converged": bool(res.ok), "warnings": [] if bool(res.ok) else [multibody.UNCONVERGED],
               "params": meta}
    else:
        from diffgait import mujoco_sim

        bar(0, None, "swimming in MuJoCo")
        res = mujoco_sim.simulate(body, harmonics, float(params.frequency), seconds=args.seconds, strict=args.strict,
                                  mjcf_out=args.mjcf, torque_limit=preset.torque_limit)
        bar.wrote(args.mjcf)
        doc = {"engine": "mujoco", "speed_m_s": res.speed, "heading_rate_rad_s": res.heading_rate,
               "joint_torque_peak_n_m": np.asarray(res.torque_peak).tolist(),
               "joint_torque_rms_n_m": np.asarray(res.torque_rms).tolist(), "power_w": res.power,
               "lateral_recoil_mm": 1e3 * res.lateral_recoil, "yaw_recoil_deg": float(np.degrees(res.yaw_recoil)),
               "tracking_rms_deg": np.asarray(res.tracking_rms_deg).tolist(),
               "tracking_peak_deg": np.asarray(res.tracking_peak_deg).tolist(),
               "phase_lag_deg": np.asarray(res.phase_lag_deg).tolist(),
               "amplitude_ratio": np.asarray(res.amplitude_ratio).tolist(),
               "converged": bool(res.converged), "seconds": res.seconds, "timestep_s": res.timestep,
               "mjcf": args.mjcf, "warnings": list(res.warnings), "params": meta}
    for w in doc["warnings"]:
        bar.say(f"diffgait: warning: {w}", always=True)
    if args.animate:
        bar(0, None, f"drawing {args.animate}")
        tr = multibody.trajectory(body, harmonics, params.frequency, cycles=3,
                                  initial=multibody.periodic_state(body, harmonics, params.frequency))
        plot.animate_swim(preset, tr, args.animate, title=f"{preset.name} swimming (multibody)")
        bar.wrote(args.animate)
    bar.close()
    if args.json:
        sys.stdout.write(json.dumps(_common.finite_json(doc), allow_nan=False) + "\n")
        return 0
    rows = [("engine", doc["engine"]), ("speed", f"{doc['speed_m_s']:.5g} m/s"),
            ("heading rate", f"{doc['heading_rate_rad_s']:.4g} rad/s (+: counter-clockwise)"),
            ("joint torques", ", ".join(f"{v:.3g}" for v in doc["joint_torque_peak_n_m"]) + " N m peak"),
            ("power", f"{doc['power_w']:.4g} W"),
            ("recoil", f"{doc['lateral_recoil_mm']:.3g} mm sideways, {doc['yaw_recoil_deg']:.3g} deg yaw")]
    if doc["engine"] == "mujoco":
        rows += [("servo tracking", ", ".join(f"{v:.2f}" for v in doc["tracking_rms_deg"]) + " deg RMS; lag "
                  + ", ".join(f"{v:.2f}" for v in doc["phase_lag_deg"]) + " deg"),
                 ("simulated", f"{doc['seconds']:.3g} s at {1e3 * doc['timestep_s']:.3g} ms steps"
                  + ("" if doc["converged"] else " (not settled)"))]
    width = max(len(k) for k, _ in rows)
    sys.stdout.write("".join(f"{k:<{width}}  {v}\n" for k, v in rows))
    return 0


def _schedule(args, bar) -> int:
    """``simulate --schedule PLAN``: the plan swum from rest (``diffgait.transient``)."""
    import math

    import numpy as np

    given = [o for o, k in _GAIT_OPTIONS if getattr(args, k) is not None] + (["--backward"] if args.backward else [])
    given += [o for o, v in (("--mjcf", args.mjcf), ("--trials", args.trials), ("--preset", args.preset),
                             ("--robot", args.robot), ("--seconds", args.seconds)) if v]
    if getattr(args, "bias_deg", None) is not None:
        given.append("--bias-deg")
    if given:
        raise _common.UsageError(f"--schedule takes the robot and every gait from the plan; it takes no "
                                 f"{', '.join(given)}")
    for flag, value in (("--figure", args.figure), ("--animate", args.animate)):
        _common.check_writable(value, flag)
    if args.figure:
        from diffgait import plot

        plot.check_figure_path(args.figure)
    if args.animate:
        from diffgait import plot

        plot.check_animation_path(args.animate)
    check_distinct(("--figure", args.figure), ("--animate", args.animate))
    from diffgait import schedule, transient

    plan = schedule.load_plan(args.schedule)
    if args.engine == "mujoco":
        from diffgait import mujoco_sim

        mujoco_sim.check_available()
    bar(0, None, f"swimming {args.schedule} from rest ({args.engine})")
    run = transient.run(plan, args.engine, angle=args.angle)
    names = [s.name for s in plan.segments]
    beat = max(1, run.times.size // 400)  # at most about 400 samples of the path
    doc = {"engine": run.engine, "plan": str(args.schedule), "robot": plan.preset.name,
           "frame": "start at the origin swimming toward +x, +y to the robot's left, heading_deg counter-clockwise "
                    "seen from above",
           "segments": [{"segment": n, **p.as_json()} for n, p in zip(names, run.segments)],
           "final_pose": run.final.as_json(), "distance_mm": 1e3 * run.distance,
           "displacement_mm": 1e3 * run.displacement,
           "path": [{"time_s": float(t), "x_mm": 1e3 * float(x), "y_mm": 1e3 * float(y),
                     "heading_deg": math.degrees(float(h))}
                    for t, x, y, h in zip(run.times[::beat], run.x[::beat], run.y[::beat], run.heading[::beat])]}
    if args.figure:
        from diffgait import plot

        plot.path_figure(run, plan, args.figure, title=f"{plan.preset.name}: {args.schedule}")
        bar.wrote(args.figure)
    if args.animate:
        from diffgait import plot

        bar(0, None, f"drawing {args.animate}")
        plot.animate_swim(plan.preset, run, args.animate, title=f"{plan.preset.name} playing {args.schedule} "
                                                                 f"({run.engine}; x toward the start's heading)")
        bar.wrote(args.animate)
    bar.close()
    if args.json:
        sys.stdout.write(json.dumps(_common.finite_json(doc), allow_nan=False) + "\n")
        return 0
    width = max(len(n) for n in names + ["end"])
    lines = [f"{plan.preset.name} playing {args.schedule} from rest ({run.engine}); x toward the start's swimming "
             "direction, y to its left",
             f"{'segment':<{width}}  {'ends s':>7}  {'x mm':>9}  {'y mm':>9}  {'heading deg':>11}"]
    for n, p in zip(names, run.segments):
        lines.append(f"{n:<{width}}  {p.time:>7.3g}  {1e3 * p.x:>9.1f}  {1e3 * p.y:>9.1f}  {math.degrees(p.heading):>11.2f}")
    lines.append(f"swum {1e3 * run.distance:.0f} mm ({1e3 * run.displacement:.0f} mm from the start); final heading "
                 f"{math.degrees(run.final.heading):.1f} deg ({'left' if run.final.heading > 0 else 'right'} of the "
                 "start's)" + ("" if np.isfinite(run.distance) else ""))
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


def _follow(args, bar) -> int:
    """``simulate --follow ROUTE``: the route followed in closed loop (``diffgait.follow``)."""
    import math

    from diffgait import follow

    given = [o for o, k in _GAIT_OPTIONS if getattr(args, k) is not None] + (["--backward"] if args.backward else [])
    given += [o for o, v in (("--mjcf", args.mjcf), ("--trials", args.trials), ("--preset", args.preset),
                             ("--robot", args.robot), ("--schedule", args.schedule), ("--animate", args.animate),
                             ("--strict", args.strict)) if v]
    if given:
        raise _common.UsageError(f"--follow takes the robot from the route and every gait from its command map; it "
                                 f"takes no {', '.join(given)}")
    if args.seconds is not None and not (math.isfinite(args.seconds) and 0 < args.seconds <= follow.MAX_SECONDS):
        raise _common.UsageError(f"--seconds {args.seconds:g} must lie in (0, {follow.MAX_SECONDS:g}] s")
    _common.check_writable(args.figure, "--figure")
    if args.figure:
        from diffgait import plot

        plot.check_figure_path(args.figure)
    route = follow.load_route(args.follow)
    preset = route.preset
    if args.engine == "mujoco":
        from diffgait import mujoco_sim

        mujoco_sim.check_available()
    if args.map is not None:
        from diffgait import _io

        doc = _io.read_json(args.map, "--map", hint=" ('diffgait command-map --out MAP.json' writes one)")
        if not isinstance(doc, dict):
            raise _common.UsageError(f"--map {args.map}: not a command map written by 'diffgait command-map'")
        cmap = follow.map_from_json(doc, float(preset.speed_limit), f"--map {args.map}")
    else:
        print(f"diffgait: building the command map of {preset.name} ({follow.MAP_GRID[0]} x {follow.MAP_GRID[1]}; "
              "--map MAP.json skips this)", file=sys.stderr)
        cmap = follow.default_map(preset, progress=bar)
        if cmap.note:
            bar.say(f"diffgait: note: {cmap.note}", always=True)
    W = len(route.waypoints)

    def progress(k, t, seconds, passed):  # news of each waypoint passed; the bar or heartbeat between
        if passed:
            bar.say(f"diffgait: waypoint {k + 1} of {W} passed at {t:.4g} s simulated")
        bar(t, seconds, f"following {args.follow} ({args.engine})", unit="s simulated", bound=True)

    bar(0, None, f"the heading loop's yaw lag ({args.engine})")
    run = follow.follow_route(route, cmap, args.engine, seconds=args.seconds, progress=progress)
    bar.close()
    if run.clamped:
        print(f"diffgait: warning: {run.clamped} beat(s) asked a command outside the map; the first: {run.message}",
              file=sys.stderr)
    beat = max(1, run.times.size // 400)
    wps = [{"x_mm": 1e3 * float(p[0]), "y_mm": 1e3 * float(p[1]), "radius_mm": 1e3 * float(r),
            "miss_mm": 1e3 * float(m), "reached": bool(math.isfinite(t)),
            "reached_s": None if not math.isfinite(t) else float(t)}
           for p, r, m, t in zip(run.points[1:], run.radii, run.miss, run.reached)]
    doc = {"engine": run.engine, "route": str(args.follow), "robot": preset.name,
           "frame": "start at the origin swimming toward +x, +y to the robot's left, heading_deg counter-clockwise "
                    "seen from above",
           "body_length_mm": 1e3 * run.body_length, "lookahead_mm": 1e3 * run.lookahead, "blend_s": run.tau,
           "yaw_lag_s": run.yaw_lag, "kp_per_s": run.kp, "lead_s": run.lead,
           "waypoints": wps, "cross_track_rms_mm": 1e3 * run.cross_track_rms, "seconds": float(run.times[-1]),
           "beats": int(run.commands.shape[0]), "clamped": int(run.clamped), "clamped_first": run.message,
           "path": [{"time_s": float(t), "x_mm": 1e3 * float(x), "y_mm": 1e3 * float(y),
                     "heading_deg": math.degrees(float(h))}
                    for t, x, y, h in zip(run.times[::beat], run.x[::beat], run.y[::beat], run.heading[::beat])]}
    if args.figure:
        from diffgait import plot

        plot.route_figure(run, args.figure, title=f"{preset.name} following {args.follow}")
        bar.wrote(args.figure)
    if args.json:
        sys.stdout.write(json.dumps(_common.finite_json(doc), allow_nan=False) + "\n")
        return 0
    lines = [f"{preset.name} following {args.follow} in closed loop ({run.engine}, {doc['beats']} beats, "
             f"{doc['seconds']:.3g} s); x toward the start's swimming direction, y to its left",
             f"{'waypoint':>8}  {'x mm':>8}  {'y mm':>8}  {'radius mm':>9}  {'miss mm':>8}  reached"]
    for k, w in enumerate(wps, 1):
        lines.append(f"{k:>8}  {w['x_mm']:>8.0f}  {w['y_mm']:>8.0f}  {w['radius_mm']:>9.0f}  {w['miss_mm']:>8.1f}  "
                     + ("not reached" if w["reached_s"] is None else f"{w['reached_s']:.3g} s"))
    lines.append(f"heading loop: yaw lag {run.yaw_lag:.3g} s in the map's model, gain {run.kp:.3g} 1/s, lead "
                 f"{run.lead:.3g} s")
    lines.append(f"cross-track error {doc['cross_track_rms_mm']:.1f} mm RMS (body length {doc['body_length_mm']:.0f} mm)"
                 + (f"; {run.clamped} beat(s) clamped to the map" if run.clamped else ""))
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


def _fin(args, preset, params, bar) -> int:
    """``simulate --engine multibody`` on a fin robot: its hull swimming free (``diffgait.finbody``)."""
    from diffgait import finbody
    from diffgait.cli import evaluate

    given = [o for o, v in (("--mjcf", args.mjcf), ("--animate", args.animate), ("--seconds", args.seconds)) if v]
    if given:
        raise _common.UsageError(f"a fin robot's hull swims in diffgait's own model alone: it takes no {', '.join(given)}")
    bar(0, None, "the hull's periodic swimming (multibody)")
    res = finbody.swim_gait(preset, params, angle=args.angle)
    bar.close()
    doc = {"engine": "multibody", "body": "hull carrying the fin (diffgait.finbody)", **evaluate.fin_swim_doc(res),
           "warnings": evaluate.fin_swim_warnings(res), "params": _common.params_json(preset, params, args)}
    for w in doc["warnings"]:
        print(f"diffgait: warning: {w}", file=sys.stderr)
    if args.strict and not doc["converged"]:
        raise _common.UsageError(finbody.UNCONVERGED)
    if args.json:
        sys.stdout.write(json.dumps(_common.finite_json(doc), allow_nan=False) + "\n")
        return 0
    rows = [("engine", "multibody (the hull swimming free under its fin)"), ("speed", f"{doc['speed_m_s']:.5g} m/s"),
            ("heading rate", f"{doc['heading_rate_rad_s']:.4g} rad/s (+: counter-clockwise)"),
            ("power", f"{doc['power_w']:.4g} W"),
            ("recoil", f"{doc['sway_m_s']:.3g} m/s side-slip, {doc['yaw_recoil_deg']:.3g} deg yaw"),
            ("stability", f"Floquet multiplier {doc['floquet_multiplier']:.3g}")]
    width = max(len(k) for k, _ in rows)
    sys.stdout.write("".join(f"{k:<{width}}  {v}\n" for k, v in rows))
    return 0


def _fin_mujoco(args, preset, params, bar) -> int:
    """``simulate --engine mujoco`` on a fin robot: the hull and its fin's plates in MuJoCo
    (``diffgait.mujoco_fin``)."""
    import math

    import numpy as np

    from diffgait import mujoco_fin, mujoco_sim

    if args.animate:
        raise _common.UsageError("--animate draws the multibody model's swimming: give --engine multibody")
    mujoco_sim.check_available()
    bar(0, None, "swimming in MuJoCo (the hull and its fin's plates)")
    res = mujoco_fin.simulate(preset, params, seconds=args.seconds, angle=args.angle, strict=args.strict,
                              mjcf_out=args.mjcf, torque_limit=preset.torque_limit)
    bar.close()
    bar.wrote(args.mjcf)
    doc = {"engine": "mujoco", "body": "hull carrying the fin's plates (diffgait.mujoco_fin)",
           "speed_m_s": res.speed, "heading_rate_rad_s": res.heading_rate, "sway_m_s": res.sway,
           "yaw_recoil_deg": math.degrees(res.yaw_recoil), "power_w": res.power,
           "tracking_rms_deg": np.asarray(res.tracking_rms_deg).tolist(), "converged": bool(res.settled),
           "seconds": res.seconds, "timestep_s": res.timestep, "mjcf": args.mjcf, "warnings": list(res.warnings),
           "params": _common.params_json(preset, params, args)}
    for w in doc["warnings"]:
        print(f"diffgait: warning: {w}", file=sys.stderr)
    if args.json:
        sys.stdout.write(json.dumps(_common.finite_json(doc), allow_nan=False) + "\n")
        return 0
    rows = [("engine", "mujoco (the hull and its fin's plates)"), ("speed", f"{doc['speed_m_s']:.5g} m/s"),
            ("heading rate", f"{doc['heading_rate_rad_s']:.4g} rad/s (+: counter-clockwise)"),
            ("power", f"{doc['power_w']:.4g} W"),
            ("recoil", f"{doc['sway_m_s']:.3g} m/s side-slip, {doc['yaw_recoil_deg']:.3g} deg yaw"),
            ("servo tracking", f"{max(doc['tracking_rms_deg']):.2f} deg RMS at worst"),
            ("simulated", f"{doc['seconds']:.3g} s at {1e3 * doc['timestep_s']:.3g} ms steps"
             + ("" if doc["converged"] else " (not settled)"))]
    width = max(len(k) for k, _ in rows)
    sys.stdout.write("".join(f"{k:<{width}}  {v}\n" for k, v in rows))
    return 0


_GAIT_OPTIONS = (("--m", "m"), ("--harmonics", "harmonics"), ("--frequency", "frequency"),
                 ("--wavelength", "wavelength"), ("--nodal-point-mm", "nodal_point_mm"),
                 ("--envelope-scale", "envelope_scale"), ("--bias-deg", "bias_deg"))


def _rehearse(args, bar) -> int:
    """``simulate --trials PLAN --out TRIALS``: every row of the plan swum in MuJoCo."""
    from pathlib import Path

    if args.trials is None:
        raise _common.UsageError("--out writes a rehearsed plan's trials file: give --trials PLAN.csv too")
    if args.out is None:
        raise _common.UsageError("give --out TRIALS.csv, the trials file the rehearsal writes")
    if args.engine != "mujoco":
        raise _common.UsageError("--trials rehearses a plan in MuJoCo (the robot's stand-in): give --engine mujoco")
    given = [o for o, k in _GAIT_OPTIONS if getattr(args, k) is not None] + (["--backward"] if args.backward else [])
    given += [o for o, v in (("--mjcf", args.mjcf), ("--animate", args.animate)) if v]
    if given:
        raise _common.UsageError(f"--trials takes each gait from the plan's rows; it takes no {', '.join(given)}")
    if Path(args.out).resolve() == Path(args.trials).resolve():
        raise _common.UsageError(f"--out {args.out} is the plan itself; write the trials elsewhere")
    _common.check_writable(args.out, "--out")
    from diffgait import calibrate, design, mujoco_sim

    preset = _common.robot_of(args)
    plan = design.read_plan(args.trials)
    serial = preset.kind == "serial"
    if serial:
        from diffgait import multibody

        body = multibody.preset_body(preset)
    mujoco_sim.check_available()
    gaits = calibrate.check_trials(preset, plan.trials, "multibody" if serial else "fin", args.angle)
    if plan.replaced:
        print(f"diffgait: warning: {plan.replaced} row(s) of {args.trials} had measured values; the rehearsal's "
              "replace them", file=sys.stderr)
    labels = [t.label for t in plan.trials.trials]

    def settled(r):
        return r.converged if serial else r.settled

    def progress(i, r):  # each trial's news, then the bar or heartbeat
        bar.say(f"diffgait: {labels[i]} ({i + 1}/{len(labels)}): {r.speed:.4g} m/s, {r.heading_rate:.3g} rad/s, "
                f"{r.power:.3g} W, {r.seconds:.3g} s simulated" + ("" if settled(r) else " (not settled)"))
        for w in r.warnings:
            bar.say(f"diffgait: warning: {labels[i]}: {w}", always=True)
        bar(i + 1, len(labels), f"the trials of {args.trials} swum in MuJoCo", unit="trials")

    bar(0, len(labels), f"the trials of {args.trials} swum in MuJoCo", unit="trials")

    if serial:
        runs = [(multibody.gait_harmonics(preset, g, args.angle), float(g.frequency)) for g in gaits]
        results = mujoco_sim.run_trials(body, runs, seconds=args.seconds, strict=args.strict,
                                        torque_limit=preset.torque_limit, progress=progress)
    else:  # a fin robot: its hull and the fin's plates (diffgait.mujoco_fin)
        from diffgait import mujoco_fin

        results = mujoco_fin.run_trials(preset, gaits, seconds=args.seconds, angle=args.angle, strict=args.strict,
                                        torque_limit=preset.torque_limit, progress=progress)
    bar.close()
    text, warnings = design.measured_csv(plan, [(r.speed, r.heading_rate, r.power) for r in results],
                                         f"--out {args.out}")
    for w in warnings:
        print(f"diffgait: warning: {w}", file=sys.stderr)
    from diffgait._io import atomic_write_text

    atomic_write_text(args.out, text)
    _progress.wrote(args.out)
    rows = [{"trial": lab, "speed_m_s": r.speed, "heading_rate_rad_s": r.heading_rate, "power_w": r.power,
             "power_kind": "mechanical", "converged": bool(settled(r)), "seconds": r.seconds,
             "warnings": list(r.warnings)} for lab, r in zip(labels, results)]
    if args.json:
        doc = {"engine": "mujoco", "robot": preset.name, "plan": str(args.trials), "out": str(args.out),
               "rows": rows, "warnings": warnings}
        sys.stdout.write(json.dumps(_common.finite_json(doc), allow_nan=False) + "\n")
        return 0
    width = max(len(r["trial"]) for r in rows)
    lines = [f"{'trial':<{width}}  {'speed m/s':>10}  {'heading rad/s':>13}  {'power W':>9}  simulated"]
    lines += [f"{r['trial']:<{width}}  {r['speed_m_s']:>10.4g}  {r['heading_rate_rad_s']:>13.3g}  "
              f"{r['power_w']:>9.3g}  {r['seconds']:.3g} s" + ("" if r["converged"] else " (not settled)") for r in rows]
    lines.append(f"{len(rows)} trials, MuJoCo as the robot; next: diffgait calibrate --trials {args.out}")
    sys.stdout.write("\n".join(lines) + "\n")
    return 0
