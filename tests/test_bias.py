"""A gait's bias (``GaitParams.bias``, ``--bias-deg``): a constant offset of every ray or joint
angle, the rudder control of docs/turning.md. Oracles: the unbiased table plus the offset
(numpy), finite differences (``check_grads``), the mirror symmetry of a turn (a bias of -b turns
the other way at the same speed), and MuJoCo as an independent engine for the sign."""

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from diffgait import chain, gaits, manoeuvre, multibody, robots, schedule, trials
from tests._cli import one_line, run

FIN = robots.get_preset("knifefish8")
FISH = robots.get_preset("carangiform4")
MANTA = robots.get_preset("manta")
T = np.linspace(0.0, 1.0, 9, endpoint=False)


@pytest.mark.parametrize("preset", [FIN, FISH, MANTA], ids=lambda p: p.name)
@pytest.mark.parametrize("angle", ["paper", "exact"])
def test_a_bias_adds_exactly_its_offset_to_every_column_of_the_joint_table(preset, angle):
    n = preset.joint_count
    per_joint = np.linspace(-0.1, 0.15, n)
    base = np.asarray(chain.preset_angles(T, preset, preset.gait_params(m=1.4, harmonics=3), angle))
    one = np.asarray(chain.preset_angles(T, preset, preset.gait_params(m=1.4, harmonics=3, bias=0.05), angle))
    each = np.asarray(chain.preset_angles(T, preset, preset.gait_params(m=1.4, harmonics=3, bias=per_joint), angle))
    assert base.shape == (len(T), n)
    np.testing.assert_allclose(one, base + 0.05, rtol=0, atol=1e-12)
    np.testing.assert_allclose(each, base + per_joint, rtol=0, atol=1e-12)


def test_no_bias_leaves_the_gait_pytree_unchanged():
    import jax

    p = FIN.gait_params()
    assert p.bias is None
    assert len(jax.tree_util.tree_leaves(p)) == len(jax.tree_util.tree_leaves(FIN.gait_params(bias=0.1))) - 1


@pytest.mark.slow
def test_the_chain_carries_the_bias_on_its_relative_angles_and_its_harmonics_mean():
    ch = chain.preset_chain(FISH)
    b = np.array([0.02, -0.03, 0.05, 0.01])
    p0, p1 = FISH.gait_params(), FISH.gait_params(bias=b)
    rel0, rel1 = (np.asarray(chain.chain_angles(T, ch, p)) for p in (p0, p1))
    abs0, abs1 = (np.asarray(chain.chain_angles(T, ch, p, relative=False)) for p in (p0, p1))
    np.testing.assert_allclose(rel1, rel0 + b, atol=1e-12)
    np.testing.assert_allclose(abs1, abs0 + np.cumsum(b), atol=1e-12)  # a link turns by the offsets up to it
    h0, h1 = (chain.chain_harmonics(ch, p, 3, samples=32) for p in (p0, p1))
    np.testing.assert_allclose(np.asarray(h1.mean), np.asarray(h0.mean) + b, atol=1e-12)
    np.testing.assert_allclose(np.asarray(h1.amplitude), np.asarray(h0.amplitude), atol=1e-12)


def test_gradients_reach_a_fins_bias():
    rays = FIN.rays()
    base = FIN.gait_params(m=1.3, harmonics=3)
    t = jnp.asarray(T)

    def fin(b):
        return jnp.sum(jnp.sin(gaits._ray_angles(t, rays, dataclasses.replace(base, bias=b))) ** 2)

    check_grads(fin, (jnp.asarray([0.1, -0.05, 0.0, 0.2, 0.1, -0.1, 0.05, 0.02]),), order=1, modes=["fwd", "rev"])


@pytest.mark.slow
def test_gradients_reach_a_chains_bias_through_its_harmonics():
    ch = chain.preset_chain(FISH)
    fish = FISH.gait_params()

    def mean_bend(b):
        h = chain.chain_harmonics(ch, dataclasses.replace(fish, bias=b), 1, samples=16)
        return jnp.sum(jnp.sin(h.mean) * jnp.arange(1.0, 5.0))

    check_grads(mean_bend, (jnp.asarray(0.07),), order=1, modes=["fwd", "rev"])


@pytest.fixture(scope="module")
def turns():
    """The fish's steady swim at a bias of +5, -5 deg and none (the free-swimming model)."""
    b = math.radians(5.0)
    return {k: multibody.swim_gait(FISH, FISH.gait_params(bias=v)) for k, v in (("+", b), ("-", -b), ("0", None))}


@pytest.mark.slow
def test_a_bias_turns_the_chain_toward_its_bent_side_and_the_mirror_the_other_way(turns):
    # A positive relative angle turns each link counter-clockwise from its parent: with the body
    # swimming toward its -x, the tail is bent to the fish's right (+y, seen from above with +z
    # up). The body follows its bend like a rudder: clockwise, heading rate < 0, a right turn.
    plus, minus, straight = turns["+"], turns["-"], turns["0"]
    L = FISH.body_length
    assert float(plus.heading_rate) < -0.1 and float(plus.speed) > 0.1
    assert abs(float(straight.heading_rate)) * L < 1e-6 * float(straight.speed)
    np.testing.assert_allclose(float(minus.heading_rate), -float(plus.heading_rate), rtol=1e-3)
    np.testing.assert_allclose(float(minus.speed), float(plus.speed), rtol=1e-3)


def test_mujoco_turns_a_biased_chain_the_same_way():
    from diffgait import mujoco_sim

    body = multibody.preset_body(FISH)
    rates = {}
    for sign in (1.0, -1.0):
        p = FISH.gait_params(bias=sign * math.radians(8.0))
        h = multibody.gait_harmonics(FISH, p)
        r = mujoco_sim.simulate(body, h, float(p.frequency), seconds=4.0, min_cycles=1, average_cycles=1)
        rates[sign] = r.heading_rate
    assert rates[1.0] < -0.02 < 0.02 < rates[-1.0]  # the multibody model's sign (the rudder)
    # -b with the same wave mirrors the steady swim but not the start from rest (the mirror of the
    # table is -b with the wave half a period later), so 4 s from rest agree to the transient only
    np.testing.assert_allclose(rates[-1.0], -rates[1.0], rtol=0.15)


@pytest.mark.slow
def test_turn_left_means_a_positive_heading_rate_on_a_chain(turns):
    left, right = manoeuvre.Manoeuvre("turn", turn="left"), manoeuvre.Manoeuvre("turn", turn="right")
    p = FISH.gait_params(bias=-math.radians(5.0))  # bent to the left: a left turn
    ok_left, got = manoeuvre.reached(left, FISH, p)
    ok_right, _ = manoeuvre.reached(right, FISH, p)
    assert got["heading_rate_rad_s"] > 0.1
    assert ok_left and not ok_right
    assert float(manoeuvre.objective(left, FISH, p)) > 0 > float(manoeuvre.objective(right, FISH, p))


def test_a_bias_on_a_fin_makes_a_yaw_moment_odd_in_the_bias():
    from diffgait import hydro

    b = math.radians(5.0)
    yaw = {s: float(hydro.evaluate(FIN, FIN.gait_params(bias=s * b)).yaw_moment) for s in (1.0, -1.0)}
    # the tips lean to +y: the thrust, acting off the centre line on the +y side, yaws about +z (left)
    assert yaw[1.0] > 1e-5
    np.testing.assert_allclose(yaw[-1.0], -yaw[1.0], rtol=1e-9)


# ---- the edges: robot files, trials, schedules, the command line ------------------------------


def test_a_robot_file_carries_its_bias_and_dumps_it_back():
    text = robots.dump(FISH).replace("frequency_hz = 1.0\n", "frequency_hz = 1.0\nbias_deg = [2, -1, 0, 3]\n", 1)
    assert "bias_deg" in text
    p = robots.loads(text)
    np.testing.assert_allclose(np.asarray(p.bias), np.radians([2, -1, 0, 3]))
    assert robots.loads(robots.dump(p)) == p and "bias_deg" in robots.dump(p)
    np.testing.assert_allclose(np.asarray(p.gait_params().bias), np.radians([2, -1, 0, 3]))
    assert robots.dump(FISH) == robots.dump(robots.loads(robots.dump(FISH)))  # no key without a bias


@pytest.mark.parametrize("line, message", [
    ("bias_deg = 70", "bias_deg = 70 is beyond the servo limit of joint1, +-60 deg"),
    ("bias_deg = [1, 2]", "bias_deg has 2 values; give one, or one per joint (4 joints)"),
    ("bias_deg = nan", "must hold finite numbers"),
    ("bias_deg = \"x\"", "must be a number or a list of numbers"),
])
def test_a_robot_files_bad_bias_is_one_line(line, message):
    text = robots.dump(FISH).replace("frequency_hz = 1.0\n", f"frequency_hz = 1.0\n{line}\n", 1)
    with pytest.raises(ValueError, match=None) as e:
        robots.loads(text, "fish.toml")
    assert message in str(e.value) and "\n" not in str(e.value)


def test_a_trials_column_and_a_schedule_segment_carry_the_bias():
    from diffgait import calibrate

    data = trials.parse("frequency_hz,wavelength_mm,bias_deg,speed_m_s\n1,330,4,0.1\n1,330,\"1;2;3;4\",0.1\n")
    a, b = (calibrate.gait_of(FISH, t) for t in data.trials)
    assert float(a.bias) == pytest.approx(math.radians(4))
    np.testing.assert_allclose(np.asarray(b.bias), np.radians([1, 2, 3, 4]))
    seg = schedule.Segment(3.0, (("bias_deg", 6.0),))
    f, C = schedule.segment_series(FISH, schedule.segment_params(FISH, seg))
    f0, C0 = schedule.segment_series(FISH, schedule.segment_params(FISH, schedule.Segment(3.0)))
    np.testing.assert_allclose(C[:, 0] - C0[:, 0], math.radians(6.0), atol=1e-12)  # the offset is the mean
    np.testing.assert_allclose(C[:, 1:], C0[:, 1:], atol=1e-12)


def test_gait_command_takes_bias_deg(capsys):
    code, out, err = run(capsys, "gait", "--preset", "carangiform4", "--rate", "8")
    code2, out2, err2 = run(capsys, "gait", "--preset", "carangiform4", "--rate", "8", "--bias-deg", "1,2,3,4")
    assert code == code2 == 0, err + err2
    a = np.loadtxt(out.splitlines()[1:], delimiter=",")
    b = np.loadtxt(out2.splitlines()[1:], delimiter=",")
    np.testing.assert_allclose(b[:, 1:] - a[:, 1:], np.broadcast_to([1, 2, 3, 4], a[:, 1:].shape), atol=2e-6)


@pytest.mark.parametrize("command", ["gait", "export", "evaluate", "simulate", "animate"])
@pytest.mark.parametrize("value, message", [
    ("50", "--bias-deg 50 with the wave reaches"),
    ("1,2", "--bias-deg has 2 values; give one, or one per joint (4 joints)"),
    ("nan", "--bias-deg nan must be a finite number"),
])
def test_every_gait_command_refuses_a_bad_bias_in_one_line(capsys, tmp_path, command, value, message):
    extra = {"export": ["--out", str(tmp_path / "t.csv")], "animate": ["--out", str(tmp_path / "a.gif")],
             "simulate": ["--engine", "multibody"]}.get(command, [])
    code, _, err = run(capsys, command, "--preset", "carangiform4", "--bias-deg", value, *extra)
    one_line(code, err, message)
    if value == "50":
        assert "servo limit of +-60 deg" in err


def test_a_sweep_has_a_bias_axis_and_refuses_a_bias_past_the_limit():
    from diffgait import sweep

    space = sweep.make_space(FISH, ["bias_deg=-4:4:3"])
    p = sweep.point_params(space, np.array([-4.0]), None)
    np.testing.assert_allclose(float(p.bias), math.radians(-4.0))
    assert sweep.point_params(sweep.make_space(FISH, ["m=1:1.5:2"]), np.array([1.2]), 3).bias is None
    with pytest.raises(ValueError, match="bias_deg -61 is beyond the servo limit of joint1, [+]-60 deg"):
        sweep.make_space(FISH, ["bias_deg=-61:61:3"])


def test_the_gait_space_tunes_a_bounded_bias_and_holds_a_robot_files_bias():
    from diffgait import optimize

    space = optimize.GaitSpace.from_preset(FISH, waveform="nonharmonic", harmonics=3, bias=True)
    assert space.bias_range == pytest.approx(0.5 * math.radians(60)) and space.n_bias == 1
    start = space.from_gait(FISH.gait_params(bias=0.1, m=1.2, harmonics=3))
    assert float(space.to_gait(start).bias) == pytest.approx(0.1, rel=1e-9)  # the map's inverse
    for u in (-50.0, 0.3, 50.0):  # any raw value stays within the range
        b = float(space.to_gait(dataclasses.replace(start, bias=jnp.asarray([u]))).bias)
        assert abs(b) <= space.bias_range and b == pytest.approx(space.bias_range * math.tanh(u))
    assert optimize.rounded_gait(space, start).bias is not None
    held = optimize.GaitSpace.from_preset(dataclasses.replace(FISH, bias=(0.01, 0.02, 0.03, 0.04)))
    assert held.bias_range is None and held.n_bias == 0
    np.testing.assert_allclose(np.asarray(held.to_gait(held.from_gait(FISH.gait_params())).bias),
                               [0.01, 0.02, 0.03, 0.04])
    assert optimize.GaitSpace.from_preset(FISH).to_gait(start).bias is None  # no bias: the gait as before


@pytest.mark.slow
def test_a_turn_job_tunes_the_bias_unless_it_is_held():
    from diffgait import optimize_job

    assert optimize_job.tunes_bias(optimize_job.JobConfig(objective="turn"))
    assert not optimize_job.tunes_bias(optimize_job.JobConfig(objective="turn", bias_fixed_deg=0.0))
    assert not optimize_job.tunes_bias(optimize_job.JobConfig(objective="speed"))
    with pytest.raises(ValueError, match="bias = true tunes the bias; bias_fixed_deg = 2 holds it"):
        optimize_job.JobConfig(objective="turn", bias=True, bias_fixed_deg=2.0)
    t = optimize_job._turning(FISH, FISH.gait_params(bias=-math.radians(5)), "paper")
    assert t["heading_rate_rad_s"] > 0  # a left turn
    L = FISH.body_length
    assert t["turning_radius_body_lengths"] == pytest.approx(t["speed_m_s"] / t["heading_rate_rad_s"] / L)
    assert optimize_job._turning(FISH, FISH.gait_params(), "paper")["turning_radius_body_lengths"] is None


@pytest.mark.slow
def test_a_fin_robot_s_turning_is_its_free_hull_s_and_its_mirror_turns_the_other_way():
    """``optimize --json``'s turning keys on a fin robot: ``finbody.swim_gait`` (the manta's hull
    is stable, multiplier below 1); m and 1/m swim the same speed at opposite heading rates, m = 1
    swims straight; the radius is U / |r| / L."""
    from diffgait import finbody, optimize_job

    assert optimize_job._free(MANTA, "fin") and optimize_job._free(FISH, "multibody")
    assert not optimize_job._free(MANTA, "reactive")
    left, right, straight = (optimize_job._turning(MANTA, MANTA.gait_params(m=m, harmonics=3), "paper")
                             for m in (1.5, 1 / 1.5, 1.0))
    res = finbody.swim_gait(MANTA, MANTA.gait_params(m=1.5, harmonics=3))
    assert left["heading_rate_rad_s"] == pytest.approx(float(res.heading_rate), rel=1e-12)
    assert left["heading_rate_rad_s"] > 0.01 and left["floquet_multiplier"] < 1
    assert right["heading_rate_rad_s"] == pytest.approx(-left["heading_rate_rad_s"], rel=1e-9)
    assert right["speed_m_s"] == pytest.approx(left["speed_m_s"], rel=1e-9)
    assert abs(straight["heading_rate_rad_s"]) < 1e-12 and straight["turning_radius_body_lengths"] is None
    assert left["turning_radius_body_lengths"] == pytest.approx(
        left["speed_m_s"] / left["heading_rate_rad_s"] / MANTA.body_length)


@pytest.mark.slow
def test_optimize_on_a_fin_robot_reports_its_hulls_heading_rates():
    from diffgait import optimize_job

    doc = optimize_job.run_job(optimize_job.JobConfig(preset="manta", steps=2, starts=1))["json"]
    assert doc["model"] == "fin"
    for key in ("baseline", "optimised"):
        assert np.isfinite(doc[key]["heading_rate_rad_s"]) and doc[key]["turning_model"].startswith("finbody")
    assert abs(doc["baseline"]["heading_rate_rad_s"]) < 1e-9  # the paper's harmonic gait swims straight
    assert "(the hull swimming free" in optimize_job.summary_table(doc)


def test_the_summary_gives_heading_rates_where_a_gait_turns_and_no_number_where_unsolved():
    from diffgait import optimize_job

    fin = {"floquet_multiplier": 0.75}
    line = optimize_job._heading_lines({"heading_rate_rad_s": 4e-17, **fin}, {"heading_rate_rad_s": 0.061, **fin})
    assert line == ["heading rate (the hull swimming free; + left): baseline +4e-17 rad/s, optimised +0.061 rad/s"]
    assert optimize_job._heading_lines({"heading_rate_rad_s": -4e-17}, {"heading_rate_rad_s": 5e-17}) == [
        "baseline and optimised swim straight (the free body)"]
    lines = optimize_job._heading_lines({"heading_rate_rad_s": 0.0, **fin}, {"heading_rate_rad_s": None, **fin})
    assert lines[0] == "baseline swims straight (the hull swimming free)"
    assert lines[1].startswith("optimised: no heading rate") and "not reached" in lines[1]
    assert not any(ch.isdigit() for ch in lines[1])  # no unconverged figure


@pytest.mark.slow
def test_optimize_turn_left_on_a_chain_bends_it_left_and_reports_its_heading_rates():
    from diffgait import optimize_job

    # one run (compare_m1 off: the side-by-side runs, m held at 1 and the bias held at 0, each
    # compile their own program; docs/turning.md shows their numbers)
    doc = optimize_job.run_job(optimize_job.JobConfig(preset="carangiform4", objective="turn", turn="left", steps=6,
                                                      starts=1, compare_m1=False))["json"]
    assert abs(doc["baseline"]["heading_rate_rad_s"]) < 1e-9 and doc["baseline"]["turning_radius_body_lengths"] is None
    opt = doc["optimised"]
    assert opt["heading_rate_rad_s"] > 0.05 and doc["manoeuvre"]["optimised_loads"]["heading_rate_rad_s"] > 0.05
    assert np.mean(opt["params"]["bias_deg"]) < 0  # bent to its left: a left turn (the rudder)
    assert opt["turning_radius_body_lengths"] == pytest.approx(opt["speed_m_s"] / opt["heading_rate_rad_s"]
                                                              / FISH.body_length)
    assert "contributions" not in doc


def test_an_animation_draws_the_chain_bent_by_its_bias():
    from diffgait.plot import gaits as plot_gaits

    t = np.array([0.0, 0.3])
    plain = plot_gaits.gait_frames(FISH, FISH.gait_params(), times=t)["joints"]
    bent = plot_gaits.gait_frames(FISH, FISH.gait_params(bias=0.1), times=t)["joints"]
    np.testing.assert_allclose(bent[:, 0], plain[:, 0], atol=1e-12)  # the same first joint
    d = np.diff(bent, axis=1)
    np.testing.assert_allclose(np.hypot(d[..., 0], d[..., 1]), np.broadcast_to(FISH.chain.link_lengths, d.shape[:2]),
                               rtol=1e-9)  # rigid links
    ch = chain.preset_chain(FISH)
    np.testing.assert_allclose(np.asarray(chain.relative_angles(jnp.asarray(bent))),
                               np.asarray(chain.chain_angles(t, ch, FISH.gait_params())) + 0.1, atol=1e-9)


def test_turn_left_means_a_positive_yaw_moment_on_a_fin():
    p = MANTA.gait_params(bias=math.radians(5.0))  # leaning to its right (+y): the thrust yaws it left
    for turn, met in (("left", True), ("right", False)):
        _, got = manoeuvre.reached(manoeuvre.Manoeuvre("turn", turn=turn), MANTA, p)
        req = {r["what"]: r for r in got["requirements"]}
        assert req[f"yaw moment to the {turn}"]["met"] is met
    assert got["yaw_moment_N_m"] > 1e-4


@pytest.mark.slow
def test_the_turning_figure_experiment_quick(tmp_path):
    import importlib.util
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "experiments" / "turning_figure.py"
    spec = importlib.util.spec_from_file_location("turning_figure", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main(["--quick", "--out", str(tmp_path), "--figure", str(tmp_path / "turning.png")])
    doc = json.loads((tmp_path / "turning.json").read_text())["chain"]
    assert doc["bias +5 deg"]["heading_rate_rad_s"] < 0 < doc["bias -5 deg"]["heading_rate_rad_s"]  # the rudder
    assert doc["m = 1.5"]["heading_rate_rad_s"] < 0 < doc["m = 1/1.5"]["heading_rate_rad_s"]
    assert (tmp_path / "turning.png").stat().st_size > 10_000


def test_the_servo_margins_count_the_offset_and_a_trials_row_past_the_limit_is_named():
    from diffgait import calibrate, losses

    b = np.linspace(-0.2, 0.3, 8)
    p = FIN.gait_params(bias=b)
    lim = losses.ServoLimits.from_preset(FIN)
    margin = np.asarray(losses.constraint_margins(FIN.rays(), p, lim, samples=64)["angle"])
    t = np.arange(64) / (64 * float(p.frequency))
    theta = np.asarray(chain.preset_angles(t, FIN, FIN.gait_params())) + b  # the wave, then the offset (numpy)
    np.testing.assert_allclose(margin, np.asarray(lim.angle) - np.max(np.abs(theta), axis=0), atol=1e-12)
    data = trials.parse("trial,frequency_hz,wavelength_mm,bias_deg,speed_m_s\nt1,1,330,50,0.1\nt2,1,330,0,0.1\n",
                        "plan.csv")
    with pytest.raises(ValueError) as e:
        calibrate.check_trials(FISH, data, "multibody")
    msg = str(e.value)
    assert msg.startswith("plan.csv line 2 (t1): bias_deg 50 with the wave reaches") and "+-60 deg" in msg
