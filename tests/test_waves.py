"""Eq (1): envelopes against numpy, travelling direction, gradients."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from jax.test_util import check_grads

import diffgait as dg


def test_polynomial_envelope_matches_numpy():
    c = np.array([0.01, -0.2, 3.0, 0.5])
    x = np.linspace(0, 0.4, 11)
    np.testing.assert_allclose(dg.PolynomialEnvelope(jnp.asarray(c))(x), np.polynomial.polynomial.polyval(x, c), rtol=1e-13)


def test_paper_quadric_in_si():
    env = dg.quadric_envelope(0.001)  # 0.001 x^2 with x, f_e in mm
    assert float(env(0.300)) == pytest.approx(0.001 * 300.0**2 / 1000.0, rel=1e-12)  # 90 mm


def test_exponential_and_control_point_envelopes():
    x = np.linspace(-0.1, 0.5, 13)
    e = dg.ExponentialEnvelope(jnp.asarray(0.02), jnp.asarray(3.0))
    np.testing.assert_allclose(e(x), 0.02 * np.exp(3.0 * x), rtol=1e-13)
    knots, values = (0.0, 0.1, 0.3), np.array([0.01, 0.03, 0.02])
    cp = dg.ControlPointEnvelope(jnp.asarray(values), knots)
    np.testing.assert_allclose(cp(x), np.interp(x, knots, values), rtol=1e-13)
    with pytest.raises(ValueError, match="strictly increasing"):
        dg.ControlPointEnvelope(jnp.asarray(values), (0.0, 0.2, 0.1))
    with pytest.raises(ValueError, match="3 knots"):
        dg.ControlPointEnvelope(jnp.asarray([0.1, 0.2]), knots)


def test_envelopes_are_pytrees_with_gradient_leaves():
    cp = dg.ControlPointEnvelope(jnp.asarray([0.01, 0.02]), (0.0, 1.0))
    leaves = jax.tree_util.tree_leaves(cp)
    assert len(leaves) == 1 and leaves[0].shape == (2,)
    g = jax.grad(lambda e: e(0.25))(cp)
    np.testing.assert_allclose(g.values, [0.75, 0.25])


@pytest.mark.parametrize("backward", [False, True])
def test_wave_travels_tailward_forward_and_headward_backward(backward):
    env = dg.PolynomialEnvelope(jnp.asarray([0.02]))
    lam, f = 0.3, 2.0
    c = lam * f * (-1 if backward else 1)  # wave speed along +x
    x = np.linspace(0, 0.5, 7)
    for t in (0.0, 0.13, 0.71):
        y0 = dg.body_wave(x, t, env, lam, f, backward=backward)
        dt = 0.037
        y1 = dg.body_wave(x + c * dt, t + dt, env, lam, f, backward=backward)
        np.testing.assert_allclose(y1, y0, atol=1e-12)


def test_backward_is_eq1_as_printed_and_forward_is_eq3():
    env = dg.quadric_envelope()
    x = np.linspace(0, 0.3, 5)[None, :]
    t = np.linspace(0, 2, 9)[:, None]
    lam, f = 1.2, 0.4
    printed = 1.0 * x**2 * np.sin(2 * np.pi * f * t + 2 * np.pi * x / lam)
    np.testing.assert_allclose(dg.body_wave(x, t, env, lam, f, backward=True), printed, atol=1e-14)
    eq3_sign = 1.0 * x**2 * np.sin(2 * np.pi * f * t - 2 * np.pi * x / lam)
    np.testing.assert_allclose(dg.body_wave(x, t, env, lam, f), eq3_sign, atol=1e-14)


def test_nonharmonic_body_wave_is_the_envelope_times_the_series():
    env = dg.PolynomialEnvelope(jnp.asarray([0.01, 0.1]))
    x, t, lam, f, m = 0.12, 0.3, 0.25, 1.5, 1.4
    b = np.asarray(dg.harmonic_coefficients(m, 3))
    phase = 2 * np.pi * f * t - 2 * np.pi * x / lam
    expected = (0.01 + 0.1 * x) * sum(bj * np.sin((j + 1) * phase) for j, bj in enumerate(b))
    assert float(dg.body_wave(x, t, env, lam, f, m=m, harmonics=3)) == pytest.approx(expected, rel=1e-12)
    exact = float(dg.body_wave(x, t, env, lam, f, m=m))  # the spline itself
    assert exact == pytest.approx((0.01 + 0.1 * x) * float(dg.unit_wave(phase, m, 2 * np.pi)), rel=1e-12)


def test_gradients_in_envelope_wavelength_frequency_and_m():
    x = jnp.linspace(0, 0.3, 6)[None, :]
    t = jnp.linspace(0, 1, 5)[:, None]

    def y(c, lam, f, m):
        return dg.body_wave(x, t, dg.PolynomialEnvelope(c), lam, f, m=m, harmonics=3)

    check_grads(y, (jnp.asarray([0.01, 0.05, 0.3]), 0.4, 1.1, 1.3), order=1, modes=("fwd", "rev"))


@pytest.mark.parametrize("bad", [0.0, -0.2, float("nan"), float("inf")])
def test_bad_wavelength_or_frequency(bad):
    env = dg.quadric_envelope()
    with pytest.raises(ValueError, match="wavelength = .* must be a finite number > 0"):
        dg.body_wave(0.1, 0.0, env, bad, 1.0)
    with pytest.raises(ValueError, match="frequency = .* must be a finite number > 0"):
        dg.body_wave(0.1, 0.0, env, 1.0, bad)


@given(
    st.floats(0.5, 2.0), st.floats(0.01, 5.0), st.floats(0.05, 3.0), st.integers(1, 6), st.booleans()
)
def test_body_wave_is_finite_and_inside_its_envelope(m, lam, f, n, backward):
    env = dg.PolynomialEnvelope(jnp.asarray([0.01, 0.05]))
    x = np.linspace(0, 0.5, 9)[None, :]
    t = np.linspace(0, 2, 17)[:, None]
    y = np.asarray(dg.body_wave(x, t, env, lam, f, m=m, harmonics=n, backward=backward))
    assert np.all(np.isfinite(y))
    assert np.all(np.abs(y) <= np.asarray(env(x)) * dg.wave_peak(m, n) * (1 + 1e-9) + 1e-15)


def test_envelope_description_is_json_ready():
    d = dg.describe_envelope(dg.quadric_envelope())
    assert d["form"] == "polynomial" and d["coeffs_si"] == [0.0, 0.0, 1.0]
    assert math.isclose(dg.describe_envelope(dg.ExponentialEnvelope(jnp.asarray(0.1), jnp.asarray(2.0)))["rate_per_m"], 2.0)
