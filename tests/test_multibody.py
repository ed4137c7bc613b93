"""The free-swimming serial body (diffgait.multibody) against conservation laws, closed forms
and independent references.

Oracles: momentum conservation with the water switched off (centre of mass from the points,
momenta by finite differences, in numpy); the closed-form coast of a body under quadratic drag;
mirror and reversal symmetries of the gait; Lighthill's small-amplitude elongated-body thrust
(numpy, from the tail's kinematics); a single segment's added-mass and drag loads against hand
formulas and scipy quadrature; joint torques against a numpy Newton-Euler reference fed with
finite-difference kinematics and the module's own fluid loads; the steady state against plain
integration from it; finite differences (check_grads) for the gradient through
chain.chain_harmonics. Compiles are shared on purpose: the swim tests use one static
configuration, the trajectory tests another.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads
from scipy import integrate

from diffgait import chain, gaits, multibody, waves

L = 0.36
FISH = multibody.SerialBody(np.asarray([0.12, 0.06, 0.06, 0.06, 0.06]), np.linspace(0.04, 0.012, 5),
                            np.linspace(0.04, 0.012, 5), np.asarray(0.45))
CHAIN = chain.Chain(jnp.asarray([0.06] * 4), base=jnp.asarray(0.12))
STEPS = 24  # every swim call below: one compiled program
SWIM = dict(steps_per_cycle=STEPS, wavelength=L)
TSTEPS, TCYCLES = 160, 2  # every trajectory call below: one compiled program
RHO = 1000.0


def fish_params(f=1.5, lam=L, scale=1.0, m=1.0):
    """A carangiform wave: envelope (0.02 - 0.0825 X + 0.1625 X^2) L, about one wave per body."""
    env = waves.PolynomialEnvelope(jnp.asarray([0.02 * L, -0.0825, 0.1625 / L]) * scale)
    return gaits.GaitParams(env, jnp.asarray(lam), jnp.asarray(f), m=jnp.asarray(m), harmonics=3)


def fish_harmonics(params):
    return chain.chain_harmonics(CHAIN, params, 3, samples=64)


def harmonics(mean, amp, phase):
    mean, amp, phase = (jnp.asarray(x, dtype=jnp.float64) for x in (mean, amp, phase))
    return chain.JointHarmonics(mean, amp, phase, None, None)


def masses(body):
    l, w, h = (np.asarray(x, dtype=float) for x in (body.lengths, body.widths, body.heights))
    vol = w * h * l
    m = float(body.mass) * vol / vol.sum()
    return m, m * (l**2 / 12 + w**2 / 16)


def fd(x, dt, order):
    """4th-order central differences along axis 0 (interior samples only, 2 lost at each end)."""
    if order == 1:
        return (-x[4:] + 8 * x[3:-1] - 8 * x[1:-3] + x[:-4]) / (12 * dt)
    return (-x[4:] + 16 * x[3:-1] - 30 * x[2:-2] + 16 * x[1:-3] - x[:-4]) / (12 * dt**2)


def centres_angles(points):
    d = np.diff(points, axis=1)
    psi = np.unwrap(np.arctan2(d[..., 1], d[..., 0]), axis=0)
    return 0.5 * (points[:, :-1] + points[:, 1:]), psi


# ---- bad input -------------------------------------------------------------------------------


@pytest.mark.parametrize("change, match", [
    (dict(lengths=np.asarray([0.12, 0.0, 0.06])), r"lengths\[1\] = 0 m"),
    (dict(widths=np.asarray([0.04, -0.02, 0.01])), r"widths\[1\] = -0.02 m"),
    (dict(heights=np.asarray([0.04, np.nan, 0.01])), r"heights\[1\] = nan m"),
    (dict(mass=np.asarray(0.0)), r"mass = 0 kg"),
    (dict(mass=np.asarray(np.inf)), r"mass = inf kg"),
    (dict(widths=np.asarray([0.04, 0.02])), r"widths has shape \(2,\) but lengths has \(3,\)"),
    (dict(lengths=np.asarray([0.1]), widths=np.asarray([0.01]), heights=np.asarray([0.01])), r"at least 2 segments"),
    (dict(mass=np.asarray([0.2, 0.3])), r"mass must be a scalar"),
    (dict(joint_names=("a",)), r"1 joint names for 2 joints"),
])
def test_check_body_refuses_bad_geometry(change, match):
    good = dict(lengths=np.asarray([0.12, 0.06, 0.06]), widths=np.asarray([0.04, 0.02, 0.01]),
                heights=np.asarray([0.04, 0.02, 0.01]), mass=np.asarray(0.3))
    multibody.check_body(multibody.SerialBody(**good))  # the good body passes
    with pytest.raises(ValueError, match=match):
        multibody.check_body(multibody.SerialBody(**{**good, **change}))


def test_swim_refuses_mismatched_gait_and_counts():
    h = harmonics(np.zeros(3), np.zeros((3, 2)), np.zeros((3, 2)))  # 3 joints for a 4-joint body
    with pytest.raises(ValueError, match=r"the body has 4 joints"):
        multibody.swim(FISH, h, 1.0)
    h4 = harmonics(np.zeros(4), np.zeros((4, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"steps_per_cycle = 3"):
        multibody.swim(FISH, h4, 1.0, steps_per_cycle=3)
    with pytest.raises(ValueError, match=r"cycles = 0"):
        multibody.swim(FISH, h4, 1.0, cycles=0)
    with pytest.raises(ValueError, match=r"frequency = -1"):
        multibody.swim(FISH, h4, -1.0)
    with pytest.raises(ValueError, match=r"Fluid.density = -1"):
        multibody.swim(FISH, h4, 1.0, fluid=multibody.Fluid(density=-1.0))


@pytest.mark.slow
def test_time_step_too_large_is_detected():
    """A hair-thin, nearly massless body (0.5 mm sections, 10 mg) is damped by its drag far
    faster than 24 steps per cycle resolve, so RK4 blows up: eagerly a ValueError, under jit
    (the same compiled core swim calls) ok = False."""
    light = multibody.SerialBody(FISH.lengths, np.full(5, 5e-4), np.full(5, 5e-4), np.asarray(1e-5))
    h = fish_harmonics(fish_params())
    with pytest.raises(ValueError, match=r"time step is too large"):
        multibody.swim(light, h, 1.5, **SWIM)
    res, blown = multibody._swim_jit(*multibody._inputs(light, h, 1.5, multibody.Fluid(), L, None, 1e-2),
                                     cycles=multibody.CYCLES, steps=STEPS, newton=multibody.NEWTON)
    assert bool(blown) and not bool(res.ok)
    assert bool(multibody.swim(FISH, h, 1.5, **SWIM).ok)  # the real body at the same step is fine


# ---- conservation and coasting (trajectory) ------------------------------------------------------


def _trajectory(body, h, f, fluid, initial):
    return multibody.trajectory(body, h, f, fluid=fluid, cycles=TCYCLES, steps_per_cycle=TSTEPS, initial=initial)


@pytest.mark.slow
def test_no_water_conserves_momentum():
    """Fluid off: started at zero impulse the centre of mass stays put and the angular momentum
    stays zero while the joints swing the body about (and its heading drifts, the falling-cat
    effect); started moving, the centre of mass moves at constant velocity."""
    h = harmonics([0.1, 0.0, -0.05, 0.0], [[0.2, 0.05, 0.0]] * 4,
                  [[0.0, 1.0, 0.0], [-1.0, 0.3, 0.0], [-2.0, 0.0, 0.0], [-3.0, 0.0, 0.0]])
    f = 1.5
    dry = multibody.Fluid(density=0.0)
    start = multibody.rest_state(FISH, h, f, fluid=dry)
    m, inertia = masses(FISH)
    for kick in (0.0, 0.05):
        initial = start._replace(velocity=start.velocity + jnp.asarray([kick, -0.5 * kick]))
        tr = _trajectory(FISH, h, f, dry, initial)
        pts, t = np.asarray(tr.points), np.asarray(tr.times)
        c, psi = centres_angles(pts)
        com = (m[None, :, None] * c).sum(1) / m.sum()
        dt = t[1] - t[0]
        vcom = fd(com, dt, 1)
        assert np.abs(np.diff(vcom, axis=0)).max() < 1e-9  # constant velocity
        if kick == 0.0:
            assert np.abs(com - com[0]).max() < 1e-7 * L  # RK4's error: the nose moves 1e4 times more
            assert np.abs(pts[:, 0] - pts[0, 0]).max() > 1e-3  # the nose does recoil
            cd, pd = fd(c, dt, 1), fd(psi, dt, 1)
            spin = (m * (c[2:-2, :, 0] * cd[..., 1] - c[2:-2, :, 1] * cd[..., 0]) + inertia * pd).sum(1)
            scale = (m * np.hypot(cd[..., 0], cd[..., 1]) * L).sum(1).max()
            assert np.abs(spin).max() < 1e-7 * scale
        else:
            assert np.hypot(*vcom[0]) > 1e-3  # it moves


@pytest.mark.slow
def test_drag_only_coast_matches_closed_form():
    """No joint motion, drag only (no added mass): a uniform straight body set moving along its
    axis slows as v0 / (1 + K v0 t / m) with K = rho C_t P L / 2; sideways with the normal
    drag's K = rho C_n h L / 2; a spinning, drifting body loses kinetic energy monotonically."""
    d = 0.02
    body = multibody.SerialBody(np.asarray([0.12, 0.06, 0.06, 0.06, 0.06]), np.full(5, d), np.full(5, d),
                                np.asarray(0.45))
    still = harmonics(np.zeros(4), np.zeros((4, 3)), np.zeros((4, 3)))
    fluid = multibody.Fluid(added_mass=0.0, tangential_drag=0.05)
    f = 0.25  # sets the step: 2 cycles of 4 s
    z2 = jnp.zeros(2)
    for axis, K in ((0, 0.5 * RHO * 0.05 * math.pi * d * L), (1, 0.5 * RHO * 1.2 * d * L)):
        v0 = 0.2
        vel = jnp.asarray([-v0, 0.0]) if axis == 0 else jnp.asarray([0.0, v0])
        tr = _trajectory(body, still, f, fluid, multibody.State(z2, jnp.asarray(0.0), vel, jnp.asarray(0.0)))
        t = np.asarray(tr.times)
        v = np.abs(np.asarray(tr.states.velocity)[:, axis])
        expected = v0 / (1 + K * v0 * t / 0.45)
        np.testing.assert_allclose(v, expected, rtol=1e-6)
        assert np.abs(np.asarray(tr.states.heading)).max() < 1e-12  # no turning by symmetry
        assert expected[-1] < 0.6 * v0  # and it does slow down
    tr = _trajectory(body, still, f, fluid,
                     multibody.State(z2, jnp.asarray(0.3), jnp.asarray([-0.2, 0.1]), jnp.asarray(1.5)))
    m, inertia = masses(body)
    c, psi = centres_angles(np.asarray(tr.points))
    dt = float(tr.times[1] - tr.times[0])
    cd, pd = fd(c, dt, 1), fd(psi, dt, 1)
    ke = 0.5 * (m * (cd**2).sum(-1) + inertia * pd**2).sum(1)
    assert np.all(np.diff(ke) < 0) and ke[-1] < 0.2 * ke[0]


@pytest.mark.slow
def test_joint_torques_match_numpy_newton_euler():
    """Torques the module reports along a start from rest in water, against a numpy Newton-Euler
    balance of each distal part, with finite-difference kinematics and the fluid loads of
    ``fluid_loads`` (added mass, drag, Lighthill's flux at the tail)."""
    h = fish_harmonics(fish_params())
    f = 1.5
    fluid = multibody.Fluid()
    tr = _trajectory(FISH, h, f, fluid, multibody.rest_state(FISH, h, f, fluid=fluid))
    pts, t = np.asarray(tr.points), np.asarray(tr.times)
    dt = t[1] - t[0]
    c, psi = centres_angles(pts)
    cd, pd, cdd, pdd = fd(c, dt, 1), fd(psi, dt, 1), fd(c, dt, 2), fd(psi, dt, 2)
    loads = jax.jit(jax.vmap(lambda *k: multibody.fluid_loads(FISH, *k, fluid=fluid)))(
        jnp.asarray(psi[2:-2]), jnp.asarray(cd), jnp.asarray(pd), jnp.asarray(cdd), jnp.asarray(pdd))
    F, M, Ft = np.asarray(loads.force), np.asarray(loads.moment), np.asarray(loads.tail_force)
    m, inertia = masses(FISH)
    P = pts[2:-2]
    cross = lambda a, b: a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]  # noqa: E731
    net = m[None, :, None] * cdd - F
    spin = inertia * pdd - M
    ref = np.stack([sum(cross(c[2:-2, i] - P[:, k], net[:, i]) + spin[:, i] for i in range(k, 5))
                    - cross(P[:, 5] - P[:, k], Ft) for k in range(1, 5)], axis=-1)
    got = np.asarray(tr.torques)[2:-2]
    assert np.abs(ref).max() > 1e-3  # real torques
    np.testing.assert_allclose(got, ref, atol=2e-5 * np.abs(ref).max())
    # and the reported power is the torques times the joint rates
    qd = np.diff(pd, axis=1)
    np.testing.assert_allclose(np.asarray(tr.power)[2:-2], (got * qd).sum(1), atol=1e-4 * np.abs(tr.power).max())


# ---- steady swimming: symmetries, the periodic state ---------------------------------------------


def test_forward_wave_swims_forward_and_the_symmetries_hold():
    h = fish_harmonics(fish_params())
    f = 1.5
    fwd = multibody.swim(FISH, h, f, **SWIM)
    assert bool(fwd.ok)
    assert float(fwd.speed) > 0.05  # head first, m/s
    assert abs(float(fwd.heading_rate)) * L < 1e-4 * float(fwd.speed)
    # the backward wave: theta_back(t) = -theta_fwd(-t) (chain.py): -mean, same amplitudes, -phase
    back = multibody.swim(FISH, h._replace(mean=-h.mean, phase=-h.phase), f, **SWIM)
    assert bool(back.ok) and float(back.speed) < -0.02
    # no joint motion: at rest
    still = multibody.swim(FISH, h._replace(mean=0 * h.mean, amplitude=0 * h.amplitude), f, **SWIM)
    assert abs(float(still.speed)) < 1e-12 and abs(float(still.heading_rate)) < 1e-12
    assert float(still.power) == 0.0
    # a mean bend (tail to the body's +y) turns the body clockwise; its mirror image the other way
    bent = h._replace(mean=h.mean + 0.1)
    turn = multibody.swim(FISH, bent, f, **SWIM)
    mirror = multibody.swim(FISH, bent._replace(mean=-bent.mean, amplitude=-bent.amplitude), f, **SWIM)
    assert float(turn.heading_rate) < -0.05 and float(turn.speed) > 0.02
    np.testing.assert_allclose(float(mirror.heading_rate), -float(turn.heading_rate), rtol=1e-6)
    for name in ("speed", "power", "lateral_recoil", "yaw_recoil", "strouhal", "efficiency"):
        np.testing.assert_allclose(float(getattr(mirror, name)), float(getattr(turn, name)), rtol=1e-6, err_msg=name)
    np.testing.assert_allclose(mirror.torque_rms, turn.torque_rms, rtol=1e-6)
    # quadratic drag and added mass have no time scale of their own: at twice the frequency the
    # same gait swims twice as fast, with four times the torques and eight times the power
    fast = multibody.swim(FISH, h, 2 * f, **SWIM)
    np.testing.assert_allclose(float(fast.speed), 2 * float(fwd.speed), rtol=1e-8)
    np.testing.assert_allclose(float(fast.power), 8 * float(fwd.power), rtol=1e-8)
    np.testing.assert_allclose(fast.torque_rms, 4 * np.asarray(fwd.torque_rms), rtol=1e-8)
    np.testing.assert_allclose(float(fast.strouhal), float(fwd.strouhal), rtol=1e-8)
    # the derived figures follow their definitions
    np.testing.assert_allclose(float(fwd.stride_length), float(fwd.speed) / (f * L), rtol=1e-12)
    np.testing.assert_allclose(float(fwd.slip), float(fwd.speed) / (L * f), rtol=1e-12)
    np.testing.assert_allclose(float(fwd.cost_of_transport), float(fwd.power) / (0.45 * 9.80665 * float(fwd.speed)),
                               rtol=1e-12)
    assert 0 < float(fwd.efficiency) < 1 and np.all(np.asarray(fwd.torque_peak) >= np.asarray(fwd.torque_rms))


@pytest.mark.slow
def test_periodic_state_is_periodic_under_plain_integration():
    """The Newton solution, integrated plainly for two periods, comes back to itself, and the
    speed plain integration gives matches swim's (different step counts: 160 against 24)."""
    h = fish_harmonics(fish_params())
    f = 1.5
    start = multibody.periodic_state(FISH, h, f, steps_per_cycle=TSTEPS)
    tr = _trajectory(FISH, h, f, multibody.Fluid(), start)
    th, v, w = (np.asarray(x) for x in (tr.states.heading, tr.states.velocity, tr.states.heading_rate))
    head = lambda k: np.asarray([np.cos(th[k]) * v[k, 0] + np.sin(th[k]) * v[k, 1],  # noqa: E731
                                 np.cos(th[k]) * v[k, 1] - np.sin(th[k]) * v[k, 0], w[k]])
    np.testing.assert_allclose(head(TSTEPS), head(0), atol=1e-7)
    m, _ = masses(FISH)
    c, _ = centres_angles(np.asarray(tr.points))
    com = (m[None, :, None] * c).sum(1) / m.sum()
    heading = np.mean(th[:TSTEPS])  # the mean heading over the period (the head yaws about it)
    U = -np.dot(com[TSTEPS] - com[0], [np.cos(heading), np.sin(heading)]) * f
    np.testing.assert_allclose(U, float(multibody.swim(FISH, h, f, **SWIM).speed), rtol=1e-4)


# ---- closed forms -----------------------------------------------------------------------------


def test_towed_small_amplitude_matches_lighthill():
    """Towed head first at U with no recoil and no drag, the mean surge force is Lighthill's
    (m / 2) [<h_t^2> - U^2 <h_x^2>] at the tail, m = rho pi s^2 / 4, to O(amplitude^2)."""
    f, U = 1.5, 0.2
    reactive = multibody.Fluid(normal_drag=0.0, tangential_drag=0.0)
    l = np.asarray(FISH.lengths)
    errors = []
    for eps in (0.1, 0.03):
        A, ph = eps * np.asarray([0.3, 0.5, 0.8, 1.0]), -np.arange(4.0)
        tw = multibody.towed(FISH, harmonics(np.zeros(4), A[:, None], ph[:, None]), f, U, fluid=reactive)
        n, w = 2048, 2 * math.pi * f
        t = np.arange(n) / (n * f)
        q, qd = A * np.sin(w * t[:, None] + ph), A * w * np.cos(w * t[:, None] + ph)
        psi = np.concatenate([np.zeros((n, 1)), np.cumsum(q, 1)], 1)
        om = np.concatenate([np.zeros((n, 1)), np.cumsum(qd, 1)], 1)
        h_t = (l * np.cos(psi) * om).sum(1)  # the tail tip's lateral velocity
        h_x = np.tan(psi[:, -1])  # the slope at the tail
        m = RHO * math.pi * float(FISH.heights[-1]) ** 2 / 4
        lighthill = m / 2 * (np.mean(h_t**2) - U**2 * np.mean(h_x**2))
        errors.append(abs(float(tw.reactive_thrust) / lighthill - 1))
        assert float(tw.resistive_thrust) == 0.0
    assert errors[0] < 5e-3 and errors[1] < 0.15 * errors[0]  # shrinks like the amplitude squared
    # a still body towed straight feels only skin friction, rho C_t P l U^2 / 2 summed
    tw = multibody.towed(FISH, harmonics(np.zeros(4), np.zeros((4, 1)), np.zeros((4, 1))), f, U)
    a, b = np.asarray(FISH.widths) / 2, np.asarray(FISH.heights) / 2
    P = math.pi * (a + b)  # circular sections here
    np.testing.assert_allclose(float(tw.thrust), -0.5 * RHO * 0.01 * np.sum(P * l) * U**2, rtol=1e-12)


def test_single_segment_loads_match_hand_formulas():
    """Kirchhoff's added-mass force and Munk moment, the normal drag integrated over a segment
    whose normal velocity changes sign (scipy quadrature), the skin friction on the ellipse's
    perimeter (scipy arc length) and Lighthill's flux at the tail, on a two-segment body."""
    body = multibody.SerialBody(np.asarray([0.1, 0.08]), np.asarray([0.03, 0.02]), np.asarray([0.04, 0.025]),
                                np.asarray(0.2))
    fluid = multibody.Fluid(axial_added_mass=0.1)
    psi = np.asarray([0.3, -0.4])
    vel = np.asarray([[-0.2, 0.05], [-0.15, 0.12]])
    rate = np.asarray([0.5, 3.0])
    acc = np.asarray([[0.3, -0.7], [1.1, 0.4]])
    alpha = np.asarray([-2.0, 5.0])
    loads = multibody.fluid_loads(body, psi, vel, rate, acc, alpha, fluid=fluid)
    for i in range(2):
        l, w, h = float(body.lengths[i]), float(body.widths[i]), float(body.heights[i])
        tau = np.asarray([math.cos(psi[i]), math.sin(psi[i])])
        n = np.asarray([-tau[1], tau[0]])
        u, v, om = vel[i] @ tau, vel[i] @ n, rate[i]
        m_v = RHO * math.pi * h**2 / 4 * l
        m_u = 0.1 * RHO * math.pi * w * h * l / 4
        F_am = -(m_u * (acc[i] @ tau) * tau + m_v * (acc[i] @ n) * n) - om * (m_u - m_v) * (v * tau + u * n)
        M_am = -m_v * l**2 / 12 * alpha[i] - (m_v - m_u) * u * v
        kn = 0.5 * RHO * 1.2 * h
        s0 = -v / om
        pts = [s0] if abs(s0) < l / 2 else None
        Fn = -kn * integrate.quad(lambda s: abs(v + om * s) * (v + om * s), -l / 2, l / 2, points=pts)[0]
        Mn = -kn * integrate.quad(lambda s: s * abs(v + om * s) * (v + om * s), -l / 2, l / 2, points=pts)[0]
        a, b = w / 2, h / 2
        perim = integrate.quad(lambda th: math.hypot(a * math.sin(th), b * math.cos(th)), 0, 2 * math.pi)[0]
        Ft = -0.5 * RHO * 0.01 * perim * l * abs(u) * u
        np.testing.assert_allclose(np.asarray(loads.force[i]), F_am + Fn * n + Ft * tau, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(float(loads.moment[i]), M_am + Mn, rtol=1e-9, atol=1e-14)
    assert abs(-vel[1] @ np.asarray([-math.sin(psi[1]), math.cos(psi[1])]) / rate[1]) < 0.04  # sign change inside
    # the tail: the flow leaves (u < 0), so F = m w (u n - w tau / 2) with w the tip's normal velocity
    tau = np.asarray([math.cos(psi[1]), math.sin(psi[1])])
    n = np.asarray([-tau[1], tau[0]])
    u, wt = vel[1] @ tau, vel[1] @ n + rate[1] * 0.04
    m_e = RHO * math.pi * 0.025**2 / 4
    gate = 0.5 * (1 + math.tanh(-u / 0.01))
    np.testing.assert_allclose(np.asarray(loads.tail_force), gate * m_e * wt * (u * n - 0.5 * wt * tau), rtol=1e-12)
    assert np.abs(np.asarray(loads.nose_force)).max() < 1e-12  # water arrives at the nose: no flux


# ---- gradients ----------------------------------------------------------------------------------


@pytest.mark.slow
def test_speed_gradient_through_chain_harmonics():
    """Forward mode against central differences, through the chain's joint harmonics:
    frequency, wavelength, envelope scale and m. For four parameters forward and reverse mode
    cost about the same (2 to 3 forward evaluations; the benchmark measures both and checks
    that they agree to 1e-13); the test compiles one of them to stay within its time budget."""

    def speed(f, lam, scale, m):
        return multibody.swim(FISH, fish_harmonics(fish_params(f, lam, scale, m)), f, **SWIM).speed

    args = (jnp.asarray(1.5), jnp.asarray(L), jnp.asarray(1.0), jnp.asarray(1.2))
    check_grads(speed, args, order=1, modes=("fwd",), eps=1e-4, atol=1e-6, rtol=1e-4)


def test_a_robot_files_water_is_the_one_every_free_swimming_figure_uses(monkeypatch):
    """``[hydro] multibody_*`` (a calibrated file's fitted values) reach ``swim_gait`` and the
    optimiser's objective, not the model's defaults."""
    from pathlib import Path

    from diffgait import robots

    text = (Path(__file__).parent / "fixtures" / "robots" / "fish4.toml").read_text()
    text = text.replace("[hydro]", "[hydro]\nmultibody_normal_drag = 2.4\nmultibody_edge_flux = 0.5", 1) \
        if "[hydro]" in text else text + "\n[hydro]\nmultibody_normal_drag = 2.4\nmultibody_edge_flux = 0.5\n"
    preset = robots.loads(text, "fish4 with its water")
    fluid = multibody.preset_fluid(preset)
    assert (fluid.normal_drag, fluid.edge_flux, fluid.density) == (2.4, 0.5, preset.water_density)
    assert (fluid.tangential_drag, fluid.added_mass) == (multibody.Fluid().tangential_drag, multibody.Fluid().added_mass)
    seen = []
    monkeypatch.setattr(multibody, "swim", lambda *a, fluid, **k: seen.append(fluid) or multibody.SwimResult(
        *[jnp.zeros(())] * len(multibody.SwimResult._fields)))
    multibody.swim_gait(preset, preset.gait_params())
    multibody.gait_objective("speed", preset, preset.gait_params())
    assert seen == [fluid, fluid]
    own = multibody.Fluid(normal_drag=3.0)
    multibody.swim_gait(preset, preset.gait_params(), fluid=own)
    assert seen[-1] is own
