"""diffgait.spheroid: a prolate spheroid's added masses in closed form (the fin hull's defaults)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from jax.test_util import check_grads

from diffgait import mujoco_sim, spheroid


@settings(max_examples=60, deadline=None)
@given(a=st.floats(0.01, 1.0), ratio=st.floats(0.01, 1.0))
def test_closed_form_against_the_general_ellipsoids_integrals(a, ratio):
    """Lamb's closed form against Tuckerman's integrals for any ellipsoid (Gauss-Legendre), the
    numbers MuJoCo's fluid model holds: the same to quadrature accuracy, series or closed form."""
    b = a * ratio
    got = spheroid.added_mass(a, b, 1000.0)
    mass, inertia = mujoco_sim.ellipsoid_added_mass([a, b, b], 1000.0)
    np.testing.assert_allclose(got, [mass[0], mass[1], inertia[2]], rtol=1e-9, atol=1e-12 * 1000 * a**5)


def test_the_limits_a_sphere_and_a_needle():
    rho, a = 1000.0, 0.1
    displaced = rho * 4 / 3 * math.pi * a**3
    surge, sway, inertia = spheroid.added_mass(a, a, rho)  # a sphere: half its displaced mass, no added inertia
    assert surge == pytest.approx(displaced / 2, rel=1e-14) and sway == pytest.approx(displaced / 2, rel=1e-14)
    assert inertia == 0.0
    surge, sway, _ = spheroid.added_mass(a, a * (1 - 1e-7), rho)  # the series, just off the sphere
    assert surge == pytest.approx(displaced / 2, rel=1e-6)
    b = 1e-3 * a  # a needle: the sway added mass tends to the displaced mass, the surge's to none
    surge, sway, _ = spheroid.added_mass(a, b, rho)
    displaced = rho * 4 / 3 * math.pi * a * b * b
    assert sway == pytest.approx(displaced, rel=1e-4) and surge < 1e-3 * displaced
    for e in (spheroid.SERIES_BELOW * (1 - 1e-9), spheroid.SERIES_BELOW * (1 + 1e-9)):  # the switch is seamless
        b = a * math.sqrt(1 - e * e)
        lo = spheroid.added_mass(a, b, rho)
        assert np.allclose(lo, spheroid.added_mass(a, b * (1 + 1e-12), rho), rtol=1e-9)


def test_traced_semi_axes_give_the_same_numbers_and_their_gradients():
    plain = spheroid.added_mass(0.14, 0.0357, 1000.0)
    traced = jax.jit(lambda b: jnp.stack(spheroid.added_mass(0.14, b, 1000.0)))(jnp.asarray(0.0357))
    np.testing.assert_allclose(traced, plain, rtol=1e-13)
    for b in (0.0357, 0.1):  # the closed form and the series
        check_grads(lambda x: jnp.stack(spheroid.added_mass(0.14, x, 1000.0)), (jnp.asarray(b),), order=1,
                    modes=("fwd", "rev"), eps=1e-6)


def test_a_bad_spheroid_is_refused():
    with pytest.raises(ValueError, match="0 < b <= a"):
        spheroid.added_mass(0.1, 0.2, 1000.0)
