"""Manoeuvres: the side force m steers with, counter-propagating waves, turning and force targets."""

import json

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import diffgait as dg
from diffgait import hydro, manoeuvre, optimize_job
from diffgait.cli import main

KF = dg.get_preset("knifefish8")


def _loads(params, speed=0.1, preset=KF):
    return hydro.performance_fn(preset, params)(speed)


@settings(max_examples=12, deadline=None)
@given(st.floats(0.5, 2.0))
def test_side_force_is_odd_in_log_m_and_thrust_even(m):
    a = _loads(KF.gait_params(m=m, harmonics=5))
    b = _loads(KF.gait_params(m=1 / m, harmonics=5))
    scale = abs(float(a.thrust))
    assert float(a.lateral) == pytest.approx(-float(b.lateral), abs=1e-9 * scale)
    assert float(a.thrust) == pytest.approx(float(b.thrust), abs=1e-9 * scale)
    assert float(a.roll_moment) == pytest.approx(-float(b.roll_moment), abs=1e-9 * scale)


def test_side_force_is_zero_at_m_one_and_grows_with_the_skew():
    lat = [float(hydro.evaluate(KF, KF.gait_params(m=m, harmonics=5), self_propelled=True).lateral)
           for m in (1.0, 1.2, 1.4, 1.7, 2.0)]
    assert abs(lat[0]) < 1e-12 and all(b > a for a, b in zip(lat, lat[1:]))
    assert lat[2] == pytest.approx(0.0065, rel=0.02) and lat[4] == pytest.approx(0.0122, rel=0.02)  # as measured when the issue was filed (self-propelled)


def _brute_force_loads(params, speed, n_t=64, n_sub=24, n_s=24):
    """Independent quadrature of the fin model's mean force: the membrane between neighbouring
    rays (angles interpolated linearly, numpy), its surface points' tangents, normals by a cross
    product, the element velocity and the quadratic normal-force law summed element by element."""
    x_r, r_r = np.asarray(KF.ray_positions), np.asarray(KF.ray_lengths)
    t = np.arange(n_t) / (n_t * float(params.frequency))
    h = 1e-6
    ray = lambda tt: np.asarray(dg.ray_angles(jnp.asarray(tt), KF.rays(), params))  # noqa: E731  (n_t, rays)
    th_r, th_r_t = ray(t), (ray(t + h) - ray(t - h)) / (2 * h)
    seg = np.repeat(np.arange(len(x_r) - 1), n_sub)
    xi = np.tile((np.arange(n_sub) + 0.5) / n_sub, len(x_r) - 1)
    dx = np.diff(x_r)[seg] / n_sub
    th = th_r[:, seg] * (1 - xi) + th_r[:, seg + 1] * xi
    th_t = th_r_t[:, seg] * (1 - xi) + th_r_t[:, seg + 1] * xi
    th_x = (th_r[:, seg + 1] - th_r[:, seg]) / np.diff(x_r)[seg]
    span = r_r[seg] * (1 - xi) + r_r[seg + 1] * xi
    sg, sw = np.polynomial.legendre.leggauss(n_s)
    total = np.zeros(3)
    zero = np.zeros_like(th)
    e_th = np.stack([zero, np.cos(th), -np.sin(th)], -1)
    e_r = np.stack([zero, np.sin(th), np.cos(th)], -1)
    for sk, wk in zip((sg + 1) / 2, sw / 2):
        s = sk * span
        Px = np.stack([zero + 1, zero, zero], -1) + (s * th_x)[..., None] * e_th  # d/dx of the surface point
        Ps = e_r * span[..., None]  # d/dsigma, sigma = s / span
        cross = np.cross(Px, Ps)
        dA = np.linalg.norm(cross, axis=-1)
        n = cross / dA[..., None]
        v = (s * th_t)[..., None] * e_th - np.array([speed, 0.0, 0.0])
        vn = np.sum(v * n, -1)
        F = -0.5 * KF.water_density * KF.fin_normal_coefficient * (np.abs(vn) * vn)[..., None] * n
        total += np.sum(F * (dA * dx * wk)[..., None], axis=(0, 1)) / n_t
    return total  # mean (F_x, F_y, F_z), N


def test_side_force_matches_an_independent_quadrature():
    params = KF.gait_params(m=1.6, harmonics=5)
    perf = hydro.performance_fn(KF, params, time_samples=64, subdivisions=24)(0.1)  # the oracle's grid
    fx, fy, fz = _brute_force_loads(params, 0.1)
    assert float(perf.lateral) == pytest.approx(fy, rel=1e-7)
    assert float(perf.thrust) == pytest.approx(-fx, rel=1e-7)
    assert float(perf.vertical) == pytest.approx(fz, abs=1e-7 * abs(fy))


def test_counter_propagating_waves_meet_at_the_nodal_point():
    mid = (KF.ray_positions[0] + KF.ray_positions[-1]) / 2
    thrust = {xn: float(_loads(KF.gait_params(nodal_point=xn), 0.0).thrust) for xn in (0.0, 0.10, mid, 0.18, 0.28)}
    scale = abs(thrust[0.28])
    assert abs(thrust[mid]) < 1e-9 * scale  # a symmetric fin, the node in the middle: no net thrust
    assert thrust[0.10] < 0 < thrust[0.18]  # moving the node changes the thrust's sign
    assert thrust[0.0] == pytest.approx(-thrust[0.28], rel=1e-9)
    # at the node's far end the gait is the ordinary forward wave, and the phase is continuous there
    end = KF.gait_params(nodal_point=KF.ray_positions[-1])
    t = np.linspace(0, 1, 7)
    np.testing.assert_allclose(np.asarray(dg.ray_angles(t, KF.rays(), end)),
                               np.asarray(dg.ray_angles(t, KF.rays(), KF.gait_params())), atol=1e-12)
    w = np.asarray(dg.body_wave(np.asarray([0.1 - 1e-9, 0.1 + 1e-9]), 0.3, KF.envelope, 0.28, 1.0, nodal_point=0.1))
    assert abs(w[0] - w[1]) < 1e-6


@pytest.mark.slow
def test_nodal_point_gradient_and_bad_values(capsys):
    from jax.test_util import check_grads

    check_grads(lambda xn: _loads(KF.gait_params(nodal_point=xn), 0.0).thrust, (jnp.asarray(0.13),), order=1,
                modes=["fwd", "rev"], atol=1e-7, rtol=1e-4)
    assert main(["gait", "--preset", "knifefish8", "--nodal-point-mm", "400"]) == 2
    err = capsys.readouterr().err
    assert "nodal point 400 mm is off the fin" in err and err.count("\n") == 1
    assert main(["evaluate", "--preset", "knifefish8", "--nodal-point-mm", "140", "--model", "reactive"]) == 2
    assert "counter-propagating waves" in capsys.readouterr().err


@pytest.mark.slow
def test_turn_optimum_uses_m_and_beats_the_best_m_one_gait():
    # the bias held at 0 (a turn tunes it too, docs/turning.md): what m alone steers
    job = optimize_job.run_job(optimize_job.JobConfig(objective="turn", steps=80, starts=2, harmonics=3, bias=False))
    doc = job["json"]
    m = doc["optimised"]["params"]["m"]
    assert abs(np.log(m)) > 0.1  # m moved away from 1
    fm = doc["from_m"]
    assert fm["objective_m_free"] > fm["objective_m_1"] + 1e-4  # more yaw moment than any m = 1 gait found
    got = doc["manoeuvre"]["optimised_loads"]
    need = float(hydro.body_drag(jnp.asarray(KF.nominal_speed), KF))
    assert got["yaw_moment_N_m"] > 0 and got["thrust_N"] >= 0.97 * need  # a left turn holding the speed
    assert doc["constraints"]["satisfied"]
    # the asks, checked on the final gait's own loads, say so
    req = {r["what"]: r for r in got["requirements"]}
    assert req["thrust"]["required"] == pytest.approx(need) and req["thrust"]["value"] == got["thrust_N"]
    assert req["thrust"]["met"] and req["yaw moment to the left"]["met"] and doc["manoeuvre"]["reached"]
    assert "met" in optimize_job.summary_table(doc) and "NOT met" not in optimize_job.summary_table(doc)


@pytest.mark.slow
def test_force_target_reached_and_unreachable(tmp_path, capsys):
    base = _loads(KF.gait_params(), KF.nominal_speed)
    man = manoeuvre.Manoeuvre("force", thrust=float(base.thrust), lateral=0.0)
    ok, got = manoeuvre.reached(man, KF, KF.gait_params())
    assert ok and got["miss_N"] < 1e-12
    code = main(["optimize", "--objective", "force", "--target-thrust", "50", "--steps", "10", "--starts", "1",
                 "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "out of this robot's reach" in err and "closest gait" in err
    assert main(["optimize", "--objective", "force", "--steps", "1"]) == 2
    assert "needs a target" in capsys.readouterr().err


def test_evaluate_reports_moments(capsys):
    assert main(["evaluate", "--preset", "knifefish8", "--m", "1.5", "--harmonics", "5", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    for key in ("thrust_N", "lateral_N", "vertical_N", "roll_moment_N_m", "pitch_moment_N_m", "yaw_moment_N_m"):
        assert isinstance(doc[key], float), key
    assert doc["lateral_N"] > 0.005 and doc["reference_point_mm"] == [140.0, 0.0, 0.0]
