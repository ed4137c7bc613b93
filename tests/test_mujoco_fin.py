"""The fin robots in MuJoCo (``diffgait.mujoco_fin``): the plates' hinges, the model it writes,
and the signs and mirror symmetry of the swimming it reports. Short runs on a coarse step."""

import dataclasses
import json
import math

import mujoco
import numpy as np
import pytest
from xml.sax.saxutils import quoteattr

import diffgait as dg
from diffgait import mujoco_fin as mf
from diffgait.cli import main

DT = 4e-3  # s: a coarse step (the speed within 2 % of 0.8 ms steps; the signs and symmetries are exact)


@pytest.fixture(scope="module")
def knife():
    return dg.get_preset("knifefish8")


def _membrane_normal(theta, x, r, X, d, i):
    """numpy float64: the membrane's unit normal (hull frame) at panel i's middle and span 2/3 r."""
    tx = (theta[i + 1] - theta[i]) / (x[i + 1] - x[i])
    tm = 0.5 * (theta[i] + theta[i + 1])
    s = 2 / 3 * 0.5 * (r[i] + r[i + 1])
    # the surface P(x, s) = (X - x, -s sin theta(x), -d/2 - s cos theta(x)): the rays hang down
    d_x = np.array([-1.0, -s * tx * math.cos(tm), s * tx * math.sin(tm)])
    d_s = np.array([0.0, -math.sin(tm), -math.cos(tm)])
    n = np.cross(d_x, d_s)
    return n / np.linalg.norm(n), d_s


def test_panel_roll_and_twist_put_each_plate_tangent_to_the_membrane(knife):
    rng = np.random.default_rng(3)
    theta = rng.uniform(-0.9, 0.9, 8)
    x, r = np.asarray(knife.ray_positions), np.asarray(knife.ray_lengths)
    roll, twist = mf.panel_angles(theta, x, r)
    for i in range(7):  # the closed form, one panel at a time
        assert roll[i] == pytest.approx((theta[i] + theta[i + 1]) / 2, abs=1e-15)
        assert twist[i] == pytest.approx(math.atan(2 / 3 * r[i] * (theta[i + 1] - theta[i]) / (x[i + 1] - x[i])),
                                         abs=1e-15)
    fm = mf.FinModel(knife, timestep=DT)
    fm.data.qpos[3:] = fm.targets(theta)
    mujoco.mj_forward(fm.model, fm.data)
    d = math.sqrt(4 * knife.drag_area / math.pi)
    for i in range(7):
        g = mujoco.mj_name2id(fm.model, mujoco.mjtObj.mjOBJ_GEOM, f"panel{i + 1}")
        frame = fm.data.geom_xmat[g].reshape(3, 3)  # columns: chord, plate normal, span (tip to base)
        n, ray = _membrane_normal(theta, x, r, knife.reference[0], d, i)
        assert abs(frame[:, 1] @ n) == pytest.approx(1.0, abs=1e-12)
        assert frame[:, 2] @ ray == pytest.approx(-1.0, abs=1e-12)


def test_mjcf_loads_escapes_the_name_and_weighs_the_robot(knife, tmp_path):
    robot = dataclasses.replace(knife, name='fin <&"x">')
    xml = mf.mjcf(robot, added_mass="mujoco", timestep=DT)
    assert quoteattr('fin <&"x">') in xml and '<&"x">' not in xml
    m = mujoco.MjModel.from_xml_string(xml)
    assert m.names.split(b"\0")[0].decode() == 'fin <&"x">'
    assert m.nu == 14 and m.njnt == 3 + 14 and m.opt.timestep == DT
    assert float(np.sum(m.body_mass)) == pytest.approx(knife.mass, rel=1e-12)  # hull + membrane = the robot
    hull = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "hull")
    L, dd = knife.body_length, math.sqrt(4 * knife.drag_area / math.pi)
    assert np.allclose(m.geom_size[hull], [L / 2, dd / 2, dd / 2], rtol=1e-9)
    # complete: the water's added mass rides in the bodies (the hull's sway added mass, finbody's default)
    mc = mujoco.MjModel.from_xml_string(mf.mjcf(knife, timestep=DT))
    b = mujoco.mj_name2id(mc, mujoco.mjtObj.mjOBJ_BODY, "hull")
    assert mc.body_mass[b] == pytest.approx(m.body_mass[b] + dg.finbody.preset_hull(knife).added_sway, rel=1e-6)


@pytest.fixture(scope="module")
def straight(knife):
    return mf.simulate(knife, knife.gait_params(), timestep=DT, seconds=6.0, min_cycles=3, average_cycles=2)


def test_a_forward_gait_swims_forward_and_straight(knife, straight):
    res = straight
    assert res.speed > 0.01 and res.settled  # m/s, toward +x (the hull's heading)
    # |r| L / U: 6e-4 here; not round-off, since the start from rest at phase 0 breaks the gait's
    # mirror symmetry and knifefish8's heading is unstable (finbody module doc), so a slow drift stays
    assert abs(res.heading_rate) < 2e-3 * res.speed / knife.body_length
    assert max(res.tracking_rms_deg) < 3.0 and res.power > 0


def test_the_negated_ray_table_swims_the_mirrored_path(knife):
    times = np.linspace(0.0, 2.0, 81)
    table = np.asarray(dg.chain.preset_angles(times, knife, knife.gait_params(m=1.5, harmonics=3)))
    a = mf.play_table(knife, times, table, timestep=DT)
    b = mf.play_table(knife, times, -table, timestep=DT)
    L = knife.body_length
    assert a.x[-1] > 0.02 * L and abs(a.heading[-1]) > 1e-6  # it swam, and an m != 1 gait turned it
    assert np.allclose(b.x, a.x, rtol=0, atol=1e-9 * L)
    assert np.allclose(b.y, -a.y, rtol=0, atol=1e-9 * L)
    assert np.allclose(b.heading, -a.heading, rtol=0, atol=1e-9)


def test_m_above_and_below_one_turn_opposite_ways(knife):
    # MuJoCo: m = 1.5 turns knifefish8 LEFT (counter-clockwise) and m = 1/1.5 right; finbody turns
    # it the other way (m = 1.5 right, -0.073 rad/s): the sign of the mean side-slip differs.
    out = {}
    for m in (1.5, 1 / 1.5):
        out[m] = mf.simulate(knife, knife.gait_params(m=m, harmonics=3), timestep=DT, seconds=6.0, min_cycles=3,
                             average_cycles=2)
    left, right = out[1.5], out[1 / 1.5]
    assert left.heading_rate > 0 > right.heading_rate
    # the mirror shifted half a beat: each run starts from rest at phase 0, so the two settle apart by a few %
    assert left.heading_rate == pytest.approx(-right.heading_rate, rel=0.1)
    assert left.speed == pytest.approx(right.speed, rel=0.01)


def test_size_check_refuses_a_run_too_long(knife):
    with pytest.raises(ValueError, match="lower seconds"):
        mf.check_size(knife, 1.0, 1e6)
    with pytest.raises(ValueError, match="mass"):
        mf.mjcf(dataclasses.replace(knife, mass=0.005))


def test_every_rehearsal_run_is_checked_before_the_first_runs(knife, monkeypatch):
    ran = []
    monkeypatch.setattr(mf, "simulate", lambda *a, **k: ran.append(a))  # a run that started would show
    gait = knife.gait_params()
    with pytest.raises(ValueError, match="1e-06 Hz needs at least"):
        mf.run_trials(knife, [gait, knife.gait_params(frequency=1e-6)], seconds=None)
    with pytest.raises(ValueError, match=r"run 2 at 0.5 Hz: seconds = 4 s .* give at least 12 s"):
        mf.run_trials(knife, [knife.gait_params(frequency=2.0), knife.gait_params(frequency=0.5)], seconds=4.0)
    assert ran == []


def test_cli_refuses_a_fin_run_too_long_before_any_work(capsys):
    assert main(["simulate", "--preset", "knifefish8", "--engine", "mujoco", "--seconds", "1e7"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("diffgait: error: ") and err.count("\n") == 1 and "lower seconds" in err
    assert main(["simulate", "--preset", "manta", "--engine", "mujoco", "--animate", "a.gif"]) == 2
    assert "--engine multibody" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_swims_a_fin_robot_in_mujoco_and_writes_its_model(tmp_path, capsys):
    xml = tmp_path / "k8.xml"
    assert main(["simulate", "--preset", "knifefish8", "--engine", "mujoco", "--seconds", "6", "--mjcf", str(xml),
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["engine"] == "mujoco" and doc["speed_m_s"] > 0 and math.isfinite(doc["heading_rate_rad_s"])
    assert mujoco.MjModel.from_xml_path(str(xml)).nu == 14


@pytest.mark.slow
@pytest.mark.parametrize("added_mass", ["complete", "mujoco"])
def test_the_keeled_hull_turns_as_finbody_says_in_sign_and_rank_over_offsets(knife, added_mass):
    """knifefish8 with its keel, steered by one offset of every ray, in MuJoCo (as it ships, and
    completed) and in ``finbody``: the same sign at every offset, the same order (Spearman 1), the
    mirror offset the other way at the same speed. Measured: +15 deg, +0.0187 rad/s (complete),
    +0.0165 (as shipped), +0.0169 (finbody)."""
    from scipy.stats import spearmanr

    offsets = (-15.0, -5.0, 5.0, 15.0)
    mj = [mf.simulate(knife, knife.gait_params(m=1.0, bias=math.radians(b)), seconds=40, timestep=2e-3,
                      min_cycles=10, average_cycles=4, added_mass=added_mass) for b in offsets]
    fb = [float(dg.finbody.swim_gait(knife, knife.gait_params(m=1.0, bias=math.radians(b))).heading_rate)
          for b in offsets]
    rates = [r.heading_rate for r in mj]
    assert np.all(np.sign(rates) == np.sign(offsets)) and np.all(np.sign(fb) == np.sign(offsets))
    assert spearmanr(rates, fb).statistic == pytest.approx(1.0)
    assert rates[3] == pytest.approx(-rates[0], rel=1e-3) and mj[3].speed == pytest.approx(mj[0].speed, rel=1e-3)
    assert 0.5 < rates[3] / fb[3] < 2  # the same turn within a factor of two (measured 1.1 and 0.98)
