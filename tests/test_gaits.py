"""Eq (2)-(4) and (11) on parallel rays: rays reproduce eq (1), direction, gradients, errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from jax.test_util import check_grads

import diffgait as dg

RAYS = dg.Rays(jnp.asarray([0.0, 0.03, 0.07, 0.12, 0.16]), jnp.asarray([0.08, 0.08, 0.09, 0.1, 0.1]))
ENV = dg.PolynomialEnvelope(jnp.asarray([0.02, 0.1, 0.5]))
T = np.linspace(0, 2.0, 41)


def _params(**kw):
    base = dict(envelope=ENV, wavelength=jnp.asarray(0.2), frequency=jnp.asarray(0.8))
    base.update(kw)
    return dg.GaitParams(**base)


@pytest.mark.parametrize("backward", [False, True])
@pytest.mark.parametrize("m,harmonics", [(None, None), (1.6, 3), (0.7, 5), (1.2, None)])
def test_exact_rays_reproduce_the_body_wave_at_their_positions(m, harmonics, backward):
    p = _params(m=None if m is None else jnp.asarray(m), harmonics=harmonics, backward=backward)
    theta = dg.ray_angles(T, RAYS, p, angle="exact")
    tips = np.asarray(dg.ray_tips(theta, RAYS))
    wave = np.asarray(dg.body_wave(np.asarray(RAYS.positions)[None, :], T[:, None], ENV, 0.2, 0.8,
                                   m=m, harmonics=harmonics, backward=backward))
    np.testing.assert_allclose(tips, wave, atol=1e-12)


def test_paper_form_is_eq4_with_eq2_amplitudes_and_meets_the_wave_at_peaks():
    p = _params()
    theta = np.asarray(dg.ray_angles(T, RAYS, p, angle="paper"))
    x, r = np.asarray(RAYS.positions), np.asarray(RAYS.lengths)
    amp = np.arcsin(np.abs(np.polynomial.polynomial.polyval(x, [0.02, 0.1, 0.5])) / r)  # eq (2)
    np.testing.assert_allclose(np.asarray(dg.ray_amplitudes(ENV, RAYS)), amp, rtol=1e-13)
    phi = -2 * np.pi * x / 0.2
    np.testing.assert_allclose(theta, amp * np.sin(2 * np.pi * 0.8 * T[:, None] + phi), atol=1e-13)
    exact = np.asarray(dg.ray_angles(T, RAYS, p, angle="exact"))
    assert np.max(np.abs(exact)) == pytest.approx(np.max(np.abs(theta)), rel=1e-3)  # same peaks
    gap = np.max(np.abs(exact - theta), axis=0)
    bound = np.array([np.max(np.abs(np.arcsin(np.sin(a) * w) - a * w)) for a, w in
                      zip(amp, [np.linspace(-1, 1, 20001)] * len(amp))])
    assert np.all(gap <= bound + 1e-12) and np.all(gap > 0)


def test_literal_eq3_accumulates_positions_and_misses_the_wave():
    x = np.asarray(RAYS.positions)
    k = 2 * np.pi / 0.2
    literal = np.cumsum(-k * x)  # phi_i = phi_{i-1} - k x_i, x_i absolute
    resolved = np.asarray(dg.phase_lags(RAYS.positions, 0.2))
    spacing = np.concatenate([[0.0], np.cumsum(-k * np.diff(x))])  # x_i read as the spacing
    np.testing.assert_allclose(resolved, spacing, atol=1e-13)
    np.testing.assert_allclose(resolved, -k * x, atol=1e-13)
    assert np.max(np.abs(np.angle(np.exp(1j * (literal - resolved))))) > 0.5


def test_backward_flips_the_travelling_direction():
    p_fwd, p_bwd = _params(), _params(backward=True)
    np.testing.assert_allclose(dg.phase_lags(RAYS.positions, 0.2, backward=True),
                               -np.asarray(dg.phase_lags(RAYS.positions, 0.2)), atol=1e-14)
    tf = np.linspace(0, 1.25, 2000, endpoint=False)  # one period at 0.8 Hz
    fwd = np.asarray(dg.ray_angles(tf, RAYS, p_fwd))
    bwd = np.asarray(dg.ray_angles(tf, RAYS, p_bwd))
    # the later ray reaches its peak later when swimming forward (wave runs tailward), earlier backward
    lag_fwd = (np.argmax(fwd[:, 1]) - np.argmax(fwd[:, 0])) % len(tf)
    lag_bwd = (np.argmax(bwd[:, 1]) - np.argmax(bwd[:, 0])) % len(tf)
    assert lag_fwd < len(tf) / 2 < lag_bwd
    # backward(t) = -forward(-t) for the odd sine
    np.testing.assert_allclose(bwd, -np.asarray(dg.ray_angles(-tf, RAYS, p_fwd)), atol=1e-13)


def test_nonharmonic_gait_is_eq11_on_every_ray():
    m, n = 1.4, 3
    p = _params(m=jnp.asarray(m), harmonics=n)
    theta = np.asarray(dg.ray_angles(T, RAYS, p, angle="paper"))
    b = np.asarray(dg.harmonic_coefficients(m, n))
    x, r = np.asarray(RAYS.positions), np.asarray(RAYS.lengths)
    amp = np.arcsin(np.polynomial.polynomial.polyval(x, [0.02, 0.1, 0.5]) / r)
    phi = -2 * np.pi * x / 0.2
    ref = sum(b[j - 1] * np.sin(j * (2 * np.pi * 0.8 * T[:, None]) + j * phi) for j in range(1, n + 1))
    np.testing.assert_allclose(theta, amp * ref, atol=1e-13)


@pytest.mark.slow
def test_gradients_of_ray_angles():
    t = jnp.linspace(0, 1, 7)

    def f(c, lam, freq, m):
        p = dg.GaitParams(dg.PolynomialEnvelope(c), lam, freq, m, harmonics=3)
        return dg.ray_angles(t, RAYS, p, angle="exact")

    check_grads(f, (jnp.asarray([0.02, 0.1, 0.5]), 0.2, 0.8, 1.3), order=1, modes=("fwd", "rev"))
    check_grads(lambda m: dg.ray_angles(t, RAYS, _params(m=m, harmonics=3), "paper"), (0.9,), order=2)


def test_jit_and_vmap_match_plain_calls_and_do_not_recompile():
    traces = []

    @jax.jit
    def angles(m, lam):
        traces.append(1)
        return dg.ray_angles(T, RAYS, _params(m=m, wavelength=lam, harmonics=3), "exact")

    ms = jnp.asarray([0.6, 1.0, 1.8])
    lams = jnp.asarray([0.15, 0.2, 0.4])
    plain = np.stack([np.asarray(dg.ray_angles(T, RAYS, _params(m=m, wavelength=lam, harmonics=3), "exact"))
                      for m, lam in zip(ms, lams)])
    for i in range(3):
        np.testing.assert_allclose(angles(ms[i], lams[i]), plain[i], atol=1e-14)
    assert len(traces) == 1
    np.testing.assert_allclose(jax.vmap(angles)(ms, lams), plain, atol=1e-14)


@given(
    m=st.floats(0.5, 2.0), n=st.integers(1, 7), lam=st.floats(0.02, 3.0), f=st.floats(0.05, 10.0),
    scale=st.floats(0.0, 0.95), backward=st.booleans(), angle=st.sampled_from(["paper", "exact"]),
)
def test_no_nan_and_no_tip_beyond_the_ray(m, n, lam, f, scale, backward, angle):
    r = np.asarray(RAYS.lengths)
    peak = dg.wave_peak(m, n)
    env = dg.ControlPointEnvelope(jnp.asarray(scale * r / peak), tuple(np.asarray(RAYS.positions)))
    p = dg.GaitParams(env, jnp.asarray(lam), jnp.asarray(f), jnp.asarray(m), harmonics=n, backward=backward)
    theta = np.asarray(dg.ray_angles(T, RAYS, p, angle))
    assert np.all(np.isfinite(theta))
    assert np.all(np.abs(theta) <= np.pi / 2 * peak)
    assert np.all(np.abs(np.asarray(dg.ray_tips(theta, RAYS))) <= r * (1 + 1e-12))


def test_a_ray_shorter_than_its_envelope_is_named():
    env = dg.PolynomialEnvelope(jnp.asarray([0.02, 0.0, 4.0]))  # 0.02 + 4 x^2: 122.4 mm at x = 0.16 m
    with pytest.raises(ValueError, match=r"^ray 5 \(x = 160 mm\) is 100 mm long but the wave reaches 122.4 mm"):
        dg.ray_angles(T, RAYS, _params(envelope=env))
    env = dg.PolynomialEnvelope(jnp.asarray([0.1]))
    with pytest.raises(ValueError, match=r"^ray 1 \(x = 0 mm\) is 80 mm long but the wave reaches 100 mm"):
        dg.ray_angles(T, RAYS, _params(envelope=env))
    # the exact form also counts the partial sum's overshoot above 1
    env = dg.PolynomialEnvelope(jnp.asarray([0.079]))
    dg.ray_angles(T, RAYS, _params(envelope=env), angle="exact")
    with pytest.raises(ValueError, match="waveform peak 1.03"):
        dg.ray_angles(T, RAYS, _params(envelope=env, m=jnp.asarray(1.0), harmonics=1), angle="exact")


@pytest.mark.parametrize(
    "kw,match",
    [
        (dict(wavelength=jnp.asarray(0.0)), "wavelength = 0"),
        (dict(frequency=jnp.asarray(-1.0)), "frequency = -1"),
        (dict(m=jnp.asarray(2.5), harmonics=3), "shape parameter m = 2.5"),
        (dict(m=jnp.asarray(1.0), harmonics=0), "harmonics = 0"),
    ],
)
def test_bad_gait_values(kw, match):
    with pytest.raises(ValueError, match=match):
        dg.ray_angles(T, RAYS, _params(**kw))


def test_bad_angle_form_and_ray_length():
    with pytest.raises(ValueError, match="angle form 'approx'"):
        dg.ray_angles(T, RAYS, _params(), angle="approx")
    with pytest.raises(ValueError, match="ray 2 has length 0 mm"):
        dg.ray_angles(T, dg.Rays(RAYS.positions, RAYS.lengths.at[1].set(0.0)), _params())


def test_sample_times():
    t = dg.sample_times(2.0, 100.0, 1.5)
    assert len(t) == 75 and t[1] == pytest.approx(0.01)
    with pytest.raises(ValueError, match="rate = 0"):
        dg.sample_times(1.0, 0.0)
    with pytest.raises(ValueError, match="give 1000000000 samples; at most 1000000 are allowed"):
        dg.sample_times(1.0, 1e9)
