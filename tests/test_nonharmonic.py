"""Oracles for eq (5)-(11): the four conditions, the erratum, scipy quadrature, symmetry."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from jax.test_util import check_grads
from scipy.integrate import quad

import diffgait as dg

M_VALUES = [0.5, 0.6, 0.8, 1.0, 1.25, 1.7, 2.0]
valid_m = st.floats(min_value=dg.M_RANGE[0], max_value=dg.M_RANGE[1], allow_nan=False)


def _conditions(coeffs, m, period):
    b3, b2, b1, b0 = coeffs
    h = period / 2
    tm = m * period / (2 * (m + 1))
    theta = lambda t: b3 * t**3 + b2 * t**2 + b1 * t + b0  # noqa: E731
    dtheta = lambda t: 3 * b3 * t**2 + 2 * b2 * t + b1  # noqa: E731
    return np.array([theta(0.0), theta(tm) - 1.0, dtheta(tm), theta(h)], dtype=float)


@pytest.mark.parametrize("m", M_VALUES)
@pytest.mark.parametrize("period", [1.0, 0.37, 2.0])
def test_coefficients_satisfy_the_four_conditions(m, period):
    coeffs = [float(c) for c in dg.spline_coefficients(m, period)]
    assert np.max(np.abs(_conditions(coeffs, m, period))) < 1e-9


@pytest.mark.parametrize("m", M_VALUES)
def test_coefficients_equal_an_independent_linear_solve(m):
    period = 1.3
    tm = m * period / (2 * (m + 1))
    h = period / 2
    a = np.array([[0, 0, 0, 1], [tm**3, tm**2, tm, 1], [3 * tm**2, 2 * tm, 1, 0], [h**3, h**2, h, 1]], float)
    expected = np.linalg.solve(a, np.array([0, 1, 0, 0], float))
    got = np.array([float(c) for c in dg.spline_coefficients(m, period)])
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("m", [0.6, 1.0, 1.5, 2.0])
def test_printed_eq8_fails_the_conditions(m):
    """The erratum: eq (8) as printed misses theta(t_m) = 1, theta'(t_m) = 0, theta(T/2) = 0."""
    printed = [float(c) for c in dg.printed_spline_coefficients(m, 1.0)]
    residual = _conditions(printed, m, 1.0)
    # theta(0) = 0, theta(t_m) = 1 and theta'(t_m) = 0 hold (B2, B1 are written to make them hold)
    np.testing.assert_allclose(residual[:3], 0.0, atol=1e-9)
    # theta(T/2) = 0 fails: the printed B3 gives theta(T/2) = -T^2 / (2 t_m^2)
    tm = m / (2 * (m + 1))
    assert residual[3] == pytest.approx(-1 / (2 * tm**2), rel=1e-9)
    assert residual[3] < -4
    # the printed B2 and B1 relations hold once B3 is corrected (2 t_m + T/2 -> 2 t_m - T/2)
    b3, b2, b1, _ = (float(c) for c in dg.spline_coefficients(m, 1.0))
    tm = m / (2 * (m + 1))
    assert b2 == pytest.approx(-1 / tm**2 - 2 * tm * b3, rel=1e-10)
    assert b1 == pytest.approx(2 / tm + tm**2 * b3, rel=1e-10)
    assert b3 == pytest.approx(-(2 * tm - 0.5) / (tm**2 * (tm - 0.5) ** 2), rel=1e-10)


def test_peak_time_and_shape_parameter_are_inverse():
    for m in M_VALUES:
        tm = float(dg.peak_time(m, 2.4))
        assert float(dg.shape_parameter(tm, 2.4)) == pytest.approx(m, rel=1e-12)
        assert tm == pytest.approx(m * 2.4 / (2 * (m + 1)))


@pytest.mark.parametrize("m", M_VALUES)
def test_harmonic_coefficients_match_scipy_quadrature(m):
    period = 1.0
    n = 9
    b = np.asarray(dg.harmonic_coefficients(m, n))
    b3, b2, b1, _ = (float(c) for c in dg.spline_coefficients(m, period))
    hump = lambda t: b3 * t**3 + b2 * t**2 + b1 * t  # noqa: E731
    h = period / 2
    for j in range(1, n + 1):
        # odd, period-T function: b_j = (2/h) int_0^h theta(t) sin(j pi t / h) dt
        ref = 2 / h * quad(lambda t: hump(t) * math.sin(j * math.pi * t / h), 0, h, epsabs=1e-14, epsrel=1e-14)[0]
        assert abs(b[j - 1] - ref) < 1e-10


def test_symmetric_wave_has_no_even_harmonics():
    b = np.asarray(dg.harmonic_coefficients(1.0, 8))
    np.testing.assert_allclose(b[1::2], 0.0, atol=1e-14)
    j = np.arange(1, 9, 2)
    np.testing.assert_allclose(b[0::2], 32 / (j * np.pi) ** 3, rtol=1e-12)


@given(valid_m)
def test_m_and_its_inverse_mirror(m):
    b = np.asarray(dg.harmonic_coefficients(m, 7))
    b_inv = np.asarray(dg.harmonic_coefficients(1 / m, 7))
    sign = (-1.0) ** (np.arange(1, 8) + 1)
    np.testing.assert_allclose(b_inv, sign * b, atol=1e-12)
    t = np.linspace(0, 0.5, 33)
    np.testing.assert_allclose(dg.half_wave(t, 1 / m), dg.half_wave(0.5 - t, m), atol=1e-12)


@pytest.mark.parametrize("m", [0.5, 1.3, 2.0])
def test_partial_sums_converge_to_the_spline(m):
    phase = np.linspace(-np.pi, np.pi, 2001)
    spline = np.asarray(dg.unit_wave(phase, m, 2 * np.pi))
    errors = []
    for n in (1, 2, 4, 8, 16, 32, 64):
        b = dg.harmonic_coefficients(m, n)
        errors.append(np.max(np.abs(np.asarray(dg.fourier_wave(phase, b)) - spline)))
    assert all(e2 < e1 for e1, e2 in zip(errors[2:], errors[3:]))
    assert errors[-1] < 2e-4
    # b_j ~ j^-3, so the sup error of the n-term sum falls like n^-2
    assert errors[-2] / errors[-1] == pytest.approx(4.0, rel=0.25)


@given(valid_m)
def test_unit_wave_is_odd_periodic_and_bounded(m):
    t = np.linspace(-1.7, 1.7, 301)
    w = np.asarray(dg.unit_wave(t, m, 1.0))
    np.testing.assert_allclose(np.asarray(dg.unit_wave(-t, m, 1.0)), -w, atol=1e-12)
    np.testing.assert_allclose(np.asarray(dg.unit_wave(t + 1.0, m, 1.0)), w, atol=1e-9)
    assert np.all(np.abs(w) <= 1 + 1e-12)
    tm = m / (2 * (m + 1))
    assert float(dg.unit_wave(tm, m, 1.0)) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("m", [dg.M_RANGE[0], dg.M_RANGE[1]])
def test_edges_of_m_range_are_single_humps_and_outside_is_not(m):
    t = np.linspace(0, 0.5, 20001)
    inside = np.asarray(dg.half_wave(t, m))
    assert inside.min() >= -1e-12 and inside.max() <= 1 + 1e-12
    # one sign change of the slope inside: a single maximum
    slope = np.diff(inside)
    assert np.count_nonzero(np.diff(np.sign(slope[np.abs(slope) > 1e-15])) != 0) == 1
    # just outside the range the cubic (same formula, unchecked) dips below zero
    outside = 0.45 if m == dg.M_RANGE[0] else 2.2
    h = 0.5
    a = outside * h / (outside + 1)
    b3 = (h - 2 * a) / (a * a * (h - a) ** 2)
    b2 = (3 * a * a - h * h) / (a * a * (h - a) ** 2)
    b1 = h * (2 * h - 3 * a) / (a * (h - a) ** 2)
    assert (b3 * t**3 + b2 * t**2 + b1 * t).min() < -1e-3


@pytest.mark.parametrize("bad", [0.49, 2.01, 0.0, -1.0, float("nan"), float("inf")])
def test_bad_m_is_a_clear_value_error(bad):
    with pytest.raises(ValueError, match=r"shape parameter m = .* valid range \[0.5, 2\]"):
        dg.spline_coefficients(bad)
    with pytest.raises(ValueError, match="shape parameter m"):
        dg.harmonic_coefficients(bad, 3)


def test_harmonics_below_one_is_an_error():
    with pytest.raises(ValueError, match="harmonics = 0"):
        dg.harmonic_coefficients(1.0, 0)


@pytest.mark.slow
def test_gradients_in_m_match_finite_differences():
    check_grads(lambda m: dg.harmonic_coefficients(m, 5), (1.3,), order=2, modes=("fwd", "rev"))
    check_grads(lambda m: jnp.stack(dg.spline_coefficients(m, 1.0)), (0.8,), order=2)
    t = jnp.linspace(-0.49, 0.49, 17)
    check_grads(lambda m: dg.unit_wave(t, m, 1.0), (1.6,), order=1)


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_jit_vmap_and_dtypes_agree_with_plain_call(dtype):
    ms = jnp.asarray([0.5, 0.9, 1.0, 1.4, 2.0], dtype=dtype)
    plain = np.stack([np.asarray(dg.harmonic_coefficients(m, 4)) for m in ms])
    batched = jax.jit(jax.vmap(lambda m: dg.harmonic_coefficients(m, 4)))(ms)
    assert batched.dtype == dtype
    tol = 1e-6 if dtype == jnp.float32 else 1e-13
    np.testing.assert_allclose(np.asarray(batched), plain, atol=tol)
    coeffs = jax.vmap(lambda m: jnp.stack(dg.spline_coefficients(m)))(ms)
    assert coeffs.dtype == dtype and coeffs.shape == (5, 4)
    g = jax.grad(lambda m: dg.harmonic_coefficients(m, 3)[1])(dtype(1.2))
    assert g.dtype == dtype and np.isfinite(float(g))


def test_changing_m_does_not_recompile():
    traces = []

    @jax.jit
    def f(m):
        traces.append(1)
        return dg.harmonic_coefficients(m, 3)

    for m in (0.6, 1.0, 1.9):
        f(jnp.asarray(m))
    assert len(traces) == 1


def test_wave_peak_of_partial_sums():
    assert dg.wave_peak() == 1.0
    assert dg.wave_peak(1.0, 1) == pytest.approx(32 / np.pi**3, rel=1e-12)
    assert dg.wave_peak(1.0, 200) == pytest.approx(1.0, abs=1e-4)


@pytest.mark.parametrize("m, n", [(1.44140625, 3), (0.5, 6), (2.0, 2), (1.3, 9)])
def test_wave_peak_is_the_partial_sum_s_true_maximum(m, n):
    """Against scipy's bounded search on |sum b_j sin(j phi)| around each of a fine grid's local
    maxima (an independent maximiser): equal to 1e-12, never short of it (a grid alone falls
    short by up to (pi / samples)^2 n^2 / 2: 5.6e-8 at m = 1.44, n = 3, which a reach check
    at 1e-9 catches)."""
    from scipy.optimize import minimize_scalar

    b = np.asarray(dg.harmonic_coefficients(m, n), dtype=float)
    j = np.arange(1, n + 1)

    def g(p):
        return abs(float(np.sin(j * p) @ b))

    grid = np.linspace(0, 2 * np.pi, 1000, endpoint=False)
    vals = np.array([g(p) for p in grid])
    best = 0.0
    for k in np.flatnonzero((vals >= np.roll(vals, 1)) & (vals >= np.roll(vals, -1))):
        r = minimize_scalar(lambda p: -g(p), bounds=(grid[k] - 0.01, grid[k] + 0.01), method="bounded",
                            options={"xatol": 1e-12})
        best = max(best, -r.fun)
    assert dg.wave_peak(m, n) == pytest.approx(best, rel=1e-12)
    assert dg.wave_peak(m, n) >= best * (1 - 1e-14)
