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
  beyond the stall torque where the model predicts one (the free-swimming body's peak joint
  torques; the fin model predicts none), each with ``HEADROOM`` to spare.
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
  twice, nor a gait the trials already hold. The optimum's 95 % interval (the coefficients'
  uncertainty alone) is reported before and after, assuming each new trial measures the speed
  with the fit's scatter. Where the trials so far do not identify the coefficients (``fit``
  refuses them), their speed Jacobians and a weak prior (``PRIOR_SD``) stand in for ``C``. The
  robot file's own ``[calibration]`` stands in for trials when none are given.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import hashlib
import io
import math

import numpy as np

from diffgait import trials as trials_mod

__all__ = ["Plan", "read_plan", "parse_plan", "measured_csv", "MEASURED_OUT", "SCALE_RANGE", "HARMONICS",
           "MAX_SUGGEST", "CANDIDATES", "HEADROOM", "ASSUMED_SCATTER", "PRIOR_SD", "Suggestion", "candidates",
           "suggest", "plan_csv"]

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
HEADROOM = 0.01
"""A candidate keeps this fraction of every servo limit to spare (the maxima are taken on 64
instants of a period, so a gait at the limit there may pass it between them)."""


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
    text, sha = trials_mod.read_text(path, "plan")
    return parse_plan(text, str(path), sha256=sha)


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


# ----------------------------------------------------------------------------- suggest

ASSUMED_SCATTER = 0.1
"""The speed's scatter (log units, about 10 %) assumed where no trials have measured it yet (the
first pass of ``calibrate.fit`` assumes the same)."""
PRIOR_SD = math.log(100.0) / (2 * 1.959963984540054)
"""A weak prior on each log coefficient (sd about 1.17), used only where the trials so far do not
identify the coefficients: the width at which ``calibrate`` calls a coefficient not determined."""


@dataclasses.dataclass(frozen=True)
class Suggestion:
    """What ``suggest`` proposes. ``trials``: the new gaits (``trials.Trial``, no measured values);
    ``speed`` (n,) their predicted speeds, m/s, at the current coefficients; ``criterion``:
    ``"first design"`` or ``"c-optimal"``; ``optimum``: the candidate of highest predicted speed
    (a ``Trial``) and ``optimum_speed`` m/s; ``before`` / ``after``: its 95 % interval (m/s; the
    coefficients' uncertainty alone) from the trials so far and expected after the new ones (None
    where not defined); ``scatter``: the speed's scatter per trial assumed (log units);
    ``names``: the coefficients; ``candidates``: playable candidates considered; ``note``: why
    a weak prior was used, or ""."""

    trials: tuple
    speed: tuple[float, ...]
    criterion: str
    optimum: object
    optimum_speed: float
    before: tuple[float, float] | None
    after: tuple[float, float] | None
    scatter: float
    names: tuple[str, ...]
    candidates: int
    note: str = ""


def _round(x: float, digits: int = 3) -> float:
    return float(f"{x:.{digits}g}")


def candidates(preset, count: int = CANDIDATES, seed: int = 0) -> list:
    """``count`` candidate trials (``trials.Trial``, SI) on a scrambled Sobol sequence over
    frequency and wavelength (log scale, the robot's ranges), envelope scale (``SCALE_RANGE``)
    and m (``nonharmonic.M_RANGE``), rounded to what a tank log writes (3 significant figures,
    wavelength to the mm); deterministic for ``seed``. Not yet checked against the robot."""
    from scipy.stats import qmc

    from diffgait import nonharmonic

    count = int(count)
    # the first count points of a power-of-two draw: the same points random(count) gives, without
    # scipy's warning that a prefix loses the balance a whole power of two has
    u = qmc.Sobol(d=4, scramble=True, seed=int(seed)).random_base2(max(0, math.ceil(math.log2(max(count, 1)))))[:count]
    (f0, f1), (w0, w1) = preset.frequency_range, preset.wavelength_bounds
    m0, m1 = nonharmonic.M_RANGE
    out = []
    for i, (a, b, c, d) in enumerate(u, 1):
        f = _round(f0 * (f1 / f0) ** a)
        w = round(w0 * (w1 / w0) ** b * 1e3) / 1e3
        out.append(trials_mod.Trial(row=i, label=f"s{i}", frequency=min(max(f, f0), f1),
                                    wavelength=min(max(w, w0), w1), m=_round(m0 + (m1 - m0) * d, 2),
                                    harmonics=HARMONICS,
                                    envelope_scale=_round(SCALE_RANGE[0] + (SCALE_RANGE[1] - SCALE_RANGE[0]) * c, 2)))
    return out


@functools.lru_cache(maxsize=8)
def _model_fn(preset, model: str, names: tuple, angle: str):
    """``(theta (p,), gaits) -> (speed m/s, d log|speed| / d theta (p,), worst servo margin)``,
    vmapped over gaits and compiled once: ``theta`` the log coefficients ``names`` (SI), the
    margin the smallest of every servo limit's (angle, speed, reach, torque where the model
    predicts it) over the limit, >= 0 where the gait is within every one."""
    import jax
    import jax.numpy as jnp

    from diffgait import calibrate, chain, hydro, losses, multibody

    fields = [calibrate.FIELDS[n][0] for n in names]
    limits = losses.ServoLimits.from_preset(preset)
    rays = preset.rays()
    joints = None if preset.kind == "parallel" else (lambda t, q: chain.preset_angles(t, preset, q, angle))
    body = multibody.preset_body(preset) if model == "multibody" else None
    torque = preset.torque_limit if model == "multibody" else None

    def swim(theta, p):
        values = {f: jnp.exp(theta[i]) for i, f in enumerate(fields)}
        if model == "fin":
            coef = calibrate.fin_coefficients(preset, values)
            at = hydro.performance_fn(preset, p, model="fin", angle=angle, coefficients=coef)
            u = hydro.self_propelled_speed_of(at, preset, coef)
            return jnp.log(jnp.abs(u)), (u, jnp.inf)
        res = multibody.swim(body, multibody.gait_harmonics(preset, p, angle), p.frequency,
                             fluid=calibrate.preset_fluid(preset, values))
        over = jnp.where(res.ok, 0.0, jnp.nan)  # an unconverged solve predicts nothing
        worst = jnp.inf if torque is None else jnp.min(1.0 - res.torque_peak / torque)
        return jnp.log(jnp.abs(res.speed)) + over, (res.speed + over, worst)

    def one(theta, p):
        jac, (u, torque_margin) = jax.jacfwd(swim, has_aux=True)(theta, p)
        m = losses.constraint_margins(rays, p, limits, angle=angle, joint_angles=joints)
        scaled = [jnp.min(m["angle"] / jnp.asarray(limits.angle)), jnp.min(m["angular_velocity"]) / limits.speed]
        if m["reach"].size:
            scaled.append(jnp.min(m["reach"] / rays.lengths))
        return u, jac, jnp.minimum(jnp.min(jnp.stack(scaled)), torque_margin)

    return jax.jit(jax.vmap(one, in_axes=(None, 0)))


def _evaluate(preset, model, names, angle, gait_list, theta, size: int | None = None):
    """``_model_fn`` over ``gait_list``, grouped by the gaits' static form: numpy arrays. With
    ``size`` each group is padded to that many gaits (repeating its first), so the program has
    one shape whatever was dropped, and is traced once per machine (``diffgait._aot``)."""
    import jax
    import jax.numpy as jnp

    from diffgait import _aot, calibrate

    # the program reads the fitted coefficients from theta alone: one program for every value of them
    preset = dataclasses.replace(preset, calibration=None, **{calibrate.FIELDS[k][0]: 1.0 for k in names})
    fn = _model_fn(preset, model, names, angle)
    static = f"{preset.fingerprint}|{model}|{','.join(names)}|{angle}"
    n = len(gait_list)
    speed, jac, margin = np.full(n, np.nan), np.full((n, len(names)), np.nan), np.full(n, -np.inf)
    groups = {}
    for i, g in enumerate(gait_list):
        groups.setdefault(jax.tree_util.tree_structure(g), []).append(i)
    for idx in groups.values():
        pad = idx + [idx[0]] * (max(size or 0, len(idx)) - len(idx))
        g = jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *[gait_list[i] for i in pad])
        u, j, m = _aot.call("design-speed", fn, (jnp.asarray(theta, dtype=float), g), static=static)
        k = len(idx)
        speed[idx], jac[idx], margin[idx] = np.asarray(u)[:k], np.asarray(j)[:k], np.asarray(m)[:k]
    return speed, jac, margin


def _interval(speed, g, cov, z=1.959963984540054):
    if cov is None or not math.isfinite(speed):
        return None
    var = float(g @ cov @ g)
    if not (var >= 0 and math.isfinite(var)):
        return None
    sd = math.sqrt(var)
    return (speed * math.exp(-z * sd), speed * math.exp(z * sd))


def _gait_key(t) -> tuple:
    return (t.frequency, t.wavelength, t.m, t.harmonics, t.envelope_scale, t.backward, t.nodal_point, t.bias)


def suggest(preset, n: int, data: trials_mod.Trials | None = None, *, names=None, angle: str = "paper",
            seed: int = 0, count: int = CANDIDATES, progress=None) -> Suggestion:
    """The next ``n`` trials to run on ``preset`` (module doc); ``data``: the trials so far (None:
    a first design, or the robot file's own ``[calibration]`` where it has one). ``progress``:
    told as each stage begins, ``progress(0, None, what)`` (``diffgait._progress``).

    ``ValueError`` for ``n`` outside 1 to ``MAX_SUGGEST`` or above the playable candidates, a
    robot whose model ``calibrate`` does not fit, or trials that fail ``calibrate``'s checks."""
    from diffgait import calibrate

    if isinstance(n, bool) or int(n) != n or not 1 <= n <= MAX_SUGGEST:
        raise ValueError(f"--n {n} must be a whole number from 1 to {MAX_SUGGEST} (the trials to propose)")
    n = int(n)
    model = calibrate.model_of(preset)
    cal = preset.calibration
    if names is None and data is None and cal is not None and cal.model == model:
        names = tuple(cal.parameters)  # a calibrated robot: the coefficients its file's fit determined
    names = calibrate.parameters(model, names)
    cov, scatter, note, base = None, ASSUMED_SCATTER, "", preset
    if data is not None:
        checked = calibrate.check_trials(preset, data, model, angle)  # the trials' own rows named
        if progress:
            progress(0, None, f"fitting the {len(data.trials)} trials so far")
        try:
            result = calibrate.fit(preset, data, names=names, angle=angle, leave_one_out=False, profile=False)
        except ValueError as e:
            if not any(w in str(e) for w in ("identif", "flat direction", "do not determine", "cannot be estimated")):
                raise  # a malformed trial, not too few of them
            note = (f"the trials so far do not identify the coefficients ({e}); the design is chosen against a weak "
                    "prior")
            result = None
        if result is not None:
            base = calibrate.calibrated(preset, result, data)
            cov = np.asarray(result.log_covariance, dtype=float)
            scatter = float(result.residual_sd.get("speed", ASSUMED_SCATTER))
    elif cal is not None and cal.model == model and tuple(cal.parameters) == tuple(names):
        cov = cal.covariance()
        scatter = float(dict(cal.residual_sd).get("speed", ASSUMED_SCATTER))
    scatter = max(scatter, 1e-6)
    theta = np.log([float(getattr(base, calibrate.FIELDS[k][0])) or calibrate.START_IF_ZERO[k] / calibrate.FIELDS[k][1]
                    for k in names])
    if progress:
        progress(0, None, f"{count} candidate gaits drawn and checked against the servos")
    pool = []
    tried = set() if data is None else {_gait_key(t) for t in data.trials}
    for t in candidates(preset, count, seed):
        if _gait_key(t) in tried:
            continue  # a gait already swum (the same seed's first design): a new one tells more
        try:
            pool.append((t, calibrate.gait_of(preset, t)))
        except ValueError:
            continue  # out of reach, or a wave the chain cannot hold
    if progress:
        progress(0, None, f"{len(pool)} candidate gaits swum in the {model} model")
    speed, jac, margin = _evaluate(preset, model, names, angle, [g for _, g in pool], theta, count)
    ok = (margin >= HEADROOM) & np.isfinite(speed) & (speed > 0) & np.all(np.isfinite(jac), axis=1)
    keep = np.flatnonzero(ok)
    if keep.size < n:
        raise ValueError(f"--n {n}: only {keep.size} of {len(pool)} candidate gaits are within {preset.name}'s servo "
                         f"limits and swim forward; ask for at most {keep.size}")
    best = int(keep[np.argmax(speed[keep])])
    g_opt = jac[best]
    if data is not None and cov is None:  # the trials' information, speed alone, and the weak prior
        s_t, j_t, _ = _evaluate(preset, model, names, angle, checked, theta)
        rows = [j_t[i] for i, t in enumerate(data.trials) if t.value("speed") is not None and np.isfinite(s_t[i])]
        info = sum((np.outer(j, j) for j in rows), np.zeros((len(names),) * 2)) / scatter**2
        cov = np.linalg.inv(info + np.eye(len(names)) / PRIOR_SD**2)
    if cov is None:  # a first design: spread over the gait space, in the sequence's order
        chosen = [int(i) for i in keep[:n]]
        criterion = "first design"
        info = sum((np.outer(jac[i], jac[i]) for i in chosen), np.zeros((len(names),) * 2)) / scatter**2
        after = None
        if np.linalg.matrix_rank(info, tol=1e-10 * max(np.max(np.abs(info)), 1e-300)) == len(names):
            after = _interval(float(speed[best]), g_opt, np.linalg.inv(info))
        before = None
    else:
        criterion = "c-optimal"
        before = _interval(float(speed[best]), g_opt, cov)
        chosen, c = [], cov.copy()
        left = list(keep)
        for _ in range(n):  # greedy: the candidate that most lowers the optimum's variance (Sherman-Morrison)
            cj = c @ jac[left].T  # (p, k)
            gain = (g_opt @ cj) ** 2 / (scatter**2 + np.einsum("kp,pk->k", jac[left], cj))
            k = int(np.argmax(gain))
            i = left.pop(k)
            chosen.append(int(i))
            v = c @ jac[i]
            c = c - np.outer(v, v) / (scatter**2 + jac[i] @ v)
        after = _interval(float(speed[best]), g_opt, c)
    picked = [dataclasses.replace(pool[i][0], label=f"s{k}", row=k) for k, i in enumerate(chosen, 1)]
    return Suggestion(trials=tuple(picked), speed=tuple(float(speed[i]) for i in chosen), criterion=criterion,
                      optimum=pool[best][0], optimum_speed=float(speed[best]), before=before, after=after,
                      scatter=scatter, names=names, candidates=int(keep.size), note=note)


def plan_csv(preset, suggestion: Suggestion, comment: str = "") -> str:
    """The suggested trials as a trials file to fill in (``trials.template``'s columns): gait
    columns in the command line's units (Hz, mm), measured cells empty."""
    from diffgait import calibrate

    quantities = calibrate.PREDICTS[calibrate.model_of(preset)]
    cols = ["trial", "frequency_hz", "wavelength_mm", "m", "harmonics", "envelope_scale", "backward"]
    for q in quantities:
        c = next(k for k, v in trials_mod.MEASURED.items() if v == q)
        cols += [c, c + "_sd"]
    cols.append("power_kind")
    k = len(suggestion.trials)
    lines = [f"# diffgait suggest: {k} trial{'s' if k > 1 else ''} for {preset.name} ({suggestion.criterion})"
             + (f"; {comment}" if comment else ""),
             "# Gait: Hz, mm; envelope_scale multiplies the robot file's envelope. Fill in what you measure "
             "(m/s, rad/s, N, W; power_kind mechanical or electrical), or rehearse: diffgait simulate --trials",
             ",".join(cols)]
    for t, u in zip(suggestion.trials, suggestion.speed):
        row = {"trial": t.label, "frequency_hz": f"{t.frequency:g}", "wavelength_mm": f"{t.wavelength * 1e3:g}",
               "m": f"{t.m:g}", "harmonics": str(t.harmonics), "envelope_scale": f"{t.envelope_scale:g}",
               "backward": "false"}
        lines.append(",".join(row.get(c, "") for c in cols))
    text = "\n".join(lines) + "\n"
    if len(suggestion.trials) >= 2:
        parse_plan(text, "the suggested plan")  # it reads back as a plan
    return text
