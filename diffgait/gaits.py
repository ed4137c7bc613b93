"""Gaits for parallel fin-ray mechanisms: eq (2)-(4) (harmonic) and eq (11) (non-harmonic).

Each ray i is a rigid link of length ``r_i`` whose base joint sits at ``x_i`` on the fin's
base line (x from the first joint, metres) and which swings through the absolute angle
``theta_i(t)``; its tip's lateral displacement is ``r_i sin(theta_i)``.

Eq (3), resolved (README "Errata"). Printed as ``phi_i = phi_{i-1} - (2 pi / lambda) x_i``, read
literally it sums absolute positions. The ray at ``x_i`` must carry the wave's phase at
``x_i``, so in the recurrence ``x_i`` is the spacing ``x_i - x_{i-1}``; summed, with the
first joint as the origin, ``phi_i = -d 2 pi x_i / lambda`` (d = +1 forward, -1 backward;
conventions in ``diffgait.waves``). ``tests/test_gaits.py`` checks that the rays then
reproduce eq (1) at their positions and that the literal reading does not.

Ray angle (README "Errata"). Two forms are offered:

* ``angle="paper"``: ``theta_i = A_i W(2 pi f t + phi_i)`` with ``A_i = arcsin(f_e(x_i) / r_i)``
  (eq 2, 4, and eq 11 read as an angle of that amplitude). A pure sinusoid per harmonic,
  as the paper drives its servos; the tip meets the wave only at the peaks and zeros.
* ``angle="exact"``: ``theta_i = arcsin(f(x_i, t) / r_i)``: the tip lies on the wave at every
  instant. For peak ray angle ``A`` the two differ by at most
  ``max_w |arcsin(sin(A) w) - A w|`` (0.07 deg at A = 15 deg, 0.54 deg at 30 deg,
  1.9 deg at 45 deg, 4.7 deg at 60 deg; ``experiments/paper_figures.py`` prints the table).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from diffgait import nonharmonic, waves

__all__ = [
    "Rays",
    "GaitParams",
    "GatedGaitParams",
    "phase_lags",
    "ray_amplitudes",
    "check_gait",
    "ray_angles",
    "ray_tips",
    "sample_times",
    "safe_arcsin",
    "ANGLE_FORMS",
    "MAX_HARMONICS",
    "check_values",
    "check_bias",
    "add_bias",
    "check_reach",
    "concrete",
]

ANGLE_FORMS = ("paper", "exact")
MAX_HARMONICS = 64
"""Most terms of eq (11) a gait may ask for: b_j falls as 1/j^3, so more add nothing visible."""
concrete = nonharmonic._concrete  # ``np.asarray(x)`` of a concrete value, ``None`` for a tracer
MAX_SAMPLES = 1_000_000
"""Most instants one gait table may hold (a guard against a mistyped rate filling memory)."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Rays:
    """Parallel fin rays: base positions ``x_i`` and lengths ``r_i``, both shape (n,), metres."""

    positions: jax.Array
    lengths: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class GaitParams:
    """Everything that defines a gait of the body wave.

    Leaves (reachable by a gradient): ``envelope`` (a pytree), ``wavelength`` (m),
    ``frequency`` (Hz), ``m`` (shape parameter, or ``None`` for the pure sine of eq 1-4).
    Static: ``harmonics`` (terms of eq 11; ``None`` with an m means the exact spline of
    eq 9) and ``backward``. ``nodal_point`` (m, a leaf, or ``None``): counter-propagating
    waves meeting there (``waves.wave_phase``), measured like the ray positions.
    ``bias`` (rad, a leaf, or ``None`` for no offset): a constant offset added to every angle
    the gait drives, one value or one per joint (a ray's absolute angle, a chain's relative
    joint angle; the turning control of a rudder, ``docs/turning.md``).
    """

    envelope: waves.Envelope
    wavelength: jax.Array
    frequency: jax.Array
    m: jax.Array | None = None
    harmonics: int | None = dataclasses.field(default=None, metadata=dict(static=True))
    backward: bool = dataclasses.field(default=False, metadata=dict(static=True))
    nodal_point: jax.Array | None = None
    bias: jax.Array | None = None

    def waveform(self, phase):
        """The unit waveform W at ``phase`` (radians). The gait's m and harmonics are trusted here:
        they are checked where the gait enters (``robots.Preset.gait_params``, ``check_gait``)."""
        return waves._unit_waveform(phase, self.m, self.harmonics)


@functools.partial(jax.tree_util.register_dataclass,
                   data_fields=["envelope", "wavelength", "frequency", "m", "nodal_point", "bias", "gates"],
                   meta_fields=["harmonics", "backward"])
@dataclasses.dataclass(frozen=True)
class GatedGaitParams(GaitParams):
    """A ``GaitParams`` whose eq (11) series is gated: ``W = sum_j gates_j b_j(m) sin(j phase)``.

    ``gates`` (harmonics,) in [0, 1], a leaf; ``harmonics`` is the largest count (static).
    Anything that draws the waveform through ``GaitParams.waveform`` (``gaits.ray_angles``)
    sees the gated wave. The optimiser's soft harmonic count (``diffgait.optimize``) is
    built on it.
    """

    gates: jax.Array | None = None

    def waveform(self, phase):
        b = nonharmonic._harmonic_coefficients(self.m, self.harmonics) * self.gates
        return nonharmonic.fourier_wave(phase, b)


def check_values(*, frequency=None, m=None, harmonics=None, labels=None) -> None:
    """``ValueError`` naming the first bad concrete gait value: frequency (Hz) finite and > 0,
    m inside ``nonharmonic.M_RANGE``, harmonics a whole number from 1 to ``MAX_HARMONICS``.

    ``labels``: ``{"frequency": (text, factor, unit), "harmonics": (text, 1, "")}`` naming the
    values in messages (``robots.Preset.gait_params``, the edge that calls this). Traced values pass.
    """
    lab = {"frequency": ("frequency =", 1.0, " Hz"), "harmonics": ("harmonics =", 1, "")} | dict(labels or {})
    f = None if frequency is None else concrete(frequency)
    if f is not None and np.any(~np.isfinite(f) | (f <= 0)):
        text, k, unit = lab["frequency"]
        v = np.ravel(f)[np.argmax(np.ravel(~np.isfinite(f) | (f <= 0)))]
        raise ValueError(f"{text} {float(v) * k:g}{unit} must be a finite number > 0")
    whole = (isinstance(harmonics, (int, np.integer)) and not isinstance(harmonics, bool)) or (
        isinstance(harmonics, float) and harmonics.is_integer())
    if harmonics is not None and not (whole and 1 <= harmonics <= MAX_HARMONICS):
        raise ValueError(f"{lab['harmonics'][0]} {harmonics} must be a whole number from 1 to {MAX_HARMONICS} "
                         f"(b_j falls as 1/j^3: the {MAX_HARMONICS}th term is below 1e-5 of the first)")
    if m is not None:
        nonharmonic.check_m(m)


def phase_lags(positions, wavelength, backward: bool = False, nodal_point=None):
    """Eq (3) resolved: ``phi_i = -d 2 pi x_i / lambda`` (radians), positions in m; with a
    ``nodal_point`` x_n, ``x_i`` becomes ``x_n - |x_i - x_n|`` (``waves.wave_phase``)."""
    waves.check_positive("wavelength", wavelength, "m")
    return _phase_lags(positions, wavelength, backward, nodal_point)


def _phase_lags(positions, wavelength, backward: bool = False, nodal_point=None):
    d = -1.0 if backward else 1.0
    x = jnp.asarray(positions)
    if nodal_point is not None:
        x = nodal_point - jnp.abs(x - nodal_point)
    return -d * 2 * math.pi * x / wavelength


def ray_amplitudes(envelope: waves.Envelope, rays: Rays):
    """Eq (2): ``A_i = arcsin(|f_e(x_i)| / r_i)`` in radians, shape (n,)."""
    _check_reach(envelope, rays, 1.0)
    return safe_arcsin(jnp.abs(envelope(rays.positions)) / rays.lengths)


def safe_arcsin(u):
    """arcsin with its argument clipped just inside [-1, 1], so values and gradients stay finite."""
    u = jnp.asarray(u)
    lim = 1 - 4 * jnp.finfo(u.dtype).eps
    return jnp.arcsin(jnp.clip(u, -lim, lim))


def _check_reach(envelope, rays, peak):
    amp = nonharmonic._concrete(envelope(rays.positions))
    lengths = nonharmonic._concrete(rays.lengths)
    positions = nonharmonic._concrete(rays.positions)
    if amp is None or lengths is None or positions is None:
        return
    if np.any(~np.isfinite(lengths) | (lengths <= 0)):
        i = int(np.argmax(~np.isfinite(lengths) | (lengths <= 0)))
        raise ValueError(f"ray {i + 1} has length {float(lengths[i]) * 1e3:g} mm; a ray length must be > 0")
    if np.any(~np.isfinite(amp)):
        i = int(np.argmax(~np.isfinite(amp)))
        raise ValueError(f"envelope is not finite at ray {i + 1} (x = {float(positions[i]) * 1e3:g} mm)")
    reach = np.abs(amp) * peak
    over = reach >= lengths
    if np.any(over):
        i = int(np.argmax(over))
        extra = "" if peak == 1.0 else f" (envelope {abs(float(amp[i])) * 1e3:.4g} mm x waveform peak {peak:.4f})"
        raise ValueError(
            f"ray {i + 1} (x = {float(positions[i]) * 1e3:g} mm) is {float(lengths[i]) * 1e3:g} mm long but the wave "
            f"reaches {float(reach[i]) * 1e3:.4g} mm there{extra}; arcsin is undefined: lower the envelope "
            "or lengthen the ray"
        )


def check_gait(rays: Rays, params: GaitParams, angle: str = "paper") -> None:
    """Validate concrete inputs (``ValueError`` naming the value); traced values pass.

    Every value of a hand-made ``GaitParams``; a gait from ``robots.Preset.gait_params`` is
    checked there already, and its robot's rays need only ``check_reach``.
    """
    if angle not in ANGLE_FORMS:
        raise ValueError(f"angle form {angle!r} is not one of {', '.join(ANGLE_FORMS)}")
    waves.check_positive("wavelength", params.wavelength, "m")
    waves.check_positive("frequency", params.frequency, "Hz")
    if params.harmonics is not None and (int(params.harmonics) != params.harmonics or params.harmonics < 1):
        raise ValueError(f"harmonics = {params.harmonics} must be a whole number >= 1")
    if params.m is not None:
        nonharmonic.check_m(params.m)
    check_reach(rays, params, angle)
    check_nodal_point(rays, params.nodal_point)
    pos = concrete(rays.positions)
    check_bias(params.bias, np.size(pos) if pos is not None and np.size(pos) else None)  # no rays: a chain's gait


def check_bias(bias, n: int | None, what: str = "rays", labels=("bias", 180 / math.pi, " deg")) -> None:
    """``ValueError`` unless a concrete bias (rad) is finite and holds one value or ``n`` (one per
    joint; ``what`` names them in the message). ``labels``: (text, factor, unit) of the value shown
    (default degrees). Traced values and ``None`` pass."""
    b = None if bias is None else concrete(bias)
    if b is None:
        return
    b = np.asarray(b, dtype=float)
    text, k, unit = labels
    if b.ndim > 1 or (b.ndim == 1 and n is not None and b.size not in (1, n)):
        raise ValueError(f"{text.removesuffix(' =')} has {b.size} values; give one, or one per {what[:-1]} "
                         f"({n} {what})")
    bad = ~np.isfinite(np.atleast_1d(b))
    if np.any(bad):
        raise ValueError(f"{text} {np.atleast_1d(b)[np.argmax(bad)] * k:g}{unit} must be a finite number")


def check_reach(rays: Rays, params: GaitParams, angle: str = "paper") -> None:
    """Eq (2) needs ``|f_e(x_i)| < r_i``: ``ValueError`` naming the first ray the gait's wave
    outreaches (with ``angle="exact"``, times the waveform's peak, which a partial sum lifts
    above 1); the angle form must be one of ``ANGLE_FORMS``. Traced values pass."""
    if angle not in ANGLE_FORMS:
        raise ValueError(f"angle form {angle!r} is not one of {', '.join(ANGLE_FORMS)}")
    peak = 1.0
    if params.m is not None and angle == "exact":
        m = nonharmonic._concrete(params.m)
        if m is not None:
            peak = nonharmonic.wave_peak(float(m), params.harmonics)
    _check_reach(params.envelope, rays, peak)


def check_nodal_point(rays: Rays, nodal_point) -> None:
    """``ValueError`` unless a concrete nodal point lies on the fin, between its first and last ray."""
    if nodal_point is None:
        return
    xn = nonharmonic._concrete(nodal_point)
    pos = nonharmonic._concrete(rays.positions)
    if xn is None or pos is None or pos.size < 2:
        return
    if not (np.isfinite(xn) and pos.min() <= xn <= pos.max()):
        raise ValueError(f"nodal point {float(xn) * 1e3:g} mm is off the fin: it must lie from the first ray "
                         f"({pos.min() * 1e3:g} mm) to the last ({pos.max() * 1e3:g} mm)")


def ray_angles(t, rays: Rays, params: GaitParams, angle: str = "paper"):
    """Absolute ray angles ``theta_i(t)`` in radians, eq (4) or eq (11).

    Args:
      t: times in s, any shape S.
      rays: ray positions and lengths (m).
      params: the gait (envelope, wavelength, frequency, waveform, direction).
      angle: ``"paper"`` (``A_i W``) or ``"exact"`` (``arcsin(f / r_i)``); module doc.

    Returns:
      array of shape ``S + (n_rays,)``.
    """
    check_gait(rays, params, angle)
    return _ray_angles(t, rays, params, angle)


@functools.partial(jax.jit, static_argnames=("angle",))  # one program for a table, not an eager op per line
def _ray_angles(t, rays: Rays, params: GaitParams, angle: str = "paper"):
    """``ray_angles`` of a gait and rays already checked (``check_gait``): the layers below a
    public entry (the surrogates' kinematics, a preset's joint table) repeat no check."""
    t = jnp.asarray(t)
    phi = _phase_lags(rays.positions, params.wavelength, params.backward, params.nodal_point)
    phase = 2 * math.pi * params.frequency * t[..., None] + phi
    w = params.waveform(phase)
    ratio = params.envelope(rays.positions) / rays.lengths
    theta = safe_arcsin(ratio) * w if angle == "paper" else safe_arcsin(ratio * w)
    return add_bias(theta, params.bias)


def add_bias(angles, bias):
    """``angles + bias`` (rad) over the last axis (one value or one per joint); ``None``: unchanged."""
    if bias is None:
        return angles
    return angles + jnp.asarray(bias, dtype=angles.dtype)


def ray_tips(angles, rays: Rays):
    """Lateral tip displacement ``r_i sin(theta_i)`` in m, same shape as ``angles``."""
    return rays.lengths * jnp.sin(angles)


def sample_times(frequency: float, rate: float, cycles: float = 1.0) -> np.ndarray:
    """Sample instants ``k / rate`` covering ``cycles`` periods (end excluded), seconds."""
    for name, value, unit in (("frequency", frequency, "Hz"), ("rate", rate, "Hz"), ("cycles", cycles, "")):
        waves.check_positive(name, value, unit)
    n = int(round(cycles * rate / frequency))
    if n < 1:
        raise ValueError(f"{cycles:g} cycle(s) at {frequency:g} Hz sampled at {rate:g} Hz give no samples")
    if n > MAX_SAMPLES:
        raise ValueError(f"{cycles:g} cycle(s) at {frequency:g} Hz sampled at {rate:g} Hz give {n} samples; "
                         f"at most {MAX_SAMPLES} are allowed: lower the rate or the cycles")
    return np.arange(n) / float(rate)
