"""Surrogate hydrodynamics (diffgait.hydro) against closed forms and independent references.

Oracles: Lighthill's travelling-wave formulas (Lighthill 1960, 1970), the Webb 1975 sockeye case, a numpy
float64 surface-element reference built from cross products (independent of the factored,
span-integrated formulas in hydro), scipy quadrature of the span integrals, finite differences
(check_grads) for the self-propelled speed, and the model's own symmetry identities.
"""

import dataclasses
import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from jax.test_util import check_grads
from scipy import integrate

from diffgait import hydro, robots, waves
from diffgait.cli import main

ROOT = Path(__file__).resolve().parents[1]
KF = robots.get_preset("knifefish8")
MANTA = robots.get_preset("manta")
SERIAL = robots.get_preset("paper-serial")
RHO = 1000.0


def sine_wave(a, k, w):
    return lambda x, t: a * jnp.sin(k * x - w * t)


# ---- Lighthill, closed forms --------------------------------------------------------------------


def test_lighthill_travelling_wave_closed_forms():
    a, lam, f, span = 0.03, 0.5, 1.5, 0.1
    k, w = 2 * math.pi / lam, 2 * math.pi * f
    V = w / k
    m = hydro.virtual_mass(span, RHO)
    assert float(m) == pytest.approx(math.pi * RHO * span**2 / 4, rel=1e-15)
    U = jnp.asarray([0.05, 0.2, 0.5, V])
    perf = hydro.reactive_wave(sine_wave(a, k, w), 0.3, f, U, m)
    Un = np.asarray(U)
    T = float(m) * a**2 * w**2 / 4 * (1 - Un**2 / V**2)
    P = float(m) * Un * a**2 * w**2 / 2 * (1 - Un / V)
    np.testing.assert_allclose(perf.thrust, T, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(perf.power, P, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(perf.efficiency[:3], (1 + Un[:3] / V) / 2, rtol=1e-6)
    assert abs(float(perf.thrust[3])) < 1e-12  # thrust vanishes where U = V
    # at U = 0 the thrust scales as f^2
    t1 = hydro.reactive_wave(sine_wave(a, k, w), 0.3, f, 0.0, m).thrust
    t2 = hydro.reactive_wave(sine_wave(a, k, 2 * w), 0.3, 2 * f, 0.0, m).thrust
    assert float(t2 / t1) == pytest.approx(4.0, rel=1e-12)


def test_webb_sockeye_efficiency():
    # Webb 1975, Table 20: L = 30 cm, U = 116 cm/s, V = 166.278 cm/s, tail amplitude 5.64 cm, span 6 cm
    U, V, a, span = 1.16, 1.66278, 0.0564, 0.06
    lam = 0.3  # any wavelength with V = f lambda
    perf = hydro.reactive_wave(sine_wave(a, 2 * math.pi / lam, 2 * math.pi * V / lam), 0.3, V / lam, U,
                               hydro.virtual_mass(span, RHO))
    assert float(perf.efficiency) == pytest.approx((1 + U / V) / 2, rel=1e-9)
    assert round(float(perf.efficiency), 3) == 0.849


def test_growing_envelope_lowers_efficiency_by_its_slope():
    # h = (a0 + a1 x) sin(k x - w t): h_x gains a1 sin(.), so <h_x^2> gains a1^2 / 2; P is unchanged
    a0, a1, L, lam, f, U = 0.01, 0.08, 0.3, 0.4, 1.0, 0.2
    k, w = 2 * math.pi / lam, 2 * math.pi * f
    m = float(hydro.virtual_mass(0.08, RHO))
    h = lambda x, t: (a0 + a1 * x) * jnp.sin(k * x - w * t)
    perf = hydro.reactive_wave(h, L, f, U, m)
    a = a0 + a1 * L
    T = m / 2 * (a**2 * w**2 / 2 - U**2 * (a1**2 + a**2 * k**2) / 2)
    P = m * U * (a**2 * w**2 / 2 - U * a**2 * w * k / 2)
    assert float(perf.thrust) == pytest.approx(T, rel=1e-9)
    assert float(perf.power) == pytest.approx(P, rel=1e-9)
    assert float(perf.efficiency) < (1 + U / (w / k)) / 2


def test_reactive_preset_matches_closed_form_and_backward_mirrors():
    p = KF.gait_params()
    a, V = 0.035, float(p.wavelength * p.frequency)
    w = 2 * math.pi * float(p.frequency)
    m = math.pi * KF.water_density * KF.tail_span**2 / 4
    for U in (0.0, 0.1, V):
        perf = hydro.performance(KF, p, U, model="reactive")
        assert float(perf.thrust) == pytest.approx(m * a**2 * w**2 / 4 * (1 - U**2 / V**2), rel=1e-9, abs=1e-14)
    back = KF.gait_params(backward=True)
    assert float(hydro.performance(KF, back, 0.0, model="reactive").thrust) == pytest.approx(-m * a**2 * w**2 / 4)
    # swimming backward at |U| mirrors swimming forward at U
    fwd = hydro.performance(KF, p, 0.1, model="reactive")
    bwd = hydro.performance(KF, back, -0.1, model="reactive")
    assert float(bwd.thrust) == pytest.approx(-float(fwd.thrust), rel=1e-12)
    assert float(bwd.efficiency) == pytest.approx(float(fwd.efficiency), rel=1e-12)
    # outside the theory's direction the efficiency is reported as 0, not > 1
    assert float(hydro.performance(KF, back, 0.1, model="reactive").efficiency) == 0.0


def test_reactive_backward_gait_sheds_at_the_head():
    # the manta's undulation envelope 0.03 + x^2 (m) differs at its ends: 30 mm with zero slope at the
    # head ray (x = 0), 70 mm with slope 0.4 at the tail ray (x = 0.2); only the head's closed form fits
    p, back = MANTA.gait_params(), MANTA.gait_params(backward=True)
    k, w = 2 * math.pi / float(p.wavelength), 2 * math.pi * float(p.frequency)
    m = math.pi * MANTA.water_density * MANTA.tail_span**2 / 4
    for U in (0.0, -0.05):
        a = 0.03  # head: h_x = a k cos(.)
        expect = -m / 2 * (a**2 * w**2 / 2 - U**2 * a**2 * k**2 / 2)
        assert float(hydro.performance(MANTA, back, U, model="reactive").thrust) == pytest.approx(expect, rel=1e-9)
        a, slope = 0.07, 0.4  # tail, forward gait: h_x = slope sin(.) + a k cos(.)
        expect = m / 2 * (a**2 * w**2 / 2 - U**2 * (slope**2 + a**2 * k**2) / 2)
        assert float(hydro.performance(MANTA, p, -U, model="reactive").thrust) == pytest.approx(expect, rel=1e-9)


# ---- fin model -------------------------------------------------------------------------------------


# a second harmonic breaks the half-period symmetry theta(t + T/2) = -theta(t), under which the
# mean lateral force vanishes identically (and the vertical nearly so): it makes those oracles bite
A2, C2 = 0.2, 0.7


def _numpy_fin(A, k, w, U, r0, r1, L, C_N, C_T, n_t, n_x, n_s=48, ref=(0.0, 0.0, 0.0)):
    """Brute-force surface elements: theta = A sin(w t - k x) + A2 sin(2 (w t - k x) + C2), span
    r0 + r1 x, midpoint x cells, uniform t, Gauss s; normals and areas from finite-difference
    tangents and np.cross."""
    t = np.arange(n_t) / n_t * (2 * np.pi / w)
    x = (np.arange(n_x) + 0.5) / n_x * L
    sg, sw = np.polynomial.legendre.leggauss(n_s)
    T, X, S = np.meshgrid(t, x, (sg + 1) / 2, indexing="ij")
    WS = np.broadcast_to(sw / 2, S.shape)
    span = r0 + r1 * X

    def pos(x, sig, t):
        th = A * np.sin(w * t - k * x) + A2 * np.sin(2 * (w * t - k * x) + C2)
        s = sig * (r0 + r1 * x)
        return np.stack([x, s * np.sin(th), s * np.cos(th)], axis=-1)

    h = 1e-6
    Px = (pos(X + h, S, T) - pos(X - h, S, T)) / (2 * h)
    Ps = (pos(X, S + h, T) - pos(X, S - h, T)) / (2 * h)  # d/dsigma
    Pt = (pos(X, S, T + h) - pos(X, S, T - h)) / (2 * h)
    cross = np.cross(Px, Ps)
    dA = np.linalg.norm(cross, axis=-1)
    n = cross / dA[..., None]
    v = Pt - np.array([U, 0.0, 0.0])
    vn = np.sum(v * n, axis=-1)
    vt_vec = v - vn[..., None] * n
    vt = np.linalg.norm(vt_vec, axis=-1)
    F = -0.5 * RHO * (C_N * np.abs(vn)[..., None] * vn[..., None] * n + C_T * vt[..., None] * vt_vec)
    wgt = dA * WS * (L / n_x) / n_t
    Fsum = lambda q: float(np.sum(q * wgt))
    M = np.cross(pos(X, S, T) - np.asarray(ref), F)  # moments about ref, element by element
    return dict(thrust=Fsum(-F[..., 0]), power=Fsum(-np.sum(F * Pt, axis=-1)),
                lateral=Fsum(F[..., 1]), vertical=Fsum(F[..., 2]), span=span,
                roll_moment=Fsum(M[..., 0]), pitch_moment=Fsum(M[..., 1]), yaw_moment=Fsum(M[..., 2]))


def _fin_arrays(A, k, w, r0, r1, L, n_t, n_x):
    t = jnp.arange(n_t, dtype=jnp.float64) / n_t * (2 * jnp.pi / w)
    x = (jnp.arange(n_x, dtype=jnp.float64) + 0.5) / n_x * L
    ph = w * t[:, None] - k * x[None, :]
    c2 = jnp.cos(2 * ph + C2)
    return (A * jnp.sin(ph) + A2 * jnp.sin(2 * ph + C2), A * w * jnp.cos(ph) + 2 * A2 * w * c2,
            -A * k * jnp.cos(ph) - 2 * A2 * k * c2, r0 + r1 * x, jnp.full((n_x,), L / n_x))


@pytest.mark.parametrize("U, C_T", [(0.0, 0.0), (0.07, 0.02)])
def test_fin_loads_match_numpy_surface_elements(U, C_T):
    A, k, w, r0, r1, L = 0.6, 2 * np.pi / 0.25, 2 * np.pi * 1.3, 0.06, 0.1, 0.3
    point = (0.11, 0.02, -0.05)  # a reference point off the fin in every direction
    ref = _numpy_fin(A, k, w, U, r0, r1, L, 1.4, C_T, n_t=24, n_x=20, ref=point)
    th, th_t, th_x, span, wts = _fin_arrays(A, k, w, r0, r1, L, 24, 20)
    nodes = (jnp.arange(20, dtype=jnp.float64) + 0.5) / 20 * L
    perf = hydro.fin_loads(th, th_t, th_x, span, wts, U, density=RHO, normal_coefficient=1.4,
                           tangential_coefficient=C_T, span_nodes=24, nodes=nodes, reference=point)
    scale = abs(ref["thrust"]) + abs(ref["power"])
    for key in ("thrust", "power", "lateral", "vertical"):
        assert abs(ref[key]) > 1e-2 * scale, key  # no oracle that is zero by symmetry
        assert float(getattr(perf, key)) == pytest.approx(ref[key], abs=1e-7 * scale), key
    mscale = scale * L
    for key in ("roll_moment", "pitch_moment", "yaw_moment"):
        assert abs(ref[key]) > 1e-3 * mscale, key
        assert float(getattr(perf, key)) == pytest.approx(ref[key], abs=1e-7 * mscale), key
    assert perf.power - perf.thrust * U >= 0


def test_span_integrals_against_quadrature_and_smooth_at_the_series_switch():
    r = 0.09
    for z in (0.0, 1e-6, 0.05, 0.0999999, 0.1, 0.1000001, 0.7, 5.0):
        a = z / r**2
        k4 = hydro.span_moment_integral(r, jnp.sqrt(jnp.asarray(a)))
        q4 = integrate.quad(lambda s: s**4 / (1 + a * s * s), 0, r, epsabs=0, epsrel=1e-13)[0]
        assert float(k4) == pytest.approx(q4, rel=1e-9)
        i3, j2 = hydro.span_integrals(r, jnp.sqrt(jnp.asarray(a)))
        q3 = integrate.quad(lambda s: s**3 / (1 + a * s * s), 0, r, epsabs=0, epsrel=1e-13)[0]
        q2 = integrate.quad(lambda s: s**2 / (1 + a * s * s), 0, r, epsabs=0, epsrel=1e-13)[0]
        assert float(i3) == pytest.approx(q3, rel=1e-11)
        assert float(j2) == pytest.approx(q2, rel=1e-11)
    check_grads(lambda sl: hydro.span_integrals(r, sl)[0], (jnp.asarray(math.sqrt(0.1) / r),), order=1,
                modes=["fwd", "rev"])


def _fin(preset, params, U, **kw):
    return hydro.performance(preset, params, U, model="fin", **kw)


def test_fin_thrust_vanishes_at_the_wave_speed_on_a_continuous_fin():
    p = KF.gait_params()
    V = float(p.wavelength * p.frequency)
    t0 = float(_fin(KF, p, 0.0, membrane="wave").thrust)
    tv = float(_fin(KF, p, V, membrane="wave").thrust)
    assert t0 > 0 and abs(tv) < 1e-12 * t0
    # above the wave speed the fin brakes
    assert float(_fin(KF, p, 1.2 * V, membrane="wave").thrust) < 0
    # the rays' piecewise-linear membrane makes its zero near, not at, V (discretisation)
    tr = float(_fin(KF, p, V).thrust)
    assert abs(tr) < 0.1 * float(_fin(KF, p, 0.0).thrust)


@pytest.mark.parametrize("membrane", hydro.MEMBRANES)
def test_fin_thrust_scales_as_f_squared_at_rest(membrane):
    t1 = _fin(KF, KF.gait_params(frequency=0.7, m=1.4, harmonics=3), 0.0, membrane=membrane)
    t2 = _fin(KF, KF.gait_params(frequency=1.4, m=1.4, harmonics=3), 0.0, membrane=membrane)
    assert float(t2.thrust / t1.thrust) == pytest.approx(4.0, rel=1e-12)
    assert float(t2.power / t1.power) == pytest.approx(8.0, rel=1e-12)


def test_fin_thrust_reverses_with_the_wave():
    for U in (0.0, 0.06):
        f = _fin(KF, KF.gait_params(), U)
        b = _fin(KF, KF.gait_params(backward=True), -U)
        assert float(f.thrust) > 0
        assert float(b.thrust) == pytest.approx(-float(f.thrust), rel=1e-10)
        assert float(b.power) == pytest.approx(float(f.power), rel=1e-10)


_eta_fin = jax.jit(lambda lam, m, u: _fin(KF, KF.gait_params(wavelength=lam, m=m, harmonics=3), u))


@given(st.floats(0.16, 1.1), st.floats(0.5, 2.0), st.floats(-0.3, 0.6))
def test_fin_efficiency_below_one_and_dissipation_nonnegative(lam, m, u):
    perf = _eta_fin(lam, m, u)
    assert float(perf.efficiency) <= 1.0
    assert float(perf.power - perf.thrust * u) >= -1e-15
    assert np.isfinite([float(perf.thrust), float(perf.power), float(perf.efficiency)]).all()


_reactive_any = jax.jit(lambda lam, m, u: hydro.performance(KF, KF.gait_params(wavelength=lam, m=m, harmonics=3),
                                                            u, model="reactive"))


@given(st.floats(0.16, 1.1), st.floats(0.5, 2.0), st.floats(0.0, 1.0))
def test_reactive_efficiency_below_one(lam, m, u):
    assert float(_reactive_any(lam, m, u).efficiency) <= 1.0


def test_fin_integrals_converge_at_second_order():
    p = KF.gait_params(m=1.6, harmonics=3, wavelength=0.2)

    def loads(j):
        return jax.jit(lambda q: _fin(KF, q, 0.05, time_samples=8 * 2**j, subdivisions=2**j)[:2])(p)

    vals = np.array([[float(v) for v in loads(j)] for j in range(1, 6)])
    d = np.abs(np.diff(vals, axis=0))
    ratios = d[:-1] / d[1:]
    np.testing.assert_allclose(ratios[-2:], 4.0, rtol=0.08)  # order 2: error / 4 per doubling
    # the default resolution is within a few 1e-3 of the finest
    default = _fin(KF, p, 0.05)
    assert abs(float(default.thrust) / vals[-1, 0] - 1) < 3e-3


_sym = jax.jit(lambda m, u: (_fin(KF, KF.gait_params(wavelength=0.45, m=m, harmonics=3), u).thrust,
                             hydro.performance(KF, KF.gait_params(wavelength=0.45, m=m, harmonics=3), u,
                                               model="reactive").thrust))


@given(st.floats(0.5, 2.0), st.floats(0.0, 0.3))
def test_surrogates_cannot_tell_m_from_one_over_m(m, u):
    # W_{1/m}(phi) = W_m(pi - phi): (x, t) -> (-x, -t) flips theta_t, theta_x and g together, and the
    # fin's rays are evenly spaced and equal, so the quadratic law returns the same thrust; Lighthill's
    # means are unchanged too. The paper's forward/backward asymmetry (m > 1 vs m < 1) is invisible here.
    a, b = _sym(m, u), _sym(1 / m, u)
    for x, y in zip(a, b):
        assert float(x) == pytest.approx(float(y), rel=1e-9, abs=1e-15)


def test_self_propelled_speed_scales_with_frequency_and_efficiency_does_not():
    # thrust(U; f) = f^2 F(U / f) in both models and the drag is quadratic, so U* is proportional to f
    for model in hydro.SURROGATES:
        run = jax.jit(jax.vmap(lambda f: [hydro.objective(n, KF, KF.gait_params(frequency=f, m=1.3, harmonics=3),
                                                          model=model) for n in ("speed", "efficiency")]))
        (u1, u2), (e1, e2) = run(jnp.asarray([0.6, 1.5]))
        assert float(u2 / u1) == pytest.approx(2.5, rel=1e-10)
        assert float(e2) == pytest.approx(float(e1), rel=1e-10)


# ---- self-propelled speed -------------------------------------------------------------------------


@pytest.mark.parametrize("a, lam, drag", [(0.035, 0.28, 0.5), (1e-5, 0.28, 0.5), (0.0799, 0.16, 1e-4)])
def test_reactive_self_propelled_speed_is_the_closed_form_root(a, lam, drag):
    # the default gait, then roots near either end of the bracket [0, sqrt(T(0) / c)]: a tiny envelope
    # (drag-limited, root near the end) and a low drag (root near 0); Newton in U from the midpoint stalled there
    preset = dataclasses.replace(KF, drag_coefficient=drag)
    p = preset.gait_params(envelope=waves.PolynomialEnvelope(np.asarray([a])), wavelength=lam)
    V, w = float(p.wavelength * p.frequency), 2 * math.pi * float(p.frequency)
    m = math.pi * KF.water_density * KF.tail_span**2 / 4
    A = m * a**2 * w**2 / 4
    c = 0.5 * KF.water_density * drag * KF.drag_area
    u = hydro.self_propelled_speed(preset, p, model="reactive")
    assert float(u) == pytest.approx(math.sqrt(A / (A / V**2 + c)), rel=1e-12)


def test_fin_self_propelled_speed_converges_for_a_tiny_envelope():
    p = KF.gait_params(envelope=waves.PolynomialEnvelope(np.asarray([1e-5])), wavelength=1.12, m=1.8, harmonics=3)
    u = hydro.self_propelled_speed(KF, p)
    assert float(hydro.performance(KF, p, u).thrust) == pytest.approx(float(hydro.body_drag(u, KF)), rel=1e-10, abs=0)


@pytest.mark.parametrize("preset, model", [(KF, "fin"), (MANTA, "fin"), (MANTA, "reactive"), (SERIAL, "reactive")])
def test_thrust_equals_drag_at_the_self_propelled_speed(preset, model):
    p = preset.gait_params()
    u = hydro.self_propelled_speed(preset, p, model=model)
    perf = hydro.performance(preset, p, u, model=model)
    assert float(u) > 0
    assert float(perf.thrust) == pytest.approx(float(hydro.body_drag(u, preset)), rel=1e-10)
    assert 0 < float(perf.efficiency) < 1


_speed = jax.jit(lambda lam, m: hydro.objective("speed", KF, KF.gait_params(wavelength=lam, m=m, harmonics=3)))


def test_self_propelled_speed_gradient_matches_finite_differences():
    check_grads(_speed, (jnp.asarray(0.35), jnp.asarray(1.4)), order=1, modes=["rev"], eps=1e-5,
                atol=1e-6, rtol=1e-5)
    gl, gm = jax.grad(_speed, argnums=(0, 1))(jnp.asarray(0.35), jnp.asarray(1.4))
    assert float(gl) != 0 and float(gm) != 0


_back_speed = jax.jit(lambda lam, f, m: (
    hydro.objective("speed", KF, KF.gait_params(wavelength=lam, frequency=f, m=m, harmonics=3, backward=True)),
    hydro.objective("speed", KF, KF.gait_params(wavelength=lam, frequency=f, m=m, harmonics=3, backward=True),
                    model="reactive"),
    hydro.objective("speed", MANTA, MANTA.gait_params(wavelength=lam, frequency=f, m=m, harmonics=3,
                                                      backward=True), model="reactive")))


@given(st.floats(0.16, 1.1), st.floats(0.25, 2.0), st.floats(0.5, 2.0))
def test_backward_gait_never_self_propels_forward(lam, f, m):
    for u in _back_speed(lam, f, m):
        assert float(u) < 0


def test_backward_serial_chain_sheds_at_its_base_and_does_not_propel():
    u = hydro.self_propelled_speed(SERIAL, SERIAL.gait_params(backward=True))
    assert float(u) == 0.0


def test_serial_chain_is_evaluated_on_its_actual_tip():
    from diffgait import chain

    p = SERIAL.gait_params()
    t = jnp.arange(32, dtype=jnp.float64) / (32 * p.frequency)
    joints, d_joints = jax.jvp(lambda tt: chain.chain_joints(tt, chain.preset_chain(SERIAL), p), (t,),
                               (jnp.ones_like(t),))
    x_tip, xdot = joints[:, -1, 0], d_joints[:, -1, 0]
    wave = lambda x, tt: waves.body_wave(x, tt, p.envelope, p.wavelength, p.frequency)
    f_t = jax.vmap(jax.grad(wave, 1))(x_tip, t)
    f_x = jax.vmap(jax.grad(wave, 0))(x_tip, t)
    # the tip rides the wave: its lateral velocity is f_t + f_x dx_tip/dt (chain rule)
    h_t = f_t + f_x * xdot
    link = joints[:, -1] - joints[:, -2]
    mass = hydro.virtual_mass(SERIAL.tail_span, RHO)
    ref = hydro.lighthill(h_t, link[:, 1] / link[:, 0], 0.05, mass)
    got = hydro.performance(SERIAL, p, 0.05)
    assert float(got.thrust) == pytest.approx(float(ref.thrust), rel=1e-8)
    assert float(got.power) == pytest.approx(float(ref.power), rel=1e-8)
    # the tip falls short of the wave's 290 mm point (the links are chords), so it sheds less
    ideal = hydro.reactive_wave(wave, 0.290, p.frequency, 0.05, mass)
    assert 0.8 < float(got.thrust / ideal.thrust) < 1.0


def test_zero_thrust_gait_gives_speed_zero_and_finite_gradients():
    def speed(amp):
        p = KF.gait_params(envelope=waves.PolynomialEnvelope(jnp.stack([amp])))
        return hydro.objective("speed", KF, p)

    def eff(amp):
        p = KF.gait_params(envelope=waves.PolynomialEnvelope(jnp.stack([amp])))
        return hydro.objective("efficiency", KF, p)

    zero = jnp.asarray(0.0)
    both = jax.jit(lambda a: (speed(a), eff(a), jax.grad(speed)(a), jax.grad(eff)(a)))
    u, e, du, de = both(zero)
    assert float(u) == 0.0 and float(e) == 0.0
    assert np.isfinite(float(du)) and np.isfinite(float(de))


# ---- objective contract ------------------------------------------------------------------------------


@pytest.mark.slow
def test_objective_jit_vmap_match_plain_calls():
    lam = jnp.asarray([0.2, 0.6])
    ms = jnp.asarray([0.7, 1.9])
    for name in hydro.OBJECTIVES:
        batched = jax.jit(jax.vmap(lambda l, m: hydro.objective(name, KF, KF.gait_params(
            wavelength=l, m=m, harmonics=3))))(lam, ms)
        plain = [float(hydro.objective(name, KF, KF.gait_params(wavelength=l, m=m, harmonics=3)))
                 for l, m in zip(lam, ms)]
        np.testing.assert_allclose(batched, plain, rtol=1e-12)
        # larger is better: the cost of transport enters with its sign flipped
        assert all((v < 0) if name == "cost_of_transport" else (v > 0) for v in plain)
    # thrust defaults to the nominal speed
    p = KF.gait_params()
    assert float(hydro.objective("thrust", KF, p)) == pytest.approx(
        float(hydro.performance(KF, p, KF.nominal_speed).thrust), rel=1e-14)
    assert float(hydro.objective("thrust", KF, p, speed=0.0)) > float(hydro.objective("thrust", KF, p))


def test_objective_rejects_unknown_names_and_models():
    with pytest.raises(ValueError, match="speed, thrust, efficiency"):
        hydro.objective("range", KF, KF.gait_params())
    with pytest.raises(ValueError, match="reactive, fin"):
        hydro.objective("speed", KF, KF.gait_params(), model="cfd")
    with pytest.raises(ValueError, match="at least 2"):
        hydro.objective("speed", SERIAL, SERIAL.gait_params(), model="fin")


@pytest.mark.parametrize("field, value, match", [
    ("water_density", -1000.0, "water_density = -1000"), ("drag_coefficient", -0.5, "drag_coefficient"),
    ("tail_span", -0.08, "tail_span"), ("drag_area", 0.0, "drag_area"), ("nominal_speed", math.inf, "speed"),
    ("fin_tangential_coefficient", -0.1, "fin_tangential_coefficient")])
def test_bad_preset_fields_are_named(field, value, match):
    bad = dataclasses.replace(KF, **{field: value})
    with pytest.raises(ValueError, match=match):
        hydro.objective("speed", bad, bad.gait_params())


def test_resolution_counts_are_validated():
    # a zero count used to give NaN (reactive) or a division error; a fraction was truncated silently
    cases = (("reactive", "time_samples", 0), ("fin", "time_samples", 2.5), ("fin", "subdivisions", 0),
             ("fin", "subdivisions", -2))
    for model, name, value in cases:
        with pytest.raises(ValueError, match=f"{name} = .* must be a whole number >= 1"):
            hydro.performance(KF, KF.gait_params(), 0.05, model=model, **{name: value})


def test_non_finite_speed_is_refused():
    for u in (math.nan, math.inf):
        with pytest.raises(ValueError, match="finite"):
            hydro.performance(KF, KF.gait_params(), u)


# ---- CLI ---------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_cli_evaluate_json_keys_and_values(capsys):
    assert main(["evaluate", "--preset", "knifefish8", "--wavelength", "300", "--m", "1.5", "--self-propelled",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {"thrust_N", "power_W", "efficiency", "speed_m_s", "self_propelled_speed_m_s", "model", "params"} <= set(doc)
    assert doc["model"] == "fin" and doc["params"]["wavelength_mm"] == pytest.approx(300.0)
    p = KF.gait_params(wavelength=0.3, m=1.5, harmonics=3)
    u = float(hydro.self_propelled_speed(KF, p))
    assert doc["self_propelled_speed_m_s"] == pytest.approx(u, rel=1e-12) and doc["speed_m_s"] == doc[
        "self_propelled_speed_m_s"]
    assert doc["thrust_N"] == pytest.approx(float(hydro.body_drag(u, KF)), rel=1e-9)
    # cost of transport P / (M g U), g = 9.80665 m/s^2
    assert doc["cost_of_transport"] == pytest.approx(doc["power_W"] / (KF.mass * 9.80665 * u), rel=1e-12)
    assert main(["evaluate", "--preset", "paper-serial", "--speed", "0.05", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["model"] == "reactive" and doc["speed_m_s"] == 0.05 and "self_propelled_speed_m_s" not in doc


@pytest.mark.slow
def test_cli_evaluate_table_and_errors(capsys):
    assert main(["evaluate", "--preset", "knifefish8", "--model", "reactive", "--speed", "0.1"]) == 0
    out = capsys.readouterr().out
    assert "thrust" in out and "efficiency" in out and "0.1 m/s" in out
    assert main(["evaluate", "--preset", "paper-serial", "--backward", "--self-propelled"]) == 0
    out = capsys.readouterr().out
    assert "no net thrust" in out and "cost of transport  inf" in out  # no speed: no cost per distance
    for argv, msg in ((["--speed", "nan"], "finite"), (["--model", "fin", "--preset", "paper-serial"], "at least 2"),
                      (["--frequency", "-1"], "--frequency")):
        full = ["evaluate"] + (argv if "--preset" in argv else ["--preset", "knifefish8"] + argv)
        assert main(full) == 2
        err = capsys.readouterr().err
        assert err.startswith("diffgait: error:") and msg in err and err.count("\n") == 1


def test_cli_evaluate_json(capsys):
    assert main(["evaluate", "--preset", "manta", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["model"] == "fin" and doc["speed_m_s"] == MANTA.nominal_speed and doc["thrust_N"] > 0


@pytest.mark.slow
def test_surrogate_maps_quick(tmp_path, capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location("surrogate_maps", ROOT / "experiments" / "surrogate_maps.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main(["--quick", "--out", str(tmp_path)])
    for name in ("knifefish8_wavelength_m", "knifefish8_frequency_amplitude", "knifefish8_specific_wavelength",
                 "manta_wavelength", "convergence"):
        assert (tmp_path / f"surrogate_{name}.png").stat().st_size > 10_000
    doc = json.loads((tmp_path / "surrogate_maps.json").read_text())
    for model in hydro.SURROGATES:
        eff = np.asarray(doc["knifefish8_wavelength_m"]["models"][model]["efficiency"])
        speed = np.asarray(doc["knifefish8_frequency_amplitude"]["models"][model]["speed_m_s"])
        assert np.all((eff > 0) & (eff < 1)) and np.all(speed > 0)
        # faster beats and larger amplitudes swim faster
        assert np.all(np.diff(speed, axis=0) > 0) and np.all(np.diff(speed, axis=1) > 0)
    order = doc["convergence"]["cases"]["knifefish8 default"]["observed_order"][-1]
    assert order == pytest.approx([2.0, 2.0], abs=0.15)
    es = doc["manta_wavelength"]["envelope_slope"]
    assert es["efficiency_with_slope"] < es["efficiency_constant_amplitude"]
    assert "Bale" in capsys.readouterr().out
