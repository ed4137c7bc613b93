"""Gait segments planned through the transient model to reach waypoints (``diffgait plan TASK.toml``).

A TASK (TOML, ``load_task``) names a robot, how many gait segments to plan and the waypoints::

    robot = "carangiform4"     # a preset name or a robot file (relative to the task)
    segments = 2               # gait segments to plan
    transition_s = 1.0         # optional: every switch, the start from rest and the stop
    max_segment_s = 6          # optional: the longest a segment may last (default from the waypoints)
    [start]                    # optional: default the origin, swimming toward +x
    x_mm = 0
    y_mm = 0
    heading_deg = 0
    [[waypoint]]
    x_mm = 600
    y_mm = 100
    heading_deg = 30           # optional: the heading wanted there
    by_s = 6                   # optional: be there at this time (else: the closest approach)

Robots: a chain (``diffgait.multibody.transient``) or a fin robot, whose hull swims under its
rays' columns of the same table (``diffgait.finbody.transient``; the run frame is the user
frame directly, the hull's reference point at the origin). A fin's bias is a ray offset and
its m steers it too (``docs/turning.md``). Knifefish8's straight swimming is unstable in the
model (``finbody`` module doc, "Stability"): the plan is open loop through that model, and
the planner steers it all the same (a waypoint 1 L ahead missed by 2 mm).

Frame: the task's own, the one user frame of every path (``diffgait.transient``): +y to the
left of +x, headings counter-clockwise seen from above. The robot starts at ``[start]``.

What is tuned, per segment, from unconstrained values ``u`` (so any Adam step stays in range):

* bias ``b = b_max tanh(u)`` rad, one offset of every joint (a fin: of every ray); ``b_max`` is the smallest servo
  limit less the peak of the robot's own wave, at least a tenth of the limit (the penalty below
  keeps the offset plus the wave inside the limits);
* ``m = optimize.bounded(u, 0.5, 2)`` (log-uniform, ``u = 0`` is m = 1);
* frequency ``optimize.bounded(u, *frequency_range)`` Hz, the robot's range;
* envelope scale ``optimize.bounded(u, 0.3, 1.5)``;
* duration ``d_lo + (d_hi - d_lo) sigmoid(u)`` s: ``d_lo`` is the segment's transitions plus
  half a second, ``d_hi`` ``max_segment_s``.

The plan's servo table in JAX (``joint_table``) is ``schedule.play``'s closed form: each
segment's Fourier coefficients from ``chain.preset_angles`` sampled over one period and a
``jnp.fft.rfft`` (``schedule.segment_series``), the phase integral of the frequency and the
quintic smoothstep ramps of the frequency and the coefficients, the start from rest and the stop.

Continuous durations, a fixed step count: the table is evaluated on a fixed grid of RK4 half
steps, ``dt = 1 / (STEPS_PER_BEAT f_hi)`` (``f_hi`` the top of the frequency range, so no gait
is under-resolved) over the horizon ``segments * max_segment_s``. Each instant belongs to the
segment whose start (a cumulative sum of the durations) it has passed; this hard assignment
needs no softening, because the closed form is continuous in the segment starts: at a switch
the ramp into the next segment starts from the previous gait (smoothstep 0), and the phase is
an integral. So the angles, rates and the swum path are continuous, piecewise smooth functions of
every duration, and their gradients reach the durations through the ramps, the phase and the
stop. After the plan's end the joints rest (the stop ramp is over) and the robot coasts; the loss
looks only at the plan's own time (below), so the coast never counts.

Loss (``loss``), in body lengths L:

* each waypoint's miss: the centre of mass's (a fin's: the reference point's) closest approach over the plan's time
  after the previous waypoint's instant (the waypoints are visited in order: a square's return
  to its start does not count the start itself; the
  position at the plan's end, interpolated, stands for every later instant, so a longer plan
  that would come closer pulls the end later), or its position at ``by_s`` (clamped to the
  plan's end), ``|p - w|^2 / L^2``;
* with ``heading_deg``: ``2 (1 - cos(heading - wanted))``, the heading averaged over the beat
  at the top frequency before that instant (the head's yaw oscillates within a beat);
* the servo limits through the transitions, sampled at every half step: ``PENALTY`` times the
  squared excess of ``|angle|`` over ``MARGIN`` of each joint's limit and of ``|rate|`` over
  ``MARGIN`` of the servos' speed, relative to the limit, summed over samples times ``dt``.

Adam (optax, one jitted step) from ``starts`` starts: start 0 from the middle gait (m = 1, no
bias, the geometric mid frequency, envelope scale 1, durations mid-range), or from a plan given
(``initial``, ``diffgait plan --from PLAN.toml``: a warm start that refines an earlier plan or
goes on with the one an interrupted run kept), the others from seeded normal perturbations of
it (``jax.random``, explicit seed). Every ``CHECKPOINT_STEPS`` steps the best plan so far is
handed to ``checkpoint`` (``plan --out DIR`` writes it to ``DIR/plan.toml``, atomically). The best start's plan is
rounded to a ``schedule.Plan`` in user units (``to_plan``), checked against the limits by
``schedule.play`` (if a rounded plan still breaks one, the envelope scales and biases are
shrunk by 5 % until it does not), and swum by ``transient.run(plan, "multibody")``: the
misses reported are that verification run's.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from diffgait import _bounds, robots, schedule

__all__ = ["Waypoint", "Task", "Space", "RawPlan", "Miss", "Result", "load_task", "task_from_dict", "space_for",
           "physical", "series", "joint_table", "loss", "optimise", "to_plan", "verify", "plan_toml",
           "plan_values", "CHECKPOINT_STEPS", "REACH", "M_RANGE", "ENVELOPE_RANGE", "MAX_SEGMENT_S"]

M_RANGE = (0.5, 2.0)
ENVELOPE_RANGE = (0.3, 1.5)
MAX_SEGMENT_S = 30.0
MIN_EXTRA_S = 0.5  # a segment lasts at least its transitions plus this
REACH = 0.1  # a waypoint missed by more than this many body lengths is out of reach
MARGIN = 0.97
PENALTY = 1e3
MAX_SEGMENTS = 8
MAX_WAYPOINTS = _bounds.MAX_WAYPOINTS  # a route's too (diffgait.follow)
_SAMPLES = 64  # per period, as schedule.segment_series
_ASSUMED_SPEED = 0.25  # body lengths per second, for the default max_segment_s

_TOP = {"robot": "str", "segments": "int", "transition_s": "num", "max_segment_s": "num", "start": "table",
        "waypoint": "list"}
_START = ("x_mm", "y_mm", "heading_deg")
_WAYPOINT = ("x_mm", "y_mm", "heading_deg", "by_s")
_WORDS = {"str": "a string", "int": "a whole number", "num": "a finite number", "table": "a table",
          "list": "a list of [[waypoint]] tables"}


@dataclasses.dataclass(frozen=True)
class Waypoint:
    """``x``, ``y`` m in the task frame; ``heading`` rad wanted there (or None); ``by`` s (or None)."""

    x: float
    y: float
    heading: float | None = None
    by: float | None = None


@dataclasses.dataclass(frozen=True)
class Task:
    """A validated TASK (module doc): SI units, task frame."""

    preset: robots.Preset
    segments: int
    waypoints: tuple[Waypoint, ...]
    transition: float = 1.0
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_segment: float | None = None
    robot: str = ""


def _ok(kind, v):
    if kind == "num":
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    if kind == "int":
        return isinstance(v, int) and not isinstance(v, bool)
    return {"str": str, "table": dict, "list": list}[kind] is type(v)


def _table(doc, keys, where):
    for key, value in doc.items():
        if key not in keys:
            raise ValueError(f"{where}: unknown key {key!r}; known keys: {', '.join(keys)}")
        if not _ok("num", value):
            raise ValueError(f"{where}: {key} = {value!r} must be a finite number")
        if key in ("x_mm", "y_mm"):
            _bounds.check_coordinate(value, f"{where}: {key}")
        if key == "heading_deg" and not abs(value) <= 360:
            raise ValueError(f"{where}: heading_deg = {value:g} must lie in [-360, 360] deg")


def task_from_dict(doc: dict, where: str = "task", base: Path | None = None) -> Task:
    """A validated ``Task`` from a parsed TOML document; ``ValueError`` naming the key."""
    for key, value in doc.items():
        if key not in _TOP:
            raise ValueError(f"{where}: unknown key {key!r}; known keys: {', '.join(_TOP)}")
        if not _ok(_TOP[key], value):
            raise ValueError(f"{where}: {key} = {value!r} must be {_WORDS[_TOP[key]]}")
    for key in ("robot", "segments"):
        if key not in doc:
            raise ValueError(f"{where}: {key} is missing" + (" (a preset name or a robot file)" if key == "robot"
                                                             else " (how many gait segments to plan)"))
    name = doc["robot"]
    if name.lower().endswith(".toml") and base is not None and not Path(name).is_absolute():
        name = str(base / name)
    n = doc["segments"]
    if not 1 <= n <= MAX_SEGMENTS:
        raise ValueError(f"{where}: segments = {n} must be from 1 to {MAX_SEGMENTS}")
    transition = float(doc.get("transition_s", 1.0))
    if not 0 < transition <= 10:
        raise ValueError(f"{where}: transition_s = {transition:g} must lie in (0, 10] s")
    start = doc.get("start", {})
    _table(start, _START, f"{where}: [start]")
    raw = doc.get("waypoint", [])
    if not raw:
        raise ValueError(f"{where}: no [[waypoint]]; a task needs at least one (x_mm, y_mm)")
    if len(raw) > MAX_WAYPOINTS:
        raise ValueError(f"{where}: {len(raw)} waypoints; at most {MAX_WAYPOINTS}")
    points = []
    for i, w in enumerate(raw, 1):
        label = f"{where}: waypoint {i}"
        if not isinstance(w, dict):
            raise ValueError(f"{label} is not a table")
        _table(w, _WAYPOINT, label)
        for key in ("x_mm", "y_mm"):
            if key not in w:
                raise ValueError(f"{label}: {key} is missing")
        if "by_s" in w and not w["by_s"] > 0:
            raise ValueError(f"{label}: by_s = {w['by_s']:g} must be > 0 s")
        points.append(Waypoint(w["x_mm"] / 1e3, w["y_mm"] / 1e3,
                               None if "heading_deg" not in w else math.radians(w["heading_deg"]),
                               None if "by_s" not in w else float(w["by_s"])))
    limit = doc.get("max_segment_s")
    need = 2 * transition + MIN_EXTRA_S  # the last segment: its ramp in and the stop
    if limit is not None and not need < limit <= MAX_SEGMENT_S:
        raise ValueError(f"{where}: max_segment_s = {limit:g} must lie in ({need:g}, {MAX_SEGMENT_S:g}] s "
                         "(a segment's transitions plus half a second, up to the most)")
    preset = robots.resolve(name)
    if preset.kind != "serial":  # a fin robot: its hull swims (diffgait.finbody)
        from diffgait import finbody

        try:
            finbody.check_fin_robot(preset)
        except ValueError as e:
            raise ValueError(f"{where}: {e}") from None
    elif preset.chain is None:
        raise ValueError(f"{where}: robot {preset.name!r} has no serial body to swim (kind {preset.file_kind!r}); "
                         "plan needs a chain or a fin robot")
    elif preset.chain.widths is None or preset.chain.heights is None:
        raise ValueError(f"{where}: robot {preset.name!r} has no free-swimming serial body (its [chain] gives no "
                         "widths_mm and heights_mm): plan swims a head and links of stated widths and heights, "
                         "or a fin's hull")
    return Task(preset, int(n), tuple(points), transition,
                (start.get("x_mm", 0.0) / 1e3, start.get("y_mm", 0.0) / 1e3, math.radians(start.get("heading_deg", 0.0))),
                None if limit is None else float(limit), name)


def load_task(path) -> Task:
    """Read a TASK file (module doc); ``ValueError`` naming the bad key or waypoint."""
    from diffgait._io import read_toml

    doc, where = read_toml(path, "task")
    return task_from_dict(doc, where, Path(path).parent)


# ----------------------------------------------------------------------------- the space


@dataclasses.dataclass(frozen=True)
class Space:
    """The static side of a planning problem: bounds (SI), the grid, the waypoints in the run frame
    (the robot at the origin swimming toward +x), as plain floats and tuples."""

    segments: int
    transition: float
    bias_max: float
    frequency_range: tuple[float, float]
    duration_range: tuple[tuple[float, float], ...]
    dt: float
    steps: int
    length: float
    targets: tuple[tuple[float, float], ...]
    headings: tuple[float | None, ...]
    by: tuple[float | None, ...]


class RawPlan(NamedTuple):
    """Unconstrained values, (segments,) each (module doc)."""

    bias: jax.Array
    m: jax.Array
    frequency: jax.Array
    envelope: jax.Array
    duration: jax.Array


def _to_run_frame(task: Task, x, y):
    x0, y0, h0 = task.start
    c, s = math.cos(h0), math.sin(h0)
    dx, dy = x - x0, y - y0
    return c * dx + s * dy, -s * dx + c * dy


def _from_run_frame(task: Task, x, y):
    x0, y0, h0 = task.start
    c, s = math.cos(h0), math.sin(h0)
    return x0 + c * x - s * y, y0 + s * x + c * y


def space_for(task: Task) -> Space:
    """The bounds and the fixed grid of a task (module doc)."""
    from diffgait import chain, transient

    preset = task.preset
    L = float(preset.body_length)
    T = task.transition
    n = task.segments
    lo = [T * (1 + (i == n - 1)) + MIN_EXTRA_S for i in range(n)]  # the ramp in (from rest too), the stop
    targets = tuple(_to_run_frame(task, w.x, w.y) for w in task.waypoints)
    if task.max_segment is not None:
        hi = task.max_segment
    else:  # the path through the waypoints at a modest speed, shared by the segments
        legs = np.hypot(*np.diff(np.asarray([(0.0, 0.0)] + list(targets)), axis=0).T)
        total = max(float(np.sum(legs)) / (_ASSUMED_SPEED * L), max((w.by or 0.0) for w in task.waypoints))
        hi = min(MAX_SEGMENT_S, max(total / n, max(lo) + 1.0))
    hi = max(hi, max(lo) + 0.5)
    f_lo, f_hi = (float(v) for v in preset.frequency_range)
    dt = 1.0 / (transient.STEPS_PER_BEAT * f_hi)
    steps = int(math.ceil(n * hi / dt)) + 1
    limits = np.asarray(chain.preset_joint_limits(preset), dtype=float)
    f0, C0 = schedule.segment_series(preset, schedule.segment_params(preset, schedule.Segment(1.0, (("m", 1.0),))))
    peak, _ = schedule._own_peaks(f0, C0)
    bias_max = float(max(np.min(limits - peak), 0.1 * np.min(limits)))
    return Space(n, T, bias_max, (f_lo, f_hi), tuple((a, hi) for a in lo), dt, steps, L, targets,
                 tuple(None if w.heading is None else w.heading - task.start[2] for w in task.waypoints),
                 tuple(w.by for w in task.waypoints))


def physical(space: Space, raw: RawPlan) -> dict:
    """Bias rad, m, frequency Hz, envelope scale and duration s, (segments,) each (module doc)."""
    from diffgait.optimize import bounded

    lo = jnp.asarray([a for a, _ in space.duration_range])
    hi = jnp.asarray([b for _, b in space.duration_range])
    return {"bias": space.bias_max * jnp.tanh(raw.bias), "m": bounded(raw.m, *M_RANGE),
            "frequency": bounded(raw.frequency, *space.frequency_range),
            "envelope": bounded(raw.envelope, *ENVELOPE_RANGE),
            "duration": lo + (hi - lo) * jax.nn.sigmoid(raw.duration)}


def raw_from(space: Space, values: dict) -> RawPlan:
    """The raw point of physical values (eager; clipped just inside the bounds)."""
    from diffgait.optimize import unbounded

    def arr(v):
        return np.broadcast_to(np.asarray(v, dtype=float), (space.segments,))

    lo = np.asarray([a for a, _ in space.duration_range])
    hi = np.asarray([b for _, b in space.duration_range])
    p = np.clip((arr(values["duration"]) - lo) / (hi - lo), 1e-6, 1 - 1e-6)
    return RawPlan(jnp.asarray(np.arctanh(np.clip(arr(values["bias"]) / space.bias_max, -1 + 1e-6, 1 - 1e-6))),
                   jnp.asarray(unbounded(arr(values["m"]), *M_RANGE)),
                   jnp.asarray(unbounded(arr(values["frequency"]), *space.frequency_range)),
                   jnp.asarray(unbounded(arr(values["envelope"]), *ENVELOPE_RANGE)),
                   jnp.asarray(np.log(p) - np.log1p(-p)))


# ----------------------------------------------------------------------------- the table in JAX


def series(preset, frequency, m, bias, envelope_scale):
    """One segment's ``[c0, a_1..a_K, b_1..b_K]`` (J, 2K + 1) rad: ``schedule.segment_series`` in
    JAX (traceable in the four values; the segment's ``harmonics`` is 3, as a plan with ``m`` has)."""
    from diffgait import chain, sweep

    params = preset.gait_params(frequency=frequency, m=m, harmonics=3, bias=bias,
                                envelope=sweep.scale_envelope(preset.envelope, envelope_scale))
    frequency = jnp.asarray(frequency, dtype=float)
    t = jnp.arange(_SAMPLES, dtype=frequency.dtype) / (frequency * _SAMPLES)
    theta = chain.preset_angles(t, preset, params)  # (N, J)
    spec = jnp.fft.rfft(theta, axis=0) / _SAMPLES
    K = schedule.HARMONICS
    c0 = spec[0].real
    a = -2 * spec[1:K + 1].imag
    b = 2 * spec[1:K + 1].real
    return jnp.concatenate([c0[:, None], a.T, b.T], axis=1)


def _smoothstep(u):
    u = jnp.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u * u), 30 * u * u * (1 - u) ** 2, u**4 * (2.5 - 3 * u + u * u)


def joint_table(preset, values: dict, transition: float, dt: float, n: int):
    """``(q, qd, qdd)`` (n, J) rad, rad/s, rad/s^2 at ``t_i = i dt / 2`` (n odd, RK4 half steps)
    of the plan whose segments have ``values`` (``physical``), started from rest and stopped at
    rest over ``transition`` s: ``schedule.play``'s closed form, and the accelerations as
    ``transient.joint_table`` takes them (``np.gradient`` of the rates, second order at the ends).
    After the plan's end every joint rests."""
    f_seg = values["frequency"]
    C_seg = jax.vmap(lambda f, m, b, e: series(preset, f, m, b, e))(f_seg, values["m"], values["bias"],
                                                                    values["envelope"])  # (G, J, 2K+1)
    dur = values["duration"]
    G = dur.shape[0]
    starts = jnp.concatenate([jnp.zeros(1, dur.dtype), jnp.cumsum(dur)])
    T = float(transition)
    t = jnp.arange(n, dtype=dur.dtype) * (dt / 2)
    k = jnp.clip(jnp.sum(t[:, None] >= starts[None, 1:-1], axis=1), 0, G - 1)
    u = (t - starts[k]) / T
    s, ds, _ = _smoothstep(u)
    ds = ds / T
    f_prev = jnp.concatenate([f_seg[:1], f_seg[:-1]])  # segment 0 ramps from its own frequency
    f = f_prev[k] + (f_seg[k] - f_prev[k]) * s
    v = (starts[-1] - t) / T
    stopping = (k == G - 1) & (v < 1)
    r_, dr_, _ = _smoothstep(v)
    r, dr = jnp.where(stopping, r_, 1.0), jnp.where(stopping, -dr_ / T, 0.0)

    def integral(fp, fi, tau):
        _, _, S = _smoothstep(jnp.minimum(tau / T, 1.0))
        return fp * tau + (fi - fp) * (T * S + jnp.maximum(tau - T, 0.0))

    base = 2 * math.pi * jnp.concatenate([jnp.zeros(1, dur.dtype), jnp.cumsum(integral(f_prev, f_seg, dur))])
    psi = base[k] + 2 * math.pi * integral(f_prev[k], f_seg[k], t - starts[k])
    C_prev_seg = jnp.concatenate([jnp.zeros_like(C_seg[:1]), C_seg[:-1]])  # from rest
    Ck, Cp = C_seg[k], C_prev_seg[k]
    C = Cp + (Ck - Cp) * s[:, None, None]
    dC = (Ck - Cp) * ds[:, None, None]
    dC = dC * r[:, None, None] + C * dr[:, None, None]
    C = C * r[:, None, None]
    K = schedule.HARMONICS
    kk = jnp.arange(1, K + 1, dtype=dur.dtype)
    sin, cos = jnp.sin(psi[:, None] * kk), jnp.cos(psi[:, None] * kk)
    a, b = C[:, :, 1:K + 1], C[:, :, K + 1:]
    q = C[:, :, 0] + jnp.einsum("sjk,sk->sj", a, sin) + jnp.einsum("sjk,sk->sj", b, cos)
    dtheta = jnp.einsum("sjk,sk->sj", a, cos * kk) - jnp.einsum("sjk,sk->sj", b, sin * kk)
    qd = (dtheta * (2 * math.pi * f[:, None]) + dC[:, :, 0] + jnp.einsum("sjk,sk->sj", dC[:, :, 1:K + 1], sin)
          + jnp.einsum("sjk,sk->sj", dC[:, :, K + 1:], cos))
    h = dt / 2
    qdd = jnp.concatenate([(-3 * qd[:1] + 4 * qd[1:2] - qd[2:3]) / (2 * h), (qd[2:] - qd[:-2]) / (2 * h),
                           (3 * qd[-1:] - 4 * qd[-2:-1] + qd[-3:-2]) / (2 * h)])
    return q, qd, qdd


# ----------------------------------------------------------------------------- the loss


def _swim(preset, space: Space, values):
    """``(times (S + 1,), x, y, heading, q, qd)``: the run frame path of the plan (module doc)."""
    from diffgait import finbody, multibody

    q, qd, qdd = joint_table(preset, values, space.transition, space.dt, 2 * space.steps + 1)
    if preset.kind != "serial":  # a fin robot's hull, already in the run frame (the reference point)
        cols = finbody.ray_columns(preset)
        tr = finbody.transient(preset, q[:, cols], qd[:, cols], space.dt)
        return tr.times, tr.x, tr.y, tr.heading, q, qd
    tr = multibody.transient(multibody.preset_body(preset), q, qd, qdd, space.dt, fluid=multibody.preset_fluid(preset))
    com, heading = tr.com, tr.states.heading
    return tr.times, -(com[:, 0] - com[0, 0]), -(com[:, 1] - com[0, 1]), heading - heading[0], q, qd


def _at(times, values, t):
    """``values`` linearly interpolated at ``t`` (traced), on the uniform grid ``times``."""
    dt = times[1] - times[0]
    i = jnp.clip(jnp.floor(t / dt).astype(int), 0, times.shape[0] - 2)
    w = (t - times[i]) / dt  # piecewise linear: a kink at each grid instant, none between
    return values[i] * (1 - w) + values[i + 1] * w


def loss_terms(preset, space: Space, raw: RawPlan) -> dict:
    """``{"miss": (W,) squared misses / L^2, "heading": (W,), "limits": ()}`` (module doc)."""
    from diffgait import chain

    values = physical(space, raw)
    times, x, y, heading, q, qd = _swim(preset, space, values)
    end = jnp.sum(values["duration"])
    window = max(1, int(round(1.0 / (space.frequency_range[1] * space.dt))))
    kernel = jnp.ones(window) / window
    padded = jnp.concatenate([jnp.full(window - 1, heading[0]), heading])
    beat_heading = jnp.convolve(padded, kernel, mode="valid")
    L = space.length
    misses, headings = [], []
    x_end, y_end, h_end = _at(times, x, end), _at(times, y, end), _at(times, beat_heading, end)
    t_prev = jnp.zeros((), dtype=times.dtype)  # the waypoints in order: each after the one before
    for (wx, wy), want, by in zip(space.targets, space.headings, space.by):
        if by is not None:
            tq = jnp.minimum(by, end)
            d2 = ((_at(times, x, tq) - wx) ** 2 + (_at(times, y, tq) - wy) ** 2) / L**2
            h = _at(times, beat_heading, tq)
            t_prev = tq
        else:
            inside = times <= end
            d2s = jnp.where(inside, (x - wx) ** 2 + (y - wy) ** 2, (x_end - wx) ** 2 + (y_end - wy) ** 2) / L**2
            d2s = jnp.where(times >= t_prev, d2s, jnp.inf)
            i = jnp.argmin(d2s)
            d2 = d2s[i]
            h = jnp.where(inside[i], beat_heading[i], h_end)
            t_prev = jnp.where(inside[i], times[i], end)
        misses.append(d2)
        headings.append(0.0 * d2 if want is None else 2 * (1 - jnp.cos(h - want)))
    limits = jnp.asarray(chain.preset_joint_limits(preset), dtype=q.dtype)
    vmax = float(preset.speed_limit)
    over = jnp.sum(jax.nn.relu(jnp.abs(q) / (MARGIN * limits) - 1) ** 2) + jnp.sum(
        jax.nn.relu(jnp.abs(qd) / (MARGIN * vmax) - 1) ** 2)
    return {"miss": jnp.stack(misses), "heading": jnp.stack(headings), "limits": PENALTY * over * space.dt / 2}


def loss(preset, space: Space, raw: RawPlan):
    """The scalar loss (module doc)."""
    terms = loss_terms(preset, space, raw)
    return jnp.sum(terms["miss"]) + jnp.sum(terms["heading"]) + terms["limits"]


# ----------------------------------------------------------------------------- the optimiser


@dataclasses.dataclass(frozen=True)
class Miss:
    """A waypoint's verification: the wanted ``x``, ``y`` m (task frame), the robot's ``closest``
    point (x, y) m there at ``time`` s, ``miss`` m, its ``heading`` rad (beat mean) there and the
    heading wanted (or None)."""

    x: float
    y: float
    closest: tuple[float, float]
    time: float
    miss: float
    heading: float
    wanted: float | None

    def as_json(self) -> dict:
        doc = {"x_mm": 1e3 * self.x, "y_mm": 1e3 * self.y, "miss_mm": 1e3 * self.miss, "time_s": self.time,
               "closest_x_mm": 1e3 * self.closest[0], "closest_y_mm": 1e3 * self.closest[1],
               "heading_deg": math.degrees(self.heading)}
        if self.wanted is not None:
            doc["heading_wanted_deg"] = math.degrees(self.wanted)
        return doc


@dataclasses.dataclass(frozen=True)
class Result:
    """A planned task: the ``plan`` (``schedule.Plan``), its ``values`` (physical, per segment), the
    losses (``history`` per start and step, ``start_loss``/``final_loss`` of the chosen start),
    the multibody verification ``path`` and its ``misses`` (``Miss`` per waypoint, task frame),
    ``start_misses`` (the first start's initial plan, verified the same way)."""

    plan: schedule.Plan
    values: dict
    history: np.ndarray
    best_start: int
    path: object
    misses: tuple[Miss, ...]
    start_misses: tuple[Miss, ...]
    unreachable: tuple[int, ...]


def _initial(space: Space) -> dict:
    f_lo, f_hi = space.frequency_range
    return {"bias": 0.0, "m": 1.0, "frequency": math.sqrt(f_lo * f_hi), "envelope": 1.0,
            "duration": [0.5 * (a + b) for a, b in space.duration_range]}


def plan_values(task: Task, plan: schedule.Plan, where: str = "--from") -> dict:
    """The physical values (``physical``'s keys) of a plan to start from: one written by ``plan``
    (every segment names ``frequency_hz``, ``m``, ``envelope_scale`` and ``bias_deg``) for the
    task's robot, segment count and transitions; ``ValueError`` in one line otherwise."""
    if plan.preset.name != task.preset.name:
        raise ValueError(f"{where}: the plan is of robot {plan.preset.name!r}, the task's is {task.preset.name!r}")
    if len(plan.segments) != task.segments:
        raise ValueError(f"{where}: the plan has {len(plan.segments)} segment(s), the task plans {task.segments}")
    if plan.transition != task.transition:
        raise ValueError(f"{where}: the plan's transition_s = {plan.transition:g} s, the task's {task.transition:g} s")
    keys = ("frequency_hz", "m", "envelope_scale", "bias_deg")
    out = {k: [] for k in ("bias", "m", "frequency", "envelope", "duration")}
    for i, seg in enumerate(plan.segments, 1):
        gait = dict(seg.gait)
        missing = [k for k in keys if k not in gait or not isinstance(gait[k], (int, float))]
        if missing:
            raise ValueError(f"{where}: segment {i} gives no single {', '.join(missing)} (a plan written by "
                             "'diffgait plan' names all four in every segment)")
        out["frequency"].append(float(gait["frequency_hz"]))
        out["m"].append(float(gait["m"]))
        out["envelope"].append(float(gait["envelope_scale"]))
        out["bias"].append(math.radians(float(gait["bias_deg"])))
        out["duration"].append(float(seg.duration))
    return {k: np.asarray(v) for k, v in out.items()}


CHECKPOINT_STEPS = 25
"""``optimise`` hands its best plan so far to ``checkpoint`` every this many steps."""


def optimise(task: Task, *, steps: int = 200, starts: int = 2, seed: int = 0, learning_rate: float = 0.1,
             spread: float = 0.5, progress=None, initial: schedule.Plan | None = None,
             checkpoint=None) -> Result:
    """Plan the task (module doc): Adam from ``starts`` starts (``seed``), then round and verify.

    ``initial``: a plan to start from (``plan_values``; the first start is it, the others
    perturbations of it): a warm start that refines an earlier plan, or goes on with one an
    interrupted run kept (Adam's moments start afresh). ``checkpoint``: called with the best
    plan so far (``schedule.Plan``, rounded as the result is) every ``CHECKPOINT_STEPS`` steps
    and once at the end of each start, where a run stopped may go on from."""
    import optax

    if int(steps) != steps or steps < 0:
        raise ValueError(f"steps = {steps} must be a whole number >= 0")
    if int(starts) != starts or starts < 1:
        raise ValueError(f"starts = {starts} must be a whole number >= 1")
    preset = task.preset
    space = space_for(task)
    raw0 = raw_from(space, _initial(space) if initial is None else plan_values(task, initial))
    key = jax.random.PRNGKey(int(seed))
    points = [raw0]
    for i in range(1, starts):
        keys = jax.random.split(jax.random.fold_in(key, i), len(raw0))
        points.append(RawPlan(*(r + spread * jax.random.normal(k, r.shape, r.dtype) for r, k in zip(raw0, keys))))
    opt = optax.adam(learning_rate)
    value_and_grad = jax.value_and_grad(lambda r: loss(preset, space, r))

    @jax.jit
    def step(raw, state):
        value, grad = value_and_grad(raw)
        with jax.numpy_dtype_promotion("standard"):  # optax mixes int counts with float decays
            updates, state = opt.update(grad, state, raw)
        return optax.apply_updates(raw, updates), state, value

    history = np.full((starts, steps + 1), np.nan)
    best = []
    overall = (math.inf, None)  # the best of every start so far, for the checkpoints

    def save():
        if checkpoint is not None and overall[1] is not None:
            checkpoint(to_plan(task, {k: np.asarray(v, dtype=float) for k, v in physical(space, overall[1]).items()}))

    for j, raw in enumerate(points):
        with jax.numpy_dtype_promotion("standard"):
            state = opt.init(raw)
        best_raw, best_value = raw, math.inf
        for i in range(steps + 1):
            new, new_state, value = step(raw, state)
            value = float(value)
            history[j, i] = value
            if math.isfinite(value) and value < best_value:
                best_raw, best_value = raw, value
                if value < overall[0]:
                    overall = (value, raw)
            if progress is not None:
                progress(j, i, value)
            if i and i % CHECKPOINT_STEPS == 0:
                save()
            if i < steps:
                raw, state = new, new_state
        best.append((best_value, best_raw))
        save()
    j = int(np.argmin([b for b, _ in best]))
    values = {k: np.asarray(v, dtype=float) for k, v in physical(space, best[j][1]).items()}
    plan = to_plan(task, values)
    path, misses = verify(task, plan)
    _, start_misses = verify(task, to_plan(task, {k: np.asarray(v, dtype=float)
                                                  for k, v in physical(space, raw0).items()}))
    L = float(preset.body_length)
    unreachable = tuple(i for i, m in enumerate(misses) if m.miss > REACH * L)
    return Result(plan, values, history, j, path, misses, start_misses, unreachable)


def _segments(values, scale: float = 1.0):
    segs = []
    for i in range(len(values["duration"])):
        gait = (("frequency_hz", round(float(values["frequency"][i]), 4)), ("m", round(float(values["m"][i]), 4)),
                ("envelope_scale", round(float(values["envelope"][i]) * scale, 4)),
                ("bias_deg", round(math.degrees(float(values["bias"][i])) * scale, 3)))
        segs.append(schedule.Segment(math.ceil(float(values["duration"][i]) * 100 - 1e-9) / 100, gait,
                                     f"segment {i + 1}"))
    return tuple(segs)


def to_plan(task: Task, values: dict, rate: float = 50.0) -> schedule.Plan:
    """The ``schedule.Plan`` of physical values, rounded to user units (durations up to 0.01 s,
    frequency and m to 1e-4, bias to 1e-3 deg), within every servo limit (``schedule.play``): a
    rounded plan that breaks one has its envelope scales and biases shrunk by 5 % until it passes
    (``ValueError`` after 40 tries)."""
    scale = 1.0
    for _ in range(40):
        plan = schedule.Plan(task.preset, _segments(values, scale), task.transition, rate)
        try:
            schedule.play(plan)
            return plan
        except ValueError:
            scale *= 0.95
    schedule.play(plan)  # raises naming the segment
    return plan


def verify(task: Task, plan: schedule.Plan, engine: str = "multibody"):
    """``(transient.Path, misses)``: the plan swum by ``transient.run`` and each waypoint's miss
    (``Miss``, task frame): its closest approach over the run after the previous waypoint's
    instant (in order, as ``loss``), or its position at ``by_s``."""
    from diffgait import transient

    path = transient.run(plan, engine)
    table = schedule.play(plan, check=False)
    frequency_at, _ = transient._beats(table)
    out = []
    t_prev = 0.0  # in order: each waypoint's approach after the one before's
    for w in task.waypoints:
        wx, wy = _to_run_frame(task, w.x, w.y)
        if w.by is not None:
            t = min(w.by, float(path.times[-1]))
        else:
            d2 = np.where(path.times >= t_prev, (path.x - wx) ** 2 + (path.y - wy) ** 2, np.inf)
            t = float(path.times[int(np.argmin(d2))])
        t_prev = t
        px, py = float(np.interp(t, path.times, path.x)), float(np.interp(t, path.times, path.y))
        h = transient._beat_mean(path.times, path.heading, frequency_at, t)
        out.append(Miss(w.x, w.y, _from_run_frame(task, px, py), t, math.hypot(px - wx, py - wy),
                        h + task.start[2], w.heading))
    return path, tuple(out)


def plan_toml(plan: schedule.Plan, robot: str) -> str:
    """The plan as a schedule file (``schedule.load_plan`` reads it back); ``robot`` as written
    (a preset name, or a robot file's path relative to the plan)."""
    from diffgait.robots import _str, _toml_float

    lines = ["# planned by diffgait plan", f"robot = {_str(robot)}", f"transition_s = {_toml_float(repr(plan.transition))}",
             f"rate_hz = {_toml_float(repr(plan.rate))}"]
    for seg in plan.segments:
        lines += ["", "[[segment]]", f"name = {_str(seg.name)}", f"duration_s = {_toml_float(repr(seg.duration))}"]
        lines += [f"{k} = {_toml_float(repr(float(v)))}" for k, v in seg.gait]
    return "\n".join(lines) + "\n"
