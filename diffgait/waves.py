"""The Lighthill body wave (eq 1) and its amplitude envelopes.

Convention (fixed once, used everywhere; README "Errata"). ``x`` runs along the body or fin
from the head end (the first joint is the origin, as in Fig. 6a) toward the tail, in metres.
For forward swimming the wave travels toward the tail (+x), against the heading::

    y(x, t) = f_e(x) W(2 pi f t - d 2 pi x / lambda),     d = +1 forward, -1 backward

where ``W`` is the unit waveform: ``sin`` for the harmonic gait (eq 1-4), or the
non-harmonic partial sum of eq (10)-(11). Eq (1) as printed, ``sin(2 pi f t + 2 pi x / lambda)``,
is the ``d = -1`` case in these coordinates (equivalently, the paper's x points headward, as
its Fig. 7a does); eq (3) subtracts, which is our ``d = +1``. Backward swimming flips the sign
of every phase lag (Section III-A).

Envelopes are pytrees (frozen dataclasses) whose numeric fields are leaves, so a gradient
reaches them; each is a callable ``envelope(x) -> amplitude`` in metres for x in metres.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Union

import jax
import jax.numpy as jnp
import numpy as np

from diffgait import nonharmonic

__all__ = [
    "PolynomialEnvelope",
    "ExponentialEnvelope",
    "ControlPointEnvelope",
    "Envelope",
    "quadric_envelope",
    "wave_phase",
    "unit_waveform",
    "body_wave",
    "check_positive",
    "describe_envelope",
    "envelope_numpy",
]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PolynomialEnvelope:
    """``f_e(x) = sum_k coeffs[k] x^k`` (x in m, f_e in m; ``coeffs[k]`` in m^(1-k)).

    The paper's quadric ``0.001 x^2`` (x and f_e in mm) is ``coeffs = (0, 0, 1.0)`` in SI,
    since ``0.001 mm^-1 = 1 m^-1``; see ``quadric_envelope``.
    """

    coeffs: jax.Array

    def __call__(self, x):
        c = jnp.asarray(self.coeffs)
        return jnp.polyval(c[::-1], jnp.asarray(x))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ExponentialEnvelope:
    """``f_e(x) = amplitude * exp(rate * x)`` (amplitude in m, rate in 1/m)."""

    amplitude: jax.Array
    rate: jax.Array

    def __call__(self, x):
        return self.amplitude * jnp.exp(self.rate * jnp.asarray(x))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ControlPointEnvelope:
    """Free-form envelope through control points, linearly interpolated (held flat outside).

    ``knots`` (m, strictly increasing) are static: they fix the shape of the problem;
    ``values`` (m) are leaves, the quantities a fit tunes.
    """

    values: jax.Array
    knots: tuple = dataclasses.field(metadata=dict(static=True))

    def __post_init__(self):
        knots = tuple(float(k) for k in np.ravel(self.knots))
        object.__setattr__(self, "knots", knots)
        if len(knots) < 2 or np.any(np.diff(knots) <= 0):
            raise ValueError(f"control-point knots {knots} must be at least two strictly increasing positions")
        shape = np.shape(self.values)
        if shape and shape[-1] != len(knots):
            raise ValueError(f"control-point envelope has {len(knots)} knots but values of shape {shape}")

    def __call__(self, x):
        values = jnp.asarray(self.values)
        knots = jnp.asarray(self.knots, dtype=values.dtype)
        return jnp.interp(jnp.asarray(x), knots, values)


Envelope = Union[PolynomialEnvelope, ExponentialEnvelope, ControlPointEnvelope]


def quadric_envelope(c2_per_mm: float = 0.001) -> PolynomialEnvelope:
    """The paper's ``f_e = c x^2`` with c in 1/mm (x, f_e in mm), as an SI envelope."""
    return PolynomialEnvelope(np.asarray([0.0, 0.0, c2_per_mm * 1000.0], dtype=np.float64))


def check_positive(name: str, value, unit: str = "") -> None:
    """``ValueError`` naming the value unless a concrete value is finite and > 0."""
    v = nonharmonic._concrete(value)
    if v is None:
        return
    if np.any(~np.isfinite(v) | (v <= 0)):
        shown = float(np.ravel(v)[0]) if v.size == 1 else v.tolist()
        raise ValueError(f"{name} = {shown}{(' ' + unit) if unit else ''} must be a finite number > 0")


def wave_phase(x, t, wavelength, frequency, backward: bool = False, nodal_point=None):
    """Phase ``2 pi f t - d 2 pi x / lambda`` in radians (d = +1 forward, -1 backward).

    x in m, t in s, wavelength in m, frequency in Hz; broadcasts.

    ``nodal_point`` (m, or None): two counter-propagating waves that meet there (Sefati et al.
    2013; Curet et al. 2011): the phase is ``2 pi f t - d 2 pi (x_n - |x - x_n|) / lambda``, so
    ahead of the node (x < x_n) it is the forward wave itself and behind it a wave of the same
    wavelength travels toward the head; the two meet at x_n, where the phase is continuous
    (``backward`` sends both away from the node instead). Differentiable in x_n except at a
    position equal to it.
    """
    check_positive("wavelength", wavelength, "m")
    check_positive("frequency", frequency, "Hz")
    return _wave_phase(x, t, wavelength, frequency, backward, nodal_point)


def _wave_phase(x, t, wavelength, frequency, backward: bool = False, nodal_point=None):
    """``wave_phase`` of values already checked (a validated gait; no check repeated below it)."""
    d = -1.0 if backward else 1.0
    x = jnp.asarray(x)
    if nodal_point is not None:
        x = nodal_point - jnp.abs(x - nodal_point)
    return 2 * math.pi * frequency * jnp.asarray(t) - d * 2 * math.pi * x / wavelength


def unit_waveform(phase, m=None, harmonics: int | None = None):
    """The unit waveform W(phase): ``sin`` (eq 1-4) or the non-harmonic series (eq 10-11).

    * ``m is None``: pure sine, the harmonic gait.
    * ``m`` given, ``harmonics`` an int: the ``harmonics``-term sine series of eq (10).
    * ``m`` given, ``harmonics is None``: the exact odd spline of eq (9) (the infinite sum).
    """
    if m is None:
        return jnp.sin(phase)
    if harmonics is None:
        return nonharmonic.unit_wave(phase, m, 2 * math.pi)
    return nonharmonic.fourier_wave(phase, nonharmonic.harmonic_coefficients(m, harmonics))


def _unit_waveform(phase, m=None, harmonics: int | None = None):
    """``unit_waveform`` of an m and a count already checked (``gaits.GaitParams.waveform``)."""
    if m is None:
        return jnp.sin(phase)
    if harmonics is None:
        return nonharmonic._unit_wave(phase, m, 2 * math.pi)
    return nonharmonic.fourier_wave(phase, nonharmonic._harmonic_coefficients(m, harmonics))


def body_wave(x, t, envelope: Envelope, wavelength, frequency, *, m=None,
              harmonics: int | None = None, backward: bool = False, nodal_point=None):
    """Lateral displacement ``y(x, t) = f_e(x) W(2 pi f t - d 2 pi x / lambda)`` (eq 1, 10), in m.

    Args:
      x: positions along the body, m. t: times, s. They broadcast against each other
        (e.g. ``x[None, :]`` with ``t[:, None]`` for a (time, position) table).
      envelope: an envelope pytree (``PolynomialEnvelope`` etc.).
      wavelength: m, > 0. frequency: Hz, > 0.
      m, harmonics: the waveform (see ``unit_waveform``); default the pure sine.
      backward: the wave travels toward the head (backward swimming).
      nodal_point: m, two waves meeting there (``wave_phase``); None: one travelling wave.
    """
    phase = wave_phase(x, t, wavelength, frequency, backward, nodal_point)
    return envelope(x) * unit_waveform(phase, m, harmonics)


def _body_wave(x, t, envelope: Envelope, wavelength, frequency, *, m=None, harmonics: int | None = None,
               backward: bool = False, nodal_point=None):
    """``body_wave`` of a gait already checked: what the chain solver and the surrogates evaluate
    many times under a trace, where the public function's checks would only repeat."""
    phase = _wave_phase(x, t, wavelength, frequency, backward, nodal_point)
    return envelope(x) * _unit_waveform(phase, m, harmonics)


def envelope_numpy(envelope: Envelope, x) -> np.ndarray:
    """An envelope's values at x (m) in numpy float64: no JAX array is made (for loaders that
    run at import, before the CLI sets the precision or ``jax.distributed`` starts)."""
    x = np.asarray(x, dtype=np.float64)
    if isinstance(envelope, PolynomialEnvelope):
        return np.polyval(np.asarray(envelope.coeffs, dtype=np.float64)[::-1], x)
    if isinstance(envelope, ExponentialEnvelope):
        return float(envelope.amplitude) * np.exp(float(envelope.rate) * x)
    if isinstance(envelope, ControlPointEnvelope):
        return np.interp(x, np.asarray(envelope.knots), np.asarray(envelope.values, dtype=np.float64))
    raise TypeError(f"not an envelope: {type(envelope).__name__}")


def describe_envelope(envelope: Envelope) -> dict:
    """A JSON-ready description of an envelope: its form and coefficients with SI units."""
    if isinstance(envelope, PolynomialEnvelope):
        c = np.asarray(envelope.coeffs, dtype=float).ravel().tolist()
        return {"form": "polynomial", "coeffs_si": c,
                "meaning": "f_e(x) = sum_k coeffs_si[k] x^k, x and f_e in m"}
    if isinstance(envelope, ExponentialEnvelope):
        return {"form": "exponential", "amplitude_m": float(envelope.amplitude),
                "rate_per_m": float(envelope.rate), "meaning": "f_e(x) = amplitude_m exp(rate_per_m x)"}
    if isinstance(envelope, ControlPointEnvelope):
        return {"form": "control-points", "knots_m": list(envelope.knots),
                "values_m": np.asarray(envelope.values, dtype=float).ravel().tolist(),
                "meaning": "linear interpolation through (knots_m, values_m), flat outside"}
    raise TypeError(f"not an envelope: {type(envelope).__name__}")
