"""A gait command map for the robot's firmware: for each (speed, heading rate) command on a grid,
a gait within every servo limit that swims it (the nearest, the least power among the nearly as
near), and the joint drive that plays it.

Real robots switch gaits on board from speed and turn commands (Crespi and Ijspeert 2008). The
map is what such a robot carries; ``to_c_header`` writes it with a small gait generator in C.

The gait family: a table of candidates, one row per gait, columns ``FAMILY`` (SI):

* ``frequency`` (Hz): ``FREQUENCIES`` levels spaced geometrically over the robot's
  ``frequency_range``;
* ``envelope_scale``: a multiplier of the robot file's envelope, ``SCALES``;
* ``m``: the non-harmonic shape parameter (eq 5, ``HARMONICS`` terms of eq 11), ``M_LEVELS``,
  symmetric in log m (the mirror pair m, 1/m turns opposite ways);
* ``bias`` (rad): ``GaitParams.bias``, one offset of every joint angle, the mean bend of a
  rudder (Yu, Tan, Wang and Chen 2004; a positive bend turns the body clockwise,
  ``diffgait.multibody``), ``BIAS_LEVELS_DEG`` on a serial robot; on a fin robot one offset of
  every ray (and of the manta's chain), ``FIN_BIAS_LEVELS_DEG``: a ray offset turns the free hull
  (measured in ``diffgait.finbody`` at m = 1, 1 Hz on knifefish8 and 0.5 Hz on the manta: 10 deg
  turns knifefish8 at -0.021 rad/s, a fifth of m = 2's -0.110, and the manta at +0.085 rad/s,
  more than m = 2's +0.077; -10 deg the opposite way at the same speed).

The rest of the wave is the robot file's (wavelength, direction).

Each candidate is evaluated once, vmapped and compiled once per robot (``evaluate``): a serial
robot in the free-swimming multibody model (``multibody.swim``: speed, heading rate, the
servos' mean mechanical power, the peak joint torques, ``ok``), a fin robot in the free-swimming
hull of ``diffgait.finbody`` (``finbody.swim_gait``: speed, heading rate, the actuators' mean
power, ``ok``, and the Floquet ``multiplier`` of the periodic state, kept in the map). The
periodic state of a fin may be unstable (multiplier above 1: knifefish8's straight swimming,
``diffgait.finbody``, "Stability"); Newton finds it all the same, but the hull never stays on
it: swum from rest it drifts off within some beats, often into the opposite turn (measured on
knifefish8: m = 2 at 1 Hz, whose periodic state turns right at -0.11 rad/s, swims left at
+0.10 rad/s over beats 6 to 10). Such a gait's speed and heading rate in the map are therefore
what it does as swum (``finbody.as_swum``: the mean over beats 6 to 10 of a run from rest,
averaged over two starts half a beat apart, so mirror pairs stay exact mirrors), the time scale
on which ``diffgait.follow`` holds a gait; its power is the periodic state's. The map says how
many in ``note``. A candidate is
kept when the solve converged and every servo margin (angle, angular speed, a ray's reach, the
stall torque where the model predicts a torque; ``losses.constraint_margins`` on the angles the
drive plays) keeps ``HEADROOM`` of its limit to spare (``RATE_RESERVE`` of the servos' speed, for
the blends), and it swims forward.

The grid and the choice (documented choices): the speeds are ``n_speeds`` points evenly from the
slowest to the fastest kept candidate; the heading rates ``n_turns`` points evenly over
``[-R, R]``, R the largest turning rate of a kept candidate (one column: heading rate 0). Each
command is a cell of half a grid step either side (``tolerance``; one point on an axis: half the
range, and ``STRAIGHT_TOLERANCE`` of R for a single heading-rate column, so a map with one
column holds straight-swimming gaits; a map whose gaits all swim one speed, or none turns
faster than ``MIN_TURN``, is refused more than one point on that axis). A kept candidate's distance from a command is
``max(|du| / tol_u, |dr| / tol_r)`` (the cell: distance <= 1). The cell's gait is the nearest kept
candidate in the cell, or of those within ``MATCH`` of being as near, the least power: the least
power alone would take the cell's slow edge, up to half a grid step short of the command.
A cell no kept candidate lies in is not reachable (``reachable``) and
holds the gait of the nearest reachable cell (in grid steps), so a firmware lookup always finds
a gait and can flag the substitution. ``speed_range`` is the reachable boundary: for each
heading rate column, the slowest and fastest kept candidate in it.

A command outside the map is clamped (``lookup``; the C generator's lookup does the same and
sets a flag).

Stable maps (``stable=True``, ``diffgait command-map --stable``; a fin robot). A cell whose gait
swims an unstable periodic state holds its command for a few beats at best: the hull drifts off
it. On knifefish8 it drifts into a spin (about 0.27 rad/s either way) that no gait of the family
at its cruising frequencies undoes (measured: the sharpest opposite cell, ray offset -10 deg,
slows a left spin of 0.29 rad/s to 0.27 and holds it there; a stable gait, 2 Hz at half the
envelope, ends it within 10 s). Its stable gaits are those at half the envelope (multipliers
0.88 to 0.99 at every frequency: the multiplier is a beat map's, independent of the frequency),
which turn it at most 0.11 rad/s (a turning circle of about 3.7 body lengths). ``stable``
keeps only the candidates whose periodic state is stable (multiplier below 1), so every cell
swims what it commands; ``stable_turns`` says whether they turn both ways.

The generator (``to_c_header``): ``theta_j = mean_j + sum_k A_jk sin(k psi + phi_jk)`` with a
phase accumulator ``psi += 2 pi f dt`` (wrapped), so a change of frequency never jumps the angle,
and a first-order blend (``alpha = 1 - exp(-dt / tau)`` a tick) of the frequency and the
frequency-weighted sine and cosine parts ``f mean``, ``f A cos(phi)``, ``f A sin(phi)`` toward the
commanded cell's. The weighting makes a blend's angle, at every phase, a convex combination of the
two gaits' angles, and its phase-driven joint rate the same of their rates, so what a blend can
add to the servos' speed is its own rate of change, of order change / tau: ``blend_peak_rate``
takes it exactly, ``blend_time`` picks the shortest ``tau`` that keeps the servos' speed (the
kept gaits leave ``RATE_RESERVE`` of it for this). Torques during a blend are not predicted
(the multibody model's solve is periodic).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import numpy as np

__all__ = ["FAMILY", "FREQUENCIES", "SCALES", "M_LEVELS", "BIAS_LEVELS_DEG", "FIN_BIAS_LEVELS_DEG", "HARMONICS",
           "HEADROOM", "RATE_RESERVE", "MAX_GRID", "MATCH", "STRAIGHT_TOLERANCE", "MIN_TURN", "SAMPLES", "BLEND_STEPS",
           "MAX_BLEND_GAITS", "BLEND_LADDER_S", "Evaluated", "CommandMap", "Lookup", "candidate_table", "evaluate",
           "command_map", "stable_turns", "lookup", "blend_peak_rate", "blend_time", "drive_angles", "to_json", "to_c_header"]

FAMILY = ("frequency", "envelope_scale", "m", "bias")
"""Columns of a candidate table (Hz, a multiplier, dimensionless, rad)."""
FREQUENCIES = 6
"""Frequency levels of the default family (geometric over the robot's ``frequency_range``)."""
SCALES = (0.5, 0.75, 1.0, 1.25, 1.5)
"""Envelope scales of the default family."""
M_LEVELS = (0.5, 2 ** -0.5, 1.0, 2 ** 0.5, 2.0)
"""m levels of the default family (symmetric in log m, inside ``nonharmonic.M_RANGE``)."""
BIAS_LEVELS_DEG = (-20.0, -10.0, 0.0, 10.0, 20.0)
"""Joint-angle offsets of the default family on a serial robot, deg."""
FIN_BIAS_LEVELS_DEG = (-10.0, 0.0, 10.0)
"""Ray-angle offsets of the default family on a fin robot, deg (the module doc's measurement;
fewer levels than a chain's: each fin candidate costs two periodic solves of the hull)."""
HARMONICS = 3
"""Terms of eq (11) every candidate plays (the command line's default with --m)."""
HEADROOM = 0.01
"""A kept candidate keeps this fraction of every servo limit to spare (the maxima are taken on
``SAMPLES`` instants of a period; ``design.HEADROOM``)."""
RATE_RESERVE = 0.1
"""A kept candidate keeps this fraction of the servos' speed to spare, for the blends between
cells (``blend_peak_rate``: what a blend adds to the gaits' own rates is of order change / tau)."""
MAX_GRID = 64
"""Most points on either axis of the command grid."""
MATCH = 0.25
"""A cell's gait is the least-power one of those within ``MATCH`` (a fraction of the cell's half
width) of being as near the command as the nearest (module doc)."""
STRAIGHT_TOLERANCE = 0.05
"""With one heading-rate column, the cell holds gaits turning at most this fraction of the
largest turning rate (straight swimming), or as little as the straightest kept gait turns, or
``MIN_TURN``."""
MIN_TURN = 1e-6
"""rad/s: a map with several heading-rate columns needs a kept gait turning faster (below it the
heading rate is the model's round-off, which a map must not rank)."""
SAMPLES = 64
"""Instants per period for the servo margins and a fin's harmonics (FFT)."""


@dataclasses.dataclass(frozen=True)
class Evaluated:
    """Candidates and what the model predicts for each. ``table`` (K, 4) in ``FAMILY`` order (SI);
    ``speed`` m/s, ``heading_rate`` rad/s (counter-clockwise seen from above, left, positive),
    ``power`` W, ``margin`` the worst servo margin as a fraction of its limit, ``ok``
    the solve converged, all (K,); ``mean`` (K, J), ``amplitude``, ``phase`` (K, J, H): the joint
    drive ``theta_j = mean_j + sum_k A_jk sin(k 2 pi f t + phi_jk)``, rad; ``rate_margin`` (K,) the
    servos' speed margin alone, a fraction of it; ``multiplier`` (K,) the largest Floquet
    multiplier's modulus of a fin's periodic state (``FinSwim.multiplier``; above 1: unstable),
    NaN on a serial robot (the multibody model does not report one)."""

    table: np.ndarray
    speed: np.ndarray
    heading_rate: np.ndarray
    power: np.ndarray
    margin: np.ndarray
    ok: np.ndarray
    mean: np.ndarray
    amplitude: np.ndarray
    phase: np.ndarray
    rate_margin: np.ndarray
    multiplier: np.ndarray

    @property
    def kept(self) -> np.ndarray:
        """(K,) bool: converged, within every servo limit with ``HEADROOM`` (the servos' speed with
        ``RATE_RESERVE``), swimming forward."""
        with np.errstate(invalid="ignore"):
            return (self.ok & (self.margin >= HEADROOM) & (self.rate_margin >= RATE_RESERVE)
                    & np.isfinite(self.speed) & (self.speed > 0)
                    & np.isfinite(self.power) & np.isfinite(self.heading_rate))


@dataclasses.dataclass(frozen=True)
class CommandMap:
    """The map (module doc). Commands: ``speeds`` (N,) m/s, ``heading_rates`` (M,) rad/s;
    ``tolerance`` (speed m/s, heading rate rad/s): a cell's half width. Per cell (N, M):
    ``reachable`` bool, ``plays`` (N, M, 2) the reachable cell whose gait it plays (itself where
    reachable), ``choice`` the candidate index, ``gait`` (N, M, 4) its ``FAMILY`` row,
    ``power`` W, ``speed`` and ``heading_rate`` the model's prediction for it, ``margin`` its
    worst servo margin (a fraction of the limit); ``mean`` (N, M, J), ``amplitude``, ``phase``
    (N, M, J, H) its joint drive, rad. ``speed_range`` (M, 2) m/s: the reachable boundary
    (NaN where a column reaches nothing). ``joints`` the joint names, ``limits`` (J,) rad,
    ``speed_limit`` rad/s; ``model`` "multibody" or "fin"; ``note``: what the map leaves out or
    warns of; ``multiplier`` (N, M) the cells' Floquet multipliers on a fin robot (``Evaluated``;
    None where the model reports none)."""

    robot: str
    source: str
    model: str
    joints: tuple[str, ...]
    limits: np.ndarray
    speed_limit: float
    wavelength: float
    backward: bool
    speeds: np.ndarray
    heading_rates: np.ndarray
    tolerance: tuple[float, float]
    reachable: np.ndarray
    plays: np.ndarray
    choice: np.ndarray
    gait: np.ndarray
    power: np.ndarray
    speed: np.ndarray
    heading_rate: np.ndarray
    margin: np.ndarray
    mean: np.ndarray
    amplitude: np.ndarray
    phase: np.ndarray
    speed_range: np.ndarray
    candidates: int
    kept: int
    note: str = ""
    multiplier: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return (len(self.speeds), len(self.heading_rates))


class Lookup(NamedTuple):
    """The cell for a command: ``index`` (i, j), ``clamped`` (the command was outside the map, or
    its cell not reachable: the gait is the nearest reachable one's), ``message`` saying why ("")."""

    index: tuple[int, int]
    clamped: bool
    message: str


def _model(preset) -> str:
    if preset.kind == "serial":
        if preset.chain is None or preset.chain.widths is None or preset.chain.heights is None:
            raise ValueError(f"robot {preset.name!r} has no free-swimming body: give its [chain] head_length_mm, "
                             "widths_mm and heights_mm for the multibody model, which the command map needs")
        return "multibody"
    return "fin"


def candidate_table(preset, frequencies=None, scales=None, m_levels=None, bias_deg=None) -> np.ndarray:
    """The family's candidates (module doc): (K, 4) in ``FAMILY`` order, SI. ``frequencies``: a
    count of levels over the robot's ``frequency_range`` or the levels (Hz); ``bias_deg``: the
    offsets (deg); each None: the module's default (``FREQUENCIES``, ``SCALES``, ``M_LEVELS``,
    ``BIAS_LEVELS_DEG`` on a serial robot, ``FIN_BIAS_LEVELS_DEG`` on a fin)."""
    from diffgait import nonharmonic

    frequencies = FREQUENCIES if frequencies is None else frequencies
    scales = SCALES if scales is None else scales
    m_levels = M_LEVELS if m_levels is None else m_levels

    f0, f1 = preset.frequency_range
    if np.ndim(frequencies) == 0:
        k = int(frequencies)
        if k != frequencies or k < 1:
            raise ValueError(f"frequency levels {frequencies} must be a whole number >= 1")
        freqs = np.array([math.sqrt(f0 * f1)]) if k == 1 else f0 * (f1 / f0) ** np.linspace(0, 1, k)
    else:
        freqs = np.asarray(frequencies, float)
    if bias_deg is None:
        bias_deg = BIAS_LEVELS_DEG if _model(preset) == "multibody" else FIN_BIAS_LEVELS_DEG
    scales, m_levels, bias = (np.asarray(v, float).ravel() for v in (scales, m_levels, bias_deg))
    for name, v, ok in (("frequency", freqs, (freqs >= f0 * (1 - 1e-12)) & (freqs <= f1 * (1 + 1e-12))),
                        ("envelope scale", scales, (scales > 0) & (scales <= 10)),
                        ("m", m_levels, (m_levels >= nonharmonic.M_RANGE[0]) & (m_levels <= nonharmonic.M_RANGE[1])),
                        ("bias", bias, np.abs(bias) < 90)):
        if v.size == 0 or not np.all(np.isfinite(v) & ok):
            raise ValueError(f"{name} levels {v.tolist()} must be finite and in range (frequency in the robot's "
                             f"{f0:g} to {f1:g} Hz, envelope scale in (0, 10], m in {nonharmonic.M_RANGE}, "
                             "|bias| < 90 deg)")
    grid = np.meshgrid(freqs, scales, m_levels, np.radians(bias), indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)


def _base(preset):
    """The robot's gait with ``HARMONICS`` terms of eq (11), validated once (the family varies its leaves)."""
    return preset.gait_params(m=1.0, harmonics=HARMONICS)


def _gait(preset, base, row):
    """The ``GaitParams`` of one candidate row (traceable): the row's bias, one value for every
    joint (every column of a fin robot's table), is ``GaitParams.bias``, in place of the robot file's."""
    import jax.numpy as jnp

    from diffgait.sweep import scale_envelope

    return dataclasses.replace(base, envelope=scale_envelope(base.envelope, row[1]), frequency=row[0],
                               m=row[2], wavelength=jnp.asarray(base.wavelength, dtype=row.dtype),
                               bias=row[3])


def _drive(preset, params):
    """The joint drive (``chain.JointHarmonics``) a candidate plays, rad.

    Serial: ``multibody.gait_harmonics`` (the chain's harmonics; the bias is in their mean). Fin:
    the FFT (``chain.joint_harmonics``) of the joint table over ``SAMPLES`` instants of a period;
    the paper form of eq (11) holds exactly ``HARMONICS`` harmonics, so the series is exact."""
    import jax.numpy as jnp

    from diffgait import chain, multibody

    if preset.kind == "serial":
        return multibody.gait_harmonics(preset, params)
    t = jnp.arange(SAMPLES, dtype=params.frequency.dtype) / (SAMPLES * params.frequency)
    return chain.joint_harmonics(chain.preset_angles(t, preset, params, "paper"), HARMONICS)


@functools.lru_cache(maxsize=8)
def _program(preset, model: str):
    """``rows (K, 4) -> (speed, heading rate, power, margin, ok, mean, amplitude, phase, rate margin,
    multiplier)``, vmapped, compiled once."""
    import jax
    import jax.numpy as jnp

    from diffgait import chain, finbody, losses, multibody

    limits = losses.ServoLimits.from_preset(preset)
    rays = preset.rays()
    base = _base(preset)
    body = multibody.preset_body(preset) if model == "multibody" else None
    fluid = multibody.preset_fluid(preset) if model == "multibody" else None
    torque = preset.torque_limit if model == "multibody" else None

    def one(row):
        p = _gait(preset, base, row)
        h = _drive(preset, p)
        drive = (lambda t, q: chain.harmonic_drive(t, h, q.frequency))
        m = losses.constraint_margins(rays, p, limits, samples=SAMPLES, joint_angles=drive)
        scaled = [jnp.min(m["angle"] / jnp.asarray(limits.angle, dtype=row.dtype)),
                  jnp.min(m["angular_velocity"]) / limits.speed]
        if m["reach"].size:
            scaled.append(jnp.min(m["reach"] / rays.lengths))
        worst = jnp.min(jnp.stack(scaled))
        if model == "multibody":
            res = multibody.swim(body, h, p.frequency, fluid=fluid)
            if torque is not None:
                worst = jnp.minimum(worst, jnp.min(1.0 - res.torque_peak / torque))
            speed, rate, power, ok = res.speed, res.heading_rate, res.power, res.ok
            multiplier = jnp.full_like(speed, jnp.nan)
        else:  # the hull swimming free under the fin (diffgait.finbody)
            res = finbody.swim_gait(preset, p)
            swum = finbody.as_swum(preset, p)  # what an unstable gait does (module doc)
            unstable = res.multiplier > 1
            speed = jnp.where(unstable, swum.speed, res.speed)
            rate = jnp.where(unstable, swum.heading_rate, res.heading_rate)
            power, multiplier = res.power, res.multiplier
            ok = res.ok & jnp.isfinite(swum.speed) & jnp.isfinite(swum.heading_rate)
        return speed, rate, power, worst, ok, h.mean, h.amplitude, h.phase, scaled[1], multiplier

    return jax.jit(jax.vmap(one))


def evaluate(preset, table) -> Evaluated:
    """Every candidate of ``table`` (``candidate_table``) in the robot's model (module doc)."""
    import jax.numpy as jnp

    from diffgait import chain

    model = _model(preset)
    table = np.asarray(table, float)
    if table.ndim != 2 or table.shape[1] != len(FAMILY) or len(table) == 0:
        raise ValueError(f"a candidate table is (K, {len(FAMILY)}) with K >= 1; got shape {table.shape}")
    base = _base(preset)
    if preset.chain is not None:  # a wave the chain cannot hold at some scale and m: refuse it here, by name
        for s, m in sorted({(float(r[1]), float(r[2])) for r in table}):
            p = _gait(preset, base, jnp.asarray([float(base.frequency), s, m, 0.0]))
            try:
                chain.check_fits(chain.preset_chain(preset), chain.chain_params(preset, p))
            except ValueError as e:
                raise ValueError(f"envelope scale {s:g}, m {m:g}: {e}") from None
    from diffgait import _aot

    # traced once per machine (a fin's hull solve takes seconds to trace), compiled once per process
    out = [np.asarray(v) for v in _aot.call("commandmap-evaluate", _program(preset, model), (jnp.asarray(table),),
                                             static=f"{preset.fingerprint}|{model}")]
    return Evaluated(table, *(np.asarray(v, float) for v in out[:4]), np.asarray(out[4], bool),
                     *(np.asarray(v, float) for v in out[5:]))


def _axis(lo, hi, n):
    """n points evenly over [lo, hi] and the cells' half width."""
    if n == 1:
        return np.array([(lo + hi) / 2]), max((hi - lo) / 2, 0.0)
    return np.linspace(lo, hi, n), (hi - lo) / (2 * (n - 1))


def _distance(delta, tol):
    """``|delta| / tol``, a cell being distance <= 1 (with round-off slack at its edge; tol 0: 0 or inf)."""
    a = np.abs(delta)
    if tol > 0:
        return a / (tol * (1 + 1e-9))
    return np.where(a <= 1e-12, 0.0, np.inf)


def _check_count(n, flag):
    if isinstance(n, bool) or int(n) != n or not 1 <= n <= MAX_GRID:
        raise ValueError(f"{flag} {n} must be a whole number from 1 to {MAX_GRID} (grid points of the command map)")
    return int(n)


def stable_turns(ev: Evaluated) -> bool:
    """Whether a fin robot's kept candidates with a stable periodic state (Floquet multiplier
    below 1) turn both ways (faster than ``MIN_TURN``): enough for a stable map (``command_map``)."""
    keep = ev.kept & (ev.multiplier < 1)
    r = ev.heading_rate[keep]
    return bool(np.any(r > MIN_TURN) and np.any(r < -MIN_TURN))


def command_map(preset, n_speeds: int = 5, n_turns: int = 5, *, table=None, frequencies=None,
                evaluated: Evaluated | None = None, stable: bool = False, progress=None) -> CommandMap:
    """The command map of ``preset`` on an ``n_speeds`` x ``n_turns`` grid (module doc).

    ``table``: the candidates (default ``candidate_table(preset, frequencies)``); ``evaluated``:
    ``evaluate(preset, table)`` already at hand (then ``table`` is its). On a fin robot
    ``note`` says how many kept gaits swim an unstable periodic state (module doc); ``stable``
    keeps only the gaits whose periodic state is stable (Floquet multiplier below 1), a map whose
    every cell holds the state it commands (module doc, "Stable maps"). ``ValueError`` for a grid
    size outside 1 to ``MAX_GRID``, a robot with no model to swim in, no candidate within the
    limits, or ``stable`` on a serial robot (its model reports no multiplier). ``progress``: told as
    each stage begins, ``progress(0, None, what)`` (``diffgait._progress``)."""
    from diffgait import chain

    n_speeds, n_turns = _check_count(n_speeds, "--speeds"), _check_count(n_turns, "--turn-rates")
    model = _model(preset)
    if stable and model != "fin":
        raise ValueError(f"--stable keeps a fin robot's gaits whose periodic state is stable; {preset.name!r} is a "
                         "serial robot, whose model reports no Floquet multiplier")
    note = ""
    if evaluated is not None:
        ev = evaluated
    else:
        table = candidate_table(preset, frequencies) if table is None else table
        if progress:
            progress(0, None, f"{len(table)} candidate gaits swum in the {model} model")
        ev = evaluate(preset, table)
    if progress:
        progress(0, None, "each command's least-power gait")
    kept = ev.kept
    if stable:
        unstable = int(np.sum(kept & ~(ev.multiplier < 1)))
        kept = kept & (ev.multiplier < 1)
        if not kept.any():
            raise ValueError(f"--stable: none of the {unstable} gait(s) of {preset.name} within the servo limits swims "
                             "a stable periodic state (every Floquet multiplier >= 1); leave --stable out")
        note = (f"stable gaits only: {int(kept.sum())} kept, {unstable} within the limits left out for an unstable "
                "periodic state (Floquet multiplier >= 1)")
    keep = np.flatnonzero(kept)
    if keep.size == 0:
        raise ValueError(f"none of the {len(ev.table)} candidate gaits of {preset.name} is within every servo limit "
                         "and swims forward: the map is empty")
    u, r, w = ev.speed[keep], ev.heading_rate[keep], ev.power[keep]
    if model == "fin" and not stable:
        mult = ev.multiplier[keep]
        unstable = int(np.sum(mult > 1))
        note = (f"{unstable} of the {keep.size} kept gaits swim an unstable periodic state (Floquet multiplier up to "
                f"{np.max(mult):.3g} > 1): the hull drifts off it, so their speed and heading rate are what they do "
                "as swum from rest over beats 6 to 10 (finbody.as_swum)") if unstable else ""
    if n_speeds > 1 and not np.ptp(u) > 1e-9 * float(np.max(np.abs(u))):
        raise ValueError(f"--speeds {n_speeds}: the {keep.size} gait(s) within the limits all swim one speed; use "
                         "--speeds 1")
    if n_turns > 1 and not np.max(np.abs(r)) > MIN_TURN:
        raise ValueError(f"--turn-rates {n_turns}: the gaits within the limits turn at most "
                         f"{np.max(np.abs(r)):.3g} rad/s (round-off: none turns); use --turn-rates 1")
    speeds, tol_u = _axis(float(u.min()), float(u.max()), n_speeds)
    big = float(np.max(np.abs(r)))
    if n_turns == 1:
        rates, tol_r = np.zeros(1), max(STRAIGHT_TOLERANCE * big, float(np.min(np.abs(r))), MIN_TURN)
    else:
        rates, tol_r = _axis(-big, big, n_turns)
    N, M = len(speeds), len(rates)
    du = _distance(u[None, :] - speeds[:, None], tol_u)  # (N, k)
    dr = _distance(r[None, :] - rates[:, None], tol_r)  # (M, k)
    choice = np.full((N, M), -1)
    speed_range = np.full((M, 2), np.nan)
    for j in range(M):
        if np.any(dr[j] <= 1):
            speed_range[j] = u[dr[j] <= 1].min(), u[dr[j] <= 1].max()
        for i in range(N):
            d = np.maximum(du[i], dr[j])
            if np.any(d <= 1):
                near = np.flatnonzero(d <= min(d.min() + MATCH, 1.0))
                choice[i, j] = keep[near[np.argmin(w[near])]]
    reachable = choice >= 0
    if not reachable.any():
        raise ValueError(f"no cell of the {N} x {M} map holds a gait within the limits; use fewer grid points")
    ii, jj = np.nonzero(reachable)
    plays = np.stack(np.meshgrid(np.arange(N), np.arange(M), indexing="ij"), axis=-1)
    for i, j in zip(*np.nonzero(~reachable)):  # the nearest reachable cell in grid steps (ties: slower, straighter)
        d = (ii - i) ** 2 + (jj - j) ** 2
        k = np.lexsort((np.abs(rates[jj]), speeds[ii], d))[0]
        choice[i, j] = choice[ii[k], jj[k]]
        plays[i, j] = ii[k], jj[k]
    c = choice
    return CommandMap(robot=preset.name, source=preset.source, model=model,
                      joints=tuple(chain.preset_joint_names(preset)),
                      limits=np.asarray(chain.preset_joint_limits(preset), float),
                      speed_limit=float(preset.speed_limit),
                      wavelength=float(preset.wavelength), backward=False, speeds=speeds, heading_rates=rates,
                      tolerance=(float(tol_u), float(tol_r)), reachable=reachable, plays=plays, choice=c,
                      gait=ev.table[c],
                      power=ev.power[c], speed=ev.speed[c], heading_rate=ev.heading_rate[c], margin=ev.margin[c],
                      mean=ev.mean[c], amplitude=ev.amplitude[c], phase=ev.phase[c], speed_range=speed_range,
                      candidates=len(ev.table), kept=int(keep.size), note=note,
                      multiplier=ev.multiplier[c] if model == "fin" else None)


def _nearest(axis, tol, x):
    """Index of the nearest grid point to ``x`` (clamped) and whether ``x`` lay outside the axis."""
    if len(axis) == 1:
        return 0, not (abs(x - axis[0]) <= tol * (1 + 1e-9))
    step = axis[1] - axis[0]
    i = int(np.clip(np.floor((x - axis[0]) / step + 0.5), 0, len(axis) - 1))
    return i, not (axis[0] - tol * (1 + 1e-9) <= x <= axis[-1] + tol * (1 + 1e-9))


def lookup(cmap: CommandMap, speed: float, heading_rate: float) -> Lookup:
    """The cell of the command (``speed`` m/s, ``heading_rate`` rad/s): the nearest grid point,
    clamped to the map; ``clamped`` when the command lay outside the map or its cell is not
    reachable (it then plays the nearest reachable cell's gait). The C generator's
    ``<prefix>_map_lookup`` is the same rule. ``ValueError`` for a command that is not a number."""
    speed, heading_rate = float(speed), float(heading_rate)
    if not (math.isfinite(speed) and math.isfinite(heading_rate)):
        raise ValueError(f"command ({speed:g} m/s, {heading_rate:g} rad/s) must be finite numbers")
    i, out_u = _nearest(cmap.speeds, cmap.tolerance[0], speed)
    j, out_r = _nearest(cmap.heading_rates, cmap.tolerance[1], heading_rate)
    why = []
    if out_u:
        why.append(f"speed {speed:g} m/s is outside the map's {cmap.speeds[0] - cmap.tolerance[0]:.4g} to "
                   f"{cmap.speeds[-1] + cmap.tolerance[0]:.4g} m/s")
    if out_r:
        why.append(f"heading rate {heading_rate:g} rad/s is outside the map's "
                   f"{cmap.heading_rates[0] - cmap.tolerance[1]:.4g}"
                   f" to {cmap.heading_rates[-1] + cmap.tolerance[1]:.4g} rad/s")
    if not cmap.reachable[i, j]:
        why.append(f"cell ({cmap.speeds[i]:.4g} m/s, {cmap.heading_rates[j]:.4g} rad/s) is not reachable within the "
                   "servo limits")
    msg = ""
    if why:
        a, b = (int(v) for v in cmap.plays[i, j])
        msg = ("; ".join(why) + f": clamped to cell ({a}, {b}), {cmap.speeds[a]:.4g} m/s, {cmap.heading_rates[b]:.4g} "
               f"rad/s (its gait swims {cmap.speed[i, j]:.4g} m/s, {cmap.heading_rate[i, j]:.4g} rad/s)")
    return Lookup((i, j), bool(why), msg)


BLEND_STEPS = 33
"""Instants of a blend (its fraction done, 0 to 1) at which ``blend_peak_rate`` takes the joint rate."""
MAX_BLEND_GAITS = 256
"""Up to this many distinct gaits in a map, ``blend_peak_rate`` takes every pair; above, neighbouring cells."""


def blend_peak_rate(cmap: CommandMap, tau_s: float):
    """The fastest joint rate (rad/s) of the generator's first-order blend from one cell's gait to
    another's, and the two cells ``(i, j)``: ``(peak, from, to)``.

    The generator blends the frequency and the frequency-weighted drive ``w = f theta``: with
    ``a = e^(-s / tau)`` the fraction of A left, ``f = f_B + a (f_A - f_B)``, ``w = w_B + a (w_A -
    w_B)``, ``theta = w / f``, the joint rate is exactly ``2 pi f d theta / d psi + (w' - theta f')
    / f`` with ``w' = -(a / tau)(w_A - w_B)`` and ``f'`` likewise; it is taken at ``BLEND_STEPS``
    fractions and ``SAMPLES`` phases, over every pair of the map's distinct gaits (up to
    ``MAX_BLEND_GAITS``; above, each cell and its eight neighbours). Its first term is a convex
    combination of the two gaits' own rates (``to_c_header``), so a slow blend keeps the servos'
    speed; the angle is a convex combination of the two gaits' angles, so within the limits both
    keep. ``tau_s = 0`` switches at once: a jump, reported as an infinite rate."""
    if not (math.isfinite(tau_s) and tau_s >= 0):
        raise ValueError(f"blend time {tau_s:g} s must be a finite number >= 0")
    N, M = cmap.shape
    cells = [(i, j) for i in range(N) for j in range(M)]
    first = {}
    for c in cells:
        first.setdefault(int(cmap.choice[c]), c)
    ids = sorted(first)
    if len(ids) < 2:
        return 0.0, first[ids[0]], first[ids[0]]
    if tau_s == 0:
        return math.inf, first[ids[0]], first[ids[1]]
    H = cmap.amplitude.shape[-1]
    k = np.arange(1, H + 1)
    psi = 2 * np.pi * np.arange(SAMPLES) / SAMPLES
    sin, cos = np.sin(k[:, None] * psi), np.cos(k[:, None] * psi)  # (H, S)
    amp = np.array([cmap.amplitude[first[g]] for g in ids])  # (G, J, H)
    ph = np.array([cmap.phase[first[g]] for g in ids])
    a, b = amp * np.cos(ph), amp * np.sin(ph)
    mean = np.array([cmap.mean[first[g]] for g in ids])  # (G, J)
    f = np.array([cmap.gait[first[g]][0] for g in ids])  # (G,)
    theta = mean[..., None] + a @ sin + b @ cos  # (G, J, S)
    dtheta = (a * k) @ cos - (b * k) @ sin  # d theta / d psi
    if len(ids) <= MAX_BLEND_GAITS:
        pairs = [(p, q) for p in range(len(ids)) for q in range(len(ids)) if p != q]
    else:
        at = {g: n for n, g in enumerate(ids)}
        gait_of = {c: at[int(cmap.choice[c])] for c in cells}
        near = {(gait_of[(i, j)], gait_of[(i + di, j + dj)]) for (i, j) in cells for di in (-1, 0, 1)
                for dj in (-1, 0, 1) if 0 <= i + di < N and 0 <= j + dj < M}
        pairs = sorted(pq for pq in near if pq[0] != pq[1])
    frac = np.linspace(0.0, 1.0, BLEND_STEPS)[:, None, None]  # the fraction of A's weighted drive left
    best = (0.0, 0, 0)
    for p, q in pairs:
        fr = (f[q] + frac * (f[p] - f[q]))  # (T, 1, 1)
        w_p, w_q = f[p] * theta[p], f[q] * theta[q]  # the weighted angles, (J, S)
        th = (w_q + frac * (w_p - w_q)) / fr  # the blend's angle (T, J, S)
        d = (f[q] * dtheta[q] + frac * (f[p] * dtheta[p] - f[q] * dtheta[q])) / fr
        # d theta / dt = 2 pi f d theta / d psi + (w' - theta f') / f, w' = -(a / tau)(w_A - w_B), f' likewise
        rate = 2 * np.pi * fr * d - frac / tau_s * ((w_p - w_q) - th * (f[p] - f[q])) / fr
        peak = float(np.max(np.abs(rate)))
        if peak > best[0]:
            best = (peak, p, q)
    return best[0], first[ids[best[1]]], first[ids[best[2]]]


BLEND_LADDER_S = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
"""Blend times ``blend_time`` tries, s."""


def blend_time(cmap: CommandMap) -> float:
    """The shortest blend time of ``BLEND_LADDER_S`` whose every blend keeps the servos' speed
    (``blend_peak_rate``); the longest where none does (the caller says so)."""
    for tau in BLEND_LADDER_S:
        if blend_peak_rate(cmap, tau)[0] <= cmap.speed_limit:
            return tau
    return BLEND_LADDER_S[-1]


def drive_angles(t, mean, amplitude, phase, frequency):
    """``theta_j(t) = mean_j + sum_k A_jk sin(2 pi k f t + phi_jk)`` in numpy float64 (rad), shape (len(t), J)."""
    t = np.asarray(t, float)
    k = np.arange(1, np.shape(amplitude)[-1] + 1)
    arg = 2 * np.pi * frequency * t[:, None, None] * k + np.asarray(phase)[None]
    return np.asarray(mean)[None] + np.sum(np.asarray(amplitude)[None] * np.sin(arg), axis=-1)


# ----------------------------------------------------------------------------- outputs


def to_json(cmap: CommandMap, tau_s: float | None = None) -> dict:
    """The map as a JSON document (user units named in the keys; no NaN: ``_io.finite_json``);
    with ``tau_s`` (s), the fastest joint rate of a blend between cells (``blend_peak_rate``)."""
    from diffgait._io import finite_json

    cells = []
    N, M = cmap.shape
    for i in range(N):
        for j in range(M):
            f, s, m, b = (float(v) for v in cmap.gait[i, j])
            cells.append({
                "speed_index": i, "turn_index": j,
                "command_speed_m_s": float(cmap.speeds[i]), "command_heading_rate_rad_s": float(cmap.heading_rates[j]),
                "reachable": bool(cmap.reachable[i, j]), "plays_cell": [int(v) for v in cmap.plays[i, j]],
                "frequency_hz": f, "envelope_scale": s, "m": m, "harmonics": HARMONICS, "bias_deg": math.degrees(b),
                "wavelength_mm": cmap.wavelength * 1e3,
                "power_w": float(cmap.power[i, j]), "speed_m_s": float(cmap.speed[i, j]),
                "heading_rate_rad_s": float(cmap.heading_rate[i, j]), "servo_margin": float(cmap.margin[i, j]),
                **({} if cmap.multiplier is None else {"floquet_multiplier": float(cmap.multiplier[i, j])}),
                "joints": [{"joint": name, "mean_deg": math.degrees(cmap.mean[i, j, q]),
                            "amplitude_deg": np.degrees(cmap.amplitude[i, j, q]).tolist(),
                            "phase_deg": np.degrees(cmap.phase[i, j, q]).tolist()}
                           for q, name in enumerate(cmap.joints)],
            })
    doc = {
        "robot": cmap.robot,
        "robot_file": None if cmap.source == "built-in" else cmap.source,
        "model": cmap.model,
        "note": cmap.note,
        "speeds_m_s": cmap.speeds.tolist(),
        "heading_rates_rad_s": cmap.heading_rates.tolist(),
        "tolerance": {"speed_m_s": cmap.tolerance[0], "heading_rate_rad_s": cmap.tolerance[1]},
        "heading_rate_sign": "counter-clockwise seen from above (to the robot's left) positive",
        "choice": "per cell, of the gaits within every servo limit whose predicted speed and heading rate lie within "
                  "the cell's tolerance, the nearest the command (distance max(|du| / tol_u, |dr| / tol_r)) or, of "
                  f"those within {MATCH:g} of being as near, the least power; a cell with none is not reachable and "
                  "plays the nearest reachable cell's gait",
        "candidates": cmap.candidates,
        "kept": cmap.kept,
        "headroom": HEADROOM, "speed_reserve": RATE_RESERVE,
        "reachable": cmap.reachable.tolist(),
        "boundary": [{"heading_rate_rad_s": float(r), "speed_min_m_s": float(lo), "speed_max_m_s": float(hi)}
                     for r, (lo, hi) in zip(cmap.heading_rates, cmap.speed_range)],
        "joints": list(cmap.joints),
        "limit_deg": np.degrees(cmap.limits).tolist(),
        "cells": cells,
    }
    if tau_s is not None:
        peak, a, b = blend_peak_rate(cmap, tau_s)
        doc["blend"] = {"tau_s": tau_s, "peak_joint_speed_deg_s": math.degrees(peak),
                        "speed_limit_deg_s": math.degrees(cmap.speed_limit), "from_cell": list(a), "to_cell": list(b),
                        "within_speed_limit": bool(peak <= cmap.speed_limit),
                        "how": "the exact joint rate of the first-order blend between every pair of the map's gaits, "
                               "at 33 fractions and 64 phases; the angles stay within the limits by convexity"}
    return finite_json(doc)


def _c_real(x) -> str:
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"a command map value {x!r} is not finite; nothing to write into a C header")
    s = repr(x)
    return s if ("e" in s or "." in s) else s + ".0"


_GENERATOR = r"""
/* The drive of one cell as the generator blends it: the frequency f and the frequency-weighted
 * coefficients fm_j = f mean_j, fa_jk = f A_jk cos(phi_jk), fb_jk = f A_jk sin(phi_jk), so that
 * theta_j = (fm_j + sum_k (fa_jk sin(k psi) + fb_jk cos(k psi))) / f. Blending sine and cosine
 * parts (not amplitude and phase) has no wrap in it. Weighting them by f makes a blend's angle, at
 * every phase, a convex combination of the two gaits' angles (within the limits both keep) and
 * its phase-driven joint rate the same of the two gaits' rates (within the servos' speed both
 * keep); what the blend adds is a rate of order (change) / tau. */
typedef struct {
    @real frequency_hz;
    @real fm[@P_N_JOINTS];
    @real fa[@P_N_JOINTS][@P_N_HARMONICS];
    @real fb[@P_N_JOINTS][@P_N_HARMONICS];
} @p_drive;

/* A gait generator: the drive now, the drive it blends toward, the phase psi (rad, in [0, 2 pi)). */
typedef struct {
    @p_drive now;
    @p_drive target;
    @real phase;
    @real dt_s;
    @real alpha;
    int cell;
    int clamped; /* 1 once any command was clamped to the map (sticky: report it once) */
} @p_gen;

/* The drive of cell (speed index * @P_N_TURNS + turn index). */
static inline void @p_drive_of(int cell, @p_drive *d)
{
    int i = cell / @P_N_TURNS, j = cell % @P_N_TURNS, q, k;
    const @p_cell *c = &@p_cells[i][j];
    @real f = c->frequency_hz;
    d->frequency_hz = f;
    for (q = 0; q < @P_N_JOINTS; q++) {
        d->fm[q] = f * c->mean_rad[q];
        for (k = 0; k < @P_N_HARMONICS; k++) {
            d->fa[q][k] = f * c->amplitude_rad[q][k] * (@real)cos(c->phase_rad[q][k]);
            d->fb[q][k] = f * c->amplitude_rad[q][k] * (@real)sin(c->phase_rad[q][k]);
        }
    }
}

/* The nearest grid index to x on an axis of n points from x0 by step (tol: a cell's half width);
 * *out set to 1 when x lies outside the axis (or is not a number). */
static inline int @p_axis_index(@real x, @real x0, @real step, int n, @real tol, int *out)
{
    @real lo = x0 - tol * (@real)(1 + 1e-9), hi = x0 + step * (@real)(n - 1) + tol * (@real)(1 + 1e-9);
    @real u;
    if (!(x >= lo && x <= hi)) *out = 1;
    if (x != x) return 0;
    if (n == 1) return 0;
    u = (x - x0) / step + (@real)0.5;
    if (!(u >= 0)) return 0;
    if (u >= (@real)(n - 1)) return n - 1;
    return (int)u;
}

/* The cell for a command (speed m/s, heading rate rad/s, counter-clockwise seen from above
 * positive): the nearest grid point, clamped to the map. *clamped is set to 1 when the command
 * lay outside the map or its cell is not reachable (the cell then plays the nearest reachable
 * cell's gait), else 0. */
static inline int @p_lookup(@real speed_m_s, @real turn_rad_s, int *clamped)
{
    int out = 0;
    int i = @p_axis_index(speed_m_s, @p_speeds_m_s[0], @P_SPEED_STEP, @P_N_SPEEDS, @P_SPEED_TOL, &out);
    int j = @p_axis_index(turn_rad_s, @p_turn_rates_rad_s[0], @P_TURN_STEP, @P_N_TURNS, @P_TURN_TOL, &out);
    if (!@p_reachable[i][j]) out = 1;
    if (clamped) *clamped = out;
    return i * @P_N_TURNS + j;
}

/* Start at a cell, phase 0, with tick dt_s seconds and blend time constant tau_s seconds
 * (first order: each tick moves the drive alpha = 1 - exp(-dt/tau) of the way to the target;
 * tau_s <= 0: switch at once). */
static inline void @p_init(@p_gen *g, int cell, @real dt_s, @real tau_s)
{
    @p_drive_of(cell, &g->now);
    g->target = g->now;
    g->phase = 0;
    g->dt_s = dt_s;
    g->alpha = tau_s > 0 ? (@real)(1.0 - exp(-(double)dt_s / (double)tau_s)) : (@real)1;
    g->cell = cell;
    g->clamped = 0;
}

/* Command a speed (m/s) and heading rate (rad/s): the generator blends toward that cell's gait.
 * Returns 1 when the command was clamped (and sets the sticky g->clamped), else 0. */
static inline int @p_command(@p_gen *g, @real speed_m_s, @real turn_rad_s)
{
    int clamped = 0;
    int cell = @p_lookup(speed_m_s, turn_rad_s, &clamped);
    if (cell != g->cell) {
        @p_drive_of(cell, &g->target);
        g->cell = cell;
    }
    if (clamped) g->clamped = 1;
    return clamped;
}

/* One tick: the joint angles now (rad, relative joint angles of a chain, absolute ray angles of
 * a fin; add the servo centre), then the drive blends toward the target and the phase advances
 * by 2 pi f dt (wrapped), so neither the angle nor the frequency ever jumps. */
static inline void @p_step(@p_gen *g, @real angles_rad[@P_N_JOINTS])
{
    const @real two_pi = (@real)6.283185307179586;
    int q, k;
    for (q = 0; q < @P_N_JOINTS; q++) {
        @real th = g->now.fm[q];
        for (k = 0; k < @P_N_HARMONICS; k++) {
            @real x = (@real)(k + 1) * g->phase;
            th += g->now.fa[q][k] * (@real)sin(x) + g->now.fb[q][k] * (@real)cos(x);
        }
        angles_rad[q] = th / g->now.frequency_hz;
    }
    g->phase += two_pi * g->now.frequency_hz * g->dt_s;
    if (g->phase >= two_pi) g->phase -= two_pi * (@real)floor(g->phase / two_pi);
    g->now.frequency_hz += g->alpha * (g->target.frequency_hz - g->now.frequency_hz);
    for (q = 0; q < @P_N_JOINTS; q++) {
        g->now.fm[q] += g->alpha * (g->target.fm[q] - g->now.fm[q]);
        for (k = 0; k < @P_N_HARMONICS; k++) {
            g->now.fa[q][k] += g->alpha * (g->target.fa[q][k] - g->now.fa[q][k]);
            g->now.fb[q][k] += g->alpha * (g->target.fb[q][k] - g->now.fb[q][k]);
        }
    }
}
"""


def to_c_header(cmap: CommandMap, prefix: str = "DIFFGAIT", tau_s: float = 0.5) -> str:
    """The map and a gait generator as one C99 header (module doc; ``tests/test_commandmap.py``
    compiles it strictly). Names from the robot file go in escaped (``export.c_comment``,
    ``c_string``); ``tau_s``: the blend time the header suggests (``<PREFIX>_MAP_TAU_S``)."""
    from diffgait.export import _c_ident, c_comment, c_string

    if not (math.isfinite(tau_s) and tau_s >= 0):
        raise ValueError(f"blend time {tau_s:g} s must be a finite number >= 0")
    P = _c_ident(prefix).upper() + "_MAP"
    p = P.lower()
    N, M = cmap.shape
    J, H = cmap.amplitude.shape[-2:]
    step_u = cmap.speeds[1] - cmap.speeds[0] if N > 1 else 1.0
    step_r = cmap.heading_rates[1] - cmap.heading_rates[0] if M > 1 else 1.0
    lines = [
        "/* Gait command map and on-board gait generator generated by diffgait command-map.",
        f" * Robot: {c_comment(cmap.robot)} ({c_comment(cmap.source)}); model: {cmap.model}.",
        f" * Joints: {c_comment(', '.join(cmap.joints))}.",
        f" * Grid: {N} speeds x {M} heading rates (m/s, rad/s, counter-clockwise seen from above positive);",
        " * each cell: the gait within every servo limit nearest its command, the least power of the nearly",
        " * as near (reachable = 0: none there; the cell plays the nearest reachable cell's gait).",
        " * Joint drive: theta_j(t) = mean_j + sum_k A_jk sin(k psi + phi_jk), rad,",
        " * psi the phase (psi += 2 pi f dt each tick).",
    ]
    if cmap.note:
        lines.append(f" * Note: {c_comment(cmap.note)}.")
    lines += [
        f" * Use: {p}_gen g; {p}_init(&g, {p}_lookup(u, r, 0), dt, {P}_TAU_S); then each tick",
        f" * {p}_command(&g, u, r) (when the command changes) and {p}_step(&g, angles).",
        f" * Define {P}_REAL as float before including for single precision. Link with -lm.",
        " */",
        f"#ifndef {P}_H",
        f"#define {P}_H",
        "",
        "#include <math.h>",
        "",
        f"#ifndef {P}_REAL",
        f"#define {P}_REAL double",
        "#endif",
        f"typedef {P}_REAL {p}_real;",
        "",
        f"#define {P}_N_SPEEDS {N}",
        f"#define {P}_N_TURNS {M}",
        f"#define {P}_N_JOINTS {J}",
        f"#define {P}_N_HARMONICS {H}",
        f"#define {P}_SPEED_STEP (({p}_real){_c_real(step_u)})",
        f"#define {P}_TURN_STEP (({p}_real){_c_real(step_r)})",
        f"#define {P}_SPEED_TOL (({p}_real){_c_real(cmap.tolerance[0])})",
        f"#define {P}_TURN_TOL (({p}_real){_c_real(cmap.tolerance[1])})",
        f"#ifndef {P}_TAU_S",
        f"#define {P}_TAU_S (({p}_real){_c_real(tau_s)})",
        "#endif",
        "",
        f"static const char *const {p}_robot = {c_string(cmap.robot)};",
        f"static const char *const {p}_joint_names[{P}_N_JOINTS] = {{"
        + ", ".join(c_string(j) for j in cmap.joints) + "};",
        f"static const {p}_real {p}_limit_rad[{P}_N_JOINTS] = {{" + ", ".join(_c_real(v) for v in cmap.limits) + "};",
        f"static const {p}_real {p}_speeds_m_s[{P}_N_SPEEDS] = {{" + ", ".join(_c_real(v) for v in cmap.speeds) + "};",
        f"static const {p}_real {p}_turn_rates_rad_s[{P}_N_TURNS] = {{"
        + ", ".join(_c_real(v) for v in cmap.heading_rates) + "};",
        f"static const unsigned char {p}_reachable[{P}_N_SPEEDS][{P}_N_TURNS] = {{",
    ]
    lines += ["    {" + ", ".join(str(int(v)) for v in row) + "}," for row in cmap.reachable]
    lines += [
        "};",
        "",
        "typedef struct {",
        f"    {p}_real frequency_hz;",
        f"    {p}_real power_w; /* the model's mean servo power */",
        f"    {p}_real speed_m_s; /* the model's speed and heading rate for this gait */",
        f"    {p}_real heading_rate_rad_s;",
        f"    {p}_real mean_rad[{P}_N_JOINTS];",
        f"    {p}_real amplitude_rad[{P}_N_JOINTS][{P}_N_HARMONICS];",
        f"    {p}_real phase_rad[{P}_N_JOINTS][{P}_N_HARMONICS];",
        f"}} {p}_cell;",
        "",
        f"static const {p}_cell {p}_cells[{P}_N_SPEEDS][{P}_N_TURNS] = {{",
    ]
    for i in range(N):
        lines.append("    {")
        for j in range(M):
            f, s, m, b = cmap.gait[i, j]
            vec = lambda a: "{" + ", ".join(_c_real(v) for v in a) + "}"  # noqa: E731
            mat = lambda a: "{" + ", ".join(vec(r) for r in a) + "}"  # noqa: E731
            lines.append(f"        /* ({i}, {j}): f {f:.4g} Hz, envelope x{s:.4g}, m {m:.4g}, "
                         f"bias {math.degrees(b):.4g} deg */")
            lines.append(f"        {{{_c_real(f)}, {_c_real(cmap.power[i, j])}, {_c_real(cmap.speed[i, j])}, "
                         f"{_c_real(cmap.heading_rate[i, j])}, {vec(cmap.mean[i, j])}, {mat(cmap.amplitude[i, j])}, "
                         f"{mat(cmap.phase[i, j])}}},")
        lines.append("    },")
    lines += ["};"]
    gen = _GENERATOR.replace("@real", f"{p}_real").replace("@P_", f"{P}_").replace("@p_", f"{p}_")
    lines += gen.split("\n")
    lines += [f"#endif /* {P}_H */", ""]
    return "\n".join(lines)
