"""The non-harmonic waveform of Zhou and Low, eq (5)-(11).

One fin ray's unit oscillation is a cubic hump on the half period ``[0, T/2]`` that
peaks at ``t_m``; the shape parameter ``m = t_m / (T/2 - t_m)`` (eq 5) skews it. The
hump is odd-expanded to ``[-T/2, T/2]`` (eq 9) and repeated with period ``T``; its
sine series (eq 10) gives the multi-harmonic gait of eq (11).

Derivation (unit amplitude, ``h = T/2``, ``a = t_m``), from the four conditions of Fig. 8,
``theta(0) = 0``, ``theta(a) = 1``, ``theta'(a) = 0``, ``theta(h) = 0``.
The first and last make ``theta(t) = t (h - t) (alpha t + beta)``; the other two give::

    alpha = -(h - 2a) / (a^2 (h - a)^2)        beta = (2h - 3a) / (a (h - a)^2)

so that, expanding,::

    B3 =  (h - 2a)       / (a^2 (h - a)^2)
    B2 =  (3a^2 - h^2)   / (a^2 (h - a)^2)     (= -1/a^2 - 2a B3, as printed)
    B1 =  h (2h - 3a)    / (a   (h - a)^2)     (=  2/a + a^2 B3, as printed)
    B0 =  0

Erratum: the printed eq (8) has ``B3 = -(2 t_m + T/2) / (t_m^2 (t_m - T/2)^2)``; the
numerator must be ``2 t_m - T/2`` (equivalently ``B3 = (T/2 - 2 t_m) / ...``). The printed
B2 and B1, written in terms of B3, encode ``theta(t_m) = 1`` and ``theta'(t_m) = 0`` for any B3,
so the printed curve still peaks at 1 at ``t_m``; it is the fourth condition,
``theta(T/2) = 0``, that the printed B3 breaks: it is off by ``-2h / (a^2 (h - a)^2)``, which
gives ``theta(T/2) = -2 h^2 / a^2 = -T^2 / (2 t_m^2)`` (-8 at m = 1, between -4.5 and -18 over
``M_RANGE``), so the half-wave dives far below zero before ``T/2`` and its odd expansion jumps
there. See ``printed_spline_coefficients`` and the
erratum test.

Valid range of m: the hump stays in ``[0, 1]`` with a single maximum exactly when the
linear factor ``alpha t + beta`` is non-negative on ``[0, h]``, i.e. at both ends:
``beta >= 0  <=>  a <= 2h/3  <=>  m <= 2`` and
``alpha h + beta = (h - a)(3a - h) / (a^2 (h - a)^2) >= 0  <=>  a >= h/3  <=>  m >= 1/2``.
A cubic positive inside ``(0, h)`` and zero at both ends has only one critical point there,
so it is a single hump. Hence ``M_RANGE = (0.5, 2.0)`` (both ends included: at ``m = 2``
the slope at ``t = 0`` vanishes, at ``m = 1/2`` the slope at ``T/2`` does). Outside it the
curve dips below 0 (``m > 2``, near ``t = 0``) or (``m < 1/2``, near ``t = T/2``).

Sine coefficients in closed form: with ``u = t/h`` the hump is
``c3 u^3 + c2 u^2 + c1 u`` (``c_k = B_k h^k``, ``c1 + c2 + c3 = 0``) and the odd, period-T
wave has ``b_j = 2 int_0^1 theta sin(j pi u) du``. Integrating the monomials by parts at
``n = j pi``, the ``1/n`` terms cancel because ``theta(h) = 0``, leaving::

    b_j = (4 / (j pi)^3) [3 c3 (-1)^j + c2 ((-1)^j - 1)]

which depends on m only (not on T). At ``m = 1`` (``c3 = 0``, ``c2 = -4``) this is
``32 / (j pi)^3`` for odd j and 0 for even j, the sine series of ``4u(1 - u)``.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "M_RANGE",
    "check_m",
    "peak_time",
    "shape_parameter",
    "spline_coefficients",
    "printed_spline_coefficients",
    "half_wave",
    "unit_wave",
    "harmonic_coefficients",
    "fourier_wave",
    "wave_peak",
]

M_RANGE: tuple[float, float] = (0.5, 2.0)
"""Valid (low, high) of the shape parameter m, both included (derived in the module doc)."""


def _concrete(x):
    """``np.asarray(x)`` for a concrete value, ``None`` for a tracer."""
    try:
        return np.asarray(x)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


def check_m(m) -> None:
    """Raise ``ValueError`` if a concrete m is not finite or lies outside ``M_RANGE``.

    Traced values pass through unchecked: an optimiser keeps them inside by construction.
    """
    value = _concrete(m)
    if value is None:
        return
    low, high = M_RANGE
    bad = ~np.isfinite(value) | (value < low) | (value > high)
    if np.any(bad):
        shown = value[bad].ravel()[0] if value.ndim else value
        raise ValueError(
            f"shape parameter m = {float(shown):g} is outside the valid range "
            f"[{low:g}, {high:g}] (below {low:g} or above {high:g} the cubic half-wave "
            "leaves [0, 1])"
        )


def _float(x):
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def peak_time(m, period=1.0):
    """Time of the hump's peak, eq (6): ``t_m = m T / (2 (m + 1))``. Same units as period."""
    m = _float(m)
    return m * period / (2 * (m + 1))


def shape_parameter(t_m, period=1.0):
    """Shape parameter from the peak time, eq (5): ``m = t_m / (T/2 - t_m)``."""
    return t_m / (period / 2 - t_m)


def spline_coefficients(m, period=1.0):
    """Cubic half-wave coefficients ``(B3, B2, B1, B0)`` of eq (7), derived (not eq 8 as printed).

    Args:
      m: shape parameter in ``M_RANGE``; any shape (broadcasts with ``period``).
      period: the oscillation period T (e.g. seconds; ``1.0`` gives t in cycles).

    Returns:
      ``(B3, B2, B1, B0)`` in units of ``1/T^3, 1/T^2, 1/T, 1`` for unit amplitude.
      Works under jit, vmap and grad.
    """
    check_m(m)
    return _spline(m, period)


def _spline(m, period=1.0):
    """``spline_coefficients`` of an m already checked (the layers below a validated gait)."""
    m = _float(m)
    h = period / 2
    a = m * h / (m + 1)
    g = h - a
    denom = a * a * g * g
    b3 = (h - 2 * a) / denom
    b2 = (3 * a * a - h * h) / denom
    b1 = h * (2 * h - 3 * a) / (a * g * g)
    return b3, b2, b1, jnp.zeros_like(b3)


def printed_spline_coefficients(m, period=1.0):
    """Eq (8) exactly as printed (with its erratum in B3); kept for the erratum test and docs."""
    m = _float(m)
    h = period / 2
    a = m * h / (m + 1)
    b3 = -(2 * a + h) / (a * a * (a - h) ** 2)
    b2 = -1 / (a * a) - 2 * a * b3
    b1 = 2 / a + a * a * b3
    return b3, b2, b1, jnp.zeros_like(b3)


def half_wave(t, m, period=1.0):
    """Eq (7) on ``[0, T/2]``: the unit hump ``B3 t^3 + B2 t^2 + B1 t`` (no wrapping)."""
    b3, b2, b1, b0 = spline_coefficients(m, period)
    return ((b3 * t + b2) * t + b1) * t + b0


def unit_wave(t, m, period=1.0):
    """The odd, T-periodic unit wave of eq (9), for any t (wrapped into ``[-T/2, T/2)``).

    Positive hump on ``(0, T/2)`` peaking at ``t_m`` with value 1, its odd mirror on
    ``(-T/2, 0)``. Values lie in ``[-1, 1]`` for m in ``M_RANGE``.
    """
    check_m(m)
    return _unit_wave(t, m, period)


def _unit_wave(t, m, period=1.0):
    """``unit_wave`` of an m already checked."""
    b3, b2, b1, _ = _spline(m, period)
    s = t - period * jnp.floor(t / period + 0.5)
    return ((b3 * s + jnp.sign(s) * b2) * s + b1) * s


def harmonic_coefficients(m, n_harmonics: int):
    """Sine-series coefficients ``b_1 .. b_n`` of the unit wave (eq 10), in closed form.

    ``b_j = 4 / (j pi)^3 * [3 c3 (-1)^j + c2 ((-1)^j - 1)]`` with ``c3 = B3 h^3``,
    ``c2 = B2 h^2`` (module doc). Independent of the period.

    Args:
      m: shape parameter in ``M_RANGE``, a scalar (vmap for a batch).
      n_harmonics: how many terms, a positive Python int (static under jit).

    Returns:
      array of shape ``(n_harmonics,)``, dimensionless, same float dtype as m.
    """
    n_harmonics = int(n_harmonics)
    if n_harmonics < 1:
        raise ValueError(f"harmonics = {n_harmonics} must be a whole number >= 1")
    check_m(m)
    return _harmonic_coefficients(m, n_harmonics)


@functools.partial(jax.jit, static_argnames=("n_harmonics",))  # one program, not an eager op per line
def _harmonic_coefficients(m, n_harmonics: int):
    """``harmonic_coefficients`` of an m and a count already checked (a validated gait)."""
    n_harmonics = int(n_harmonics)
    m = _float(m)
    b3, b2, _, _ = _spline(m, 2.0)  # h = 1: c_k = B_k
    j = jnp.arange(1, n_harmonics + 1, dtype=m.dtype)
    sign = 1 - 2 * (jnp.arange(1, n_harmonics + 1) % 2).astype(m.dtype)  # (-1)^j
    n3 = (j * math.pi) ** 3
    return 4 / n3 * (3 * b3[..., None] * sign + b2[..., None] * (sign - 1))


def fourier_wave(phase, b):
    """Partial sine sum ``sum_j b_j sin(j phase)`` (eq 10-11), phase in radians.

    ``phase`` broadcasts against the leading axes; ``b`` has shape ``(n,)``. The result has
    the shape of ``phase``.
    """
    phase = jnp.asarray(phase)
    j = jnp.arange(1, b.shape[-1] + 1, dtype=b.dtype)
    return jnp.sum(b * jnp.sin(phase[..., None] * j), axis=-1)


def wave_peak(m=None, n_harmonics: int | None = None, samples: int = 4096) -> float:
    """Largest ``|unit wave|`` over a cycle, eagerly (for reach checks before tracing).

    ``m=None`` or ``n_harmonics=None`` with m None: the pure sine, peak 1. ``n_harmonics=None``
    with an m: the exact spline, peak 1. Otherwise the n-term partial sum, whose peak can
    exceed 1 (``b_1 = 32/pi^3 ~ 1.032`` at m = 1).
    """
    if m is None or n_harmonics is None:
        return 1.0
    b = np.asarray(harmonic_coefficients(float(m), n_harmonics), dtype=np.float64)
    phase = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    j = np.arange(1, n_harmonics + 1)
    g = np.abs(np.sin(np.outer(phase, j)) @ b)
    # each sampled local maximum of |g| polished by Newton on g' = 0 (the samples alone fall
    # short of the peak by up to (pi / samples)^2 n^2 / 2 of it, 3e-6 at n = 6)
    peaks = np.flatnonzero((g >= np.roll(g, 1)) & (g >= np.roll(g, -1)))
    x = phase[peaks]
    for _ in range(8):
        d1 = np.cos(np.outer(x, j)) @ (j * b)
        d2 = -np.sin(np.outer(x, j)) @ (j**2 * b)
        step = np.where(d2 != 0, d1 / np.where(d2 != 0, d2, 1.0), 0.0)
        x = x - np.clip(step, -2 * np.pi / samples, 2 * np.pi / samples)  # within a sample of the start
    polished = np.abs(np.sin(np.outer(x, j)) @ b)
    return float(max(np.max(g), np.max(polished)))
