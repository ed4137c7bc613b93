"""Loss terms: exact angle rates, constraint margins against closed forms, penalty, fit loss."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from jax.test_util import check_grads

import diffgait as dg
from diffgait import losses

RAYS = dg.Rays(jnp.asarray([0.0, 0.04, 0.09, 0.15]), jnp.asarray([0.08, 0.08, 0.09, 0.1]))
ENV = dg.PolynomialEnvelope(jnp.asarray([0.02, 0.1]))
LIMITS = losses.ServoLimits(angle=(1.0, 1.0, 1.0, 1.0), speed=5.0)


def _params(**kw):
    base = dict(envelope=ENV, wavelength=jnp.asarray(0.25), frequency=jnp.asarray(0.8))
    base.update(kw)
    return dg.GaitParams(**base)


def _amplitudes():
    x, r = np.asarray(RAYS.positions), np.asarray(RAYS.lengths)
    return np.arcsin((0.02 + 0.1 * x) / r)  # eq (2)


def test_cycle_times_cover_one_period():
    t = np.asarray(losses.cycle_times(jnp.asarray(2.5), 8))
    np.testing.assert_allclose(t, np.arange(8) / (8 * 2.5), rtol=1e-15)


def test_angle_rates_are_the_closed_form_derivative_of_eq4():
    p = _params()
    t = np.linspace(0.0, 1.7, 23)
    theta, rate = losses.ray_angle_rates(jnp.asarray(t), RAYS, p)
    a = _amplitudes()
    phase = 2 * np.pi * 0.8 * t[:, None] - 2 * np.pi * np.asarray(RAYS.positions) / 0.25
    np.testing.assert_allclose(theta, a * np.sin(phase), atol=1e-14)
    np.testing.assert_allclose(rate, a * 2 * np.pi * 0.8 * np.cos(phase), atol=1e-13)


def test_angle_rates_of_the_nonharmonic_gait_match_central_differences():
    p = _params(m=jnp.asarray(1.6), harmonics=4)
    t = jnp.asarray(np.linspace(0.05, 1.1, 9))
    _, rate = losses.ray_angle_rates(t, RAYS, p, angle="exact")
    h = 1e-6
    fd = (dg.ray_angles(t + h, RAYS, p, "exact") - dg.ray_angles(t - h, RAYS, p, "exact")) / (2 * h)
    np.testing.assert_allclose(rate, fd, rtol=1e-7, atol=1e-8)


def test_margins_match_the_harmonic_closed_form_on_the_sample_grid():
    p = _params()
    samples = 64
    mg = losses.constraint_margins(RAYS, p, LIMITS, samples=samples)
    a = _amplitudes()
    t = np.arange(samples) / (samples * 0.8)
    phase = 2 * np.pi * 0.8 * t[:, None] - 2 * np.pi * np.asarray(RAYS.positions) / 0.25
    np.testing.assert_allclose(mg["angle"], 1.0 - np.max(np.abs(a * np.sin(phase)), axis=0), atol=1e-14)
    np.testing.assert_allclose(mg["angular_velocity"],
                               5.0 - np.max(np.abs(a * 2 * np.pi * 0.8 * np.cos(phase)), axis=0), atol=1e-12)
    np.testing.assert_allclose(mg["reach"], np.asarray(RAYS.lengths) - (0.02 + 0.1 * np.asarray(RAYS.positions)),
                               atol=1e-15)
    assert "power" not in mg
    # the sampled peak is within the grid's bound 1 - cos(pi / samples) of the true peak
    np.testing.assert_array_less(1.0 - np.asarray(mg["angle"]), a + 1e-15)
    np.testing.assert_array_less(a * math.cos(math.pi / samples), 1.0 - np.asarray(mg["angle"]))


def test_power_margin_and_feasibility():
    lim = losses.ServoLimits(angle=LIMITS.angle, speed=LIMITS.speed, power=2.0)
    mg = losses.constraint_margins(RAYS, _params(), lim, power_fn=lambda p: 3.0 * p.frequency)
    np.testing.assert_allclose(mg["power"], 2.0 - 2.4)
    assert not bool(losses.feasible(mg))
    mg_ok = losses.constraint_margins(RAYS, _params(), lim, power_fn=lambda p: 1.0 * p.frequency)
    assert bool(losses.feasible(mg_ok))


def test_penalty_is_the_squared_relative_shortfall():
    margins = {"angle": jnp.asarray([0.5, -0.1, 0.005, 1.0]), "angular_velocity": jnp.asarray([1.0, 1.0, -1.0, 4.0]),
               "reach": jnp.asarray([0.05, 0.05, 0.05, 0.05])}
    tol = 0.01
    got = float(losses.constraint_penalty(margins, RAYS, LIMITS, tol))
    want = (tol + 0.1) ** 2 + (tol - 0.005) ** 2 + (tol + 1.0 / 5.0) ** 2
    assert got == pytest.approx(want, rel=1e-13)
    far = {k: jnp.abs(v) + 10.0 for k, v in margins.items()}
    assert float(losses.constraint_penalty(far, RAYS, LIMITS, tol)) == 0.0


@given(st.floats(0.0, 0.5), st.floats(0.0, 0.5))
def test_penalty_grows_as_a_margin_shrinks(a, b):
    lo, hi = min(a, b), max(a, b)

    def pen(v):
        m = {"angle": jnp.asarray([v, 1.0, 1.0, 1.0]), "angular_velocity": jnp.full((4,), 5.0),
             "reach": jnp.full((4,), 0.1)}
        return float(losses.constraint_penalty(m, RAYS, LIMITS, 0.1))

    assert pen(lo) >= pen(hi)


def test_fit_loss_is_zero_at_the_target_and_one_at_rest():
    t = np.linspace(0, 1.25, 17)
    p = _params(m=jnp.asarray(1.3), harmonics=3)
    target = dg.ray_angles(t, RAYS, p)
    assert float(losses.waveform_fit_loss(p, RAYS, t, target)) == pytest.approx(0.0, abs=1e-28)
    rest = _params(envelope=dg.PolynomialEnvelope(jnp.asarray([0.0])), m=jnp.asarray(1.3), harmonics=3)
    assert float(losses.waveform_fit_loss(rest, RAYS, t, target)) == pytest.approx(1.0, rel=1e-14)
    half = _params(envelope=dg.PolynomialEnvelope(jnp.asarray([0.01, 0.05])), harmonics=None)
    ref = np.asarray(dg.ray_angles(t, RAYS, half))
    tg = np.asarray(target)
    assert float(losses.waveform_fit_loss(half, RAYS, t, target)) == pytest.approx(
        np.sum((ref - tg) ** 2) / np.sum(tg ** 2), rel=1e-12)


def test_fit_loss_and_margins_have_correct_gradients():
    t = jnp.asarray(np.linspace(0, 1.0, 11))
    target = dg.ray_angles(t, RAYS, _params(m=jnp.asarray(1.3), harmonics=3))

    def fit(m, f, lam):
        return losses.waveform_fit_loss(_params(m=m, frequency=f, wavelength=lam, harmonics=3), RAYS, t, target)

    check_grads(jax.jit(fit), (jnp.asarray(1.1), jnp.asarray(0.9), jnp.asarray(0.3)), order=1, modes=("rev",))

    def margin_sum(f):
        mg = losses.constraint_margins(RAYS, _params(frequency=f, m=jnp.asarray(1.2), harmonics=3), LIMITS)
        return jnp.sum(mg["angular_velocity"]) + jnp.sum(mg["angle"])

    check_grads(jax.jit(margin_sum), (jnp.asarray(0.8),), order=1, modes=("rev",))


def test_harmonic_cost_prices_the_gates_beyond_the_fundamental():
    g = jnp.asarray([1.0, 0.8, 0.3, 0.0])
    assert float(losses.harmonic_cost(g, 0.25)) == pytest.approx(0.25 * 1.1)


def test_limits_from_presets_cover_every_joint_column():
    kf = losses.ServoLimits.from_preset(dg.get_preset("knifefish8"))
    assert kf.angle == dg.get_preset("knifefish8").ray_limits and kf.speed == dg.get_preset("knifefish8").speed_limit
    from diffgait import chain

    manta = dg.get_preset("manta")
    lim = losses.ServoLimits.from_preset(manta, power=3.0)
    np.testing.assert_allclose(lim.angle, chain.preset_joint_limits(manta))
    assert len(lim.angle) == len(chain.preset_joint_names(manta)) == 4 and lim.power == 3.0
    with pytest.raises(ValueError, match="power budget -1 W"):
        losses.ServoLimits.from_preset(manta, power=-1.0)


def test_margins_on_a_joint_table_other_than_the_rays():
    # a joint table that doubles the ray angles: the margins must see the doubled peaks
    p = _params()
    mg = losses.constraint_margins(RAYS, p, LIMITS, samples=32,
                                   joint_angles=lambda t, q: 2.0 * dg.ray_angles(t, RAYS, q))
    ref = losses.constraint_margins(RAYS, p, LIMITS, samples=32)
    np.testing.assert_allclose(1.0 - np.asarray(mg["angle"]), 2 * (1.0 - np.asarray(ref["angle"])), rtol=1e-14)
    np.testing.assert_allclose(5.0 - np.asarray(mg["angular_velocity"]),
                               2 * (5.0 - np.asarray(ref["angular_velocity"])), rtol=1e-14)


_margins_at = jax.jit(lambda m: losses.constraint_margins(RAYS, _params(m=m, harmonics=5), LIMITS, samples=32))


@given(st.floats(0.5, 2.0))
def test_m_and_its_inverse_have_the_same_margins(m):
    """W_{1/m}(psi) = -W_m(psi + pi): the lateral mirror, half a period later, so every peak |theta|
    and |theta'| (hence every margin) is the same; an even sample count makes the grids coincide."""
    a, b = _margins_at(jnp.asarray(m)), _margins_at(jnp.asarray(1.0 / m))
    for k in a:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-12, atol=1e-13)
