"""Gait schedules: a plan of gait segments played one after another, with smooth transitions.

A plan (TOML, ``load_plan``) names a robot and a list of segments, each a duration and any gait
keys (the CLI's options, with units in the names)::

    robot = "knifefish8"        # a preset name or a robot file (relative to the plan)
    transition_s = 1.0          # every switch, and the start from rest and the stop
    rate_hz = 50                # servo table samples per second
    [[segment]]
    duration_s = 5
    frequency_hz = 1.0          # frequency_hz, wavelength_mm, m, harmonics, backward,
    [[segment]]                 # nodal_point_mm, envelope_scale, bias_deg, name
    duration_s = 3
    m = 1.8                     # or bias_deg = 5 (one value, or one per joint): docs/turning.md
    [[segment]]
    duration_s = 4
    backward = true

A segment's gait is the robot's default gait with its keys changed (not the previous
segment's): every segment means what it says on its own.

How the blend is done, and why. Every gait of every robot kind (rays, a chain, the manta) is
a periodic joint table, so each segment is reduced to the Fourier series of its joint angles
in the phase psi = 2 pi f t::

    theta_j(psi) = c_j0 + sum_{k=1..K} a_jk sin(k psi) + b_jk cos(k psi)

(K = ``HARMONICS`` terms, from ``chain.preset_angles`` sampled over one period: exact for the
paper-form ray gaits up to K harmonics, and for chains to the series' tail). The plan then
plays ``theta(t) = series(psi(t), C(t))`` with

* the phase integrated from the frequency, ``psi(t) = 2 pi int_0^t f``, so the phase is
  continuous whatever the frequency does (no jump when f changes);
* the frequency and the coefficients ramped from one segment's to the next over
  ``transition_s`` by the quintic smoothstep ``s(u) = 10u^3 - 15u^4 + 6u^5`` (u from 0 to 1),
  whose first and second derivatives vanish at both ends: angle, angular speed and angular
  acceleration are continuous at every switch, and each segment's own gait is played exactly
  once its transition is over;
* a start from rest (all coefficients zero) and a stop at rest, each over ``transition_s``.

A ramp was chosen over a CPG-style first-order convergence (Crespi and Ijspeert 2008): it
reaches the next gait exactly in a known time (a first-order system only approaches it), its
derivative is in closed form, so the servo limits are checked exactly at every sample of the
transitions too, and a plan is reproducible sample by sample. Blending coefficients, not
parameters, works for any change (direction, harmonic count, nodal point, robot kind): the
halfway point of a forward-to-backward switch is the standing wave in between.

Limits: every sample's angle against the joint's limit and its angular speed (exact,
``d theta/dt = d theta/d psi psi' + sum d theta/dC C'``) against the servo's. A plan that
cannot meet one is refused naming the joint and what is to blame: each segment's own gait is checked
first and named; a transition (or the stop) is named only when the segments on its ends pass.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from diffgait import robots

__all__ = ["HARMONICS", "Segment", "Plan", "load_plan", "plan_from_dict", "Table", "play", "segment_series",
           "smoothstep", "GAIT_KEYS"]

HARMONICS = 16
_SAMPLES = 64  # per period, for the series (>= 2 HARMONICS + 1)
_CHUNK = 8192
MAX_DURATION_S = 24 * 3600.0
MAX_SAMPLES = 1_000_000
GAIT_KEYS = {"frequency_hz": "num", "wavelength_mm": "num", "m": "num", "harmonics": "int", "backward": "bool",
             "nodal_point_mm": "num", "envelope_scale": "num", "bias_deg": "nums", "name": "str"}
_PLAN_KEYS = {"robot": "str", "transition_s": "num", "rate_hz": "num", "from_rest": "bool", "to_rest": "bool",
              "segment": "list"}


@dataclasses.dataclass(frozen=True)
class Segment:
    """One segment: its duration (s) and the gait keys it changes (user units)."""

    duration: float
    gait: tuple[tuple[str, object], ...] = ()
    name: str = ""


@dataclasses.dataclass(frozen=True)
class Plan:
    preset: robots.Preset
    segments: tuple[Segment, ...]
    transition: float = 1.0
    rate: float = 50.0
    from_rest: bool = True
    to_rest: bool = True

    @property
    def duration(self) -> float:
        return float(sum(s.duration for s in self.segments))


_KIND_WORDS = {"num": "a finite number", "int": "a whole number", "bool": "true or false", "str": "a string",
               "list": "a list of [[segment]] tables", "nums": "a finite number or a list of them (one per joint)"}


def _type_ok(kind, v):
    if kind == "num":
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    if kind == "int":
        return isinstance(v, int) and not isinstance(v, bool)
    if kind == "nums":
        return _type_ok("num", v) or (isinstance(v, list) and len(v) > 0 and all(_type_ok("num", x) for x in v))
    return {"bool": bool, "str": str, "list": list}[kind] is type(v)


def plan_from_dict(doc: dict, where: str = "plan", base: Path | None = None) -> Plan:
    """A validated ``Plan`` from a parsed TOML document (module doc)."""
    for key, value in doc.items():
        if key not in _PLAN_KEYS:
            raise ValueError(f"{where}: unknown key {key!r}; known keys: {', '.join(_PLAN_KEYS)}")
        if not _type_ok(_PLAN_KEYS[key], value):
            raise ValueError(f"{where}: {key} = {value!r} must be {_KIND_WORDS[_PLAN_KEYS[key]]}")
    if "robot" not in doc:
        raise ValueError(f"{where}: robot is missing (a preset name or a robot file)")
    name = doc["robot"]
    if name.lower().endswith(".toml") and base is not None and not Path(name).is_absolute():
        name = str(base / name)
    preset = robots.resolve(name)
    transition = float(doc.get("transition_s", 1.0))
    rate = float(doc.get("rate_hz", 50.0))
    if not 0 <= transition <= MAX_DURATION_S:
        raise ValueError(f"{where}: transition_s = {transition:g} must lie in [0, {MAX_DURATION_S:g}] s")
    if not 0 < rate <= 10_000:
        raise ValueError(f"{where}: rate_hz = {rate:g} must lie in (0, 10000] Hz")
    raw = doc.get("segment", [])
    if not raw:
        raise ValueError(f"{where}: no [[segment]]; a plan needs at least one")
    segments = []
    for i, seg in enumerate(raw, 1):
        if not isinstance(seg, dict):
            raise ValueError(f"{where}: segment {i} is not a table")
        label = f"{where}: segment {i}" + (f" ({seg['name']})" if isinstance(seg.get("name"), str) else "")
        if "duration_s" not in seg:
            raise ValueError(f"{label}: duration_s is missing")
        d = seg["duration_s"]
        if not _type_ok("num", d) or not 0 < d <= MAX_DURATION_S:
            raise ValueError(f"{label}: duration_s = {d!r} must be a number in (0, {MAX_DURATION_S:g}] s")
        gait = []
        for key, value in seg.items():
            if key == "duration_s":
                continue
            if key not in GAIT_KEYS:
                raise ValueError(f"{label}: unknown gait key {key!r}; known: duration_s, {', '.join(GAIT_KEYS)}")
            if not _type_ok(GAIT_KEYS[key], value):
                raise ValueError(f"{label}: {key} = {value!r} must be {_KIND_WORDS[GAIT_KEYS[key]]}")
            if key != "name":
                gait.append((key, value))
        segments.append(Segment(float(d), tuple(gait), seg.get("name", f"segment {i}")))
    plan = Plan(preset, tuple(segments), transition, rate, bool(doc.get("from_rest", True)),
                bool(doc.get("to_rest", True)))
    n = round(plan.duration * rate)
    if n < 2:
        raise ValueError(f"{where}: {plan.duration:g} s at rate_hz = {rate:g} is {n:g} sample(s); at least 2 "
                         f"(rate_hz >= {2 / plan.duration:g} for this plan)")
    if n > MAX_SAMPLES:
        raise ValueError(f"{where}: {plan.duration:g} s at {rate:g} Hz is {n:g} samples; at most {MAX_SAMPLES:g} "
                         "(lower rate_hz or split the plan)")
    for i, seg in enumerate(plan.segments):
        need = transition * ((i > 0 or plan.from_rest) + (i == len(plan.segments) - 1 and plan.to_rest))
        if seg.duration < need - 1e-12:
            raise ValueError(f"{where}: {seg.name} lasts {seg.duration:g} s, shorter than its transition(s) "
                             f"({need:g} s); lengthen it or shorten transition_s")
    return plan


def load_plan(path) -> Plan:
    """Read a plan file (module doc); ``ValueError`` naming the bad key or segment."""
    from diffgait._io import read_toml

    doc, where = read_toml(path, "plan")
    return plan_from_dict(doc, where, Path(path).parent)


# ----------------------------------------------------------------------------- series


def segment_params(preset, seg: Segment):
    """The segment's ``GaitParams`` (SI): the robot's default gait with the segment's keys."""
    from diffgait import sweep

    g = dict(seg.gait)
    m = g.get("m")
    harmonics = g.get("harmonics")
    if harmonics is not None and m is None:
        m = 1.0
    if m is not None and harmonics is None:
        harmonics = 3
    if harmonics is not None and not 1 <= harmonics <= HARMONICS:
        raise ValueError(f"harmonics = {harmonics} must be from 1 to {HARMONICS}")  # play() names the segment
    for key in ("frequency_hz", "wavelength_mm", "envelope_scale"):
        if key in g and not g[key] > 0:
            raise ValueError(f"{key} = {g[key]:g} must be > 0")
    env = None
    if "envelope_scale" in g:
        env = sweep.scale_envelope(preset.envelope, float(g["envelope_scale"]))
    params = preset.gait_params(
        frequency=g.get("frequency_hz"), wavelength=None if "wavelength_mm" not in g else g["wavelength_mm"] / 1e3,
        m=m, harmonics=harmonics, backward=bool(g.get("backward", False)), envelope=env,
        nodal_point=None if "nodal_point_mm" not in g else g["nodal_point_mm"] / 1e3,
        bias=None if "bias_deg" not in g else (tuple(math.radians(v) for v in g["bias_deg"])
                                               if isinstance(g["bias_deg"], list) else math.radians(g["bias_deg"])),
        labels={"wavelength": ("wavelength_mm =", 1e3, ""), "frequency": ("frequency_hz =", 1.0, ""),
                "bias": ("bias_deg =", 180 / math.pi, "")})
    return params


def segment_series(preset, params, angle: str = "paper"):
    """``(frequency Hz, coefficients (J, 2K + 1))`` of a gait's joint table in its phase:
    ``[c0, a_1..a_K, b_1..b_K]`` per joint (module doc), rad."""
    import jax.numpy as jnp

    from diffgait import chain, gaits

    if preset.ray_positions:
        gaits.check_gait(preset.rays(), params, angle)
    f = float(params.frequency)
    t = chain.cycle_times(f, _SAMPLES)
    theta = np.asarray(chain.preset_angles(jnp.asarray(t), preset, params, angle), dtype=float)  # (N, J)
    spec = np.fft.rfft(theta, axis=0) / _SAMPLES
    k = np.arange(1, HARMONICS + 1)
    c0 = spec[0].real
    a = -2 * spec[k].imag  # theta = c0 + sum a sin + b cos
    b = 2 * spec[k].real
    return f, np.concatenate([c0[:, None], a.T, b.T], axis=1)


def smoothstep(u):
    """Quintic ramp ``10u^3 - 15u^4 + 6u^5`` on [0, 1] and its derivative and integral."""
    u = np.clip(u, 0.0, 1.0)
    s = u**3 * (10 - 15 * u + 6 * u * u)
    ds = 30 * u * u * (1 - u) ** 2
    S = u**4 * (2.5 - 3 * u + u * u)  # int_0^u s
    return s, ds, S


@dataclasses.dataclass(frozen=True)
class Table:
    """A played plan: times (S,) s, joint names, angles and speeds (S, J) rad, rad/s, the segment
    each sample belongs to (S,), and what was checked per segment and transition."""

    time_s: np.ndarray
    joints: list
    angles: np.ndarray
    speeds: np.ndarray
    segment: np.ndarray
    phase: np.ndarray
    frequency: np.ndarray
    report: list


def play(plan: Plan, *, angle: str = "paper", check: bool = True) -> Table:
    """The plan's joint table at ``plan.rate`` (module doc); ``ValueError`` naming the first
    segment or transition where a joint exceeds its angle or speed limit (``check``)."""
    from diffgait import chain

    preset = plan.preset
    series = []
    for seg in plan.segments:
        try:
            series.append(segment_series(preset, segment_params(preset, seg), angle))
        except ValueError as e:
            raise ValueError(f"{seg.name}: {e}") from None
    J = series[0][1].shape[0]
    zero = np.zeros_like(series[0][1])
    # knots: (start time, f, C) at which each ramp begins, and the ramp lengths
    n = int(round(plan.duration * plan.rate))
    t = np.arange(n) / plan.rate
    starts = np.concatenate([[0.0], np.cumsum([s.duration for s in plan.segments])])
    k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(plan.segments) - 1)
    f_seg = np.asarray([f for f, _ in series])
    C_seg = np.stack([c for _, c in series])  # (segments, J, 2K+1)
    T = plan.transition
    # per sample: the segment k, the ramp into it (progress u, smoothstep s), the stop ramp r
    u = (t - starts[k]) / T if T > 0 else np.ones_like(t)
    s, ds, _ = smoothstep(u)
    ds = ds / T if T > 0 else np.zeros_like(ds)
    f_prev = np.where(k > 0, f_seg[np.maximum(k - 1, 0)], f_seg[0])
    f = f_prev + (f_seg[k] - f_prev) * s
    stopping = np.zeros(n, bool)
    r, dr = np.ones(n), np.zeros(n)
    if plan.to_rest and T > 0:
        v = (starts[-1] - t) / T
        stopping = (k == len(plan.segments) - 1) & (v < 1)
        r_, dr_, _ = smoothstep(v)
        r, dr = np.where(stopping, r_, 1.0), np.where(stopping, -dr_ / T, 0.0)
    psi = _phase(plan, starts, f_seg, k, t)
    K = HARMONICS
    kk = np.arange(1, K + 1)
    angles, speeds = np.zeros((n, J)), np.zeros((n, J))
    for lo in range(0, n, _CHUNK):  # C is (samples, J, 2K + 1): in chunks, so long plans stay small
        sl = slice(lo, min(n, lo + _CHUNK))
        kc = k[sl]
        first = (kc == 0)[:, None, None]
        C_prev = np.where(first, zero if plan.from_rest else C_seg[0], C_seg[np.maximum(kc - 1, 0)])
        C = C_prev + (C_seg[kc] - C_prev) * s[sl, None, None]
        dC = (C_seg[kc] - C_prev) * ds[sl, None, None]
        dC = dC * r[sl, None, None] + C * dr[sl, None, None]  # the stop ramp (r = 1, dr = 0 elsewhere)
        C = C * r[sl, None, None]
        sin, cos = np.sin(psi[sl, None] * kk), np.cos(psi[sl, None] * kk)  # (S, K)
        a, b = C[:, :, 1:K + 1], C[:, :, K + 1:]
        angles[sl] = C[:, :, 0] + np.einsum("sjk,sk->sj", a, sin) + np.einsum("sjk,sk->sj", b, cos)
        dtheta_dpsi = np.einsum("sjk,sk->sj", a, cos * kk) - np.einsum("sjk,sk->sj", b, sin * kk)
        speeds[sl] = (dtheta_dpsi * (2 * math.pi * f[sl, None]) + dC[:, :, 0]
                      + np.einsum("sjk,sk->sj", dC[:, :, 1:K + 1], sin) + np.einsum("sjk,sk->sj", dC[:, :, K + 1:], cos))
    joints = chain.preset_joint_names(preset)
    limits = np.asarray(chain.preset_joint_limits(preset))
    if check:  # each segment's own gait first: a transition is blamed only when the gaits on its ends pass
        for seg, (fi, Ci) in zip(plan.segments, series):
            pa, pv = _own_peaks(fi, Ci)
            _check_part(seg.name, pa, pv, limits, preset.speed_limit, joints,
                        "lower that segment's frequency or envelope (a longer transition_s cannot help)",
                        bias=dict(seg.gait).get("bias_deg"))
    report = []
    for i, seg in enumerate(plan.segments):
        sel = k == i
        ramp = sel & (u < 1)
        stop = sel & stopping & ~ramp
        for part, mask in ((f"the transition into {seg.name}", ramp), (f"the stop at the end of {seg.name}", stop),
                           (seg.name, sel & ~ramp & ~stop)):
            if not mask.any():
                continue
            pa = np.max(np.abs(angles[mask]), axis=0)
            pv = np.max(np.abs(speeds[mask]), axis=0)
            report.append({"part": part, "peak_deg": np.degrees(pa).tolist(), "peak_deg_s": np.degrees(pv).tolist()})
            if check:
                _check_part(part, pa, pv, limits, preset.speed_limit, joints,
                            "lower the frequency or the envelope, or lengthen transition_s")
    return Table(t, joints, angles, speeds, k, psi, f, report)


def _own_peaks(frequency, C, samples: int = 16 * HARMONICS):
    """Peak |angle| (rad) and |speed| (rad/s) per joint of one segment's own gait, over a period
    (its series ``C`` (J, 2K + 1) at ``frequency`` Hz, ``segment_series``)."""
    K = HARMONICS
    psi = 2 * math.pi * np.arange(samples) / samples
    kk = np.arange(1, K + 1)
    sin, cos = np.sin(psi[:, None] * kk), np.cos(psi[:, None] * kk)  # (S, K)
    a, b = C[:, 1:K + 1], C[:, K + 1:]
    theta = C[:, 0] + sin @ a.T + cos @ b.T
    speed = 2 * math.pi * frequency * ((cos * kk) @ a.T - (sin * kk) @ b.T)
    return np.max(np.abs(theta), axis=0), np.max(np.abs(speed), axis=0)


def _check_part(part, pa, pv, limits, speed_limit, joints, advice, bias=None):
    """``ValueError`` naming ``part`` and the joint when a peak angle or speed is over its limit
    (and the segment's ``bias_deg``, deg, when it has one: the offset plus the wave)."""
    if np.any(pa > limits * (1 + 1e-9)):
        j = int(np.argmax(pa / limits))
        if bias is not None:
            b = float(np.broadcast_to(np.asarray(bias, dtype=float), limits.shape)[j])
            raise ValueError(f"{part}: bias_deg = {b:g} with the wave reaches {np.degrees(pa[j]):.4g} deg at joint "
                             f"{joints[j]}, over its {np.degrees(limits[j]):.4g} deg limit; lower that segment's "
                             "bias_deg or envelope")
        raise ValueError(f"{part}: joint {joints[j]} reaches {np.degrees(pa[j]):.4g} deg, over its "
                         f"{np.degrees(limits[j]):.4g} deg limit; lower that segment's envelope")
    if np.any(pv > speed_limit * (1 + 1e-9)):
        j = int(np.argmax(pv))
        raise ValueError(f"{part}: joint {joints[j]} turns at {np.degrees(pv[j]):.4g} deg/s, over the "
                         f"servos' {np.degrees(speed_limit):.4g} deg/s; {advice}")


def _phase(plan, starts, f_seg, k, t):
    """``psi(t) = 2 pi int_0^t f`` for the piecewise quintic frequency ramps, in closed form."""
    T = plan.transition
    psi = np.zeros(t.size)
    base = 0.0

    def integral(fp, fi, tau):
        if T <= 0:
            return fi * tau
        _, _, S = smoothstep(np.minimum(tau / T, 1.0))
        return fp * tau + (fi - fp) * (T * S + np.maximum(tau - T, 0.0))

    for i, seg in enumerate(plan.segments):
        fp = f_seg[i - 1] if i > 0 else f_seg[0]
        sel = k == i
        psi[sel] = base + 2 * math.pi * integral(fp, f_seg[i], t[sel] - starts[i])
        base += 2 * math.pi * float(integral(fp, f_seg[i], np.asarray(seg.duration)))
    return psi
