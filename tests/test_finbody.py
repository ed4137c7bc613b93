"""diffgait.finbody: a fin robot's hull swimming free (surge, sway, yaw) under its fin's loads."""

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import Phase, given, settings, strategies as st
from jax.test_util import check_grads

from diffgait import finbody, hydro, robots

from _cli import one_line, run


@pytest.fixture(scope="module")
def knife():
    return robots.get_preset("knifefish8")


def _gait(preset, m=1.0, bias_deg=0.0, frequency=None):
    """Every gait here has an m and a bias, so they share one compiled solve."""
    return preset.gait_params(m=m, bias=math.radians(bias_deg), frequency=frequency)


@pytest.fixture(scope="module")
def swims(knife):
    return {m: finbody.swim_gait(knife, _gait(knife, m)) for m in (1.0, 1.5, 1 / 1.5)}


def test_heading_rate_is_zero_at_m_1_and_odd_in_log_m(swims, knife):
    scale = knife.body_length * 1.0  # f L, m/s
    one, up, down = swims[1.0], swims[1.5], swims[1 / 1.5]
    assert all(bool(r.ok) for r in (one, up, down))
    assert abs(float(one.heading_rate)) * knife.body_length < 1e-13 * scale  # round-off
    # m != 1 turns (rad/s): a little, since m steers knifefish8 by a side force at mid-fin (its yaw
    # moment there is round-off), which the keel's lift mostly holds
    assert abs(float(up.heading_rate)) > 1e-4
    assert float(up.heading_rate) == pytest.approx(-float(down.heading_rate), rel=1e-9)
    assert float(up.sway) == pytest.approx(-float(down.sway), rel=1e-9)
    assert float(up.speed) == pytest.approx(float(down.speed), rel=1e-3)
    assert float(up.power) == pytest.approx(float(down.power), rel=1e-3)
    assert float(one.speed) > 0


def test_the_fins_mirror_a_bias_turns_the_other_way_at_the_same_speed(knife):
    left, right = (finbody.swim_gait(knife, _gait(knife, 1.0, b)) for b in (5.0, -5.0))
    assert bool(left.ok) and bool(right.ok)
    assert abs(float(left.heading_rate)) > 1e-3
    assert float(left.heading_rate) == pytest.approx(-float(right.heading_rate), rel=1e-9)
    assert float(left.speed) == pytest.approx(float(right.speed), rel=1e-9)


def test_traced_coefficients_give_the_hull_and_loads_of_the_robot_file_with_them(knife):
    import dataclasses

    other = dataclasses.replace(knife, fin_normal_coefficient=2.1, fin_tangential_coefficient=0.03, drag_area=0.006)
    coef = hydro.Coefficients(*(jnp.asarray(float(v)) for v in hydro.coefficients(other)))
    want = finbody.preset_hull(other)  # the hull defaults at the edited file's drag area (plain floats)
    got = jax.jit(lambda c: finbody.preset_hull(knife, c))(coef)
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-13)
    assert want.added_sway != pytest.approx(finbody.preset_hull(knife).added_sway, rel=1e-2)  # the area counts
    # the drag area's derivative of the hull: central differences of the robot files
    h = 1e-8
    fd = (np.asarray(finbody.preset_hull(dataclasses.replace(other, drag_area=0.006 + h)))
          - np.asarray(finbody.preset_hull(dataclasses.replace(other, drag_area=0.006 - h)))) / (2 * h)
    jac = jax.jit(jax.jacfwd(lambda s: jnp.stack(finbody.preset_hull(knife, coef._replace(drag_area=s)))))(coef.drag_area)
    np.testing.assert_allclose(np.asarray(jac), fd, rtol=1e-6, atol=1e-9)
    # the fin's C_N and C_T in the loads
    tb = finbody.fin_tables(knife, _gait(knife, 1.5), steps_per_beat=8, subdivisions=2)
    state = jnp.asarray([0.09, 0.02, -0.4])
    loads = jax.jit(lambda c: jnp.stack(finbody.instant_loads(tb, 3, state, knife, c)))(coef)
    plain = jax.jit(lambda: jnp.stack(finbody.instant_loads(tb, 3, state, other)))()
    np.testing.assert_allclose(np.asarray(loads), np.asarray(plain), rtol=1e-12)
    # a file with its hull written out keeps it: only the surge drag follows the area
    written = robots.loads(robots.dump(knife))
    fixed = finbody.preset_hull(written, coef)
    assert fixed.added_sway == finbody.preset_hull(knife).added_sway
    assert float(fixed.drag_factor) == pytest.approx(0.5 * knife.water_density * knife.drag_coefficient * 0.006)


@pytest.mark.slow
def test_locked_sway_and_yaw_surge_at_the_force_balance_speed(knife):
    # The force balance takes the mean loads at a constant speed; the locked hull feels them
    # instant by instant and its surge oscillates under a quadratic drag: they differ by those
    # second-order effects only (measured 1e-6 here, 0.1 % on the manta): 2 % allowed.
    g = _gait(knife, 1.5)
    locked = finbody.swim_gait(knife, g, locked=True)
    balance = float(hydro.self_propelled_speed(knife, g))
    assert bool(locked.ok) and float(locked.heading_rate) == 0.0
    assert float(locked.speed) == pytest.approx(balance, rel=2e-2)


def test_instant_loads_average_to_the_fin_model_at_rest_in_sway_and_yaw(knife):
    g = _gait(knife, 1.5, 3.0)
    tb = finbody.fin_tables(knife, g, steps_per_beat=16)
    u = 0.08
    n = tb.theta.shape[0]
    X, Y, N, P = jax.vmap(lambda k: finbody.instant_loads(tb, k, jnp.asarray([u, 0.0, 0.0]), knife))(jnp.arange(n))
    th, th_t, th_x, span, w = hydro.fin_kinematics(knife.rays(), g, time_samples=n)
    nodes = hydro._cell_nodes(knife.rays().positions, hydro.SUBDIVISIONS)[1]
    ref = hydro.fin_loads(th, th_t, th_x, span, w, u, density=knife.water_density,
                          normal_coefficient=knife.fin_normal_coefficient, nodes=nodes, reference=knife.reference)
    np.testing.assert_allclose([X.mean(), -Y.mean(), N.mean(), P.mean()],
                               [ref.thrust, ref.lateral, ref.yaw_moment, ref.power], rtol=1e-12, atol=1e-18)


def _oracle_rhs(tb, k, state, preset, hull):
    """numpy float64: the equivalent-rate normal force on every membrane element as 3-D vectors
    (fin frame), a fine midpoint rule across the span, moments as (P - R) x dF; then the hull's
    Kirchhoff equations with the fin frame turned to the user frame (forward -x, left -y)."""
    th, tt, tx = (np.asarray(a[k]) for a in (tb.theta, tb.theta_t, tb.theta_x))
    span, w, dx = np.asarray(tb.span), np.asarray(tb.weights), np.asarray(tb.dx)
    u, v, r = state
    X0, Y0, Z0 = preset.reference
    rho, cn = preset.water_density, preset.fin_normal_coefficient
    F, M, P = np.zeros(3), np.zeros(3), 0.0
    ns = 4000
    for i in range(th.size):
        s = (np.arange(ns) + 0.5) / ns * span[i]
        ds = span[i] / ns
        e_th = np.array([0.0, np.cos(th[i]), -np.sin(th[i])])
        normal_area = np.outer(np.ones(ns), e_th) - np.outer(s * tx[i], [1.0, 0.0, 0.0])  # n q
        q = np.sqrt(1 + (s * tx[i]) ** 2)
        lateral = -v + r * dx[i]
        g = tt[i] + (u - r * Y0) * tx[i] + lateral * np.cos(th[i]) / (2 * span[i] / 3)
        vn = s * g / q
        dF = -0.5 * rho * cn * (np.abs(vn) * vn)[:, None] * normal_area * ds * w[i]
        pos = np.stack([np.full(ns, dx[i]), s * np.sin(th[i]) - Y0, s * np.cos(th[i]) - Z0], axis=1)
        F += dF.sum(0)
        M += np.cross(pos, dF).sum(0)
        P += -np.sum(dF @ e_th * s * tt[i])
    Xf, Yf, Nf = -F[0], -F[1], M[2]
    M1, M2, J = hull.mass + hull.added_surge, hull.mass + hull.added_sway, hull.inertia + hull.added_inertia
    # the keel: slender-wing lift (pi/4) rho b^2 U w at its trailing edge, w its sideways velocity
    # (Jones 1946); the sway drag at the centre of lateral area; both positions from the file's
    # fin-frame x (toward the tail), so forward of the reference point is X0 - x
    default = robots.hull_defaults(preset)
    b, x_t, x_c = (default[k] if getattr(preset, k) is None else getattr(preset, k)
                   for k in ("hull_keel_span", "hull_trailing_edge", "hull_lateral_centre"))
    x_t, x_c = X0 - x_t, X0 - x_c
    lift = -math.pi / 4 * rho * b * b * abs(u) * (v + r * x_t)
    w_c = v + r * x_c
    drag = hull.sway_drag_factor * w_c * abs(w_c)
    du = (Xf + M2 * v * r - hull.drag_factor * u * abs(u)) / M1
    dv = (Yf - M1 * u * r + lift - drag) / M2
    dr = (Nf + (M1 - M2) * u * v + x_t * lift - x_c * drag - hull.yaw_drag_factor * r * abs(r)) / J
    return np.array([du, dv, dr, r, P])


def test_rhs_against_a_numpy_oracle(knife):
    preset = robots.loads(robots.dump(knife).replace("[hydro]", "[hydro]\nreference_point_mm = [100, 5, -10]"))
    g = _gait(preset, 1.5, 2.0)
    tb = finbody.fin_tables(preset, g, steps_per_beat=8, subdivisions=2)
    hull = finbody.preset_hull(preset)
    state = (0.09, 0.02, -0.4)
    got = finbody.rhs(tb, 3, jnp.asarray(state + (0.0, 0.0)), preset, hull)
    want = _oracle_rhs(tb, 3, state, preset, hull)
    np.testing.assert_allclose(np.asarray(got), want, rtol=2e-6, atol=1e-12)


def test_hull_defaults_are_the_ellipsoids_and_a_file_overrides_them(knife):
    d = finbody.hull_defaults(knife)
    L, dia = 0.28, math.sqrt(4 * knife.drag_area / math.pi)
    keel = dia * robots.KEEL_CHORD * dia  # as deep as the hull, half as long, ending at its aft end
    assert d["hull_keel_span"] == pytest.approx(dia) and d["hull_trailing_edge"] == pytest.approx(0.28)
    assert d["hull_sway_drag_area"] == pytest.approx(math.pi * L * dia / 4 + keel)
    side = math.pi * L * dia / 4  # the spheroid's side area centred mid-fin, the keel's centred half its chord ahead
    centre = (side * 0.14 + keel * (0.28 - robots.KEEL_CHORD * dia / 2)) / (side + keel)
    assert d["hull_lateral_centre"] == pytest.approx(centre) and 0.14 < centre < 0.28
    assert d["hull_inertia_yaw"] == pytest.approx(knife.mass * (L**2 + dia**2) / 20)
    # slender-body limits of a prolate spheroid of aspect 3.9: sway near its displaced mass, surge far below
    displaced = knife.water_density * 4 / 3 * math.pi * (L / 2) * (dia / 2) ** 2
    assert 0.75 * displaced < d["hull_added_mass_sway"] < displaced
    assert d["hull_added_mass_surge"] < 0.1 * displaced
    text = robots.dump(knife)
    assert "hull_added_mass_sway_kg" in text
    edited = robots.loads(text.replace("[hydro]", "[hydro]\nhull_added_mass_sway_kg = 2.5", 1)
                          .replace(f"hull_added_mass_sway_kg = {d['hull_added_mass_sway']!r}\n", ""))
    assert finbody.preset_hull(edited).added_sway == 2.5
    assert robots.loads(robots.dump(edited)) == edited


@pytest.mark.slow
def test_speed_gradient_in_frequency(knife):
    def speed(f):
        g = knife.gait_params(m=1.5, bias=0.0, frequency=f)
        return finbody.swim_gait(knife, g, steps_per_beat=8, subdivisions=2).speed

    f = jnp.asarray(1.0)
    check_grads(speed, (f,), order=1, modes=("fwd", "rev"), eps=1e-4, atol=1e-6, rtol=1e-4)
    # quasi-steady loads and quadratic drag scale as f^2 F(U / f), and the added-mass terms as the
    # accelerations: time scales with 1 / f, so U = c f and dU/df = U / f (closed form)
    assert float(jax.grad(speed)(f)) == pytest.approx(float(speed(f)) / 1.0, rel=1e-6)


@pytest.mark.slow
def test_evaluate_multibody_on_a_fin_robot_prints_a_heading_rate(capsys, swims, tmp_path, knife):
    code, out, err = run(capsys, "evaluate", "--preset", "knifefish8", "--model", "multibody", "--m", "1.5",
                         "--harmonics", "3", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["model"] == "multibody" and doc["converged"] is True and doc["speed_m_s"] > 0
    assert doc["stable"] is True and "unstable" not in err
    bare = tmp_path / "bare.toml"  # without its keel the hull is unstable, and evaluate says so
    bare.write_text(robots.dump(_keelless(knife)))
    code, out, err = run(capsys, "evaluate", "--robot", str(bare), "--model", "multibody", "--m", "1.5",
                         "--harmonics", "3", "--json")
    assert code == 0 and json.loads(out)["stable"] is False and "unstable" in err
    code, out, err = run(capsys, "evaluate", "--preset", "knifefish8", "--model", "multibody", "--m", "1.5",
                         "--harmonics", "3")
    assert code == 0 and "heading rate" in out
    code, out, err = run(capsys, "simulate", "--preset", "knifefish8", "--engine", "multibody", "--m", "1.5",
                         "--harmonics", "3", "--json")
    assert code == 0 and json.loads(out)["heading_rate_rad_s"] == doc["heading_rate_rad_s"]


def _keelless(preset):
    """The robot with no keel: its hull is the spheroid alone (this package's fin hull before the keel)."""
    return dataclasses.replace(preset, hull_keel_span=0.0)


def test_the_keel_makes_knifefish8_swim_straight_stably(swims, knife):
    """The spheroid alone is unstable in yaw (Munk's moment turns it broadside, and nothing aft holds
    it); the keel's lift at the tail makes the straight swimming attract (multiplier < 1)."""
    assert float(swims[1.0].multiplier) < 0.9 and bool(swims[1.0].ok)
    bare = _keelless(knife)
    assert bare.hull_keel_span == 0.0 and finbody.preset_hull(bare).lift_factor == 0.0
    res = finbody.swim_gait(bare, _gait(bare, 1.0))
    assert bool(res.ok) and float(res.multiplier) > 1.2  # measured 1.34 (module doc, "Stability")
    with pytest.raises(ValueError, match=r"unstable swimming straight \(Floquet multiplier 1\.\d+ > 1\).*keel"):
        finbody.check_stable(bare, res)
    finbody.check_stable(knife, swims[1.0])  # a stable hull passes


def test_a_bias_turns_the_way_its_yaw_moment_asks(knife):
    """Offset steering: the bias's mean yaw moment (the fin model's, at the swimming speed) and the
    hull's steady heading rate agree in sign, left for a positive bias, and mirror exactly."""
    from diffgait import manoeuvre

    for b in (4.0, 12.0):
        left, right = (finbody.swim_gait(knife, _gait(knife, 1.0, s * b)) for s in (1, -1))
        moment = float(manoeuvre.loads(knife, _gait(knife, 1.0, b), float(left.speed)).yaw_moment)
        assert moment > 0 and float(left.heading_rate) > 1e-3 and float(left.multiplier) < 1
        assert float(right.heading_rate) == pytest.approx(-float(left.heading_rate), rel=1e-9)


def test_a_negative_hull_key_is_refused_in_one_line(capsys, tmp_path, knife):
    path = tmp_path / "fin.toml"
    path.write_text(robots.dump(knife).replace("hull_added_mass_sway_kg = ", "hull_added_mass_sway_kg = -", 1))
    code, out, err = run(capsys, "evaluate", "--robot", str(path), "--model", "multibody")
    one_line(code, err, "hull_added_mass_sway_kg = -")
    chain = robots.dump(robots.get_preset("carangiform4")).replace("[hydro]", "[hydro]\nhull_yaw_drag_arm_mm = 50", 1)
    with pytest.raises(ValueError, match="fin robot's hull"):
        robots.loads(chain)


# ---- transient runs -----------------------------------------------------------------------------


def _ray_table(preset, params, steps, beats=1):
    """Ray angles and rates (rad, rad/s) at the ``2 S + 1`` half steps of ``beats`` beats, S =
    ``steps`` a beat, from the gait's own law (forward mode in time), and the step ``dt`` s."""
    from diffgait import gaits

    f = float(params.frequency)
    dt = 1 / (steps * f)
    t = jnp.arange(2 * steps * beats + 1, dtype=float) * (dt / 2)
    q, qd = jax.jvp(lambda tt: gaits._ray_angles(tt, preset.rays(), params, "paper"), (t,), (jnp.ones_like(t),))
    return q, qd, dt


@pytest.fixture(scope="module")
def periodic_run(swims, knife):
    """One beat of the transient from the periodic state ``swim_gait`` reports (m = 1.5)."""
    g = _gait(knife, 1.5)
    q, qd, dt = _ray_table(knife, g, finbody.STEPS_PER_BEAT)
    res = swims[1.5]
    u, v, r = (float(a) for a in res.state)
    return q, qd, dt, res, finbody.transient(knife, q, qd, dt, initial=finbody.FinState(0.0, 0.0, 0.0, u, v, r))


def test_a_transient_from_the_periodic_state_swims_the_periodic_beat(periodic_run, knife):
    """The steady beat: back to its state after one beat (the solve's tolerance), the heading
    turned by the reported rate times the period, and the reference point carried along the
    mean path at the reported speed (the chord of one beat's arc: within 1 %)."""
    q, qd, dt, res, tr = periodic_run
    T = dt * (q.shape[0] - 1) / 2
    scale = abs(float(res.speed)) + 0.1 * float(knife.frequency_range[0]) * knife.body_length
    end = finbody.state_at(tr, -1)
    for a, b, L in zip((end.u, end.v, end.r), res.state, (1.0, 1.0, knife.body_length)):
        assert abs(float(a) - float(b)) * L < 1e-6 * scale
    assert float(tr.heading[-1]) / T == pytest.approx(float(res.heading_rate), rel=1e-6)
    assert math.hypot(float(end.x), float(end.y)) / T == pytest.approx(float(res.speed), rel=0.01)
    assert float(tr.work[-1]) / T == pytest.approx(float(res.power), rel=0.01)
    assert tr.times.shape == (q.shape[0] // 2 + 1,) and float(tr.times[-1]) == pytest.approx(T, rel=1e-12)


def test_the_negated_table_swims_the_mirrored_path(periodic_run, knife):
    """Every ray angle negated, from rest: y -> -y, heading -> -heading, sway and yaw rate
    negated, surge and work unchanged, to round-off (the fin and hull are symmetric, Y = 0)."""
    q, qd, dt, _, _ = periodic_run
    a, b = finbody.transient(knife, q, qd, dt), finbody.transient(knife, -q, -qd, dt)
    for name, sign in (("x", 1), ("y", -1), ("heading", -1), ("u", 1), ("v", -1), ("r", -1), ("work", 1)):
        np.testing.assert_allclose(sign * np.asarray(getattr(b, name)), np.asarray(getattr(a, name)), atol=1e-14,
                                   rtol=1e-12, err_msg=name)
    assert abs(float(a.y[-1])) > 1e-6 and abs(float(a.heading[-1])) > 1e-6 and float(a.x[-1]) > 0


@pytest.mark.slow
def test_gradients_of_the_final_pose_reach_the_ray_table(knife):
    g = _gait(knife, 1.5)
    q, qd, dt = _ray_table(knife, g, 2, beats=2)  # 4 steps, a coarse fin (the gradients are exact anyway)
    ramp = jnp.linspace(0.5, 1.0, q.shape[0])[:, None]

    def final(scale, bias):
        tr = finbody.transient(knife, scale * ramp * q + bias, scale * ramp * qd, dt,
                               initial=finbody.FinState(0.0, 0.0, 0.0, 0.05, 0.0, 0.0), subdivisions=2)
        return jnp.stack([tr.x[-1], tr.y[-1], tr.heading[-1]])

    check_grads(final, (jnp.asarray(1.0), jnp.asarray(0.05)), order=1, modes=["fwd", "rev"], atol=1e-7, rtol=1e-4)


@pytest.mark.parametrize("name", ["knifefish8", "manta"])
def test_ray_columns_pick_the_rays_from_the_joint_table(name):
    from diffgait import chain

    preset = robots.get_preset(name)
    names = chain.preset_joint_names(preset)
    cols = finbody.ray_columns(preset)
    assert [names[c] for c in cols] == list(preset.ray_names)
    assert len(cols) == len(preset.ray_positions) == len(set(cols))


@settings(max_examples=6, deadline=None, derandomize=True, phases=(Phase.explicit, Phase.generate))
@given(lift=st.floats(0.0, 2.5), arm=st.floats(0.5, 1.0), centre=st.floats(-0.5, 1.0), sway=st.floats(0.5, 2.0),
       bias=st.floats(2.0, 20.0))
def test_a_stable_hull_turns_the_way_its_yaw_moment_asks_and_an_unstable_one_is_refused(knife, lift, arm, centre,
                                                                                        sway, bias):
    """Property over hulls (knifefish8's fin, its hull's keel, centre of lateral area and sway added
    mass drawn, the keel's trailing edge in the hull's aft half; the hull is traced, so one compiled
    solve): where the steady swimming is stable the bias turns the robot the way the fin's yaw
    moment asks (left for a positive bias), the mirror the other way at the same speed; where it is
    not, ``check_stable`` refuses it in words; a solve that did not converge says so (``ok``), and
    the turn job does not return it."""
    from diffgait import optimize_job

    base = finbody.preset_hull(knife)
    half = knife.body_length / 2
    hull = base._replace(lift_factor=lift * base.lift_factor, lift_arm=-arm * half, drag_arm=-centre * half,
                         added_sway=sway * base.added_sway)
    left, right = (finbody.swim_gait(knife, _gait(knife, 1.0, s * bias), hull=hull) for s in (1, -1))
    if not bool(left.ok):
        with pytest.raises(ValueError, match="not solved"):
            optimize_job._check_fin_turn(knife, "left", {"heading_rate_rad_s": None,
                                                         "floquet_multiplier": float(left.multiplier)})
        return
    assert float(right.heading_rate) == pytest.approx(-float(left.heading_rate), rel=1e-8, abs=1e-13)
    assert float(right.speed) == pytest.approx(float(left.speed), rel=1e-8)
    if float(left.multiplier) < 1:
        assert float(left.heading_rate) > 0
    else:
        with pytest.raises(ValueError, match="unstable swimming straight"):
            finbody.check_stable(knife, left)


@pytest.mark.slow
@settings(max_examples=6, deadline=None, derandomize=True, phases=(Phase.explicit, Phase.generate))
@given(rays=st.integers(3, 7), spacing=st.floats(25.0, 60.0), ray=st.floats(40.0, 120.0), mass=st.floats(0.5, 3.0),
       area=st.floats(1500.0, 8000.0), keel=st.floats(0.0, 1.5), bias=st.floats(3.0, 15.0))
def test_random_fin_robots_turn_the_way_their_yaw_moment_asks_or_are_refused(rays, spacing, ray, mass, area, keel,
                                                                             bias):
    """Property over fin robots (ray count, spacing and length, mass, drag area and keel drawn): a
    stable hull's steady turn has the sign of the fin's mean yaw moment at its speed, and mirrors;
    an unstable one is refused by ``check_stable``; an unsolved one is flagged and not returned."""
    from diffgait import manoeuvre, optimize_job

    d = math.sqrt(4 * area / math.pi)
    text = (f'name = "random"\nkind = "rays"\nmass_kg = {mass}\n[rays]\n'
            f"positions_mm = {[round(i * spacing, 3) for i in range(rays)]}\nlengths_mm = {[ray] * rays}\n"
            f"[wave]\nenvelope_poly_mm = [{0.4 * ray:.3f}]\nwavelength_mm = {max(4, rays - 1) * spacing:.3f}\n"
            f"frequency_hz = 1.0\n[hydro]\ndrag_area_mm2 = {area}\nhull_keel_span_mm = {keel * d:.3f}\n")
    robot = robots.loads(text)
    left, right = (finbody.swim_gait(robot, _gait(robot, 1.0, s * bias)) for s in (1, -1))
    if not bool(left.ok):  # the solver says so, and the turn job does not return it
        with pytest.raises(ValueError, match="not solved"):
            optimize_job._check_fin_turn(robot, "left", {"heading_rate_rad_s": None,
                                                         "floquet_multiplier": float(left.multiplier)})
        return
    assert float(right.heading_rate) == pytest.approx(-float(left.heading_rate), rel=1e-8, abs=1e-13)
    moment = float(manoeuvre.loads(robot, _gait(robot, 1.0, bias), float(left.speed)).yaw_moment)
    if float(left.multiplier) < 1:
        assert np.sign(float(left.heading_rate)) == np.sign(moment) != 0
    else:
        with pytest.raises(ValueError, match="unstable swimming straight"):
            finbody.check_stable(robot, left)
