"""Servo export: a gait's joint angles as commands a servo controller can play.

Pipeline, for a table of joint angles ``theta[k, j]`` (rad, from ``chain.preset_angles``;
relative angles for serial joints, absolute for parallel rays) sampled at ``rate`` over one
period, and their exact angular velocities (rad/s, from a JVP in time):

1. **Limits.** Each joint has a limit ``L_j`` (``chain.preset_joint_limits``): the angle must
   stay in ``[-L_j, L_j]`` about the servo's centre. ``limits="clamp"`` clips and warns,
   naming the joint, the peak and by how much it was over; ``limits="error"`` refuses with a
   ``ValueError`` naming the joint.
2. **Speed.** The peak ``|d theta / dt|`` of each joint is checked against the preset's servo
   speed (rad/s). Clamping cannot fix a speed without changing the gait, so an excess is a
   warning under ``clamp`` (the servo will lag) and an error under ``error``.
3. **Centre and quantisation.** The command is ``center + theta`` in degrees (90 deg: the
   middle of a 0-180 deg hobby servo), rounded to a multiple of ``resolution`` (``counts``, an
   integer per sample); counts are then kept inside the limits, so rounding never crosses one.
   ``resolution = 0`` keeps full precision (CSV and JSON only).
4. **Formats.** CSV (``time_s`` then ``<joint>_cmd_deg``), JSON (units in the key names), or a
   C header with ``const`` integer arrays of counts, the sample period and the scale, for a
   microcontroller loop. ``read_csv`` and ``read_c_header`` read them back (round-trip tests).

One exported table is one period, to be played in a loop; if the period is not a whole
number of samples at ``rate``, a warning says how far the loop drifts per cycle.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import re

import numpy as np

__all__ = [
    "LIMIT_MODES",
    "FORMATS",
    "ServoTable",
    "joint_report",
    "servo_table",
    "to_csv",
    "to_json",
    "to_c_header",
    "c_comment",
    "c_string",
    "c_unstring",
    "read_csv",
    "read_c_header",
    "format_report",
    "render",
    "preset_export",
]

LIMIT_MODES = ("clamp", "error")
MAX_CENTER_DEG = 360.0  # a servo command beyond a full turn is no servo command
MAX_RESOLUTION_DEG = 90.0
MIN_RESOLUTION_DEG = 1e-4  # so integer counts of a table stay well inside int32
_CHECK_SAMPLES = 512  # per period, for the peak angle and speed checks
FORMATS = ("csv", "json", "c-header")


@dataclasses.dataclass(frozen=True)
class ServoTable:
    """An exported gait: per-sample servo commands and what was checked.

    ``time_s`` (N,); ``angle_deg`` (N, J) the joint angles after limits (about the centre);
    ``command_deg`` (N, J) = ``center_deg`` + angle, quantised; ``counts`` (N, J) ints with
    ``command_deg = counts * resolution_deg`` (``None`` when ``resolution_deg == 0``);
    ``report``: one dict per joint (``joint_report``); ``warnings``: messages for the user.
    """

    joints: tuple[str, ...]
    time_s: np.ndarray
    angle_deg: np.ndarray
    command_deg: np.ndarray
    counts: np.ndarray | None
    center_deg: float
    resolution_deg: float
    rate_hz: float
    limits_deg: np.ndarray
    speed_limit_deg_s: float
    report: tuple[dict, ...]
    warnings: tuple[str, ...]

    @property
    def sample_period_s(self) -> float:
        return 1.0 / self.rate_hz


def joint_report(joints, angles, speeds, limits, speed_limit) -> tuple[dict, ...]:
    """Per-joint peak angle and speed against the limits (inputs rad, rad/s; output degrees).

    angles, speeds: (N, J); limits: (J,) rad; speed_limit: rad/s (scalar or (J,)).
    """
    angles, speeds = np.asarray(angles, float), np.asarray(speeds, float)
    limits = np.broadcast_to(np.asarray(limits, float), (angles.shape[1],))
    speed_limit = np.broadcast_to(np.asarray(speed_limit, float), (angles.shape[1],))
    out = []
    for j, name in enumerate(joints):
        peak = float(np.max(np.abs(angles[:, j])))
        vpeak = float(np.max(np.abs(speeds[:, j])))
        out.append({
            "joint": name,
            "peak_deg": math.degrees(peak),
            "limit_deg": math.degrees(limits[j]),
            "peak_speed_deg_s": math.degrees(vpeak),
            "speed_limit_deg_s": math.degrees(speed_limit[j]),
            "angle_ok": bool(peak <= limits[j]),
            "speed_ok": bool(vpeak <= speed_limit[j]),
        })
    return tuple(out)


def _check_options(center_deg, resolution_deg, limits, rate):
    if not (math.isfinite(center_deg) and abs(center_deg) <= MAX_CENTER_DEG):
        raise ValueError(f"centre {center_deg:g} deg must be a servo angle in [-{MAX_CENTER_DEG:g}, {MAX_CENTER_DEG:g}] deg "
                         "(90: the middle of a 0-180 deg hobby servo)")
    if not (math.isfinite(resolution_deg) and 0 <= resolution_deg <= MAX_RESOLUTION_DEG):
        raise ValueError(f"resolution {resolution_deg:g} deg must lie in [0, {MAX_RESOLUTION_DEG:g}] deg "
                         "(0: no quantisation)")
    if 0 < resolution_deg < MIN_RESOLUTION_DEG:
        raise ValueError(f"resolution {resolution_deg:g} deg is finer than {MIN_RESOLUTION_DEG:g} deg, past any servo's "
                         "precision (use 0 for unquantised commands)")
    if limits not in LIMIT_MODES:
        raise ValueError(f"limits mode {limits!r} is not one of {', '.join(LIMIT_MODES)}")
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate {rate:g} Hz must be a finite number > 0")


def servo_table(joints, t, angles, speeds, limits, speed_limit, *, rate, center_deg=90.0, resolution_deg=1.0,
                limit_mode="clamp", period=None, check=None) -> ServoTable:
    """Apply limits, the speed check, the centre offset and quantisation (module doc).

    Args:
      joints: J names. t: (N,) s. angles: (N, J) rad. speeds: (N, J) rad/s (exact
        ``d theta / dt``). limits: (J,) rad. speed_limit: rad/s. rate: samples per second.
      center_deg: servo command at angle 0, deg. resolution_deg: command step, deg (0: none).
      limit_mode: ``"clamp"`` (clip and warn) or ``"error"`` (``ValueError`` naming the joint).
      period: the gait's period, s; when given, a loop that does not close is warned about.
      check: optional ``(angles, speeds)`` on a finer grid of the same period, used for the
        peaks, the limit and speed checks (so a coarse rate cannot hide a peak).
    """
    _check_options(float(center_deg), float(resolution_deg), limit_mode, float(rate))
    joints = tuple(joints)
    angles = np.asarray(angles, float)
    speeds = np.asarray(speeds, float)
    limits = np.asarray(limits, float)
    if angles.ndim != 2 or angles.shape[1] != len(joints) or limits.shape != (len(joints),):
        raise ValueError(f"{len(joints)} joints but angles of shape {angles.shape} and limits of shape {limits.shape}")
    if not np.all(np.isfinite(angles)) or not np.all(np.isfinite(speeds)):
        raise ValueError("the joint angles are not finite; check the gait")
    ca, cs = (angles, speeds) if check is None else (np.asarray(check[0], float), np.asarray(check[1], float))
    report = joint_report(joints, np.concatenate([angles, ca]), np.concatenate([speeds, cs]), limits, speed_limit)
    warnings = []
    for r in report:
        if not r["angle_ok"]:
            over = r["peak_deg"] - r["limit_deg"]
            frac = np.mean(np.abs(ca[:, list(joints).index(r["joint"])]) > limits[list(joints).index(r["joint"])])
            msg = (f"joint {r['joint']} reaches {r['peak_deg']:.2f} deg, {over:.2f} deg over its "
                   f"+-{r['limit_deg']:.2f} deg limit ({100 * frac:.0f}% of the period)")
            if limit_mode == "error":
                raise ValueError(msg + "; lower the amplitude or use --limits clamp")
            warnings.append(msg + "; clamped")
        if not r["speed_ok"]:
            over = r["peak_speed_deg_s"] - r["speed_limit_deg_s"]
            msg = (f"joint {r['joint']} needs {r['peak_speed_deg_s']:.1f} deg/s, {over:.1f} deg/s over the servo "
                   f"speed {r['speed_limit_deg_s']:.1f} deg/s")
            if limit_mode == "error":
                raise ValueError(msg + "; lower the frequency or the amplitude")
            warnings.append(msg + "; the servo will lag")
    if period is not None:
        n = len(angles)
        drift = n / float(rate) - float(period)
        if abs(drift) > 1e-9 * max(1.0, float(period)):
            warnings.append(f"one period ({float(period):.6g} s) is not a whole number of samples at {float(rate):g} Hz; "
                            f"the {n}-sample loop lasts {n / float(rate):.6g} s ({drift * 1e3:+.3g} ms per cycle)")
    lim_deg = np.degrees(limits)
    angle_deg = np.clip(np.degrees(angles), -lim_deg, lim_deg)
    command = float(center_deg) + angle_deg
    counts = None
    if resolution_deg > 0:
        res = float(resolution_deg)
        lo = np.ceil((center_deg - lim_deg) / res - 1e-9)
        hi = np.floor((center_deg + lim_deg) / res + 1e-9)
        if np.any(lo > hi):
            j = int(np.argmax(lo > hi))
            raise ValueError(f"joint {joints[j]}: no multiple of the {res:g} deg resolution lies within its "
                             f"+-{lim_deg[j]:.3g} deg limit about the {float(center_deg):g} deg centre; "
                             "use a finer resolution or a centre on the grid")
        counts = np.clip(np.round(command / res), lo, hi).astype(np.int64)
        command = counts * res
    return ServoTable(joints, np.asarray(t, float), angle_deg, command, counts, float(center_deg),
                      float(resolution_deg), float(rate), lim_deg, math.degrees(float(np.max(speed_limit))),
                      report, tuple(warnings))


def _fmt(v: float) -> str:
    return f"{v:.6f}".rstrip("0").rstrip(".") if math.isfinite(v) else str(v)


def to_csv(table: ServoTable) -> str:
    """``time_s,<joint>_cmd_deg,...`` rows, one per sample."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["time_s"] + [f"{j}_cmd_deg" for j in table.joints])
    for ti, row in zip(table.time_s, table.command_deg):
        w.writerow([f"{ti:.6f}"] + [_fmt(float(v)) for v in row])
    return buf.getvalue()


def to_json(table: ServoTable, meta: dict | None = None) -> str:
    """JSON with units in the key names; ``meta`` (e.g. the gait's parameters) under ``params``."""
    doc = {
        "joints": list(table.joints),
        "time_s": [float(v) for v in table.time_s],
        "command_deg": np.round(table.command_deg, 6).tolist(),
        "counts": None if table.counts is None else table.counts.tolist(),
        "center_deg": table.center_deg,
        "resolution_deg": table.resolution_deg,
        "rate_hz": table.rate_hz,
        "sample_period_s": table.sample_period_s,
        "limits_deg": dict(zip(table.joints, [round(float(v), 9) for v in table.limits_deg])),
        "speed_limit_deg_s": round(table.speed_limit_deg_s, 9),
        "report": list(table.report),
        "warnings": list(table.warnings),
    }
    if meta is not None:
        doc["params"] = meta
    return json.dumps(doc) + "\n"


def _c_ident(name: str) -> str:
    s = re.sub(r"[^0-9A-Za-z_]", "_", name)
    return s if not s[:1].isdigit() else "_" + s


def c_comment(text) -> str:
    """``text`` made safe inside a C block comment, on one line: no ``*/`` (nor ``/*``) can close
    or open one; control characters (newlines among them) and the backslash appear as escapes
    (``\\n``, ``\\x5c``) and ``??`` as ``?\\x3f``, so no line splice or trigraph forms; other
    characters as they are (UTF-8 is allowed in comments)."""
    out = []
    for ch in str(text):
        o = ord(ch)
        if ch == "\\":
            out.append("\\x5c")
        elif o < 32 or o == 127 or 0x80 <= o < 0xA0 or ch in "\u2028\u2029":
            out.append({"\n": "\\n", "\r": "\\r", "\t": "\\t"}.get(ch, f"\\x{o:02x}" if o < 256 else f"\\u{o:04x}"))
        else:
            out.append(ch)
    return "".join(out).replace("??", "?\\x3f").replace("*/", "* /").replace("/*", "/ *")


_C_PLAIN = frozenset(chr(c) for c in range(32, 127)) - {'"', "\\", "?"}


def c_string(text) -> str:
    """``text`` as a C string literal (with its quotes) holding its UTF-8 bytes: printable ASCII as
    it is, except ``"``, ``\\`` and ``?`` (escaped, so no ``??`` trigraph forms), every other byte
    as a three-digit octal escape (so a following digit is never read into it)."""
    out = []
    for b in str(text).encode("utf-8"):
        ch = chr(b)
        if ch in _C_PLAIN:
            out.append(ch)
        elif ch in '"\\?':
            out.append("\\" + ch)
        else:
            out.append(f"\\{b:03o}")
    return '"' + "".join(out) + '"'


def c_unstring(literal: str) -> str:
    """The text of a C string literal written by ``c_string`` (quotes included); ``ValueError`` if it is not one."""
    m = re.fullmatch(r'"((?:[^"\\]|\\[0-7]{1,3}|\\["\\?\'abfnrtv])*)"', literal.strip())
    if m is None:
        raise ValueError(f"not a C string literal: {literal[:40]!r}")
    simple = {"a": 7, "b": 8, "f": 12, "n": 10, "r": 13, "t": 9, "v": 11}
    out = bytearray()
    body, i = m.group(1), 0
    while i < len(body):
        if body[i] != "\\":
            out += body[i].encode("utf-8")
            i += 1
            continue
        octal = re.match(r"[0-7]{1,3}", body[i + 1:])
        if octal:
            out.append(int(octal.group(0), 8) & 0xFF)
            i += 1 + len(octal.group(0))
        else:
            out.append(simple.get(body[i + 1], ord(body[i + 1])))
            i += 2
    return out.decode("utf-8")


def to_c_header(table: ServoTable, meta: dict | None = None, prefix: str = "DIFFGAIT", loop: bool = True) -> str:
    """A C header: ``const`` arrays of integer counts per sample and joint, with the scale.

    ``command_deg = counts * <PREFIX>_RESOLUTION_DEG``; play row k at ``k * <PREFIX>_SAMPLE_PERIOD_US``
    microseconds and loop. Needs ``resolution_deg > 0``.
    """
    if table.counts is None:
        raise ValueError("a C header stores integer counts: give a resolution > 0 deg (e.g. --resolution-deg 1)")
    P = _c_ident(prefix).upper()
    p = P.lower()
    n, J = table.counts.shape
    big = int(np.max(np.abs(table.counts))) if table.counts.size else 0
    ctype = "int16_t" if big <= 32767 else "int32_t"
    period_us = table.sample_period_s * 1e6
    lines = [
        "/* Servo gait table generated by diffgait export.",
    ]
    if meta:
        desc = ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}"
                         for k, v in meta.items() if not isinstance(v, (dict, list)) and v is not None)
        lines.append(f" * Gait: {c_comment(desc)}.")
    lines += [
        f" * Joints: {c_comment(', '.join(table.joints))}.",
        f" * Command (deg) = count * {P}_RESOLUTION_DEG; {P}_CENTER_DEG is the body axis (angle 0).",
        (f" * Play row k at k * {P}_SAMPLE_PERIOD_US microseconds and loop ({n} rows = one period)." if loop else
         f" * Play row k at k * {P}_SAMPLE_PERIOD_US microseconds, once ({n} rows: the whole plan)."),
        " * On AVR, add PROGMEM to keep the table in flash.",
        " */",
        f"#ifndef {P}_GAIT_H",
        f"#define {P}_GAIT_H",
        "",
        "#include <stdint.h>",
        "",
        f"#define {P}_N_SAMPLES {n}",
        f"#define {P}_N_JOINTS {J}",
        f"#define {P}_SAMPLE_PERIOD_US {int(round(period_us))}UL",
        f"#define {P}_SAMPLE_PERIOD_S {table.sample_period_s!r}",
        f"#define {P}_RATE_HZ {table.rate_hz!r}",
        f"#define {P}_RESOLUTION_DEG {table.resolution_deg!r}",
        f"#define {P}_CENTER_DEG {table.center_deg!r}",
        "",
        f"static const char *const {p}_joint_names[{P}_N_JOINTS] = {{"
        + ", ".join(c_string(j) for j in table.joints) + "};",
        f"static const float {p}_limit_deg[{P}_N_JOINTS] = {{"
        + ", ".join(f"{v:.6f}f" for v in table.limits_deg) + "};",
        f"static const {ctype} {p}_counts[{P}_N_SAMPLES][{P}_N_JOINTS] = {{",
    ]
    for row in table.counts:
        lines.append("    {" + ", ".join(str(int(v)) for v in row) + "},")
    lines += ["};", "", f"#endif /* {P}_GAIT_H */", ""]
    if abs(round(period_us) - period_us) > 1e-6:
        lines.insert(1, f" * Note: the sample period {period_us:.6g} us is rounded to {int(round(period_us))} us.")
    return "\n".join(lines)


def read_csv(text: str):
    """``(joints, time_s (N,), command_deg (N, J))`` from ``to_csv`` output."""
    rows = list(csv.reader(io.StringIO(text)))
    header = rows[0]
    if not header or header[0] != "time_s" or not all(h.endswith("_cmd_deg") for h in header[1:]):
        raise ValueError(f"not a diffgait servo CSV: header {header}")
    data = np.array(rows[1:], dtype=float)
    return [h[: -len("_cmd_deg")] for h in header[1:]], data[:, 0], data[:, 1:]


def read_c_header(text: str, prefix: str = "DIFFGAIT") -> dict:
    """Parse ``to_c_header`` output: joints, counts (N, J), resolution, centre, period (s)."""
    P = _c_ident(prefix).upper()
    p = P.lower()

    def define(name):
        m = re.search(rf"#define {P}_{name}\s+([^\s]+)", text)
        if m is None:
            raise ValueError(f"no {P}_{name} in the header")
        return m.group(1).rstrip("UL")

    names = re.search(rf'{p}_joint_names\[[^\]]*\]\s*=\s*\{{((?:\s*"(?:[^"\\]|\\.)*"\s*,?)*)\s*\}};', text)
    body = re.search(rf"{p}_counts\[[^\]]*\]\[[^\]]*\]\s*=\s*\{{(.*?)\n\}};", text, re.S)
    if names is None or body is None:
        raise ValueError("not a diffgait servo header")
    joints = [c_unstring(v) for v in re.findall(r'"(?:[^"\\]|\\.)*"', names.group(1))]
    counts = np.array([[int(v) for v in r.split(",")] for r in re.findall(r"\{([^{}]*)\}", body.group(1))])
    n, J = int(define("N_SAMPLES")), int(define("N_JOINTS"))
    if counts.shape != (n, J):
        raise ValueError(f"header declares {n} x {J} but holds {counts.shape}")
    return {"joints": joints, "counts": counts, "resolution_deg": float(define("RESOLUTION_DEG")),
            "center_deg": float(define("CENTER_DEG")), "sample_period_s": float(define("SAMPLE_PERIOD_S")),
            "sample_period_us": int(define("SAMPLE_PERIOD_US"))}


def format_report(table: ServoTable, torque=None, torque_limit=None) -> str:
    """The ``--check`` table: per-joint peak angle and speed against the limits; with ``torque``
    (peak N m per joint, steady free swimming) and ``torque_limit`` (the servo's stall torque,
    N m), the torque too."""
    head = f"{'joint':<14}{'peak_deg':>10}{'limit_deg':>11}{'peak_deg_s':>12}{'limit_deg_s':>13}"
    if torque is not None:
        head += f"{'peak_n_m':>11}{'limit_n_m':>11}"
    lines = [head + "  status"]
    for j, r in enumerate(table.report):
        checks = [("ANGLE OVER", r["angle_ok"]), ("SPEED OVER", r["speed_ok"])]
        row = (f"{r['joint']:<14}{r['peak_deg']:>10.2f}{r['limit_deg']:>11.2f}"
               f"{r['peak_speed_deg_s']:>12.1f}{r['speed_limit_deg_s']:>13.1f}")
        if torque is not None:
            checks.append(("TORQUE OVER", torque[j] <= torque_limit))
            row += f"{torque[j]:>11.3g}{torque_limit:>11.3g}"
        status = "ok" if all(ok for _, ok in checks) else ", ".join(s for s, ok in checks if not ok)
        lines.append(f"{row}  {status}")
    return "\n".join(lines) + "\n"


def render(table: ServoTable, fmt: str, meta: dict | None = None, loop: bool = True) -> str:
    """The table in ``fmt`` (one of ``FORMATS``)."""
    if fmt == "csv":
        return to_csv(table)
    if fmt == "json":
        return to_json(table, meta)
    if fmt == "c-header":
        return to_c_header(table, meta, loop=loop)
    raise ValueError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")


def preset_export(preset, params, *, angle="paper", rate=50.0, center_deg=90.0, resolution_deg=1.0,
                  limit_mode="clamp") -> ServoTable:
    """One period of a preset's gait (``chain.preset_angles``) as a ``ServoTable``.

    Angular velocities are exact: a forward-mode derivative of the angle table in time.
    """
    import jax
    import jax.numpy as jnp

    from diffgait import chain, gaits

    _check_options(float(center_deg), float(resolution_deg), limit_mode, float(rate))
    f = float(params.frequency)
    t = jnp.asarray(gaits.sample_times(f, rate, 1.0))

    def table(s):
        return jax.jvp(lambda u: chain.preset_angles(u, preset, params, angle), (s,), (jnp.ones_like(s),))

    angles, speeds = table(t)
    fine = table(jnp.asarray(chain.cycle_times(f, _CHECK_SAMPLES)))
    return servo_table(chain.preset_joint_names(preset), np.asarray(t), np.asarray(angles), np.asarray(speeds),
                       chain.preset_joint_limits(preset), preset.speed_limit, rate=rate, center_deg=center_deg,
                       resolution_deg=resolution_deg, limit_mode=limit_mode, period=1.0 / f,
                       check=(np.asarray(fine[0]), np.asarray(fine[1])))
