"""Planning tank trials: a plan (a trials file with gait columns only), its rehearsal's
measurements written back as a trials file, and ``suggest``, the next trials to run.

A plan is a trials file (``diffgait.trials``) whose measured columns are empty or absent:
``read_plan`` reads it with the trials file's own checks of the gait columns, every error
naming the file, the row and the column in one line. ``measured_csv`` writes the plan back with
``speed_m_s``, ``heading_rate_rad_s`` and ``power_w`` (``power_kind = mechanical``) filled in,
as ``diffgait calibrate --trials`` reads it.

``suggest`` (the design, every choice stated):

* Candidates: a scrambled Sobol sequence (deterministic for a seed) over frequency,
  wavelength, envelope scale and m, within the robot's ``[ranges]`` (``frequency_range``,
  ``wavelength_bounds``), envelope scale ``SCALE_RANGE`` and m in ``nonharmonic.M_RANGE``
  (``HARMONICS`` harmonics), frequency and wavelength on a log scale. A candidate the robot
  cannot play is dropped: out of reach, a chain that cannot hold the wave, a joint beyond the
  servo's angle limit or its speed limit (``calibrate.check_trials``' checks), or a servo torque
  beyond the stall torque where the model predicts one.
* No trials yet: the first design is the first ``n`` playable points of the sequence, so they
  spread over the four gait parameters (6 to 8 is a good first design: enough to fit a model's
  three or four coefficients with a few degrees of freedom left for the scatter).
* With trials: the criterion is the variance of the predicted speed at the model's predicted
  optimum (the playable candidate of highest predicted speed), a c-optimal design: that is the
  figure the user acts on (which gait to swim, how fast it goes), whereas a D-optimal design
  would spend trials on coefficients that hardly move that speed. The fit's covariance of the
  log coefficients ``C`` (``calibrate.fit``) is updated, trial by trial, with the Jacobian
  ``j`` of a candidate's log speed in the log coefficients and the fit's speed scatter
  ``sigma``: ``C' = C - C j j^T C / (sigma^2 + j^T C j)`` (Sherman-Morrison); the candidate that
  most lowers ``g^T C' g`` (``g`` the optimum's Jacobian) is taken, greedily, ``n`` times, none
  twice. The optimum's 95 % interval (coefficients' uncertainty alone) is reported before and
  after, assuming each new trial measures the speed with the fit's scatter.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import math
from pathlib import Path

import numpy as np

from diffgait import trials as trials_mod

__all__ = ["Plan", "read_plan", "parse_plan", "measured_csv", "MEASURED_OUT", "SCALE_RANGE", "HARMONICS",
           "MAX_SUGGEST", "CANDIDATES", "Suggestion", "candidates", "suggest", "plan_csv"]

_OUTPUTS = tuple(c for q in trials_mod.MEASURED for c in (q, q + "_sd")) + ("power_kind",)
MEASURED_OUT = ("speed_m_s", "heading_rate_rad_s", "power_w", "power_kind")
"""The columns a rehearsal fills in (power_kind: mechanical, the servos' power on the water)."""
SCALE_RANGE = (0.5, 1.5)
"""Envelope scales a design spreads over (a multiplier of the robot file's envelope)."""
HARMONICS = 3
"""Harmonics of a designed non-harmonic gait (the command line's default with --m)."""
MAX_SUGGEST = 50
"""The most trials ``suggest`` proposes at once (a tank day is a dozen)."""
CANDIDATES = 128
"""Sobol points a design chooses from."""


@dataclasses.dataclass(frozen=True)
class Plan:
    """A plan of trials: ``trials`` (no measured values), the file's gait ``header`` and each
    row's gait ``cells`` as written (echoed verbatim into the measured file), ``replaced``:
    rows whose measured cells were not empty (a rehearsal overwrites them)."""

    trials: trials_mod.Trials
    header: tuple[str, ...]
    cells: tuple[tuple[str, ...], ...]
    replaced: int = 0


def read_plan(path) -> Plan:
    """The plan in the CSV file ``path`` (module doc); ``ValueError`` in one line."""
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"--trials {path} is a folder; give a CSV file")
    if not p.exists():
        raise ValueError(f"--trials {path}: no such file")
    if not p.is_file():
        raise ValueError(f"--trials {path} is not a regular file")
    with open(p, "rb") as f:
        data = f.read(trials_mod.MAX_FILE_BYTES + 1)
    if len(data) > trials_mod.MAX_FILE_BYTES:
        raise ValueError(f"--trials {path} is larger than {trials_mod.MAX_FILE_BYTES >> 20} MiB; a plan is one row per "
                         "trial")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not UTF-8 text (byte {e.start}); save the plan as a UTF-8 CSV file") from None
    return parse_plan(text, str(path), sha256=hashlib.sha256(data).hexdigest())


def _cells(where, n, line):
    try:
        return [c.strip() for c in next(csv.reader(io.StringIO(line), skipinitialspace=True))]
    except (csv.Error, StopIteration) as e:
        raise ValueError(f"{where} line {n}: not a CSV line ({e})") from None


def _line(cells) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="").writerow(cells)
    return buf.getvalue()


def parse_plan(text: str, where: str = "plan", *, sha256: str | None = None) -> Plan:
    """The plan in CSV ``text``: the gait columns checked by ``trials.parse`` (line numbers as
    the file's); measured columns, if any, are set aside (module doc)."""
    text = text.removeprefix("\ufeff")
    lines = text.splitlines()
    body = [i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")]
    if not body:
        raise ValueError(f"{where}: no header and no rows; 'diffgait suggest' writes a plan")
    head = _cells(where, body[0] + 1, lines[body[0]])
    keep = [i for i, h in enumerate(head) if h not in _OUTPUTS]
    header = [head[i] for i in keep]
    if len(body) - 1 < 2:
        raise ValueError(f"{where}: {len(body) - 1} trial row(s); a plan holds at least 2 (what it becomes is a "
                         "trials file, and a calibration needs 2)")
    out, cells, replaced = list(lines), [], 0
    out[body[0]] = _line(header + ["heading_rate_rad_s"])  # a stand-in measured column: trials.parse needs one
    for k, i in enumerate(body[1:], 1):
        row = _cells(where, i + 1, lines[i])
        if len(row) != len(head):
            raise ValueError(f"{where} row {k} (line {i + 1}): {len(row)} cell(s) for the header's {len(head)} columns")
        replaced += any(row[j] for j in range(len(head)) if j not in keep)
        mine = [row[j] for j in keep]
        cells.append(tuple(mine))
        out[i] = _line(mine + ["0"])
    data = trials_mod.parse("\n".join(out) + "\n", where, sha256=sha256 or hashlib.sha256(text.encode()).hexdigest())
    bare = tuple(dataclasses.replace(t, measured=(), sd=(), power_kind=None) for t in data.trials)
    return Plan(trials_mod.Trials(bare, data.source, data.sha256), tuple(header), tuple(cells), replaced)


def measured_csv(plan: Plan, measured, where: str = "--out") -> tuple[str, list[str]]:
    """The plan as a trials file with ``MEASURED_OUT`` filled in, and the warnings.

    ``measured``: one ``(speed m/s, heading rate rad/s, power W)`` per row. A speed against the
    gait's way (a forward gait that drifted backward, or one that did not swim) and a power that
    is not > 0 are left empty with a warning: the trials file holds only what a tank could have
    measured. The text is read back by ``trials.parse`` before it is returned."""
    header = list(plan.header) + list(MEASURED_OUT)
    lines = ["# diffgait simulate --engine mujoco: the plan's gaits swum in MuJoCo (a rehearsal, not a tank)",
             "# speed_m_s: m/s; heading_rate_rad_s: rad/s; power_w: W, the servos' mean mechanical power",
             _line(header)]
    warnings = []
    for t, cells, (speed, rate, power) in zip(plan.trials.trials, plan.cells, measured):
        sign = -1.0 if t.backward else 1.0
        s = ""
        if math.isfinite(speed) and sign * speed > 0:
            s = f"{speed:.6g}"
        else:
            warnings.append(f"{t.label}: a {'backward' if t.backward else 'forward'} gait swam {speed:.3g} m/s; "
                            "speed_m_s left empty")
        w = f"{power:.6g}" if math.isfinite(power) and power > 0 else ""
        if not w:
            warnings.append(f"{t.label}: the servos' mean power is {power:.3g} W; power_w left empty")
        lines.append(_line(list(cells) + [s, f"{rate:.6g}", w, "mechanical" if w else ""]))
    text = "\n".join(lines) + "\n"
    trials_mod.parse(text, where)  # what is written reads back as a trials file
    return text, warnings
