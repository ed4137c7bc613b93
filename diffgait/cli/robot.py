"""``diffgait robot``: list the built-in robots, print one as a robot file, check a robot file.

    diffgait robot list
    diffgait robot show knifefish8 > myfin.toml      # a complete template to edit
    diffgait robot check myfin.toml                  # validate it; its derived numbers
"""

from __future__ import annotations

import json
import sys

from diffgait import _progress
from diffgait.cli import _common

__all__ = ["register", "run", "derived"]


def register(sub) -> None:
    p = sub.add_parser("robot", help="list, show or check robot files (TOML; README: Your robot)",
                       description="Robot files describe your own robot: fin rays or a serial body, its default "
                                   "wave and servo limits, in mm, degrees and Hz.")
    # one sub-command per action, so options and the robot may come in any order ("show --json NAME")
    actions = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    helps = {"list": "the built-in robots", "show": "print a robot as a complete robot file (NAME|FILE)",
             "check": "validate a robot file and print its derived numbers (NAME|FILE)"}
    for action, text in helps.items():
        a = actions.add_parser(action, help=text, description=text[0].upper() + text[1:] + ".")
        if action == "list":
            a.set_defaults(robot=None, json=False, out=None)
        else:
            a.add_argument("robot", nargs="?", default=None, metavar="NAME|FILE",
                           help="a built-in robot's name or a robot file (.toml)")
            a.add_argument("--json", action="store_true",
                           help="print the robot file's content as JSON" if action == "show"
                           else "print the derived numbers as JSON")
        if action == "show":
            a.add_argument("--out", default=None, metavar="FILE", help="write the file here (atomically)")
        elif action == "check":
            a.set_defaults(out=None)
        a.set_defaults(run=run)
    p.set_defaults(run=run)


def _robot(args):
    from diffgait import robots

    if args.robot is None or not args.robot.strip():
        raise _common.UsageError(f"robot {args.action} needs a robot: a name ({', '.join(robots.PRESETS)}) "
                                 "or a robot file")
    return robots.resolve(None, args.robot) if args.robot.lower().endswith(".toml") else robots.resolve(args.robot)


def run(args) -> int:
    from diffgait import robots

    if args.action == "list":
        width = max(len(n) for n in robots.PRESETS)
        for name, p in robots.PRESETS.items():
            sys.stdout.write(f"{name:<{width}}  {p.file_kind:<5}  {p.description}\n")
        return 0
    preset = _robot(args)
    if args.action == "show":
        _common.check_writable(args.out)
        text = robots.dump(preset)
        if args.json:  # the same file, as JSON (every value finite: the loader refuses the rest)
            from diffgait.robots import tomllib

            text = json.dumps(tomllib.loads(text), indent=1, allow_nan=False) + "\n"
        _common.emit(text, args.out)
        _progress.wrote(args.out)
        return 0
    doc = derived(preset)
    if args.json:
        sys.stdout.write(json.dumps(_common.finite_json(doc), indent=1, allow_nan=False) + "\n")
    else:
        sys.stdout.write(_table(doc))
    return 0 if doc["within_limits"] else 1


def derived(preset) -> dict:
    """The numbers a robot file implies for its default gait: geometry, wave, each joint against its limits."""
    import numpy as np

    from diffgait import chain, export

    params = preset.gait_params()
    table = export.preset_export(preset, params, limit_mode="clamp")
    lam = float(params.wavelength)
    doc = {"name": preset.name, "kind": preset.file_kind, "source": preset.source, "description": preset.description,
           "mass_kg": preset.mass, "frequency_hz": float(params.frequency), "wavelength_mm": lam * 1e3,
           "bias_deg": None if preset.bias is None else np.degrees(np.asarray(preset.bias, dtype=float)).tolist()}
    if preset.ray_positions:
        x = np.asarray(preset.ray_positions)
        fe = np.abs(np.asarray(params.envelope(x), dtype=float))
        r = np.asarray(preset.ray_lengths)
        doc["rays"] = len(x)
        doc["fin_length_mm"] = float(x.max() - x.min()) * 1e3
        doc["waves_on_fin"] = float(x.max() - x.min()) / lam
        doc["ray_spacings_per_wave"] = lam / float(np.min(np.diff(x))) if len(x) > 1 else None
        doc["envelope_at_rays_mm"] = (fe * 1e3).tolist()
        doc["ray_amplitudes_deg"] = np.degrees(np.arcsin(fe / r)).tolist()
        doc["reach_margin_mm"] = ((r - fe) * 1e3).tolist()
    if preset.chain is not None:
        ch = preset.chain
        knots = np.asarray(ch.joint_positions)
        fe = np.abs(np.asarray(chain.chain_params(preset, params).envelope(knots), dtype=float))
        doc["chain"] = {"joints": len(ch.link_lengths), "head_length_mm": ch.head_length * 1e3,
                        "body_length_mm": float(knots[-1]) * 1e3, "active_length_mm": ch.active_length * 1e3,
                        "waves_on_body": float(knots[-1] if preset.kind == "serial" else knots[-1] - knots[0])
                        / float(chain.chain_params(preset, params).wavelength),
                        "envelope_at_joints_and_tip_mm": (fe * 1e3).tolist(),
                        "widths_mm": None if ch.widths is None else [w * 1e3 for w in ch.widths],
                        "heights_mm": None if ch.heights is None else [h * 1e3 for h in ch.heights]}
    doc["joints"] = [{"joint": r["joint"], "peak_deg": r["peak_deg"], "limit_deg": r["limit_deg"],
                      "angle_margin_deg": r["limit_deg"] - r["peak_deg"], "peak_speed_deg_s": r["peak_speed_deg_s"],
                      "speed_limit_deg_s": r["speed_limit_deg_s"],
                      "speed_margin_deg_s": r["speed_limit_deg_s"] - r["peak_speed_deg_s"]} for r in table.report]
    doc["servo_torque_n_m"] = preset.torque_limit
    ok = all(r["angle_ok"] and r["speed_ok"] for r in table.report)
    from diffgait import hydro

    if hydro.default_model(preset) == "multibody":  # a free body: its joint torques in steady swimming
        from diffgait import multibody

        res = multibody.swim_gait(preset, params)
        torque = np.asarray(res.torque_peak, dtype=float)
        doc["free_swimming"] = {"speed_m_s": float(res.speed),
                                "stride_length_body_lengths": float(res.stride_length),
                                "joint_torque_peak_n_m": torque.tolist(),
                                "torque_margin_n_m": None if preset.torque_limit is None
                                else (preset.torque_limit - torque).tolist()}
        if preset.torque_limit is not None:
            ok = ok and bool(np.all(torque <= preset.torque_limit))
    doc["within_limits"] = ok
    doc["warnings"] = list(table.warnings)
    return doc


def _g(v: float) -> str:
    """A speed for the table: one decimal while it fits, else 4 significant digits (never 300 of them)."""
    return f"{v:.1f}" if abs(v) < 1e5 else f"{v:.4g}"


def _table(doc: dict) -> str:
    lines = [f"{doc['name']} ({doc['kind']}, {doc['source']}): {doc['description']}".rstrip(": "),
             f"default wave: {doc['frequency_hz']:.4g} Hz, wavelength {doc['wavelength_mm']:.4g} mm"]
    if "rays" in doc:
        spacing = doc["ray_spacings_per_wave"]
        lines.append(f"fin: {doc['rays']} rays over {doc['fin_length_mm']:.4g} mm, {doc['waves_on_fin']:.3g} waves on the "
                     "fin" + ("" if spacing is None else f", {spacing:.3g} ray spacings per wave"))
        lines.append("ray amplitudes (deg): " + ", ".join(f"{a:.2f}" for a in doc["ray_amplitudes_deg"]))
    if "chain" in doc:
        c = doc["chain"]
        lines.append(f"chain: {c['joints']} joints, head {c['head_length_mm']:.4g} mm, body {c['body_length_mm']:.4g} mm, "
                     f"{c['waves_on_body']:.3g} waves on the body")
        if c["widths_mm"] is None or c["heights_mm"] is None:
            lines.append("note: no widths_mm/heights_mm: the free-swimming model needs them")
    lines.append(f"{'joint':<14}{'peak deg':>10}{'limit':>8}{'margin':>8}{'peak deg/s':>12}{'limit':>8}{'margin':>8}")
    for j in doc["joints"]:
        lines.append(f"{j['joint']:<14}{j['peak_deg']:>10.2f}{j['limit_deg']:>8.1f}{j['angle_margin_deg']:>8.2f}"
                     f"{_g(j['peak_speed_deg_s']):>12}{_g(j['speed_limit_deg_s']):>8}{_g(j['speed_margin_deg_s']):>8}")
    if "free_swimming" in doc:
        fs = doc["free_swimming"]
        lines.append(f"swimming free (multibody): {fs['speed_m_s']:.3g} m/s, {fs['stride_length_body_lengths']:.3g} body "
                     "lengths per beat; peak joint torques " + ", ".join(f"{v:.3g}" for v in fs["joint_torque_peak_n_m"])
                     + " N m")
    if doc["servo_torque_n_m"] is not None:
        lines.append(f"servo stall torque {doc['servo_torque_n_m']:.3g} N m"
                     + ("" if "free_swimming" not in doc else
                        ", margins " + ", ".join(f"{v:.3g}" for v in doc["free_swimming"]["torque_margin_n_m"])))
    lines += [f"warning: {w}" for w in doc["warnings"]]
    lines.append("within every limit" if doc["within_limits"] else "OVER A LIMIT (exit 1): lower the envelope or frequency"
                 + ("" if doc.get("bias_deg") is None else ", or the bias"))
    return "\n".join(lines) + "\n"
