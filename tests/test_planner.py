"""diffgait.planner: the JAX servo table against the schedule's numpy closed form, gradients of the
loss, a planned waypoint and the ``diffgait plan`` command (README: Gait schedules, diffgait plan)."""

import importlib.util
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from diffgait import planner, schedule, transient
from diffgait.cli import main

TASK = {"robot": "carangiform4", "segments": 2, "waypoint": [{"x_mm": 600, "y_mm": 100}]}  # 1.5 L ahead, a bit left
VALUES = {"bias": np.array([0.05, -0.08]), "m": np.array([1.3, 0.8]), "frequency": np.array([1.2, 0.7]),
          "envelope": np.array([0.9, 1.1]), "duration": np.array([2.5, 3.0])}


@pytest.fixture(scope="module")
def task():
    return planner.task_from_dict(dict(TASK))


def _values_of(plan):
    g = [dict(s.gait) for s in plan.segments]
    return {"bias": np.radians([x["bias_deg"] for x in g]), "m": np.array([x["m"] for x in g]),
            "frequency": np.array([x["frequency_hz"] for x in g]),
            "envelope": np.array([x["envelope_scale"] for x in g]),
            "duration": np.array([s.duration for s in plan.segments])}


@pytest.mark.slow
def test_series_equals_the_schedule_s_numpy_series(task):
    """The jnp FFT of the sampled gait against ``schedule.segment_series`` (numpy), per segment."""
    plan = planner.to_plan(task, VALUES)
    v = _values_of(plan)
    f = jax.jit(lambda *a: planner.series(task.preset, *a))
    for i, seg in enumerate(plan.segments):
        _, ref = schedule.segment_series(task.preset, schedule.segment_params(task.preset, seg))
        got = np.asarray(f(v["frequency"][i], v["m"][i], v["bias"][i], v["envelope"][i]))
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_joint_table_equals_transient_joint_table(task):
    """Fixed parameters: the jnp closed form equals ``transient.joint_table`` (numpy) to 1e-9,
    angles, rates and accelerations, over the ramps, the switch, the stop and the rests."""
    plan = planner.to_plan(task, VALUES)
    q, qd, qdd, dt = transient.joint_table(plan)
    v = {k: jnp.asarray(x) for k, x in _values_of(plan).items()}
    got = jax.jit(lambda v: planner.joint_table(task.preset, v, plan.transition, dt, q.shape[0]))(v)
    for a, b in zip(got, (q, qd, qdd)):
        np.testing.assert_allclose(np.asarray(a), b, rtol=0, atol=1e-9 * max(1.0, float(np.max(np.abs(b)))))
    assert np.max(np.abs(q)) > 0.1  # a real gait was compared


@pytest.mark.slow
def test_waypoints_are_approached_in_order_so_a_return_to_the_start_is_not_the_start():
    """A square's last waypoint is its start: its miss is the closest approach after the waypoint
    before it was passed, in the loss and in the verification, not the 0 of the first instant.
    A plan swimming straight ahead: the return's miss is about the distance it swam past."""
    t = planner.task_from_dict({"robot": "carangiform4", "segments": 1, "max_segment_s": 4.0,
                                "waypoint": [{"x_mm": 200, "y_mm": 0}, {"x_mm": 0, "y_mm": 0}]})
    space = planner.space_for(t)
    values = {"bias": 0.0, "m": 1.0, "frequency": 1.5, "envelope": 1.0, "duration": 3.5}
    raw = planner.raw_from(space, values)
    terms = planner.loss_terms(t.preset, space, raw)
    plan = planner.to_plan(t, {k: np.array([v]) for k, v in values.items()})
    path, misses = planner.verify(t, plan)
    i = int(np.argmin((path.x - 0.2) ** 2 + path.y ** 2))  # numpy: the first waypoint's instant, then the return
    want = float(np.min(np.hypot(path.x[i:], path.y[i:])))
    assert misses[1].miss == pytest.approx(want) and want > 0.1  # it swam on past the first waypoint
    L = t.preset.body_length
    assert float(terms["miss"][1]) == pytest.approx((want / L) ** 2, rel=0.05)


def _tiny(task):
    """A short problem (one segment of at most 3.5 s) for the gradient checks; the plan ends between
    two steps (the end's position is interpolated linearly, with a kink at each step)."""
    small = planner.task_from_dict({"robot": "carangiform4", "segments": 1, "max_segment_s": 3.5,
                                    "waypoint": [{"x_mm": 150, "y_mm": 30, "heading_deg": 10}]})
    space = planner.space_for(small)
    raw = planner.raw_from(space, {"bias": 0.03, "m": 1.2, "frequency": 1.0, "envelope": 0.9, "duration": 2.99})
    return small, space, raw


@pytest.mark.slow
def test_gradients_reach_every_parameter_and_match_finite_differences(task):
    small, space, raw = _tiny(task)
    f = jax.jit(lambda r: planner.loss(small.preset, space, r))
    g = jax.jit(jax.grad(lambda r: planner.loss(small.preset, space, r)))(raw)
    for name, leaf in zip(planner.RawPlan._fields, g):
        assert np.all(np.isfinite(leaf)) and np.all(np.abs(leaf) > 0), name
    check_grads(f, (raw,), order=1, modes=("rev",), eps=1e-5, atol=1e-5, rtol=1e-4)  # against central differences


@pytest.mark.slow
def test_planned_miss_falls_below_the_start_s(task):
    res = planner.optimise(task, steps=15, starts=1, seed=0)
    assert res.misses[0].miss < 0.5 * res.start_misses[0].miss
    assert res.history[0, 0] > np.nanmin(res.history[0])
    schedule.play(res.plan)  # within every servo limit (raises naming the segment otherwise)


@pytest.mark.slow
def test_written_plan_reads_back_and_simulate_reproduces_the_final_pose(tmp_path, capsys):
    (tmp_path / "task.toml").write_text('robot = "carangiform4"\nsegments = 2\n[[waypoint]]\nx_mm = 600\n'
                                        'y_mm = 100\n')
    out = tmp_path / "out"
    rc = main(["plan", str(tmp_path / "task.toml"), "--steps", "5", "--starts", "1", "--out", str(out), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc in (0, 1)
    for name in ("plan.toml", "table.csv", "path.png"):
        assert (out / name).stat().st_size > 0
    plan = schedule.load_plan(out / "plan.toml")
    assert [dict(s.gait) for s in plan.segments] == [{k: s[k] for k in ("frequency_hz", "m", "envelope_scale",
                                                                         "bias_deg")} for s in doc["segments"]]
    assert rc == (1 if doc["waypoints"][0]["miss_mm"] > 40 else 0)
    have_mujoco = importlib.util.find_spec("mujoco") is not None
    assert ("mujoco_waypoints" in doc) == have_mujoco and len(doc.get("mujoco_waypoints", [0])) == 1
    assert main(["simulate", "--schedule", str(out / "plan.toml"), "--engine", "multibody", "--json"]) == 0
    sim = json.loads(capsys.readouterr().out)
    for key in ("x_mm", "y_mm", "heading_deg"):
        assert math.isclose(sim["final_pose"][key], doc["final_pose"][key], abs_tol=1e-6), key
    w = doc["waypoints"][0]
    assert math.isclose(w["miss_mm"], math.hypot(w["closest_x_mm"] - 600, w["closest_y_mm"] - 100), rel_tol=1e-9)


@pytest.mark.slow
def test_a_waypoint_out_of_reach_says_so_and_still_writes(tmp_path, capsys):
    (tmp_path / "task.toml").write_text('robot = "carangiform4"\nsegments = 1\nmax_segment_s = 4\n[[waypoint]]\n'
                                        'x_mm = 0\ny_mm = 3000\n')
    rc = main(["plan", str(tmp_path / "task.toml"), "--steps", "0", "--starts", "1", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    wrote = [line for line in err if line.startswith("diffgait: wrote ")]  # the files named first (stderr)
    err = [line for line in err if line not in wrote]
    assert rc == 1 and len(err) == 1 and len(wrote) == 1 and str(tmp_path / "o" / "plan.toml") in wrote[0]
    assert "waypoint 1 (0, 3000) mm is out of reach" in err[0] and "closest approach" in err[0]
    assert "written" in err[0] and (tmp_path / "o" / "plan.toml").exists()


@pytest.mark.parametrize("text, words", [
    ('robot = "carangiform4"\nsegments = 2\ncolour = 1\n[[waypoint]]\nx_mm = 1\ny_mm = 2\n', "unknown key 'colour'"),
    ('robot = "carangiform4"\nsegments = 2\n', "no [[waypoint]]"),
    ('robot = "carangiform4"\nsegments = 0\n[[waypoint]]\nx_mm = 1\ny_mm = 2\n', "segments = 0"),
    ('robot = "carangiform4"\nsegments = 1\n[[waypoint]]\nx_mm = 1\nz_mm = 2\n', "unknown key 'z_mm'"),
    ('robot = "carangiform4"\nsegments = 1\n[[waypoint]]\nx_mm = 1\n', "y_mm is missing"),
    ('segments = 1\n[[waypoint]]\nx_mm = 1\ny_mm = 1\n', "robot is missing"),
    ('robot = "carangiform4"\nsegments = 1\n[start]\nh = 1\n[[waypoint]]\nx_mm = 1\ny_mm = 1\n', "unknown key 'h'"),
])
def test_bad_task_is_one_line_exit_2(tmp_path, capsys, text, words):
    (tmp_path / "t.toml").write_text(text)
    assert main(["plan", str(tmp_path / "t.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0] and "Traceback" not in err[0], err


def test_a_plan_to_start_from_gives_back_its_values_and_a_wrong_one_is_one_line(task, tmp_path, capsys):
    """``plan_values`` reads a written plan back to the values it was rounded from (to the
    rounding: durations 0.01 s, frequency and m 1e-4, bias 1e-3 deg); a plan of another
    segment count, or one that leaves a key to the robot file, is refused in one line naming it,
    and ``plan --from`` does so before any work (exit 2)."""
    plan = planner.to_plan(task, VALUES)
    back = planner.plan_values(task, schedule.plan_from_dict(
        __import__("tomllib").loads(planner.plan_toml(plan, "carangiform4")), "plan"))
    for k, tol in (("duration", 0.01), ("frequency", 1e-4), ("m", 1e-4), ("envelope", 1e-4),
                   ("bias", math.radians(1e-3))):
        np.testing.assert_allclose(back[k], VALUES[k], atol=tol, err_msg=k)
    three = planner.task_from_dict({**TASK, "segments": 3})
    with pytest.raises(ValueError, match=r"--from: the plan has 2 segment\(s\), the task plans 3"):
        planner.plan_values(three, plan)
    bare = schedule.plan_from_dict({"robot": "carangiform4", "segment": [{"duration_s": 2.0, "m": 1.2},
                                                                          {"duration_s": 2.0}]}, "p")
    with pytest.raises(ValueError, match="segment 1 gives no single frequency_hz, envelope_scale, bias_deg"):
        planner.plan_values(task, bare)
    (tmp_path / "task.toml").write_text('robot = "carangiform4"\nsegments = 3\n[[waypoint]]\nx_mm = 600\ny_mm = 0\n')
    (tmp_path / "p.toml").write_text(planner.plan_toml(plan, "carangiform4"))
    assert main(["plan", str(tmp_path / "task.toml"), "--from", str(tmp_path / "p.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the plan has 2 segment(s), the task plans 3" in err[0]
    assert main(["plan", str(tmp_path / "task.toml"), "--learning-rate", "nan"]) == 2
    assert "--learning-rate nan must be in (0, 10]" in capsys.readouterr().err


def test_ctrl_c_says_how_to_go_on_from_the_plan_kept(tmp_path):
    """The one line Ctrl-C prints: with ``--out DIR`` and a plan this run kept there, the same command
    from it (``--from DIR/plan.toml``, an earlier ``--from`` dropped); without, that nothing was kept
    (an earlier run's plan.toml there is not this run's: tests/test_hostile_limits.py)."""
    from diffgait.cli import _resume_hint, build_parser

    out = tmp_path / "o"
    argv = ["plan", "t.toml", "--steps", "50", "--from", "old.toml", "--out", str(out)]
    args = build_parser().parse_args(argv)
    assert "saved nothing in" in _resume_hint(args, argv)
    out.mkdir()
    (out / "plan.toml").write_text("# kept\n")
    args.plan_kept = str(out / "plan.toml")  # as plan's checkpoint sets it once it has written the file
    hint = _resume_hint(args, argv)
    assert hint.startswith(f"the best plan so far is in {out / 'plan.toml'}; go on from it with: diffgait plan t.toml")
    assert "old.toml" not in hint and hint.endswith(f"--out {out} --from {out / 'plan.toml'}")


@pytest.mark.slow
def test_an_interrupted_plan_keeps_its_best_and_goes_on_from_it(tmp_path, capsys, monkeypatch):
    """Ctrl-C after the first checkpoint: exit 130, one line naming the plan kept; the command it
    gives (``--from`` that plan, no steps) verifies that very plan: the same misses as the plan
    kept, swum again."""
    import shlex

    (tmp_path / "task.toml").write_text('robot = "carangiform4"\nsegments = 2\n[[waypoint]]\nx_mm = 600\n'
                                        'y_mm = 100\n')
    real = planner.optimise

    def interrupted(task, **kw):
        keep = kw["checkpoint"]

        def then_stop(plan):
            keep(plan)
            raise KeyboardInterrupt

        return real(task, **{**kw, "checkpoint": then_stop})

    monkeypatch.setattr(planner, "optimise", interrupted)
    monkeypatch.setattr(planner, "CHECKPOINT_STEPS", 3)
    out = tmp_path / "o"
    assert main(["plan", str(tmp_path / "task.toml"), "--steps", "10", "--starts", "1", "--out", str(out)]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the best plan so far is in" in err[0]
    kept = schedule.load_plan(out / "plan.toml")
    monkeypatch.setattr(planner, "optimise", real)
    again = shlex.split(err[0].split("go on from it with: ")[1])[1:]
    assert main(again + ["--steps", "0", "--json"]) in (0, 1)
    doc = json.loads(capsys.readouterr().out)
    task = planner.load_task(tmp_path / "task.toml")
    _, misses = planner.verify(task, kept)
    assert doc["waypoints"][0]["miss_mm"] == pytest.approx(1e3 * misses[0].miss, rel=1e-6)


def test_start_pose_maps_waypoints_into_the_run_frame():
    """A waypoint one metre along the start's heading is straight ahead in the run frame."""
    t = planner.task_from_dict({"robot": "carangiform4", "segments": 1,
                                "start": {"x_mm": 100, "y_mm": 200, "heading_deg": 90},
                                "waypoint": [{"x_mm": 100, "y_mm": 1200}]})
    x, y = planner._to_run_frame(t, t.waypoints[0].x, t.waypoints[0].y)
    assert math.isclose(x, 1.0) and abs(y) < 1e-12
    assert np.allclose(planner._from_run_frame(t, x, y), (0.1, 1.2))


@pytest.mark.slow
def test_a_fin_robot_s_hull_reaches_a_waypoint_one_body_length_ahead(tmp_path, capsys):
    """knifefish8's hull (diffgait.finbody), unstable straight swimming and all: the plan's miss,
    verified by ``transient.run`` of the rounded schedule (numpy's table), under 0.1 L."""
    (tmp_path / "task.toml").write_text('robot = "knifefish8"\nsegments = 1\nmax_segment_s = 6\n[[waypoint]]\n'
                                        'x_mm = 280\ny_mm = 0\n')
    out = tmp_path / "out"
    rc = main(["plan", str(tmp_path / "task.toml"), "--steps", "16", "--starts", "1", "--out", str(out), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0 and doc["robot"] == "knifefish8"
    w = doc["waypoints"][0]
    assert w["miss_mm"] < 0.1 * doc["body_length_mm"] < doc["start_waypoints"][0]["miss_mm"]
    have_mujoco = importlib.util.find_spec("mujoco") is not None  # the open loop replayed on the fin's plates
    assert ("mujoco_waypoints" in doc) == have_mujoco and len(doc.get("mujoco_waypoints", [0])) == 1
    assert (out / "path.png").stat().st_size > 5000
