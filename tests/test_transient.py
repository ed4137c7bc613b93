"""diffgait.transient and ``simulate --schedule``: a schedule swum from rest, its path in the user frame."""

import json
import math

import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from diffgait import multibody, robots, schedule, transient
from tests._cli import one_line, run

C4 = robots.get_preset("carangiform4")


def _plan(*segments, transition=1.0, robot="carangiform4"):
    return schedule.plan_from_dict({"robot": robot, "transition_s": transition,
                                    "segment": [dict(s) for s in segments]})


def _drive(h, f, t):
    """Angles, rates and accelerations of a harmonic joint drive (numpy, closed form)."""
    A, ph = np.asarray(h.amplitude), np.asarray(h.phase)
    w = 2 * math.pi * f * np.arange(1, A.shape[1] + 1)
    arg = t[:, None, None] * w + ph
    return (np.asarray(h.mean) + np.sum(A * np.sin(arg), -1), np.sum(A * w * np.cos(arg), -1),
            -np.sum(A * w**2 * np.sin(arg), -1))


@pytest.mark.slow
def test_a_constant_gait_s_table_gives_the_trajectory_s_run():
    """The transient driven by a gait's own joint table is ``multibody.trajectory`` (the same RK4
    steps from the same impulse-free start), to round-off."""
    g = C4.gait_params()
    h = multibody.gait_harmonics(C4, g)
    f, steps = float(g.frequency), 24
    dt = 1 / (f * steps)
    q, qd, qdd = _drive(h, f, np.arange(2 * 3 * steps + 1) * dt / 2)
    body = multibody.preset_body(C4)
    tr = multibody.transient(body, q, qd, qdd, dt)
    ref = multibody.trajectory(body, h, f, cycles=3)
    np.testing.assert_allclose(np.asarray(tr.states.position), np.asarray(ref.states.position), atol=1e-12)
    np.testing.assert_allclose(np.asarray(tr.states.heading), np.asarray(ref.states.heading), atol=1e-12)
    # the centre of mass: the segments' midpoints weighted by their mass, from the run's own points
    share = np.asarray(body.segment_masses()) / float(body.mass)
    pts = np.asarray(ref.points)
    np.testing.assert_allclose(np.asarray(tr.com), np.einsum("n,snx->sx", share, 0.5 * (pts[:, 1:] + pts[:, :-1])),
                               atol=1e-12)


def test_a_run_from_rest_reaches_the_periodic_speed_within_2_percent():
    plan = _plan({"duration_s": 24, "name": "cruise"})
    path = transient.run(plan, "multibody")
    f = float(C4.gait_params().frequency)
    t1 = plan.duration - plan.transition  # before the stop
    t0 = t1 - 1 / f
    dx = np.interp(t1, path.times, path.x) - np.interp(t0, path.times, path.x)
    periodic = float(multibody.swim_gait(C4, C4.gait_params()).speed)
    assert dx * f == pytest.approx(periodic, rel=0.02)
    assert abs(path.final.y) < 0.02 * path.final.x and abs(path.final.heading) < math.radians(1)
    assert path.final.x > 0  # forward is +x in the user frame
    assert path.distance == pytest.approx(path.displacement, rel=0.01)


def test_the_mirrored_table_swims_the_mirrored_path():
    """Every joint angle negated: the same run reflected in the start's axis, to round-off."""
    g = C4.gait_params(bias=0.08)
    h = multibody.gait_harmonics(C4, g)
    f, steps = float(g.frequency), 24
    dt = 1 / (f * steps)
    q, qd, qdd = _drive(h, f, np.arange(2 * 4 * steps + 1) * dt / 2)
    body = multibody.preset_body(C4)
    a, b = multibody.transient(body, q, qd, qdd, dt), multibody.transient(body, -q, -qd, -qdd, dt)
    np.testing.assert_allclose(np.asarray(b.com) * [1, -1], np.asarray(a.com), atol=1e-12)
    np.testing.assert_allclose(-np.asarray(b.states.heading), np.asarray(a.states.heading), atol=1e-12)
    assert abs(float(a.states.heading[-1])) > 0.05  # it did turn


def _rate(path, plan, beats=3):
    """The heading rate (rad/s) over the last ``beats`` beats before the stop (beat-mean headings)."""
    f = float(plan.preset.gait_params().frequency)
    t1 = plan.duration - plan.transition
    fa = lambda t: f  # noqa: E731  (one frequency throughout)
    h1 = transient._beat_mean(path.times, path.heading, fa, t1)
    h0 = transient._beat_mean(path.times, path.heading, fa, t1 - beats / f)
    return (h1 - h0) / (beats / f)


def test_a_bias_and_its_mirror_turn_opposite_ways_at_the_periodic_rate():
    plans = [_plan({"duration_s": 24, "bias_deg": d}) for d in (4.0, -4.0)]  # turning settles in about 15 s
    right, left = (transient.run(p) for p in plans)
    r_right, r_left = _rate(right, plans[0]), _rate(left, plans[1])
    periodic = float(multibody.swim_gait(C4, C4.gait_params(bias=math.radians(4.0))).heading_rate)
    assert periodic < 0 and r_right == pytest.approx(periodic, rel=0.02)  # the bias's side: docs/turning.md
    assert r_left == pytest.approx(-r_right, rel=0.01)
    assert right.final.heading < 0 < left.final.heading


def test_mujoco_plays_the_servo_table_and_turns_the_same_way():
    plan = _plan({"duration_s": 6, "bias_deg": 5.0}, transition=1.0)
    mj = transient.run(plan, "mujoco")
    mb = transient.run(plan, "multibody")
    assert mj.final.x > 0 and mb.final.x > 0
    assert mj.final.heading < -math.radians(2) and mb.final.heading < -math.radians(2)
    assert mj.points.shape[1:] == (len(C4.chain.link_lengths) + 2, 2)


@pytest.mark.slow
def test_gradients_of_the_final_pose_reach_the_joint_table():
    g = C4.gait_params()
    h = multibody.gait_harmonics(C4, g)
    f, steps = float(g.frequency), 12
    dt = 1 / (f * steps)
    q, qd, qdd = (jnp.asarray(x) for x in _drive(h, f, np.arange(2 * 2 * steps + 1) * dt / 2))
    ramp = jnp.asarray(np.clip(np.arange(q.shape[0]) / q.shape[0] * 2, 0, 1))[:, None]
    body = multibody.preset_body(C4)

    def final(scale, bias):
        a = scale * ramp
        tr = multibody.transient(body, a * q + bias, a * qd, a * qdd, dt)
        return jnp.stack([tr.com[-1, 0], tr.com[-1, 1], tr.states.heading[-1]])

    check_grads(final, (jnp.asarray(1.0), jnp.asarray(0.05)), order=1, modes=["fwd", "rev"], atol=1e-5, rtol=1e-4)


def test_the_command_reports_segments_the_final_pose_and_writes_the_figure(tmp_path, capsys):
    plan = tmp_path / "plan.toml"
    plan.write_text('robot = "carangiform4"\ntransition_s = 1.0\n[[segment]]\nname = "go"\nduration_s = 4\n'
                    '[[segment]]\nname = "bend"\nduration_s = 4\nm = 1.6\n')
    fig = tmp_path / "path.png"
    code, out, err = run(capsys, "simulate", "--schedule", str(plan), "--engine", "multibody", "--json",
                         "--figure", str(fig))
    assert code == 0, err
    doc = json.loads(out)
    assert [s["segment"] for s in doc["segments"]] == ["go", "bend"]
    assert {k: doc["segments"][-1][k] for k in doc["final_pose"]} == doc["final_pose"]
    assert doc["final_pose"]["x_mm"] > 0 and doc["final_pose"]["heading_deg"] < 0
    assert doc["path"][0] == {"time_s": 0.0, "x_mm": 0.0, "y_mm": 0.0, "heading_deg": 0.0}
    assert doc["distance_mm"] >= doc["displacement_mm"] > 0
    assert fig.stat().st_size > 5000


@pytest.mark.parametrize("extra,says", [
    (["--preset", "carangiform4"], "--schedule takes the robot and every gait from the plan; it takes no --preset"),
    (["--m", "1.2"], "it takes no --m"),
    (["--figure", "x.txt"], "x.txt"),
])
def test_options_the_plan_holds_are_refused_in_one_line(tmp_path, capsys, extra, says):
    plan = tmp_path / "plan.toml"
    plan.write_text('robot = "carangiform4"\n[[segment]]\nduration_s = 3\n')
    code, _, err = run(capsys, "simulate", "--schedule", str(plan), "--engine", "multibody", *extra)
    one_line(code, err, says)


def test_a_fin_plan_turns_the_way_its_m_says():
    """The manta's hull (diffgait.finbody) from rest: m > 1 turns a fin left, m < 1 right
    (docs/turning.md: its fin sits off the reference point), forward along +x."""
    plans = [_plan({"duration_s": 8, "m": m}, robot="manta") for m in (1.5, 1 / 1.5)]
    left, right = (transient.run(p) for p in plans)
    assert right.final.heading < -math.radians(5) and left.final.heading > math.radians(5)
    assert left.final.x > 0 and right.final.x > 0  # (its side force slips it the other way first: y not asserted)
    assert left.points.shape == (left.times.size, 2, 2)  # the hull: its first ray to its last
    manta = robots.get_preset("manta")
    length = np.hypot(*(left.points[:, 0] - left.points[:, 1]).T)
    np.testing.assert_allclose(length, manta.ray_positions[-1] - manta.ray_positions[0], rtol=1e-12)


def test_a_fin_plan_in_mujoco_turns_the_way_the_hull_model_says():
    """The manta's plates in MuJoCo (``mujoco_fin.play_table``, an engine independent of the hull
    model) from rest: forward along +x, m > 1 left and m < 1 right, as in ``finbody``
    (docs/mujoco_fin.md: the two agree on the manta's turning sign)."""
    plans = [_plan({"duration_s": 6, "m": m}, robot="manta") for m in (1.5, 1 / 1.5)]
    left, right = (transient.run(p, "mujoco") for p in plans)
    assert left.engine == "mujoco" and left.x[0] == pytest.approx(0, abs=1e-12)
    assert left.final.heading > math.radians(5) and right.final.heading < -math.radians(5)
    assert left.final.x > 0 and right.final.x > 0 and left.points.shape == (left.times.size, 2, 2)


def test_a_fin_robot_s_plan_swims_in_the_command_in_both_engines(tmp_path, capsys):
    plan = tmp_path / "plan.toml"
    plan.write_text('robot = "knifefish8"\n[[segment]]\nduration_s = 3\n')
    fig = tmp_path / "path.png"
    code, out, err = run(capsys, "simulate", "--schedule", str(plan), "--engine", "multibody", "--json",
                         "--figure", str(fig))
    assert code == 0, err
    doc = json.loads(out)
    assert doc["final_pose"]["x_mm"] > 0 and doc["path"][0]["x_mm"] == 0.0 and fig.stat().st_size > 5000
    code, out, err = run(capsys, "simulate", "--schedule", str(plan), "--engine", "mujoco", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["engine"] == "mujoco" and doc["final_pose"]["x_mm"] > 0 and doc["path"][0]["x_mm"] == 0.0


def test_a_figure_without_a_schedule_is_refused(capsys):
    code, _, err = run(capsys, "simulate", "--preset", "carangiform4", "--figure", "p.png")
    one_line(code, err, "--figure draws a schedule's path")
