"""``diffgait evaluate``: surrogate thrust, power, efficiency and speed of a gait (``diffgait.hydro``).

Units at this edge: wavelength mm, frequency Hz (the shared gait options), speed m/s.
"""

from __future__ import annotations

import json
import math
import sys


from diffgait.cli import _common

__all__ = ["register", "run"]


def register(sub) -> None:
    """Add the ``evaluate`` sub-command to an argparse sub-parser set."""
    p = sub.add_parser("evaluate", help="surrogate hydrodynamics of a gait: thrust, power, efficiency, speed")
    _common.add_gait_options(p)
    where = p.add_mutually_exclusive_group()
    where.add_argument("--speed", type=float, default=None, metavar="M_S",
                       help="swimming speed to evaluate at, m/s along the heading (default: the preset's "
                            "nominal speed)")
    where.add_argument("--self-propelled", action="store_true",
                       help="evaluate at the self-propelled speed (thrust = body drag)")
    p.add_argument("--model", choices=("reactive", "fin", "multibody"), default=None,
                   help="reactive = Lighthill elongated-body theory at the trailing edge; fin = resistive "
                        "blade elements on the rays' membrane; multibody = a serial body swimming free with "
                        "recoil (diffgait.multibody), or a fin robot's hull swimming free under its fin "
                        "(diffgait.finbody: its speed and heading rate) (default: fin with rays, multibody for a "
                        "serial robot file with a head, widths and heights, else reactive)")
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.set_defaults(run=run, rate=None, cycles=None)


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


MAX_BODY_LENGTHS_PER_S = 10.0  # beyond this the surrogate was never checked against anything that swims


def run(args) -> int:
    """Run ``diffgait evaluate``; user errors are ``ValueError`` (one line, exit 2 in ``cli.main``)."""
    import jax

    from diffgait import calibrate, hydro

    if args.speed is not None:
        hydro.check_speed(args.speed)
    preset, params = _common.gait_setup(args)
    model = hydro.default_model(preset) if args.model is None else args.model
    _common.check_gait(preset, params, args.angle)
    if model == "multibody" and preset.kind != "serial":
        return _finbody(args, preset, params)
    if model == "multibody":
        return _multibody(args, preset, params)
    warnings = [w for w in [_common.servo_speed_warning(preset, params, args.angle)] if w]
    angle, self_propelled = args.angle, args.self_propelled
    notes = [] if args.model is not None else [n for n in [_why_not_multibody(preset)] if n]

    @jax.jit  # one compiled evaluation: kinematics, the self-propelled root, the loads
    def compute(p, u):
        at = hydro.performance_fn(preset, p, model=model, angle=angle)
        if self_propelled:
            u = hydro.self_propelled_speed_of(at, preset)
        perf = at(u)
        return perf, u, hydro.cost_of_transport(perf, preset.mass)

    speed = preset.nominal_speed if args.speed is None else args.speed
    perf, speed, cot = compute(params, jax.numpy.asarray(float(speed)))
    speed = float(speed)
    if self_propelled and speed == 0.0:
        notes.append("the gait makes no net thrust at rest, so it does not self-propel (speed 0)")
    elif self_propelled and speed < 0:
        notes.append("the gait self-propels backward (negative speed)")
    efficiency = _num(perf.efficiency)
    if float(perf.thrust) * speed < 0:
        efficiency = None
        notes.append(f"at {speed:g} m/s the robot moves against its own thrust ({float(perf.thrust):.3g} N): the Froude "
                     "efficiency is not defined there (null)")
    length = preset.body_length
    if length > 0 and abs(speed) > MAX_BODY_LENGTHS_PER_S * length:
        warnings.append(f"the speed, {abs(speed) / length:.3g} body lengths per second, is far beyond what fish and "
                        f"robots reach (about 1-10): the surrogate is not to be trusted there")
    for w in warnings:
        print(f"diffgait: warning: {w}", file=sys.stderr)
    meta = _common.params_json(preset, params, args)
    doc = {
        "thrust_N": _num(perf.thrust),
        "power_W": _num(perf.power),
        "efficiency": efficiency,
        "speed_m_s": _num(perf.speed),
    }
    if self_propelled:
        doc["self_propelled_speed_m_s"] = _num(speed)
        doc["cost_of_transport"] = _num(cot)
    for key, value in (("lateral_N", perf.lateral), ("vertical_N", perf.vertical),
                       ("roll_moment_N_m", perf.roll_moment), ("pitch_moment_N_m", perf.pitch_moment),
                       ("yaw_moment_N_m", perf.yaw_moment)):
        doc[key] = None if value is None else _num(value)
    doc["reference_point_mm"] = [1e3 * v for v in preset.reference] if perf.yaw_moment is not None else None
    intervals = calibrate.evaluate_intervals(preset, params, model, angle, self_propelled, speed)
    for key, (lo, hi) in intervals.items():  # a calibrated robot: 95 % prediction intervals (the delta method)
        doc[key + "_interval"] = [lo, hi]
    doc["model"] = model
    doc["note"] = "; ".join(notes) or None
    doc["warnings"] = warnings
    doc["params"] = meta
    if args.json:
        sys.stdout.write(json.dumps(_common.finite_json(doc), allow_nan=False) + "\n")
        return 0
    rows = [("model", model), ("speed", f"{float(perf.speed) + 0.0:.6g} m/s"
                               + (" (self-propelled)" if self_propelled else "")),
            ("thrust", f"{float(perf.thrust) + 0.0:.6g} N"), ("power", f"{float(perf.power) + 0.0:.6g} W"),
            ("efficiency", "-" if efficiency is None else f"{efficiency:.4f}")]
    if perf.lateral is not None:
        rows += [("lateral force", f"{float(perf.lateral):.6g} N (+y)"),
                 ("vertical force", f"{float(perf.vertical):.6g} N (+z)")]
    if perf.yaw_moment is not None:
        at = ", ".join(f"{1e3 * v:.4g}" for v in preset.reference)
        rows += [("roll moment", f"{float(perf.roll_moment):.6g} N m (about +x through ({at}) mm)"),
                 ("pitch moment", f"{float(perf.pitch_moment):.6g} N m (about +y)"),
                 ("yaw moment", f"{float(perf.yaw_moment):.6g} N m (about +z)")]
    if self_propelled:
        rows.append(("cost of transport", "inf" if not math.isfinite(float(cot)) else f"{float(cot):.4g}"))
    rows = _with_intervals(rows, intervals, {"speed": "speed_m_s", "thrust": "thrust_N", "power": "power_W",
                                             "efficiency": "efficiency"})
    width = max(len(k) for k, _ in rows)
    lines = [f"{k:<{width}}  {v}" for k, v in rows]
    lines += [f"note: {n}" for n in notes]
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


def _with_intervals(rows, intervals, keys):
    """The table's rows with a calibrated robot's 95 % prediction interval beside each figure it has."""
    out = []
    for name, text in rows:
        key = keys.get(name)
        if key in intervals:
            lo, hi = intervals[key]
            text = f"{text}   [{lo:.4g}, {hi:.4g}] 95 % prediction interval (calibrated)"
        out.append((name, text))
    return out


def _why_not_multibody(preset):
    """For a serial robot on the reactive model by default: one line saying why the free-swimming
    model is not the default and what the robot file needs for it (else None)."""
    ch = preset.chain
    if preset.kind != "serial":
        return None
    missing = [k for k, bad in (("head_length_mm > 0", not ch.head_length > 0), ("widths_mm", ch.widths is None),
                                ("heights_mm", ch.heights is None)) if bad]
    return (f"the reactive model (Lighthill, at a given speed) is the default here: the free-swimming model "
            f"(--model multibody: its own speed, recoil and joint torques) needs {', '.join(missing)} in the robot "
            "file's [chain]; add them and it becomes the default")


def _multibody(args, preset, params) -> int:
    """``evaluate --model multibody``: steady free swimming (or, with ``--speed``, towed at that speed)."""
    import jax
    import numpy as np

    from diffgait import calibrate, multibody

    body = multibody.preset_body(preset)
    fluid = calibrate.preset_fluid(preset)  # the robot file's coefficients (calibrated, or the model's own)
    warnings = [w for w in [_common.servo_speed_warning(preset, params, args.angle)] if w]
    harmonics = jax.jit(lambda p: multibody.gait_harmonics(preset, p, args.angle))(params)
    meta = _common.params_json(preset, params, args)
    if args.speed is not None:  # checked in run, before any work
        tw = multibody.towed(body, harmonics, params.frequency, args.speed, fluid=fluid)
        doc = {"model": "multibody", "towed_speed_m_s": args.speed, "thrust_N": _num(tw.thrust),
               "reactive_thrust_N": _num(tw.reactive_thrust), "resistive_thrust_N": _num(tw.resistive_thrust),
               "lateral_N": _num(tw.lateral_force), "yaw_moment_N_m": _num(tw.yaw_moment), "power_W": _num(tw.power),
               "warnings": warnings, "params": meta}
        rows = [("model", "multibody, towed head first (no recoil)"), ("speed", f"{args.speed:g} m/s"),
                ("thrust", f"{doc['thrust_N']:.6g} N (reactive {doc['reactive_thrust_N']:.4g}, resistive "
                           f"{doc['resistive_thrust_N']:.4g})"),
                ("lateral force", f"{doc['lateral_N']:.6g} N (+y)"), ("yaw moment", f"{doc['yaw_moment_N_m']:.6g} N m"),
                ("power", f"{doc['power_W']:.6g} W")]
    else:
        res = multibody.swim(body, harmonics, params.frequency, wavelength=params.wavelength, fluid=fluid)
        if not bool(res.ok):
            warnings.append("the periodic steady state was not reached to the solver's tolerance for this gait "
                            "(a gait with almost no thrust); its numbers are approximate")
        torque = np.asarray(res.torque_peak, dtype=float)
        if preset.torque_limit is not None and np.any(torque > preset.torque_limit):
            j = int(np.argmax(torque))
            warnings.append(f"joint {preset.chain.joint_names[j]} needs {torque[j]:.3g} N m, over the servos' "
                            f"{preset.torque_limit:g} N m stall torque")
        length = preset.body_length
        if abs(float(res.speed)) > MAX_BODY_LENGTHS_PER_S * length:
            warnings.append(f"the speed, {abs(float(res.speed)) / length:.3g} body lengths per second, is far beyond what "
                            "fish and robots reach (about 1-10): the model is not to be trusted there")
        doc = {"model": "multibody", "self_propelled_speed_m_s": _num(res.speed), "speed_m_s": _num(res.speed),
               "heading_rate_rad_s": _num(res.heading_rate),
               "lateral_recoil_mm": _num(1e3 * res.lateral_recoil), "yaw_recoil_deg": _num(np.degrees(res.yaw_recoil)),
               "joint_torque_peak_n_m": [float(v) for v in torque],
               "joint_torque_rms_n_m": [float(v) for v in np.asarray(res.torque_rms)],
               "servo_torque_n_m": preset.torque_limit,
               "torque_margin_n_m": None if preset.torque_limit is None else [preset.torque_limit - float(v) for v in torque],
               "power_w": _num(res.power), "power_W": _num(res.power), "efficiency": _num(res.efficiency),
               "cost_of_transport": _num(res.cost_of_transport),
               "stride_length_body_lengths": _num(res.stride_length), "strouhal": _num(res.strouhal),
               "slip": _num(res.slip), "converged": bool(res.ok), "warnings": warnings, "params": meta}
        intervals = calibrate.swim_intervals(preset, params, args.angle)
        for key, (lo, hi) in intervals.items():  # a calibrated robot: 95 % prediction intervals (the delta method)
            doc[key + "_interval"] = [lo, hi]
        rows = [("model", "multibody (free swimming, recoil)"),
                ("speed", f"{doc['speed_m_s']:.6g} m/s ({doc['stride_length_body_lengths']:.3g} body lengths per beat)"),
                ("heading rate", f"{doc['heading_rate_rad_s']:.4g} rad/s (+: counter-clockwise)"),
                ("recoil", f"{doc['lateral_recoil_mm']:.3g} mm sideways, {doc['yaw_recoil_deg']:.3g} deg yaw (the nose)"),
                ("joint torques", ", ".join(f"{v:.3g}" for v in torque) + " N m peak"
                 + ("" if preset.torque_limit is None else f" (stall {preset.torque_limit:g})")),
                ("power", f"{doc['power_w']:.6g} W"), ("efficiency", f"{doc['efficiency']:.4f}"),
                ("cost of transport", f"{doc['cost_of_transport']:.4g}"),
                ("Strouhal", f"{doc['strouhal']:.3g}"), ("slip", f"{doc['slip']:.3g}")]
        rows = _with_intervals(rows, intervals, {"speed": "speed_m_s", "heading rate": "heading_rate_rad_s",
                                                 "power": "power_w"})
    for w in warnings:
        print(f"diffgait: warning: {w}", file=sys.stderr)
    if args.json:
        sys.stdout.write(json.dumps(_common.finite_json(doc), allow_nan=False) + "\n")
        return 0
    width = max(len(k) for k, _ in rows)
    sys.stdout.write("".join(f"{k:<{width}}  {v}\n" for k, v in rows))
    return 0


def fin_swim_doc(res) -> dict:
    """The JSON keys of a fin robot's free swimming (``finbody.FinSwim``), the multibody model's names."""
    return {"speed_m_s": _num(res.speed), "heading_rate_rad_s": _num(res.heading_rate),
            "sway_m_s": _num(res.sway), "yaw_recoil_deg": _num(math.degrees(float(res.yaw_recoil))),
            "power_w": _num(res.power), "power_W": _num(res.power), "efficiency": _num(res.efficiency),
            "cost_of_transport": _num(res.cost_of_transport), "floquet_multiplier": _num(res.multiplier),
            "stable": bool(float(res.multiplier) < 1.0), "converged": bool(res.ok)}


def fin_swim_warnings(res) -> list[str]:
    """What a fin robot's free swimming says about itself: not converged, or unstable."""
    from diffgait import finbody

    out = [] if bool(res.ok) else [finbody.UNCONVERGED]
    if float(res.multiplier) >= 1.0:
        out.append(f"this steady swimming is unstable (Floquet multiplier {float(res.multiplier):.3g} > 1): a "
                   "disturbance of the heading grows, and the robot would settle into another turn "
                   "(diffgait.finbody, module doc: Stability)")
    return out


def _finbody(args, preset, params) -> int:
    """``evaluate --model multibody`` on a fin robot: its hull swimming free (``diffgait.finbody``)."""
    from diffgait import finbody

    if args.speed is not None or args.self_propelled:
        raise _common.UsageError("--model multibody swims the fin robot's hull free at its own speed: it takes no "
                                 "--speed or --self-propelled (the fin model, --model fin, does)")
    warnings = [w for w in [_common.servo_speed_warning(preset, params, args.angle)] if w]
    res = finbody.swim_gait(preset, params, angle=args.angle)
    warnings += fin_swim_warnings(res)
    length = preset.body_length
    if length > 0 and abs(float(res.speed)) > MAX_BODY_LENGTHS_PER_S * length:
        warnings.append(f"the speed, {abs(float(res.speed)) / length:.3g} body lengths per second, is far beyond what "
                        "fish and robots reach (about 1-10): the model is not to be trusted there")
    doc = {"model": "multibody", "body": "hull carrying the fin (diffgait.finbody)",
           "self_propelled_speed_m_s": _num(res.speed), **fin_swim_doc(res), "warnings": warnings,
           "params": _common.params_json(preset, params, args)}
    for w in warnings:
        print(f"diffgait: warning: {w}", file=sys.stderr)
    if args.json:
        sys.stdout.write(json.dumps(_common.finite_json(doc), allow_nan=False) + "\n")
        return 0
    rows = [("model", "multibody (the hull swimming free under its fin)"),
            ("speed", f"{doc['speed_m_s']:.6g} m/s"),
            ("heading rate", f"{doc['heading_rate_rad_s']:.4g} rad/s (+: counter-clockwise, left)"),
            ("side-slip", f"{doc['sway_m_s']:.4g} m/s (+: left)"),
            ("yaw recoil", f"{doc['yaw_recoil_deg']:.3g} deg"),
            ("power", f"{doc['power_w']:.6g} W"), ("efficiency", f"{doc['efficiency']:.4f}"),
            ("cost of transport", f"{doc['cost_of_transport']:.4g}"),
            ("stability", f"Floquet multiplier {doc['floquet_multiplier']:.3g} ("
                          + ("stable" if doc["stable"] else "unstable") + ")")]
    width = max(len(k) for k, _ in rows)
    sys.stdout.write("".join(f"{k:<{width}}  {v}\n" for k, v in rows))
    return 0
