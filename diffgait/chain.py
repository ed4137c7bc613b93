"""Planar serial open chains on a body wave (Section II-A, III, IV; Fig. 2, 11).

A chain of ``n`` rigid links of lengths ``r_1 .. r_n`` joined by revolute joints follows the
body wave ``y = f(x, t)`` (eq 1, 10; ``diffgait.waves.body_wave``, both directions, harmonic
or non-harmonic). At every instant the joints are placed on the curve:

    P_0 = (x_b, f(x_b, t)),     P_i = (x_i, f(x_i, t)),     |P_i - P_{i-1}| = r_i,

with ``x_b`` the chain's base (0 in the paper; a serial robot's head length, x measured from
the nose, ``Chain.base``) and ``x_i`` the first crossing of the circle of radius ``r_i`` about ``P_{i-1}`` by the
graph of ``f`` to the right of ``x_{i-1}``. The residual
``g(x) = (x - x_{i-1})^2 + (f(x, t) - y_{i-1})^2 - r_i^2`` is ``-r_i^2 < 0`` at
``x_{i-1}`` and ``>= 0`` at ``x_{i-1} + r_i``, so on an unbounded wave a root always exists.
What can fail is the body: the wave only spans the active length ``R`` (Sec. IV), so a chain
whose far end would pass ``x = R`` at some instant is longer than the wave can hold
(``check_chain`` refuses it, naming the joint).

Angles (Sec. III: serial chains are driven by RELATIVE angles). The absolute angle of link i
is the direction of ``P_i - P_{i-1}`` from the +x axis; the relative angle of joint i is the
turn from link i-1 to link i (joint 1 from the body's x axis, so its relative and absolute
angles coincide). Both in radians.

Differentiability. Each crossing is bracketed on a 32-point grid over ``(x_{i-1}, x_{i-1} + r_i]``
(so an exit and re-entry of the circle closer together than ``r_i / 32`` is not seen: waves
that wiggle that fast within one link are outside what a rigid chain can follow), bisected
to float precision and polished by Newton steps, then wrapped in ``jax.lax.custom_root``: its
derivatives with respect to everything the residual closes over (the wave's envelope,
wavelength, frequency, m, the time, the link lengths, the previous joint) come from the
implicit function theorem, ``dx_i = -g_theta dtheta / g_x``, not from the iterations.
``method="newton"`` instead differentiates through a fixed count of unrolled Newton steps
from a chord guess; ``tests/test_chain.py`` shows with ``check_grads`` that the implicit
derivative matches finite differences of the converged solution, and that a short unrolled
Newton count does not (its gradient is that of an unconverged approximation), which is why
the implicit form is the default.

Joint harmonics. Over one period ``T = 1/f`` each joint angle is periodic; its sine series
``theta_i(t) = c_i + sum_j A_ij sin(2 pi j f t + phi_ij)`` gives the paper's drive
``theta_i = A^s_i sin(2 pi f t + phi^s_i)`` (Sec. IV) as the first term. For the sine, and
the non-harmonic wave at m = 1 (a symmetric hump), the wave satisfies
``f(x, t + T/2) = -f(x, t)``, so the chain mirrors every half period and the even harmonics
and the mean vanish; the higher odd harmonics carry what the chain's geometry adds to the
wave (``JointHarmonics.higher_fraction``). For m != 1 the wave loses that symmetry and the
joints carry even harmonics too. Every unit waveform here is odd, ``W(-u) = -W(u)``, so
backward swimming mirrors forward in phase: ``f_back(x, t) = -f_fwd(x, -t)``, hence
``theta_back(t) = -theta_fwd(-t)``: the same amplitudes, negated phases.

The manta (``robots.PRESETS["manta"]``): the flapping chain sits on the middle ray. Chosen
rule (the paper does not say): the chain rides on the undulating ray, so the middle ray's
base servo plays the SUM of its parallel-ray undulation angle (eq 4 or 11, at x = 100 mm)
and the chain's first joint angle (the flapping of eq 12); the second joint plays the chain's
relative angle unchanged, since a rotation of the base does not change a relative angle.
This superposes the two rajiform modes (undulation plus flapping, Sec. IV) and keeps the fin's
undulation continuous across the three rays. The flapping wave runs along the ray (its own x,
from the ray's root), with its own envelope and wavelength from the preset's ``ChainSpec``;
frequency, waveform and direction are shared with the undulation.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from diffgait import gaits, nonharmonic, waves

__all__ = [
    "Chain",
    "JointHarmonics",
    "CHAIN_METHODS",
    "chain_wave",
    "chain_joints",
    "link_angles",
    "relative_angles",
    "chain_angles",
    "forward_kinematics",
    "check_chain",
    "check_fits",
    "cycle_times",
    "joint_harmonics",
    "chain_harmonics",
    "harmonic_drive",
    "chain_params",
    "preset_chain",
    "preset_joint_names",
    "preset_joint_limits",
    "preset_angles",
    "check_angle_limits",
]

CHAIN_METHODS = ("implicit", "newton")
_GRID = 32
_BISECT = 48
_POLISH = 3


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Chain:
    """A planar serial open chain: link lengths ``(n,)`` in m, leaves a gradient can reach.

    ``active_length``: the body length R (m) the wave spans, or ``None`` for an unbounded wave
    (only used by ``check_chain``). ``joint_names`` (static): names for messages and tables.
    ``base``: the x (m) of ``P_0``, where the first link starts on the wave (``None``: 0, the
    paper's chain; a serial robot's head length, with x measured from the nose).
    """

    link_lengths: jax.Array
    active_length: jax.Array | None = None
    joint_names: tuple[str, ...] | None = dataclasses.field(default=None, metadata=dict(static=True))
    base: jax.Array | None = None

    @classmethod
    def from_spec(cls, spec) -> "Chain":
        """The chain of a preset's ``robots.ChainSpec``."""
        return cls(jnp.asarray(spec.link_lengths), jnp.asarray(spec.active_length), tuple(spec.joint_names),
                   jnp.asarray(spec.head_length))

    def name(self, i: int) -> str:
        """``"joint i+1 (name)"`` for messages."""
        label = f"joint {i + 1}"
        if self.joint_names is not None and i < len(self.joint_names):
            label += f" ({self.joint_names[i]})"
        return label


class JointHarmonics(NamedTuple):
    """Sine series of joint angles over one period: ``theta = mean + sum_j A_j sin(j w t + phi_j)``.

    mean: (J,) rad. amplitude, phase: (J, H) rad (harmonic j = 1..H in column j-1).
    higher_fraction: (J,) share of the angle's variance carried by harmonics >= 2 (all of
    them the samples resolve, by Parseval), dimensionless. first_harmonic_error: (J,) rad,
    the largest ``|theta - mean - A_1 sin(w t + phi_1)|`` over the samples.
    """

    mean: jax.Array
    amplitude: jax.Array
    phase: jax.Array
    higher_fraction: jax.Array
    first_harmonic_error: jax.Array


def chain_wave(params: gaits.GaitParams):
    """``y(x, t)`` in m (x m, t s) of the gait's body wave (eq 1 / 10, ``waves.body_wave``)."""

    def wave(x, t):
        return waves._body_wave(x, t, params.envelope, params.wavelength, params.frequency,
                                m=params.m, harmonics=params.harmonics, backward=params.backward,
                                nodal_point=params.nodal_point)  # checked where the gait entered

    return wave


def _crossing_bracket(g, x0, r):
    """``(lo, hi)`` of width r / _GRID around the first sign change of g on (x0, x0 + r]."""
    s = jnp.arange(1, _GRID + 1, dtype=r.dtype) / _GRID
    vals = jax.vmap(g)(x0 + r * s)
    # g(x0 + r) >= 0 in exact arithmetic; rounding can make it -0-ish, so the end always qualifies
    ok = (vals >= 0).at[-1].set(True)
    k = jnp.argmax(ok)
    kf = k.astype(r.dtype)
    return x0 + r * kf / _GRID, x0 + r * (kf + 1) / _GRID


def _bracketed_root(g, x0, r):
    """Root of g by grid bracket, bisection and clamped Newton polishing (no gradient used)."""
    lo, hi = _crossing_bracket(g, x0, r)

    def bisect(_, b):
        lo, hi = b
        mid = 0.5 * (lo + hi)
        neg = g(mid) < 0
        return jnp.where(neg, mid, lo), jnp.where(neg, hi, mid)

    lo, hi = jax.lax.fori_loop(0, _BISECT, bisect, (lo, hi))
    dg = jax.grad(g)

    def polish(_, x):
        d = dg(x)
        step = jnp.where(d != 0, g(x) / jnp.where(d != 0, d, 1.0), 0.0)
        return jnp.clip(x - step, lo, hi)

    return jax.lax.fori_loop(0, _POLISH, polish, 0.5 * (lo + hi))


def _next_joint(wave, t, x0, y0, r, method: str, newton_steps: int):
    def g(x):
        return (x - x0) ** 2 + (wave(x, t) - y0) ** 2 - r**2

    if method == "implicit":
        guess = x0 + r
        x = jax.lax.custom_root(g, guess, lambda f, _: _bracketed_root(f, x0, r), lambda lin, v: v / lin(1.0))
    else:
        # chord guess along the local secant, then unrolled Newton (differentiated through)
        slope = (wave(x0 + 1e-3 * r, t) - y0) / (1e-3 * r)
        x = x0 + r / jnp.sqrt(1 + slope**2)
        dg = jax.grad(g)
        x = jax.lax.fori_loop(0, newton_steps, lambda _, x: x - g(x) / dg(x), x)
    return x, wave(x, t)


def _joints_one(t, link_lengths, base, params, method, newton_steps):
    wave = chain_wave(params)
    x0 = jnp.asarray(base, dtype=link_lengths.dtype)
    y0 = wave(x0, t)

    def step(carry, r):
        x, y = carry
        xn, yn = _next_joint(wave, t, x, y, r, method, newton_steps)
        return (xn, yn), jnp.stack([xn, yn])

    _, pts = jax.lax.scan(step, (x0, y0), link_lengths)
    return jnp.concatenate([jnp.stack([x0, y0])[None], pts], axis=0)


@jax.jit
def _joints_implicit(t, link_lengths, base, params):
    return jax.vmap(lambda ti: _joints_one(ti, link_lengths, base, params, "implicit", 0))(t)


def _joints_newton(t, link_lengths, base, params, newton_steps):
    return jax.vmap(lambda ti: _joints_one(ti, link_lengths, base, params, "newton", newton_steps))(t)


_joints_newton_jit = jax.jit(_joints_newton, static_argnums=4)


def chain_joints(t, chain: Chain, params: gaits.GaitParams, *, method: str = "implicit", newton_steps: int = 4):
    """Joint positions ``P_0 .. P_n`` on the wave at times t.

    Args:
      t: times in s, any shape S.
      chain: the links (m).
      params: the body wave (envelope, wavelength, frequency, waveform, direction).
      method: ``"implicit"`` (default; derivatives by the implicit function theorem) or
        ``"newton"`` (``newton_steps`` unrolled Newton steps, differentiated through).

    Returns:
      array of shape ``S + (n + 1, 2)``: ``[..., i, 0]`` = x_i, ``[..., i, 1]`` = y_i, in m.
    """
    if method not in CHAIN_METHODS:
        raise ValueError(f"chain solve method {method!r} is not one of {', '.join(CHAIN_METHODS)}")
    _check_links(chain)
    return _chain_joints(t, chain, params, method, newton_steps)


def _chain_joints(t, chain: Chain, params: gaits.GaitParams, method: str = "implicit", newton_steps: int = 4):
    """``chain_joints`` on values already checked (no validation)."""
    lengths = jnp.asarray(chain.link_lengths)
    if not jnp.issubdtype(lengths.dtype, jnp.floating):
        lengths = lengths.astype(jnp.result_type(float))
    t = jnp.asarray(t)
    if not jnp.issubdtype(t.dtype, jnp.floating):
        t = t.astype(lengths.dtype)
    flat = t.reshape(-1)
    base = jnp.zeros((), lengths.dtype) if chain.base is None else jnp.asarray(chain.base, lengths.dtype)
    if method == "implicit":
        pts = _joints_implicit(flat, lengths, base, params)
    else:
        pts = _joints_newton_jit(flat, lengths, base, params, int(newton_steps))
    return pts.reshape(t.shape + pts.shape[-2:])


def link_angles(joints):
    """Absolute link angles from the +x axis, rad: ``(..., n + 1, 2) -> (..., n)``."""
    d = jnp.diff(joints, axis=-2)
    return jnp.arctan2(d[..., 1], d[..., 0])


def relative_angles(joints):
    """Relative joint angles, rad: joint 1 from the +x axis, joint i from link i-1 to link i.

    ``(..., n + 1, 2) -> (..., n)``; computed as ``atan2(u_{i-1} x u_i, u_{i-1} . u_i)`` of the
    link vectors (with ``u_0 = +x``), so no angle wrapping is needed.
    """
    d = jnp.diff(joints, axis=-2)
    ex = jnp.zeros_like(d[..., :1, :]).at[..., 0].set(1.0)
    prev = jnp.concatenate([ex, d[..., :-1, :]], axis=-2)
    cross = prev[..., 0] * d[..., 1] - prev[..., 1] * d[..., 0]
    dot = prev[..., 0] * d[..., 0] + prev[..., 1] * d[..., 1]
    return jnp.arctan2(cross, dot)


def chain_angles(t, chain: Chain, params: gaits.GaitParams, *, relative: bool = True, method: str = "implicit"):
    """Joint angles (rad) of the chain on the wave at times t: shape ``S + (n,)``.

    ``relative=True`` (default): the relative angles a serial chain's servos play (Sec. III);
    ``False``: the absolute link angles.
    """
    joints = chain_joints(t, chain, params, method=method)
    return _biased(relative_angles(joints) if relative else link_angles(joints), params.bias, relative)


def _chain_angles(t, chain: Chain, params: gaits.GaitParams, relative: bool = True):
    """``chain_angles`` (implicit solve) of a chain and gait already checked."""
    joints = _chain_joints(t, chain, params)
    return _biased(relative_angles(joints) if relative else link_angles(joints), params.bias, relative)


def _biased(angles, bias, relative: bool):
    """The gait's bias on the chain's angles: each relative angle plus its joint's offset, so a
    link's absolute angle plus the sum of the offsets up to it."""
    if bias is None:
        return angles
    b = jnp.broadcast_to(jnp.asarray(bias, dtype=angles.dtype), angles.shape[-1:])
    return angles + (b if relative else jnp.cumsum(b))


def forward_kinematics(angles, link_lengths, base=None, *, relative: bool = True):
    """Joint positions from joint angles: ``(..., n) -> (..., n + 1, 2)`` in m.

    ``base``: ``P_0`` as ``(..., 2)`` (default the origin); ``relative``: whether ``angles`` are
    relative (summed along the chain) or absolute.
    """
    angles = jnp.asarray(angles)
    absolute = jnp.cumsum(angles, axis=-1) if relative else angles
    r = jnp.asarray(link_lengths)
    steps = jnp.stack([r * jnp.cos(absolute), r * jnp.sin(absolute)], axis=-1)
    if base is None:
        base = jnp.zeros(steps.shape[:-2] + (2,), dtype=steps.dtype)
    base = jnp.broadcast_to(jnp.asarray(base), steps.shape[:-2] + (2,))
    return jnp.concatenate([base[..., None, :], base[..., None, :] + jnp.cumsum(steps, axis=-2)], axis=-2)


def _check_links(chain: Chain) -> None:
    lengths = nonharmonic._concrete(chain.link_lengths)
    if lengths is None:
        return
    lengths = np.atleast_1d(lengths)
    if lengths.ndim != 1 or lengths.size < 1:
        raise ValueError(f"link lengths must be a non-empty 1-D sequence, got shape {lengths.shape}")
    bad = ~np.isfinite(lengths) | (lengths <= 0)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ValueError(f"link {i + 1} of {chain.name(i)} has length {float(lengths[i]) * 1e3:g} mm; "
                         "a link length must be a finite number > 0")


def check_chain(chain: Chain, params: gaits.GaitParams, samples: int = 64) -> None:
    """Validate concrete inputs: positive links, a valid wave, and a chain the wave can hold.

    Solves the chain at ``samples`` instants of one period; a joint whose x passes the active
    length R at any instant means the links are longer than the wave over the body, and the
    ``ValueError`` names that joint, where and when. Traced values pass.
    """
    _check_links(chain)
    gaits.check_gait(gaits.Rays(jnp.zeros((0,)), jnp.zeros((0,))), params)
    lengths = nonharmonic._concrete(chain.link_lengths)
    gaits.check_bias(params.bias, None if lengths is None else int(np.size(lengths)), "joints")
    check_fits(chain, params, samples)


def check_fits(chain: Chain, params: gaits.GaitParams, samples: int = 64) -> None:
    """The part of ``check_chain`` a validated robot and gait still need: that the wave holds the
    chain (no joint passes the active length R at any of ``samples`` instants of a period)."""
    R = nonharmonic._concrete(chain.active_length) if chain.active_length is not None else None
    f = nonharmonic._concrete(params.frequency)
    if R is None or f is None or nonharmonic._concrete(chain.link_lengths) is None:
        return
    R = float(R)
    if not (math.isfinite(R) and R > 0):
        raise ValueError(f"active length R = {R * 1e3:g} mm must be a finite number > 0")
    t = _cycle_times(float(f), samples)
    try:
        pts = np.asarray(_chain_joints(t, chain, params))
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return
    if not np.all(np.isfinite(pts)):
        raise ValueError("the chain solve is not finite for this wave; check the envelope")
    over = pts[:, 1:, 0] > R * (1 + 1e-12)
    if np.any(over):
        k, i = np.unravel_index(int(np.argmax(np.where(over, pts[:, 1:, 0], -np.inf))), over.shape)
        total = float(np.sum(np.asarray(chain.link_lengths)))
        raise ValueError(
            f"{chain.name(int(i))} would sit at x = {pts[k, i + 1, 0] * 1e3:.4g} mm at t = {t[k]:.4g} s, beyond the "
            f"active length R = {R * 1e3:g} mm: the links (total {total * 1e3:g} mm) are longer than the wave can hold"
        )


def cycle_times(frequency: float, samples: int) -> np.ndarray:
    """``samples`` instants ``k T / samples`` spanning one period ``T = 1/frequency`` (end excluded), s."""
    waves.check_positive("frequency", frequency, "Hz")
    if int(samples) != samples or samples < 3:
        raise ValueError(f"samples = {samples} must be a whole number >= 3")
    return _cycle_times(frequency, samples)


def _cycle_times(frequency: float, samples: int) -> np.ndarray:
    return np.arange(int(samples)) / (float(frequency) * int(samples))


def _safe_polar(a, b):
    """``(hypot(a, b), atan2(b, a))`` with finite gradients at the origin."""
    s = a * a + b * b
    ok = s > 0
    amp = jnp.where(ok, jnp.sqrt(jnp.where(ok, s, 1.0)), 0.0)
    phase = jnp.arctan2(jnp.where(ok, b, 0.0), jnp.where(ok, a, 1.0))
    return amp, phase


def joint_harmonics(angles, n_harmonics: int = 5) -> JointHarmonics:
    """Sine series of angles sampled uniformly over exactly one period.

    Args:
      angles: ``(N, J)`` rad at ``t_k = k T / N`` (e.g. ``cycle_times``), N >= 2 n_harmonics + 1.
      n_harmonics: H, how many harmonics to return (static).

    Returns:
      ``JointHarmonics`` with phases for ``theta = mean + sum_j A_j sin(2 pi j t / T + phi_j)``.
    """
    angles = jnp.asarray(angles)
    n = angles.shape[0]
    H = int(n_harmonics)
    if H < 1 or n < 2 * H + 1:
        raise ValueError(f"{n} samples cannot resolve {H} harmonic(s): need at least {2 * H + 1}")
    k = jnp.arange(n, dtype=angles.dtype)
    j = jnp.arange(1, n // 2 + 1, dtype=angles.dtype)
    arg = 2 * math.pi * k[:, None] * j[None, :] / n  # (N, N/2)
    mean = jnp.mean(angles, axis=0)
    a = 2 / n * jnp.einsum("kj,ki->ij", jnp.sin(arg), angles)  # (J, N/2) sine parts
    b = 2 / n * jnp.einsum("kj,ki->ij", jnp.cos(arg), angles)  # cosine parts
    amp_all, phase_all = _safe_polar(a, b)
    var = jnp.mean((angles - mean) ** 2, axis=0)
    safe_var = jnp.where(var > 0, var, 1.0)
    higher = jnp.where(var > 0, 1 - amp_all[:, 0] ** 2 / (2 * safe_var), 0.0)
    fit = mean + amp_all[:, 0] * jnp.sin(arg[:, :1] + phase_all[:, 0])
    err = jnp.max(jnp.abs(angles - fit), axis=0)
    return JointHarmonics(mean, amp_all[:, :H], phase_all[:, :H], jnp.clip(higher, 0.0, 1.0), err)


def harmonic_drive(t, harmonics: JointHarmonics, frequency, n_terms: int | None = None):
    """Angles ``mean + sum_{j <= n_terms} A_j sin(2 pi j f t + phi_j)``, rad, shape ``S + (J,)``.

    ``n_terms = 1`` is the paper's serial drive ``A^s_i sin(2 pi f t + phi^s_i)``.
    """
    available = harmonics.amplitude.shape[-1]
    H = available if n_terms is None else int(n_terms)
    if n_terms is not None and (H != n_terms or not 1 <= H <= available):
        raise ValueError(f"n_terms = {n_terms} must be a whole number from 1 to {available} (the harmonics given)")
    t = jnp.asarray(t)
    j = jnp.arange(1, H + 1, dtype=harmonics.amplitude.dtype)
    arg = 2 * math.pi * frequency * t[..., None, None] * j + harmonics.phase[:, :H]
    return harmonics.mean + jnp.sum(harmonics.amplitude[:, :H] * jnp.sin(arg), axis=-1)


def chain_harmonics(chain: Chain, params: gaits.GaitParams, n_harmonics: int = 5, samples: int = 256,
                    *, relative: bool = True) -> JointHarmonics:
    """Joint harmonics of the chain's (relative) angles over one period (phases in rad).

    Differentiable in the chain and the wave; ``samples`` instants per period (static).
    """
    _check_links(chain)
    return _chain_harmonics(chain, params, n_harmonics, samples, relative)


def _chain_harmonics(chain: Chain, params: gaits.GaitParams, n_harmonics: int = 5, samples: int = 256,
                     relative: bool = True) -> JointHarmonics:
    """``chain_harmonics`` of a chain and gait already checked."""
    f = params.frequency
    k = jnp.arange(int(samples), dtype=jnp.asarray(chain.link_lengths).dtype)
    t = k / (f * int(samples))
    return joint_harmonics(_chain_angles(t, chain, params, relative), n_harmonics)


# ---- presets ---------------------------------------------------------------------------------


def preset_chain(preset) -> Chain:
    """The ``Chain`` of a preset with a serial chain (``ValueError`` for a parallel one)."""
    if preset.chain is None:
        raise ValueError(f"preset {preset.name!r} has no serial chain")
    return Chain.from_spec(preset.chain)


def chain_params(preset, params: gaits.GaitParams) -> gaits.GaitParams:
    """The gait of the preset's chain from its ray gait ``params``.

    For a serial preset the chain's wave is the preset's wave, so ``params`` is returned as is
    (with any overrides). For a hybrid (the manta) the chain keeps its own envelope and
    wavelength (eq 12: 0.001 x^2 mm, 1200 mm) and shares frequency, waveform and direction;
    its bias, one per column of the joint table, is added to that table (``preset_angles``).
    """
    if preset.kind == "hybrid":
        return dataclasses.replace(params, envelope=preset.chain.envelope,
                                   wavelength=jnp.asarray(preset.chain.wavelength), bias=None)
    return params


def preset_joint_names(preset) -> list[str]:
    """Column names of the preset's joint table (the manta: ray1, ray2, ray2_joint2, ray3)."""
    if preset.kind == "parallel":
        return list(preset.ray_names)
    if preset.kind == "serial":
        return list(preset.chain.joint_names)
    k = preset.chain_on_ray
    return list(preset.ray_names[:k]) + list(preset.chain.joint_names) + list(preset.ray_names[k + 1:])


def preset_joint_limits(preset) -> np.ndarray:
    """Per-column angle limits (rad) matching ``preset_joint_names``; a ray carrying a chain gets
    the stricter of the ray's and the chain's first joint's limit."""
    if preset.kind == "parallel":
        return np.asarray(preset.ray_limits, dtype=float)
    if preset.kind == "serial":
        return np.asarray(preset.chain.joint_limits, dtype=float)
    k = preset.chain_on_ray
    lim = list(preset.chain.joint_limits)
    lim[0] = min(lim[0], preset.ray_limits[k])
    return np.asarray(list(preset.ray_limits[:k]) + lim + list(preset.ray_limits[k + 1:]), dtype=float)


def _chain_table(t, preset, params, angle):
    chain = preset_chain(preset)
    cp = chain_params(preset, params)
    check_chain(chain, cp)
    if angle == "exact" or (cp.m is not None and cp.harmonics is None):
        return _chain_angles(t, chain, cp)
    n_terms = 1 if cp.m is None else int(cp.harmonics)
    h = _chain_harmonics(chain, cp, n_harmonics=n_terms, samples=max(64, 16 * n_terms))  # 64 resolve the series to 1e-8
    return harmonic_drive(t, h, cp.frequency)


def preset_angles(t, preset, params: gaits.GaitParams, angle: str = "paper"):
    """Joint-angle table of any preset: shape ``S + (J,)`` rad, columns ``preset_joint_names``.

    * parallel rays: ``gaits.ray_angles`` (absolute angles, eq 4 / 11).
    * serial chain: relative angles; ``angle="exact"`` places every joint on the wave,
      ``angle="paper"`` drives each joint by its harmonics up to the gait's count (the first
      harmonic alone, ``A^s sin(2 pi f t + phi^s)``, for the harmonic gait; Sec. IV).
    * hybrid (the manta): the ray carrying the chain plays undulation + flapping joint 1,
      the next column the chain's joint 2 (module doc).

    The gait's bias (``GaitParams.bias``, one value or one per column) is added to every column.
    """
    t = jnp.asarray(t)
    if preset.kind == "parallel":
        return gaits.ray_angles(t, preset.rays(), params, angle)  # its one check of the gait
    if angle not in gaits.ANGLE_FORMS:
        raise ValueError(f"angle form {angle!r} is not one of {', '.join(gaits.ANGLE_FORMS)}")
    chain_part = _chain_table(t, preset, params, angle)
    if preset.kind == "serial":
        return chain_part
    k = preset.chain_on_ray
    gaits.check_bias(params.bias, len(preset_joint_names(preset)), "columns")
    rays = gaits.ray_angles(t, preset.rays(), dataclasses.replace(params, bias=None), angle)
    carrier = rays[..., k:k + 1] + chain_part[..., :1]
    table = jnp.concatenate([rays[..., :k], carrier, chain_part[..., 1:], rays[..., k + 1:]], axis=-1)
    return gaits.add_bias(table, params.bias)


def check_angle_limits(preset, params: gaits.GaitParams, angle: str = "paper", *, text: str = "bias",
                       factor: float = 180 / math.pi, unit: str = " deg", samples: int = 64) -> None:
    """``ValueError`` (one line, naming the bias and the limit) when a gait with a bias reaches past
    a servo's angle limit: the offset plus the wave, ``max_t |theta_j(t)| > limit_j`` over
    ``samples`` instants of one period (``preset_angles``, ``preset_joint_limits``). A gait without
    a bias, or with traced values, passes (its limits are the optimiser's and ``robot check``'s).
    ``text``, ``factor``, ``unit`` name the bias as the edge does (``--bias-deg``, degrees)."""
    b = None if params.bias is None else nonharmonic._concrete(params.bias)
    f = nonharmonic._concrete(params.frequency)
    if b is None or f is None:
        return
    theta = nonharmonic._concrete(preset_angles(_cycle_times(float(f), samples), preset, params, angle))
    if theta is None:
        return
    peak = np.max(np.abs(theta), axis=0)
    limits = preset_joint_limits(preset)
    over = peak > limits
    if np.any(over):
        i = int(np.argmax(peak - limits))
        bi = float(np.broadcast_to(np.asarray(b, dtype=float), limits.shape)[i])
        raise ValueError(f"{text} {bi * factor:g}{unit} with the wave reaches {math.degrees(peak[i]):.4g} deg at "
                         f"{preset_joint_names(preset)[i]}, beyond its servo limit of +-{math.degrees(limits[i]):g} "
                         "deg: lower the bias or the envelope")
