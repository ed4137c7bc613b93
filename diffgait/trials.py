"""Tank trials, the user's measurements, as a CSV file; and the calibration record a fit leaves in a robot file.

One row per trial. Gait columns, named as the command line's options with their units::

    frequency_hz, wavelength_mm           (required)
    m, harmonics, envelope_scale, backward, nodal_point_mm, bias_deg   (optional; empty: the robot's own)

``envelope_scale`` multiplies the robot file's envelope (``--envelope-scale``); ``backward``
is ``true`` / ``false`` (also 1 / 0, yes / no); ``bias_deg`` is the joints' constant offset
(``--bias-deg``: one number, or one per joint separated by ``;``). Measured columns, any subset (at least one),
each row giving at least one of them::

    speed_m_s            steady speed along the heading (m/s, > 0 forward, < 0 for a backward gait)
    heading_rate_rad_s   steady turning rate (rad/s, + counter-clockwise seen from above)
    thrust_n             tethered (bollard) thrust (N, along the heading)
    power_w              power (W), with ``power_kind`` = mechanical (on the water, what the
                         models predict) or electrical (the servos' supply: reported, not fitted)

and for each measured column an optional ``<column>_sd``, its standard deviation in the same
unit (otherwise it is estimated from the fit's residuals). An optional ``trial`` column labels
the rows. Lines starting with ``#`` and empty lines are skipped. Every error names the file,
the row (its line number) and the column, in one line; nothing is half-read.

SI units inside: ``Trial`` holds m, Hz, m/s, rad/s, N, W.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import math
from pathlib import Path

__all__ = ["Trial", "Trials", "Calibration", "GAIT_COLUMNS", "MEASURED", "QUANTITIES", "MAX_TRIALS",
           "MAX_ENVELOPE_SCALE", "read", "read_text", "parse", "template", "read_calibration", "calibration_lines"]

GAIT_COLUMNS = ("frequency_hz", "wavelength_mm", "m", "harmonics", "envelope_scale", "backward", "nodal_point_mm",
                "bias_deg")
REQUIRED = ("frequency_hz", "wavelength_mm")
MEASURED = {"speed_m_s": "speed", "heading_rate_rad_s": "heading_rate", "thrust_n": "thrust", "power_w": "power"}
"""Measured column -> quantity name."""
QUANTITIES = tuple(MEASURED.values())
LOG_QUANTITIES = ("speed", "thrust", "power")
"""Fitted as the log of their magnitude (a relative error); heading rate as is (rad/s)."""
UNITS = {"speed": "m/s", "heading_rate": "rad/s", "thrust": "N", "power": "W"}
POWER_KINDS = ("mechanical", "electrical")
OTHER = ("trial", "power_kind")
COLUMNS = ("trial",) + GAIT_COLUMNS + tuple(c for q in MEASURED for c in (q, q + "_sd")) + ("power_kind",)
MAX_TRIALS = 10000
"""Rows a trials file may hold (tank trials are dozens)."""
MAX_FILE_BYTES = 1 << 20
MAX_ENVELOPE_SCALE = 10.0
_UNIT_SUFFIXES = ("_mm_s", "_m_s", "_cm_s", "_rad_s", "_deg_s", "_mm", "_cm", "_m", "_hz", "_rad", "_deg", "_n", "_w",
                  "_mw", "_kw", "_mn", "_s")
_TRUE, _FALSE = ("true", "1", "yes"), ("false", "0", "no")


@dataclasses.dataclass(frozen=True)
class Trial:
    """One tank trial, SI units. ``row``: the file's line number (for messages); ``label``: the
    ``trial`` column or ``row N``. ``measured`` / ``sd``: quantity -> value (m/s, rad/s, N, W)."""

    row: int
    label: str
    frequency: float
    wavelength: float
    m: float | None = None
    harmonics: int | None = None
    envelope_scale: float = 1.0
    backward: bool = False
    nodal_point: float | None = None
    bias: float | tuple[float, ...] | None = None  # rad: one offset, or one per joint (``bias_deg``)
    measured: tuple[tuple[str, float], ...] = ()
    sd: tuple[tuple[str, float], ...] = ()
    power_kind: str | None = None

    def value(self, quantity: str):
        return dict(self.measured).get(quantity)

    def sd_of(self, quantity: str):
        return dict(self.sd).get(quantity)


@dataclasses.dataclass(frozen=True)
class Trials:
    """The rows of a trials file, with where they came from and the file's SHA-256."""

    trials: tuple[Trial, ...]
    source: str
    sha256: str

    @property
    def quantities(self) -> tuple[str, ...]:
        """The measured quantities present in any row, in ``QUANTITIES`` order."""
        have = {q for t in self.trials for q, _ in t.measured}
        return tuple(q for q in QUANTITIES if q in have)

    def __len__(self):
        return len(self.trials)


def _hint(column: str) -> str:
    low = column.lower()
    if low in COLUMNS:
        return f"write it in lower case, {low}"
    stem = low
    for suffix in sorted(_UNIT_SUFFIXES, key=len, reverse=True):
        if low.endswith(suffix):
            stem = low[: -len(suffix)]
            break
    same = [c for c in COLUMNS if c == stem or (c.startswith(stem + "_") and not c.endswith("_sd"))]
    if same:
        return f"write it as {same[0]} (the unit is part of the column's name: mm, Hz, m/s, rad/s, N, W)"
    return f"known columns: {', '.join(COLUMNS)}"


def _number(where: str, column: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        unit = any(ch.isalpha() for ch in text.replace("e", "").replace("E", ""))
        why = f" (the unit belongs in the column's name, {column}, not in the cell)" if unit else ""
        raise ValueError(f"{where}, column {column}: {text!r} is not a number{why}") from None
    if not math.isfinite(v):
        raise ValueError(f"{where}, column {column}: {text} is not a finite number (leave the cell empty for "
                         "'not measured')")
    return v


def read(path) -> Trials:
    """The trials in the CSV file ``path`` (module doc); ``ValueError`` naming the row and column."""
    text, sha = read_text(path, "trials")
    return parse(text, str(path), sha256=sha)


def read_text(path, what: str = "trials") -> tuple[str, str]:
    """``(text, sha256)`` of the CSV file ``path`` given as ``--trials``: a regular file of UTF-8
    text (a byte-order mark dropped) of at most ``MAX_FILE_BYTES``; ``ValueError`` in one line."""
    from diffgait import _io

    p = Path(path)
    if not p.exists() and not p.is_symlink():
        raise ValueError(f"--trials {path}: no such file")
    data = _io.read_input(p, "--trials", limit=MAX_FILE_BYTES,  # a regular file, its size, before it is read
                          kind=f"CSV file (a {what} file is one row per trial, at most {MAX_TRIALS:,})")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not UTF-8 text (byte {e.start}); save the {what} as a UTF-8 CSV file") from None
    return text, hashlib.sha256(data).hexdigest()


def parse(text: str, where: str = "trials", *, sha256: str | None = None) -> Trials:
    """The trials in CSV ``text``; ``where`` names it in messages (module doc)."""
    text = text.removeprefix("\ufeff")
    sha = sha256 or hashlib.sha256(text.encode()).hexdigest()
    lines = [(n, line) for n, line in enumerate(text.splitlines(), 1) if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise ValueError(f"{where}: no header and no rows; 'diffgait calibrate --template' prints one to fill in")
    try:
        parsed = [(n, next(csv.reader(io.StringIO(line), skipinitialspace=True))) for n, line in lines]
    except csv.Error as e:
        raise ValueError(f"{where}: not a CSV file ({e})") from None
    head_line, header = parsed[0]
    header = [h.strip() for h in header]
    for i, h in enumerate(header):
        if not h:
            raise ValueError(f"{where} line {head_line}: column {i + 1} of the header has no name")
        if h not in COLUMNS:
            raise ValueError(f"{where} line {head_line}: column {h!r} is not a known column; {_hint(h)}")
        if header.index(h) != i:
            raise ValueError(f"{where} line {head_line}: column {h} is given twice")
    for c in REQUIRED:
        if c not in header:
            raise ValueError(f"{where} line {head_line}: the header has no {c} column (each trial's gait needs "
                             f"{' and '.join(REQUIRED)})")
    measured = [c for c in MEASURED if c in header]
    if not measured:
        raise ValueError(f"{where} line {head_line}: no measured column; give at least one of {', '.join(MEASURED)}")
    for c in header:
        if c.endswith("_sd") and c[:-3] not in header:
            raise ValueError(f"{where} line {head_line}: column {c} has no {c[:-3]} column to go with")
    if "power_w" in header and "power_kind" not in header:
        raise ValueError(f"{where} line {head_line}: power_w needs a power_kind column ({' or '.join(POWER_KINDS)}: "
                         "the models predict the mechanical power on the water)")
    rows = parsed[1:]
    if len(rows) > MAX_TRIALS:
        raise ValueError(f"{where}: {len(rows):,} rows; a trials file holds at most {MAX_TRIALS:,}")
    if len(rows) < 2:
        raise ValueError(f"{where}: {len(rows)} trial row(s); a calibration needs at least 2 (a dozen is usual: "
                         "docs/calibration.md)")
    out, seen = [], {}
    for k, (n, cells) in enumerate(rows, 1):
        at = f"{where} row {k} (line {n})"
        cells = [c.strip() for c in cells]
        if len(cells) != len(header):
            raise ValueError(f"{at}: {len(cells)} cell(s) for the header's {len(header)} columns")
        key = tuple(cells)
        if key in seen:
            raise ValueError(f"{at}: the same as row {seen[key]} in every column (a row pasted twice?); a repeated "
                             "trial has its own measurement")
        seen[key] = k
        out.append(_row(at, k, n, dict(zip(header, cells))))
    return Trials(tuple(out), where, sha)


def _row(at: str, k: int, line: int, cell: dict) -> Trial:
    def num(c):
        return None if not cell.get(c) else _number(at, c, cell[c])

    for c in REQUIRED:
        if not cell[c]:
            raise ValueError(f"{at}, column {c}: empty; every trial needs its {c}")
    frequency, wavelength_mm = num("frequency_hz"), num("wavelength_mm")
    for c, v in (("frequency_hz", frequency), ("wavelength_mm", wavelength_mm)):
        if not v > 0:
            raise ValueError(f"{at}, column {c}: {v:g} must be > 0")
    m = num("m")
    harmonics = None
    if cell.get("harmonics"):
        h = _number(at, "harmonics", cell["harmonics"])
        if h != int(h) or h < 1:
            raise ValueError(f"{at}, column harmonics: {cell['harmonics']} must be a whole number >= 1")
        harmonics = int(h)
    if harmonics is not None and m is None:
        m = 1.0
    if m is not None and harmonics is None:
        harmonics = 3
    scale = num("envelope_scale")
    if scale is not None and not 0 < scale <= MAX_ENVELOPE_SCALE:
        raise ValueError(f"{at}, column envelope_scale: {scale:g} must be > 0 and at most {MAX_ENVELOPE_SCALE:g} "
                         "(a multiplier of the robot file's envelope)")
    backward = False
    b = cell.get("backward", "").lower()
    if b:
        if b not in _TRUE + _FALSE:
            raise ValueError(f"{at}, column backward: {cell['backward']!r} must be true or false")
        backward = b in _TRUE
    nodal = num("nodal_point_mm")
    bias = None
    if cell.get("bias_deg", "").strip():
        parts = [p for p in cell["bias_deg"].replace(";", ",").split(",")]
        bias = tuple(math.radians(_number(at, "bias_deg", p.strip())) for p in parts)
        bias = bias[0] if len(bias) == 1 else bias
    measured, sds = [], []
    for c, q in MEASURED.items():
        v = num(c)
        sd = num(c + "_sd")
        if v is None:
            if sd is not None:
                raise ValueError(f"{at}, column {c}_sd: a standard deviation with no {c}")
            continue
        sign = -1.0 if backward else 1.0
        if q == "speed" and not sign * v > 0:
            way = "backward" if backward else "forward"
            raise ValueError(f"{at}, column speed_m_s: {v:g} m/s for a {way} gait; a {way} gait's speed is "
                             f"{'< 0' if backward else '> 0'} (leave the cell empty for a gait that did not swim)")
        if q == "thrust" and not sign * v > 0:
            raise ValueError(f"{at}, column thrust_n: {v:g} N; a {'backward' if backward else 'forward'} gait's "
                             f"tethered thrust is {'< 0' if backward else '> 0'}")
        if q == "power" and not v > 0:
            raise ValueError(f"{at}, column power_w: {v:g} W must be > 0")
        if abs(v) > {"speed": 20.0, "heading_rate": 100.0, "thrust": 1e4, "power": 1e6}[q]:
            raise ValueError(f"{at}, column {c}: {v:g} {UNITS[q]} is beyond any swimming robot (is the unit "
                             f"{UNITS[q]}?)")
        if sd is not None and not sd > 0:
            raise ValueError(f"{at}, column {c}_sd: {sd:g} must be > 0 (a standard deviation)")
        measured.append((q, v))
        if sd is not None:
            sds.append((q, sd))
    if not measured:
        raise ValueError(f"{at}: no measured value; give at least one of "
                         f"{', '.join(c for c in MEASURED if c in cell)}")
    kind = cell.get("power_kind", "").lower() or None
    if kind is not None and kind not in POWER_KINDS:
        raise ValueError(f"{at}, column power_kind: {cell['power_kind']!r} must be {' or '.join(POWER_KINDS)}")
    if dict(measured).get("power") is not None and kind is None:
        raise ValueError(f"{at}, column power_kind: empty; say whether power_w is mechanical or electrical")
    return Trial(row=line, label=cell.get("trial") or f"row {k}", frequency=frequency, wavelength=wavelength_mm / 1e3,
                 m=m, harmonics=harmonics, envelope_scale=1.0 if scale is None else scale, backward=backward,
                 nodal_point=None if nodal is None else nodal / 1e3, bias=bias, measured=tuple(measured), sd=tuple(sds),
                 power_kind=kind)


def template(preset, quantities: tuple[str, ...]) -> str:
    """A trials file to fill in: a comment, the header and three example gaits around the robot's
    default (its frequency times 0.75, 1 and 1.25), measured cells empty."""
    cols = ["trial", "frequency_hz", "wavelength_mm", "m", "harmonics", "envelope_scale", "backward"]
    for q in quantities:
        c = next(k for k, v in MEASURED.items() if v == q)
        cols += [c, c + "_sd"]
    if "power" in quantities:
        cols.append("power_kind")
    lo, hi = preset.frequency_range
    lines = ["# diffgait trials: one row per tank trial; fill in what you measured, leave the rest empty.",
             "# Gait: as the command-line options (mm, Hz); envelope_scale multiplies the robot file's envelope.",
             "# Measure: settle 5 beats, time 10 beats, repeat 3 times (docs/calibration.md); *_sd: the spread.",
             "# " + ", ".join(f"{c}: {UNITS[q]}" for c, q in MEASURED.items() if q in quantities)
             + ("; power_kind: mechanical or electrical" if "power" in quantities else ""),
             ",".join(cols)]
    for i, (fs, es) in enumerate(((0.75, 1.0), (1.0, 1.0), (1.25, 0.8)), 1):
        f = min(max(preset.frequency * fs, lo), hi)
        row = {"trial": f"t{i}", "frequency_hz": f"{f:.4g}", "wavelength_mm": f"{preset.wavelength * 1e3:.4g}",
               "envelope_scale": f"{es:g}", "backward": "false",
               "power_kind": "mechanical" if "power" in quantities else ""}
        lines.append(",".join(row.get(c, "") for c in cols))
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- the calibration record


@dataclasses.dataclass(frozen=True)
class Calibration:
    """What a calibration left in a robot file's ``[calibration]`` table.

    ``parameters``: the ``[hydro]`` keys fitted; ``values``: their fitted values in those keys'
    units (they must equal the file's ``[hydro]`` values); ``log_covariance``: the covariance of
    their natural logs, row-major (p x p); ``residual_sd``: quantity -> the scatter of one trial
    about the fit (log units for speed, thrust and power; rad/s for the heading rate);
    ``trials`` and ``dof`` (trials' residuals less the parameters they determine); ``source`` and
    ``source_sha256``: the trials file; ``prior_width`` (a factor at one sd), ``prior_centre``
    (the keys' units) the fit's prior, ``held`` the parameters the prior held (the trials did not
    determine them: their covariance is about the prior's); None and () in a file written
    before the fit had a prior.
    """

    model: str
    parameters: tuple[str, ...]
    values: tuple[float, ...]
    log_covariance: tuple[float, ...]
    trials: int
    dof: int
    residual_sd: tuple[tuple[str, float], ...]
    source: str
    source_sha256: str
    prior_width: float | None = None
    prior_centre: tuple[float, ...] = ()
    held: tuple[str, ...] = ()

    def covariance(self):
        import numpy as np

        p = len(self.parameters)
        return np.asarray(self.log_covariance, dtype=float).reshape(p, p)


FIN_HULL = "keel"
"""The fin hull a fin calibration was fitted on (``diffgait.finbody``: a hull with a keel, its lift
and its centre of lateral area); written as ``fin_hull`` in a fin's ``[calibration]``. A fin
calibration without it was fitted on the hull before the keel and is refused."""
_FIN_HULL_CHANGED = ("was fitted on the fin hull before it had a keel; the hull now has one ([hydro] "
                     "hull_keel_span_mm, hull_trailing_edge_mm, hull_lateral_centre_mm: the keel's lift and the "
                     "centre of lateral area), which changes its sway and yaw, so the fitted coefficients no longer "
                     "hold: calibrate again ('diffgait calibrate TRIALS --robot FILE') or delete [calibration]")
_CAL_TYPES = {"model": str, "parameters": list, "values": list, "log_covariance": list, "trials": int, "dof": int,
              "source": str, "source_sha256": str}
_CAL_OPTIONAL = {"prior_width": float, "prior_centre": list, "held_by_prior": list}
"""Keys a calibration written with a prior has (an older file has none of them)."""
_RESIDUAL_KEYS = {"residual_sd_log_speed": "speed", "residual_sd_heading_rate_rad_s": "heading_rate",
                  "residual_sd_log_thrust": "thrust", "residual_sd_log_power": "power"}
FITTABLE = {"fin": ("fin_normal_coefficient", "fin_tangential_coefficient", "drag_area_mm2"),
            "multibody": ("multibody_normal_drag", "multibody_tangential_drag", "multibody_added_mass",
                          "multibody_edge_flux")}
"""The ``[hydro]`` keys a calibration may fit, by model."""


def read_calibration(where: str, table: dict, hydro_value) -> Calibration:
    """The ``[calibration]`` table of a robot file; ``hydro_value(key)`` is the file's ``[hydro]``
    value of a key in its units. ``ValueError`` naming the key when it is malformed or does not
    match the file's coefficients."""
    import numpy as np

    at = f"{where}: [calibration]"
    for key, value in table.items():
        if key == "fin_hull":  # checked with the model, below
            continue
        if key not in _CAL_TYPES and key not in _RESIDUAL_KEYS and key not in _CAL_OPTIONAL:
            raise ValueError(f"{at} {key} is not a known key; known keys: "
                             f"{', '.join(list(_CAL_TYPES) + list(_CAL_OPTIONAL) + list(_RESIDUAL_KEYS))}")
        kind = _CAL_TYPES.get(key, _CAL_OPTIONAL.get(key, float))
        ok = (isinstance(value, (int, float)) and not isinstance(value, bool)) if kind is float else (
            isinstance(value, kind) and not isinstance(value, bool))
        if not ok:
            raise ValueError(f"{at} {key} must be {dict(str='a string', list='a list', int='a whole number', float='a number')[kind.__name__]}")
    for key in _CAL_TYPES:
        if key not in table:
            raise ValueError(f"{at} has no {key}; a calibration table is written whole by 'diffgait calibrate'")
    model, params = table["model"], table["parameters"]
    if model not in FITTABLE:
        raise ValueError(f"{at} model = {model!r} is not one of {', '.join(FITTABLE)}")
    if model == "fin" and table.get("fin_hull") != FIN_HULL:
        said = f"fin_hull = {table['fin_hull']!r} is not this version's fin hull ({FIN_HULL!r}): it " \
            if "fin_hull" in table else ""
        raise ValueError(f"{at} {said}" + _FIN_HULL_CHANGED)
    if model != "fin" and "fin_hull" in table:
        raise ValueError(f"{at} fin_hull belongs to a fin calibration; this one is model = {model!r}")
    if not params or not all(isinstance(p, str) for p in params) or len(set(params)) != len(params):
        raise ValueError(f"{at} parameters must be a list of distinct [hydro] keys")
    for key in params:
        if key not in FITTABLE[model]:
            raise ValueError(f"{at} parameters: {key!r} is not a coefficient of the {model} model "
                             f"({', '.join(FITTABLE[model])})")
    p = len(params)
    values = table["values"]
    cov = table["log_covariance"]
    for key, v, size in (("values", values, p), ("log_covariance", cov, p * p)):
        if len(v) != size or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                                     for x in v):
            raise ValueError(f"{at} {key} must be {size} finite numbers (one per parameter"
                             f"{', squared, row by row' if key == 'log_covariance' else ''})")
    for i, key in enumerate(params):
        have = hydro_value(key)
        if not math.isclose(float(values[i]), float(have), rel_tol=1e-9, abs_tol=0.0):
            raise ValueError(f"{at} values[{i}] = {values[i]:.10g} does not match [hydro] {key} = {have:.10g}: the "
                             "coefficients were changed after the calibration; calibrate again or delete [calibration]")
    from diffgait import _bounds

    c = np.asarray(cov, dtype=float).reshape(p, p)
    top = _bounds.CALIBRATION_MAX["log_covariance"]
    if np.max(np.abs(c)) > top:
        raise ValueError(f"{at} log_covariance holds {np.max(np.abs(c)):.6g}; a variance of a coefficient's natural "
                         f"log is at most {top:g} (a factor of {math.exp(math.sqrt(top)):.3g} at one standard "
                         "deviation): calibrate again (docs/limits.md)")
    if not np.allclose(c, c.T, rtol=1e-9, atol=1e-300) or np.any(np.diag(c) <= 0) or \
            np.min(np.linalg.eigvalsh(0.5 * (c + c.T))) < -1e-9 * np.max(np.diag(c)):
        raise ValueError(f"{at} log_covariance is not a covariance (symmetric, positive diagonal, no negative "
                         "eigenvalue)")
    if table["trials"] < 2 or not 1 <= table["dof"] <= 4 * table["trials"]:
        raise ValueError(f"{at} trials = {table['trials']} and dof = {table['dof']} must be at least 2 and 1")
    sha = table["source_sha256"]
    if len(sha) != 64 or any(ch not in "0123456789abcdef" for ch in sha):
        raise ValueError(f"{at} source_sha256 must be 64 hexadecimal digits")
    residual = []
    for key, q in _RESIDUAL_KEYS.items():
        if key in table:
            v = table[key]
            top = _bounds.CALIBRATION_MAX["residual_sd_log" if "_log_" in key else key]
            if not (math.isfinite(v) and 0 <= v <= top):
                raise ValueError(f"{at} {key} = {v:.6g} must be a finite number from 0 to {top:g} (docs/limits.md)")
            residual.append((q, float(v)))
    width, centre, held = table.get("prior_width"), table.get("prior_centre", []), table.get("held_by_prior", [])
    if width is not None and not (math.isfinite(width) and 1.0 < width <= 1000.0):
        raise ValueError(f"{at} prior_width = {width} must be a factor above 1 and at most 1000")
    if centre and (len(centre) != p or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                and math.isfinite(x) and 0 < x < 1e300 for x in centre)):
        raise ValueError(f"{at} prior_centre must be {p} finite numbers > 0 (one per parameter)")
    if (centre or held) and width is None:
        raise ValueError(f"{at} prior_centre and held_by_prior need prior_width (the prior they belong to)")
    if not all(isinstance(x, str) and x in params for x in held) or len(set(held)) != len(held):
        raise ValueError(f"{at} held_by_prior must list distinct parameters of the calibration "
                         f"({', '.join(params)})")
    return Calibration(model, tuple(params), tuple(float(v) for v in values), tuple(float(v) for v in cov),
                       int(table["trials"]), int(table["dof"]), tuple(residual), table["source"], sha,
                       None if width is None else float(width), tuple(float(x) for x in centre), tuple(held))


def calibration_lines(cal: Calibration, number, strings) -> list[str]:
    """The ``[calibration]`` table as TOML lines; ``number(v)`` and ``strings(list)`` write values
    (the robot writer's own, so the file reads back to the same numbers)."""
    keys = {v: k for k, v in _RESIDUAL_KEYS.items()}
    out = ["", "[calibration]                     # written by diffgait calibrate: the fit behind [hydro]",
           f"model = {strings([cal.model])[1:-1]}",
           *([f"fin_hull = {strings([FIN_HULL])[1:-1]}   # the fin hull it was fitted on"] if cal.model == "fin" else []),
           f"parameters = {strings(list(cal.parameters))}",
           f"values = [{', '.join(number(v) for v in cal.values)}]   # as in [hydro]",
           f"log_covariance = [{', '.join(number(v) for v in cal.log_covariance)}]   # of their natural logs, row by row",
           f"trials = {cal.trials}", f"dof = {cal.dof}"]
    out += [f"{keys[q]} = {number(v)}" for q, v in cal.residual_sd]
    if cal.prior_width is not None:
        out += [f"prior_width = {number(cal.prior_width)}   # the prior's factor at one sd, about prior_centre",
                f"prior_centre = [{', '.join(number(v) for v in cal.prior_centre)}]   # the uncalibrated defaults",
                f"held_by_prior = {strings(list(cal.held))}   # not determined by the trials: the prior's interval"]
    out += [f"source = {strings([cal.source])[1:-1]}", f"source_sha256 = {strings([cal.source_sha256])[1:-1]}"]
    return out
