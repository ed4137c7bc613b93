"""Gradient-based gait optimisation: bounded parametrisations, a soft harmonic count, optax loops.

What is tuned (all from unconstrained values ``u``, so any optax step stays in range):

* the envelope at each ray, ``f_e(x_i) = (1 - margin) r_i sigmoid(u_i)``: positive and inside
  the ray's reach ``r_i`` with a margin (eq 2 needs ``|f_e| < r_i``); the gait's envelope is a
  ``waves.ControlPointEnvelope`` with a knot at each ray;
* frequency and wavelength, ``v = exp(log lo + log(hi / lo) sigmoid(u))`` inside the preset's
  ``frequency_range`` and ``wavelength_bounds`` (log-uniform, so a step is a relative change);
* the shape parameter, ``m = exp(log 0.5 + log 4 sigmoid(u))`` inside ``nonharmonic.M_RANGE``;
  symmetric in ``log m`` (``u -> -u`` maps m to 1/m, the mirror wave), ``u = 0`` is m = 1;
* with ``waveform="gated"``, a **soft harmonic count**: the eq (11) series
  ``sum_j g_j b_j(m) sin(j phase)`` with nested gates ``g_1 = 1``,
  ``g_j = prod_{k=2..j} s_k``, ``s_k = clip(1.2 sigmoid(v_k) - 0.1, 0, 1)`` (a stretched
  sigmoid that reaches 0 and 1 exactly). Nesting keeps the gates decreasing, so
  ``sum_j g_j`` is a continuous count and "round" means "keep the harmonics whose gate is at
  least 1/2", always a prefix ``1..n``. A cost per harmonic (``losses.harmonic_cost``) prices
  the gates; ``rounded_gait`` gives the discrete gait of ``gaits.GaitParams``.

The loop follows optax: ``init`` builds an ``OptState`` (NamedTuple) for several starts at
once (start 0 from a given gait, the others seeded random perturbations of it in ``u``), and
``run_chunk`` advances it ``chunk`` steps under ``lax.scan`` with the starts vmapped; no Python
runs per step. The best feasible iterate of every start is tracked inside the scan.
``optimise`` drives the chunks with an optional progress callback and atomic checkpoints (every
chunk: raw parameters, optimiser state, best iterates, step, PRNG key, loss history), and
resumes from one so that a killed and resumed run ends exactly where an uninterrupted run with
the same seed ends (the chunk boundaries are multiples of ``chunk`` from step 0 in both).

After the loop, ``finalise`` rounds the harmonic count and projects the gait onto the servo
limits on a dense grid: each ray's amplitude is scaled by ``min(1, limit / peak)`` over its
angle and angular-velocity limits (exact for ``angle="paper"``, where both scale linearly with
``A_i``; conservative for ``"exact"``, by the convexity of arcsin), then a global amplitude
factor is bisected if a power budget is still exceeded (power assumed to grow with amplitude).
For a preset with a chain on a ray (the manta) the chain's joints cannot be scaled through the
ray envelope; a speed-limit excess there is removed by lowering the frequency (exact, since over
a period the angles do not depend on f and the rates scale with it).

m = 1 is a stationary point of every objective that is symmetric under the lateral mirror
``y -> -y``. From the closed form ``b_j(1/m) = (-1)^(j+1) b_j(m)``,
``W_{1/m}(psi) = -W_m(psi + pi)``: the wave for 1/m is the wave for m mirrored to the other side
of the fin and shifted by half a period. Time means over a period, peak angles and peak rates
are all unchanged, so the loss is even in ``log m`` and its gradient vanishes at m = 1. Only a
term that tells the two sides apart (a fit to a recorded asymmetric wave, a lateral force) can
make the optimiser leave m = 1, whatever the hydrodynamic model, provided it is symmetric.

Gates and chains: ``GatedGaitParams.waveform`` carries the gates, so everything that draws the
wave through ``gaits.ray_angles`` (the rays, ``hydro``'s fin model) sees the gated series; the
serial chain (``chain.chain_wave``) and ``hydro``'s reactive model call ``waves.body_wave`` with
``m`` and ``harmonics`` and see the full ``harmonics``-term series instead. Use
``waveform="nonharmonic"`` for the manta (``experiments/optimise_manta.py`` does).
"""

from __future__ import annotations

import dataclasses
import functools
import io
import json
import math
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from diffgait import _aot, _interrupt, _io, gaits, losses, nonharmonic, waves

GatedGaitParams = gaits.GatedGaitParams  # defined beside the gait it extends

__all__ = [
    "WAVEFORMS",
    "OPTIMIZERS",
    "GatedGaitParams",
    "RawParams",
    "GaitSpace",
    "FitTerm",
    "Problem",
    "OptState",
    "Result",
    "make_optimizer",
    "loss_terms",
    "init",
    "run_chunk",
    "optimise",
    "rounded_gait",
    "fixed_count",
    "project_to_limits",
    "finalise",
    "bounded",
    "unbounded",
    "CHECKPOINT_NAME",
]

WAVEFORMS = ("harmonic", "nonharmonic", "gated")
OPTIMIZERS = ("adam", "adamw", "adabelief", "adamax", "amsgrad", "nadam", "radam", "lamb", "lion",
              "yogi", "rmsprop", "adagrad", "novograd", "sgd")
CHECKPOINT_NAME = "checkpoint.npz"
_CHECKPOINT_FORMAT = "diffgait-optimize-checkpoint"
_CHECKPOINT_VERSION = 3  # 2: RawParams gained the nodal point; 3: the bias
_GATE_STRETCH = (-0.1, 1.1)


# ----------------------------------------------------------------------------- parametrisation


CHAIN_ENVELOPE_CAP = 0.5  # of the active length: a serial chain's envelope bound (its joint limits bind first)


def envelope_knots(preset) -> tuple[tuple[float, ...], tuple[float, ...], bool]:
    """``(knots, caps, are_rays)`` of a robot's tunable envelope, m.

    Fin rays (and the manta, whose chain keeps its own eq 12 wave): the rays, capped at their
    lengths (eq 2 needs ``|f_e| < r_i``). A serial chain: its joints and tail tip at rest
    (``ChainSpec.joint_positions``), each capped at ``CHAIN_ENVELOPE_CAP`` of the active length.
    """
    if preset.kind == "serial":
        knots = tuple(float(x) for x in preset.chain.joint_positions)
        cap = CHAIN_ENVELOPE_CAP * float(preset.chain.active_length)
        return knots, (cap,) * len(knots), False
    if len(preset.ray_positions) < 2:
        raise ValueError(f"robot {preset.name!r} has {len(preset.ray_positions)} ray; tuning an envelope needs "
                         "at least two rays or a serial chain")
    return tuple(float(x) for x in preset.ray_positions), tuple(float(r) for r in preset.ray_lengths), True


def bounded(u, low: float, high: float):
    """``exp(log low + log(high / low) sigmoid(u))``: any real u to a value in [low, high] (> 0)."""
    lo, hi = math.log(low), math.log(high)
    return jnp.clip(jnp.exp(lo + (hi - lo) * jax.nn.sigmoid(u)), low, high)


def unbounded(v, low: float, high: float, eps: float = 1e-6):
    """Inverse of ``bounded`` (eager), with v clipped just inside (low, high)."""
    s = (np.log(np.asarray(v, dtype=float)) - math.log(low)) / (math.log(high) - math.log(low))
    s = np.clip(s, eps, 1 - eps)
    return np.log(s) - np.log1p(-s)


def _stretched_sigmoid(v):
    lo, hi = _GATE_STRETCH
    return jnp.clip(lo + (hi - lo) * jax.nn.sigmoid(v), 0.0, 1.0)


def _inverse_stretched(s):
    lo, hi = _GATE_STRETCH
    p = np.clip((np.asarray(s, dtype=float) - lo) / (hi - lo), 1e-6, 1 - 1e-6)
    return np.log(p) - np.log1p(-p)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class RawParams:
    """Unconstrained leaves of a gait (see the module doc for each map).

    ``envelope`` (n_rays,), ``wavelength`` (), ``frequency`` (), ``m`` (),
    ``gates`` (harmonics - 1,) for ``waveform="gated"``, else (0,); ``nodal`` (1,) when the
    space tunes a nodal point (``GaitSpace.nodal_range``), else (0,); ``bias`` (1,) when it tunes
    a bias (``GaitSpace.bias_range``), else (0,). Dimensionless.
    """

    envelope: jax.Array
    wavelength: jax.Array
    frequency: jax.Array
    m: jax.Array
    gates: jax.Array
    nodal: jax.Array = dataclasses.field(default_factory=lambda: np.zeros(0))
    bias: jax.Array = dataclasses.field(default_factory=lambda: np.zeros(0))


@dataclasses.dataclass(frozen=True)
class GaitSpace:
    """What is optimised and inside which bounds (static; plain floats and tuples).

    ``positions``, ``lengths``: the envelope's knots and the cap on the envelope at each, m: the
    rays and their lengths (``knots_are_rays``), or a serial chain's joints and tail tip, each
    capped at half the active length (``envelope_knots``). ``frequency_range`` Hz, ``wavelength_range`` m.
    ``waveform``: ``"harmonic"`` (pure sine, eq 4), ``"nonharmonic"`` (``harmonics`` terms of
    eq 11, m tuned) or ``"gated"`` (up to ``harmonics`` terms with a soft count).
    ``reach_margin``: the envelope stays below ``(1 - reach_margin) r_i``.
    ``m_fixed``: hold m at this value instead of tuning it (e.g. 1, to see what m adds).
    ``nodal_range``: tune a nodal point of counter-propagating waves within ``(low, high)`` m,
    ``x_n = low + (high - low) sigmoid(u)`` (``None``: not tuned). ``nodal_fixed``: a nodal point
    held at this value, m, when it is not tuned (``None``: one travelling wave).
    ``bias_range``: tune one offset of every joint angle (``GaitParams.bias``, the turning control)
    within ``(-bias_range, bias_range)`` rad, ``b = bias_range tanh(u)`` (``None``: not tuned; the
    servo penalty keeps the offset plus the wave within the limits). ``bias_fixed``: a bias held
    at this value (rad, one or one per joint) when it is not tuned (``None``: no offset).
    """

    positions: tuple[float, ...]
    lengths: tuple[float, ...]
    frequency_range: tuple[float, float]
    wavelength_range: tuple[float, float]
    waveform: str = "gated"
    harmonics: int = 5
    reach_margin: float = 0.1
    backward: bool = False
    knots_are_rays: bool = True
    m_fixed: float | None = None
    nodal_range: tuple[float, float] | None = None
    nodal_fixed: float | None = None
    bias_range: float | None = None
    bias_fixed: float | tuple[float, ...] | None = None

    def __post_init__(self):
        if self.waveform not in WAVEFORMS:
            raise ValueError(f"waveform {self.waveform!r} is not one of {', '.join(WAVEFORMS)}")
        if len(self.positions) < 2 or len(self.positions) != len(self.lengths):
            raise ValueError(f"a gait space needs at least two rays with a length each, got {len(self.positions)} "
                             f"positions and {len(self.lengths)} lengths")
        if int(self.harmonics) != self.harmonics or self.harmonics < 1:
            raise ValueError(f"harmonics = {self.harmonics} must be a whole number >= 1")
        if not 0 <= self.reach_margin < 1:
            raise ValueError(f"reach margin {self.reach_margin:g} must lie in [0, 1)")
        for name, (lo, hi), unit in (("frequency", self.frequency_range, "Hz"),
                                     ("wavelength", self.wavelength_range, "m")):
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise ValueError(f"{name} range ({lo:g}, {hi:g}) {unit} must satisfy 0 < low < high")

    @classmethod
    def from_preset(cls, preset, *, waveform: str = "gated", harmonics: int = 5, reach_margin: float = 0.1,
                    backward: bool = False, frequency_range=None, wavelength_range=None, m_fixed=None,
                    nodal_point: bool = False, nodal_fixed: float | None = None, bias: bool = False,
                    bias_fixed=None) -> "GaitSpace":
        """The space of a robot's envelope (``envelope_knots``), with its ``frequency_range`` and
        ``wavelength_bounds``; ``nodal_point``: also tune where counter-propagating waves meet
        (anywhere between the first and the last ray; the start is the gait's own,
        ``from_gait``); ``nodal_fixed``: else hold them meeting there, m. ``bias``: also tune one
        offset of every joint, within half the smallest angle limit; ``bias_fixed`` (rad): else
        hold it there (default the robot file's ``bias_deg``)."""
        positions, caps, are_rays = envelope_knots(preset)
        if nodal_point and not are_rays:
            raise ValueError(f"robot {preset.name!r}: a nodal point is tuned on fin rays only")
        return cls(
            m_fixed=None if m_fixed is None else float(m_fixed),
            nodal_range=(positions[0], positions[-1]) if nodal_point else None,
            nodal_fixed=None if nodal_point or nodal_fixed is None else float(nodal_fixed),
            bias_range=0.5 * _smallest_limit(preset) if bias else None,
            bias_fixed=None if bias else _bias_value(preset.bias if bias_fixed is None else bias_fixed),
            positions=positions,
            lengths=caps,
            knots_are_rays=are_rays,
            frequency_range=tuple(float(v) for v in (frequency_range or preset.frequency_range)),
            wavelength_range=tuple(float(v) for v in (wavelength_range or preset.wavelength_bounds)),
            waveform=waveform, harmonics=int(harmonics), reach_margin=float(reach_margin), backward=backward,
        )

    @property
    def n_gates(self) -> int:
        return self.harmonics - 1 if self.waveform == "gated" else 0

    def rays(self) -> gaits.Rays:
        return gaits.Rays(jnp.asarray(self.positions), jnp.asarray(self.lengths))

    def envelope_values(self, raw: RawParams):
        """``f_e(x_i)`` (n,) m."""
        r = jnp.asarray(self.lengths, dtype=raw.envelope.dtype)
        return (1 - self.reach_margin) * r * jax.nn.sigmoid(raw.envelope)

    def gates(self, raw: RawParams):
        """Nested gates ``g_1 .. g_n`` (n,) in [0, 1], ``g_1 = 1`` (module doc)."""
        s = _stretched_sigmoid(raw.gates)
        return jnp.concatenate([jnp.ones((1,), s.dtype), jnp.cumprod(s)])

    def m(self, raw: RawParams):
        if self.m_fixed is not None:
            return jnp.asarray(self.m_fixed, dtype=raw.m.dtype)
        return bounded(raw.m, *nonharmonic.M_RANGE)

    @property
    def n_nodal(self) -> int:
        return 0 if self.nodal_range is None else 1

    def nodal_point(self, raw: RawParams):
        """The nodal point x_n (m) of a raw point (``nodal_fixed`` when not tuned), or None."""
        if self.nodal_range is None:
            return None if self.nodal_fixed is None else jnp.asarray(self.nodal_fixed, dtype=raw.frequency.dtype)
        lo, hi = self.nodal_range
        return lo + (hi - lo) * jax.nn.sigmoid(raw.nodal[0])

    @property
    def n_bias(self) -> int:
        return 0 if self.bias_range is None else 1

    def bias(self, raw: RawParams):
        """The bias (rad) of a raw point (``bias_fixed`` when not tuned), or None."""
        if self.bias_range is None:
            return None if self.bias_fixed is None else jnp.asarray(self.bias_fixed, dtype=raw.frequency.dtype)
        return self.bias_range * jnp.tanh(raw.bias[0])

    def to_gait(self, raw: RawParams) -> gaits.GaitParams:
        """The gait of a raw point (traceable). Waveform per ``self.waveform``."""
        envelope = waves.ControlPointEnvelope(self.envelope_values(raw), self.positions)
        common = dict(envelope=envelope, wavelength=bounded(raw.wavelength, *self.wavelength_range),
                      frequency=bounded(raw.frequency, *self.frequency_range), backward=self.backward,
                      nodal_point=self.nodal_point(raw), bias=self.bias(raw))
        if self.waveform == "harmonic":
            return gaits.GaitParams(**common)
        if self.waveform == "nonharmonic":
            return gaits.GaitParams(**common, m=self.m(raw), harmonics=self.harmonics)
        return GatedGaitParams(**common, m=self.m(raw), harmonics=self.harmonics, gates=self.gates(raw))

    def from_gait(self, params: gaits.GaitParams, gate: float = 0.75) -> RawParams:
        """A raw point whose gait matches ``params`` (eager; values clipped into the bounds).

        The envelope is taken at the rays; m defaults to 1 for a harmonic gait; each gate
        factor ``s_k`` starts at ``gate``.
        """
        values = np.abs(np.asarray(params.envelope(np.asarray(self.positions)), dtype=float))
        cap = (1 - self.reach_margin) * np.asarray(self.lengths)
        p = np.clip(values / cap, 1e-6, 1 - 1e-6)
        m = 1.0 if params.m is None else float(params.m)
        return RawParams(
            envelope=jnp.asarray(np.log(p) - np.log1p(-p)),
            wavelength=jnp.asarray(unbounded(float(params.wavelength), *self.wavelength_range)),
            frequency=jnp.asarray(unbounded(float(params.frequency), *self.frequency_range)),
            m=jnp.asarray(unbounded(m, *nonharmonic.M_RANGE)),
            gates=jnp.asarray(np.full(self.n_gates, float(_inverse_stretched(gate)))),
            nodal=jnp.asarray(self._nodal_raw(params)),
            bias=jnp.asarray(self._bias_raw(params)),
        )

    def _bias_raw(self, params) -> np.ndarray:
        if self.bias_range is None:
            return np.zeros(0)
        b = 0.0 if params.bias is None else float(np.mean(np.asarray(params.bias, dtype=float)))
        return np.asarray([np.arctanh(np.clip(b / self.bias_range, -1 + 1e-6, 1 - 1e-6))])

    def _nodal_raw(self, params) -> np.ndarray:
        if self.nodal_range is None:
            return np.zeros(0)
        lo, hi = self.nodal_range
        xn = (lo + hi) / 2 if params.nodal_point is None else float(params.nodal_point)
        p = np.clip((xn - lo) / (hi - lo), 1e-6, 1 - 1e-6)
        return np.asarray([np.log(p) - np.log1p(-p)])

    def soft_count(self, raw: RawParams):
        """Continuous harmonic count ``sum_j g_j`` (the fixed count unless gated)."""
        if self.waveform == "gated":
            return jnp.sum(self.gates(raw))
        return jnp.asarray(1.0 if self.waveform == "harmonic" else float(self.harmonics))


def _smallest_limit(preset) -> float:
    """The smallest angle limit over the robot's joint-table columns, rad."""
    from diffgait import chain

    return float(np.min(chain.preset_joint_limits(preset)))


def _bias_value(bias):
    """A bias as the space holds it: a float, a tuple of floats, or None."""
    if bias is None:
        return None
    b = np.asarray(bias, dtype=float)
    return float(b) if b.ndim == 0 else tuple(float(v) for v in b)


def rounded_gait(space: GaitSpace, raw: RawParams) -> gaits.GaitParams:
    """The discrete gait of a raw point (eager): gated harmonics with ``g_j >= 1/2`` kept, full b_j."""
    p = space.to_gait(raw)
    if not isinstance(p, GatedGaitParams):
        return p
    n = int(np.sum(np.asarray(p.gates) >= 0.5))
    return gaits.GaitParams(envelope=p.envelope, wavelength=p.wavelength, frequency=p.frequency,
                            m=p.m, harmonics=max(n, 1), backward=p.backward, nodal_point=p.nodal_point,
                            bias=p.bias)


def fixed_count(problem: "Problem", harmonics: int) -> "Problem":
    """The same problem over ``waveform="nonharmonic"`` with ``harmonics`` terms, no harmonic cost.

    For polishing a rounded gated gait: start it at ``space.from_gait(rounded_gait(...))``.
    """
    space = dataclasses.replace(problem.space, waveform="nonharmonic", harmonics=int(harmonics))
    return dataclasses.replace(problem, space=space, harmonic_cost=0.0)


# ----------------------------------------------------------------------------- problem and loss


@dataclasses.dataclass(frozen=True, eq=False)
class FitTerm:
    """A waveform-fitting term: ``weight * losses.waveform_fit_loss`` against ``target`` (S, n) rad at ``times`` (S,) s."""

    times: Any
    target: Any
    weight: float = 1.0


@dataclasses.dataclass(frozen=True, eq=False)
class Problem:
    """An optimisation problem (hashed by identity: one compiled loop per problem object).

    ``loss = -J + penalty_weight * max(1, |J|) * penalty + fit.weight * fit
    + harmonic_cost * (soft count - 1)`` with ``J = objective(gait) / objective_scale`` and
    ``max(1, |J|)`` held constant under differentiation (``stop_gradient``): the penalty grows
    with the objective, so the balance between them (hence how far past a limit the optimum
    would sit) does not depend on how far the objective has risen above its scale (a gait
    10^2 times the baseline's bollard thrust is held to its limits as firmly as one at 2 times).

    ``objective``: a traceable ``GaitParams -> scalar``, larger is better (e.g.
    ``hydro.objective`` bound to a name and a preset), or ``None``. ``limits``: servo limits
    (``None``: unconstrained). ``power_fn``: ``GaitParams -> W`` for the power budget.
    ``joint_angles``: ``(t, GaitParams) -> (S, J)`` rad, the joint table the servo limits
    apply to, when it is not the rays' (``chain.preset_angles`` for the manta).
    ``torque_fn``: ``GaitParams -> (J,)`` N m, the peak joint torques (``diffgait.multibody``)
    held within ``limits.torque``, the servos' stall torque.
    """

    space: GaitSpace
    objective: Callable | None = None
    objective_scale: float = 1.0
    limits: losses.ServoLimits | None = None
    penalty_weight: float = 100.0
    tolerance: float = 0.01
    fit: FitTerm | None = None
    harmonic_cost: float = 0.0
    angle: str = "paper"
    samples: int = 64
    power_fn: Callable | None = None
    joint_angles: Callable | None = None
    torque_fn: Callable | None = None

    def __post_init__(self):
        if self.angle not in gaits.ANGLE_FORMS:
            raise ValueError(f"angle form {self.angle!r} is not one of {', '.join(gaits.ANGLE_FORMS)}")
        if self.objective is None and self.fit is None:
            raise ValueError("a problem needs an objective or a waveform-fitting term")
        for name in ("objective_scale", "penalty_weight", "tolerance", "harmonic_cost"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0) or (name == "objective_scale" and v == 0):
                raise ValueError(f"{name} = {v:g} must be a finite number >= 0" + (" and not 0" if name == "objective_scale" else ""))


def loss_terms(problem: Problem, raw: RawParams) -> dict:
    """All terms of the loss at one raw point (traceable): a dict of scalars.

    Keys: ``loss``, ``objective`` (raw objective, larger better), ``penalty``, ``fit``,
    ``cost``, ``feasible`` (bool), ``m``, ``count`` (soft harmonic count).
    """
    space = problem.space
    params = space.to_gait(raw)
    rays = space.rays()
    zero = jnp.zeros((), raw.frequency.dtype)
    obj = zero if problem.objective is None else jnp.asarray(problem.objective(params), dtype=zero.dtype)
    loss = -obj / problem.objective_scale
    penalty, ok = zero, jnp.asarray(True)
    if problem.limits is not None:
        margins = losses.constraint_margins(rays, params, problem.limits, samples=problem.samples,
                                            angle=problem.angle, power_fn=problem.power_fn,
                                            joint_angles=problem.joint_angles, torque_fn=problem.torque_fn)
        penalty = losses.constraint_penalty(margins, rays, problem.limits, problem.tolerance)
        ok = losses.feasible(margins)
        weight = problem.penalty_weight * jax.lax.stop_gradient(jnp.maximum(1.0, jnp.abs(obj) / problem.objective_scale))
        loss = loss + weight * penalty
    fit = zero
    if problem.fit is not None:
        fit = losses.waveform_fit_loss(params, rays, problem.fit.times, problem.fit.target, problem.angle,
                                       None if space.knots_are_rays else problem.joint_angles)
        loss = loss + problem.fit.weight * fit
    cost = zero
    if space.waveform == "gated" and problem.harmonic_cost > 0:
        cost = losses.harmonic_cost(space.gates(raw), problem.harmonic_cost)
        loss = loss + cost
    m = space.m(raw) if space.waveform != "harmonic" else jnp.ones((), zero.dtype)
    return dict(loss=loss, objective=obj, penalty=penalty, fit=fit, cost=cost, feasible=ok, m=m,
                count=space.soft_count(raw).astype(zero.dtype))


# ----------------------------------------------------------------------------- optimiser loop


@functools.lru_cache(maxsize=None)
def make_optimizer(name: str = "adam", learning_rate: float = 0.05) -> optax.GradientTransformation:
    """The optax transformation ``optax.<name>(learning_rate)`` (memoised, so loops reuse their compilation)."""
    if name not in OPTIMIZERS:
        raise ValueError(f"unknown optimiser {name!r}; known: {', '.join(OPTIMIZERS)}")
    if not (math.isfinite(learning_rate) and learning_rate > 0):
        raise ValueError(f"learning rate {learning_rate:g} must be a finite number > 0")
    return getattr(optax, name)(learning_rate)


class OptState(NamedTuple):
    """Loop state; every leaf but ``step`` and ``key`` has a leading axis of starts."""

    raw: RawParams
    opt_state: Any
    best_raw: RawParams
    best_loss: jax.Array
    step: jax.Array
    key: jax.Array


def init(problem: Problem, optimizer: optax.GradientTransformation, start: RawParams, *, starts: int = 1,
         seed: int = 0, init_scale: float = 0.5, also: RawParams | None = None) -> OptState:
    """Initial state: start 0 at ``start``, starts 1.. at ``start + init_scale * N(0, 1)`` (seeded);
    ``also``: raw points with a leading axis of k <= ``starts`` that take the last k starts' places
    (a warm start, such as another run's optimum)."""
    if int(starts) != starts or starts < 1:
        raise ValueError(f"starts = {starts} must be a whole number >= 1")
    k = 0 if also is None else int(np.shape(jax.tree_util.tree_leaves(also)[0])[0])
    if not k <= starts:
        raise ValueError(f"{k} given starts (also) do not fit in starts = {starts}")
    if not (math.isfinite(init_scale) and init_scale >= 0):
        raise ValueError(f"init scale {init_scale:g} must be a finite number >= 0")
    if int(seed) != seed or not -2**63 <= int(seed) < 2**63:
        raise ValueError(f"seed = {seed} must be a whole number in [-2^63, 2^63)")
    return _init(start, jnp.asarray(float(init_scale)), jax.random.PRNGKey(int(seed)), also, optimizer=optimizer,
                 starts=int(starts))


@functools.partial(jax.jit, static_argnames=("optimizer", "starts"))  # one program, not an eager op per leaf
def _init(start: RawParams, init_scale, seed_key, also, *, optimizer, starts: int) -> OptState:
    key, sub = jax.random.split(seed_key)
    leaves, treedef = jax.tree_util.tree_flatten(start)
    given = [None] * len(leaves) if also is None else jax.tree_util.tree_leaves(also)
    keys = jax.random.split(sub, len(leaves))
    batched = []
    for k, leaf, extra in zip(keys, leaves, given):
        leaf = jnp.asarray(leaf)
        noise = init_scale.astype(leaf.dtype) * jax.random.normal(k, (starts,) + leaf.shape, dtype=leaf.dtype)
        noise = noise.at[0].set(0.0)
        row = leaf[None] + noise
        if extra is not None:
            row = row.at[starts - extra.shape[0]:].set(jnp.asarray(extra, leaf.dtype))
        batched.append(row)
    raw = jax.tree_util.tree_unflatten(treedef, batched)
    dtype = batched[0].dtype
    with jax.numpy_dtype_promotion("standard"):  # optax's own arithmetic is not strict-clean
        opt_state = jax.vmap(optimizer.init)(raw)
    return OptState(raw=raw, opt_state=opt_state, best_raw=raw,
                    best_loss=jnp.full((starts,), jnp.inf, dtype=dtype),
                    step=jnp.zeros((), jnp.int32), key=key)


@functools.partial(jax.jit, static_argnames=("problem", "optimizer", "chunk"))
def run_chunk(state: OptState, total, *, problem: Problem, optimizer: optax.GradientTransformation,
              chunk: int):
    """Advance ``chunk`` steps (those at or past ``total`` are no-ops) under ``lax.scan``.

    Returns ``(state, record)``; ``record`` maps ``loss``, ``objective``, ``penalty``, ``m``,
    ``count`` to arrays of shape (chunk, starts) (rows past ``total`` are stale; trim them).
    """
    value_and_grad = jax.vmap(jax.value_and_grad(lambda r: _loss_aux(problem, r), has_aux=True))
    total = jnp.asarray(total, dtype=state.step.dtype)

    def body(s: OptState, _):
        (loss, aux), grad = value_and_grad(s.raw)
        with jax.numpy_dtype_promotion("standard"):  # optax mixes int counts with float decays
            updates, opt_state = jax.vmap(optimizer.update)(grad, s.opt_state, s.raw)
        raw = optax.apply_updates(s.raw, updates)
        active = s.step < total
        better = active & aux["feasible"] & (loss < s.best_loss)
        pick = lambda new, old: jnp.where(better.reshape(better.shape + (1,) * (new.ndim - 1)), new, old)  # noqa: E731
        keep = lambda new, old: jnp.where(active, new, old)  # noqa: E731
        new = OptState(raw=jax.tree_util.tree_map(keep, raw, s.raw),
                       opt_state=jax.tree_util.tree_map(keep, opt_state, s.opt_state),
                       best_raw=jax.tree_util.tree_map(pick, s.raw, s.best_raw),
                       best_loss=jnp.where(better, loss, s.best_loss),
                       step=s.step + active.astype(s.step.dtype), key=s.key)
        record = dict(loss=loss, objective=aux["objective"], penalty=aux["penalty"], m=aux["m"],
                      count=aux["count"])
        return new, record

    return jax.lax.scan(body, state, None, length=chunk)


def _loss_aux(problem, raw):
    terms = loss_terms(problem, raw)
    return terms["loss"], terms


@dataclasses.dataclass(frozen=True)
class Result:
    """Outcome of ``optimise``: the best raw point over steps and starts, and the history.

    ``raw`` (unbatched) and ``params`` (its gait, before rounding); ``start`` its index;
    ``loss`` its loss; ``final_loss`` (starts,) of every start's best; ``history`` numpy arrays
    (steps, starts) per recorded quantity; ``steps`` steps done; ``state`` the final OptState.
    ``feasible_found``: False if no start ever met every constraint (then the best last iterate
    is returned).
    """

    raw: RawParams
    params: gaits.GaitParams
    start: int
    loss: float
    final_loss: np.ndarray
    history: dict
    steps: int
    state: OptState
    feasible_found: bool


def _take(tree, i):
    return jax.tree_util.tree_map(lambda a: jnp.asarray(np.asarray(a)[i]), tree)  # in numpy: no kernel per leaf


def optimise(problem: Problem, start: RawParams, *, steps: int = 200, starts: int = 4, seed: int = 0,
             optimizer: str | optax.GradientTransformation = "adam", learning_rate: float = 0.05,
             init_scale: float = 0.5, chunk: int = 50, checkpoint=None, resume: bool = False,
             fingerprint: dict | None = None, progress=None, stop_after: int | None = None,
             cache_key: str | None = None, also: RawParams | None = None) -> Result:
    """Minimise ``loss_terms(problem, .)["loss"]`` from ``starts`` starts for ``steps`` steps.

    Args:
      problem, start: the problem and the raw point of start 0 (``GaitSpace.from_gait``).
      steps: total optimiser steps. starts: parallel starts (vmapped). seed: PRNG seed.
      optimizer: an ``OPTIMIZERS`` name (with ``learning_rate``) or any optax transformation.
      chunk: steps per compiled ``lax.scan`` call, and the checkpoint interval.
      checkpoint: a directory; the state is written there atomically after every chunk.
      resume: continue from the checkpoint in that directory (its settings must match).
      fingerprint: JSON-able settings stored with the checkpoint and compared on resume.
      progress: ``progress(done, steps)`` after every chunk (``diffgait._progress``: a bar or a
        heartbeat); None (or False): nothing is said.
      stop_after: stop once this many steps are done (as if killed after that checkpoint).
      cache_key: text that fixes ``problem`` (its settings and robot), so the loop's program is
        kept on disk and a later process skips its trace (``diffgait._aot``); ``None``: not kept.
        Only with a named optimizer.
      also: raw points (leading axis k <= ``starts``) in place of the last k seeded starts (``init``).
    """
    steps, chunk = int(steps), int(chunk)
    if steps < 0:
        raise ValueError(f"steps = {steps} must be >= 0")
    if chunk < 1:
        raise ValueError(f"checkpoint interval (chunk) = {chunk} must be >= 1")
    if isinstance(optimizer, str):
        opt_label = {"optimizer": optimizer, "learning_rate": float(learning_rate)}
        optimizer = make_optimizer(optimizer, float(learning_rate))
    else:
        opt_label = {"optimizer": "custom"}
        cache_key = None  # nothing names a custom transformation
    state = init(problem, optimizer, start, starts=starts, seed=seed, init_scale=init_scale, also=also)
    meta = {"format": _CHECKPOINT_FORMAT, "version": _CHECKPOINT_VERSION, "starts": int(starts), "seed": int(seed),
            "chunk": chunk, "init_scale": float(init_scale), **opt_label,
            "leaves": [[list(np.shape(a)), str(np.asarray(a).dtype)] for a in jax.tree_util.tree_leaves(state)],
            **(fingerprint or {})}
    names = ("loss", "objective", "penalty", "m", "count")
    history = {k: np.zeros((0, int(starts))) for k in names}
    path = None if checkpoint is None else Path(checkpoint) / CHECKPOINT_NAME
    if path is not None:
        if resume:
            state, history = _load_checkpoint(path, state, meta)
        elif path.exists():
            raise ValueError(f"{path} already holds a checkpoint; pass --resume to continue it or choose another directory")
    elif resume:
        raise ValueError("resume needs a checkpoint directory")
    done = int(state.step)
    if progress:
        progress(done, steps)
    while done < steps and (stop_after is None or done < stop_after):
        if cache_key is None:
            state, record = run_chunk(state, steps, problem=problem, optimizer=optimizer, chunk=chunk)
        else:  # the loop's program traced once per machine (diffgait._aot)
            state, record = _aot.call("optimise_chunk", functools.partial(run_chunk, problem=problem,
                                                                          optimizer=optimizer, chunk=chunk),
                                      (state, jnp.asarray(steps, jnp.int32)),
                                      static=f"{cache_key}|{json.dumps(opt_label, sort_keys=True)}|{chunk}")
        new = int(state.step)
        history = {k: np.concatenate([history[k], np.asarray(record[k], dtype=float)[: new - done]]) for k in names}
        done = new
        if path is not None:
            _save_checkpoint(path, state, history, meta)
        if progress:
            progress(done, steps)
        _interrupt.check()  # after the checkpoint: a Ctrl-C that something swallowed still stops here
    found = bool(np.any(np.isfinite(np.asarray(state.best_loss))))
    if found:
        best = np.asarray(state.best_loss)
        i = int(np.argmin(best))
        raw = _take(state.best_raw, i)
    else:  # nothing feasible: the lowest last iterate
        last = jax.vmap(lambda r: _loss_aux(problem, r)[0])(state.raw)
        best = np.asarray(last)
        i = int(np.nanargmin(best)) if np.any(np.isfinite(best)) else 0
        raw = _take(state.raw, i)
    return Result(raw=raw, params=problem.space.to_gait(raw), start=i, loss=float(best[i]), final_loss=best,
                  history=history, steps=done, state=state, feasible_found=found)


def _save_checkpoint(path: Path, state: OptState, history: dict, meta: dict) -> None:
    leaves = jax.tree_util.tree_leaves(state)
    arrays = {f"leaf{i:04d}": np.asarray(a) for i, a in enumerate(leaves)}
    arrays.update({f"history_{k}": v for k, v in history.items()})
    arrays["meta"] = np.asarray(json.dumps(meta, sort_keys=True))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    _io.atomic_write_bytes(path, buf.getvalue())


def _flat(d: dict, prefix: str = "") -> dict:
    """``{"config": {"seed": 1}}`` -> ``{"config.seed": 1}`` (so a mismatch names one setting)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _load_checkpoint(path: Path, template: OptState, meta: dict):
    if not path.exists():
        raise ValueError(f"no checkpoint to resume: {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        saved = json.loads(str(data["meta"]))
    except Exception as e:  # a truncated, foreign or corrupt file
        raise ValueError(f"{path} is not a readable diffgait checkpoint ({type(e).__name__})") from None
    if saved.get("format") != _CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a diffgait optimise checkpoint")
    if saved.get("version") != _CHECKPOINT_VERSION:
        raise ValueError(f"{path} has checkpoint version {saved.get('version')!r}; this diffgait reads version "
                         f"{_CHECKPOINT_VERSION}: start a new run in another directory")
    saved, meta = _flat(saved), _flat(json.loads(json.dumps(meta)))
    first = ("diffgait_version", "preset")
    for key in [k for k in first if k in saved or k in meta] + sorted((set(saved) | set(meta)) - set(first)):
        if saved.get(key) != meta.get(key):
            raise ValueError(f"checkpoint {path} was written with {key} = {json.dumps(saved.get(key))}, this run has "
                             f"{key} = {json.dumps(meta.get(key))}; resume with the same settings or use another directory")
    leaves, treedef = jax.tree_util.tree_flatten(template)
    loaded = [jnp.asarray(data[f"leaf{i:04d}"], dtype=jnp.asarray(a).dtype) for i, a in enumerate(leaves)]
    history = {k[len("history_"):]: v for k, v in data.items() if k.startswith("history_")}
    return jax.tree_util.tree_unflatten(treedef, loaded), history


# ----------------------------------------------------------------------------- finishing


def project_to_limits(rays: gaits.Rays, params: gaits.GaitParams, limits: losses.ServoLimits, *,
                      angle: str = "paper", samples: int = 1024, power_fn: Callable | None = None,
                      joint_angles: Callable | None = None, safety: float = 1e-6,
                      chain_envelope: bool = False, torque_fn: Callable | None = None) -> gaits.GaitParams:
    """Scale the gait (eagerly) until the servo limits hold on a ``samples`` grid.

    1. Rays (when the joints are the rays): per ray,
       ``s_i = min(1, k angle_i / peak|theta_i|, k speed / peak|theta_i'|)`` with
       ``k = (1 - safety) (1 - (pi H / samples)^2 / 2)`` (H harmonics: the grid's largest
       shortfall on a peak of a degree-H trigonometric polynomial, so the limits hold between
       the samples too); the
       amplitude ``A_i`` becomes ``s_i A_i`` (``angle="paper"``, exact) or ``f_e`` becomes
       ``s_i f_e`` (``"exact"``, conservative by the convexity of arcsin).
    2. Any joint still over the speed limit (a chain's joint, whose wave is fixed): the
       frequency is scaled by ``min(speed / peak|theta'|)``; over a period the angles do not
       depend on f and the rates are proportional to it, so this is exact.
    3. ``chain_envelope`` (the knots are a serial chain's joints, ``envelope_knots``): a joint
       still over its angle limit lowers the whole envelope by a bisected factor (30 halvings;
       a chain's joint angles grow with the envelope, though not in proportion).
    4. With a power budget, a global amplitude factor is bisected (30 halvings); with a torque
       limit and ``torque_fn``, likewise until the peak joint torque is within the stall torque.
    Angle limits on a chain carried by a ray (the manta's) cannot be met by scaling the fin's
    envelope and are left to the margins.
    The envelope returned is a ``ControlPointEnvelope`` at the rays.
    """
    x = np.asarray(rays.positions, dtype=float)
    r = np.asarray(rays.lengths, dtype=float)
    fe = np.asarray(params.envelope(rays.positions), dtype=float)

    @jax.jit  # one compiled peak check for the bisections below (a chain's joints are costly eagerly)
    def _peaks(p):
        t = losses.cycle_times(p.frequency, samples)
        theta, rate = losses.ray_angle_rates(t, rays, p, angle, joint_angles)
        return jnp.max(jnp.abs(theta), axis=0), jnp.max(jnp.abs(rate), axis=0)

    def peaks(p):
        a, r = _peaks(p)
        return np.asarray(a), np.asarray(r)

    def scaled(factor):
        if chain_envelope:
            values = factor * fe
        elif angle == "paper":
            values = r * np.sin(factor * np.arcsin(np.clip(fe / r, -1, 1)))
        else:
            values = factor * fe
        return dataclasses.replace(params, envelope=waves.ControlPointEnvelope(jnp.asarray(values), tuple(x)))

    # The peaks are taken on a grid. A ray angle of the paper form is a trigonometric polynomial
    # of degree H in time, as is its rate, so its true peak exceeds the grid's by at most a factor
    # 1 / (1 - (pi H / samples)^2 / 2) (Bernstein's inequality at the nearest sample): scale by that too.
    H = int(params.harmonics) if params.m is not None and params.harmonics is not None else 1
    keep = (1 - safety) * (1 - 0.5 * (math.pi * H / samples) ** 2)
    s = np.ones_like(r)
    if joint_angles is None:
        peak, peak_rate = peaks(params)
        with np.errstate(divide="ignore"):
            s = np.minimum.reduce([s, np.asarray(limits.angle) / peak * keep, limits.speed / peak_rate * keep])
    out = scaled(s)
    peak_rate = peaks(out)[1]
    if np.any(peak_rate > limits.speed * keep):
        factor = float(np.min(limits.speed / peak_rate)) * keep
        out = dataclasses.replace(out, frequency=jnp.asarray(float(out.frequency) * factor))
        params = dataclasses.replace(params, frequency=out.frequency)
    if chain_envelope:
        lim = np.asarray(limits.angle) * keep
        if np.any(peaks(out)[0] > lim):
            lo, hi = 0.0, 1.0
            for _ in range(30):
                mid = (lo + hi) / 2
                lo, hi = (mid, hi) if np.all(peaks(scaled(s * mid))[0] <= lim) else (lo, mid)
            s = s * lo
            out = scaled(s)
    if limits.power is not None and power_fn is not None and float(power_fn(out)) > limits.power:
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if float(power_fn(scaled(s * mid))) <= limits.power else (lo, mid)
        s = s * lo
        out = scaled(s)
    if limits.torque is not None and torque_fn is not None:  # torques grow with the amplitude: bisect it
        over = lambda p: float(np.max(np.asarray(torque_fn(p)))) > limits.torque * (1 - safety)  # noqa: E731
        if over(out):
            lo, hi = 0.0, 1.0
            for _ in range(20):
                mid = (lo + hi) / 2
                lo, hi = (lo, mid) if over(scaled(s * mid)) else (mid, hi)
            out = scaled(s * lo)
    return out


def finalise(problem: Problem, raw: RawParams, *, samples: int = 1024) -> tuple[gaits.GaitParams, dict]:
    """The exportable gait of a raw point: harmonics rounded, projected onto the limits.

    Returns ``(params, margins)`` with the margins on a ``samples``-point grid (numpy).
    """
    params = rounded_gait(problem.space, raw)
    rays = problem.space.rays()
    if problem.limits is None:
        return params, {}
    params = project_to_limits(rays, params, problem.limits, angle=problem.angle, samples=samples,
                               power_fn=problem.power_fn, joint_angles=problem.joint_angles,
                               chain_envelope=not problem.space.knots_are_rays, torque_fn=problem.torque_fn)
    margins = losses.constraint_margins(rays, params, problem.limits, samples=samples, angle=problem.angle,
                                        power_fn=problem.power_fn, joint_angles=problem.joint_angles,
                                        torque_fn=problem.torque_fn)
    return params, {k: np.asarray(v) for k, v in margins.items()}
