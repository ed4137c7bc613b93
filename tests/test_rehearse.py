"""Rehearsing a plan of tank trials with MuJoCo as the robot (``simulate --trials PLAN --out TRIALS``)."""

import json

import pytest

from diffgait import design, trials
from diffgait.cli import main

PLAN = ("# two gaits at 2 Hz (short runs)\n"
        "trial,frequency_hz,wavelength_mm,envelope_scale,speed_m_s,power_kind\n"
        "a,2.0,400,1,,\n"
        "b,2.0,600,0.8,,\n")


def test_a_rehearsal_writes_a_trials_file_calibrate_reads(tmp_path, capsys):
    plan = tmp_path / "plan.csv"
    plan.write_text(PLAN)
    out = tmp_path / "trials.csv"
    assert main(["simulate", "--preset", "carangiform4", "--trials", str(plan), "--out", str(out),
                 "--seconds", "3", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    data = trials.read(out)  # what calibrate --trials reads
    assert [t.label for t in data.trials] == ["a", "b"]
    assert [t.wavelength for t in data.trials] == [0.4, 0.6]
    assert [t.envelope_scale for t in data.trials] == [1.0, 0.8]
    assert data.quantities == ("speed", "heading_rate", "power")
    for t, row in zip(data.trials, doc["rows"]):
        assert t.power_kind == "mechanical"
        assert t.value("speed") == pytest.approx(row["speed_m_s"], rel=1e-5) and t.value("speed") > 0
        assert t.value("power") == pytest.approx(row["power_w"], rel=1e-5)
        assert row["seconds"] <= 3.0 + 1e-9
    assert data.trials[0].value("speed") != data.trials[1].value("speed")  # each row its own gait


FIN_PLAN = ("# two knifefish8 gaits at 2 Hz (short runs), a mirror-like pair in m\n"
            "trial,frequency_hz,wavelength_mm,m,envelope_scale,speed_m_s,power_kind\n"
            "a,2.0,280,1.3,0.6,,\n"
            "b,2.0,320,0.7692307692307693,0.5,,\n")


@pytest.mark.slow
def test_a_fin_robots_plan_is_rehearsed_on_its_hull_and_fin_in_mujoco(tmp_path, capsys):
    from diffgait import calibrate, mujoco_fin, robots

    plan = tmp_path / "plan.csv"
    plan.write_text(FIN_PLAN)
    out = tmp_path / "trials.csv"
    assert main(["simulate", "--preset", "knifefish8", "--trials", str(plan), "--out", str(out), "--seconds", "3",
                 "--engine", "mujoco", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    data = trials.read(out)  # what calibrate --trials reads
    assert [t.label for t in data.trials] == ["a", "b"] and [t.m for t in data.trials] == pytest.approx([1.3, 1 / 1.3])
    assert data.quantities == ("speed", "heading_rate", "power")
    knife = robots.get_preset("knifefish8")
    gaits = calibrate.check_trials(knife, data, "fin")  # the rows read back as fin trials
    # the first row is mujoco_fin's own run of its gait (an independent call, the same numbers)
    want = mujoco_fin.simulate(knife, gaits[0], seconds=3.0, torque_limit=knife.torque_limit)
    t, row = data.trials[0], doc["rows"][0]
    assert t.value("speed") == pytest.approx(want.speed, rel=1e-5) and want.speed > 0
    assert t.value("heading_rate") == pytest.approx(want.heading_rate, rel=1e-5, abs=1e-9)
    assert t.value("power") == pytest.approx(want.power, rel=1e-5) and t.power_kind == "mechanical"
    assert row["seconds"] <= 3.0 + 1e-9 and row["converged"] == want.settled
    assert data.trials[1].value("speed") != t.value("speed")  # each row its own gait


@pytest.mark.parametrize("extra, says", [(["--frequency", "1"], "--frequency"), (["--engine", "multibody"], "mujoco"),
                                         ([], "--out")])
def test_a_plan_with_a_gait_option_or_no_out_is_refused(tmp_path, capsys, extra, says):
    plan = tmp_path / "plan.csv"
    plan.write_text(PLAN)
    argv = ["simulate", "--preset", "carangiform4", "--trials", str(plan)] + extra
    argv += [] if says == "--out" else ["--out", str(tmp_path / "t.csv")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err


def test_a_plan_is_checked_as_a_trials_file_s_gait_columns():
    with pytest.raises(ValueError, match=r"plan row 2 \(line 4\), column wavelength_mm: 'abc' is not a number"):
        design.parse_plan("# c\ntrial,frequency_hz,wavelength_mm\na,1,400\nb,1,abc\n")
    with pytest.raises(ValueError, match="1 trial row"):
        design.parse_plan("frequency_hz,wavelength_mm\n1,400\n")
    with pytest.raises(ValueError, match=r"row 2 \(line 3\): 2 cell\(s\) for the header's 3 columns"):
        design.parse_plan("frequency_hz,wavelength_mm,m\n1,400,1\n1,400\n")
    p = design.parse_plan("frequency_hz,wavelength_mm,speed_m_s\n1,400,0.1\n1.5,400,\n")
    assert p.replaced == 1 and p.header == ("frequency_hz", "wavelength_mm")
    assert all(t.measured == () for t in p.trials.trials)


def test_a_speed_against_the_gait_s_way_is_left_empty():
    plan = design.parse_plan("trial,frequency_hz,wavelength_mm,backward\nf,1,400,false\nb,1,400,true\n")
    text, warnings = design.measured_csv(plan, [(0.05, 0.0, 0.01), (0.02, 0.001, -0.003)])
    data = trials.parse(text)
    assert data.trials[0].value("speed") == 0.05 and data.trials[1].value("speed") is None
    assert data.trials[1].value("power") is None and data.trials[1].value("heading_rate") == 0.001
    assert len(warnings) == 2 and "backward gait swam 0.02 m/s" in warnings[0]


def test_every_run_s_size_is_checked_before_the_first_runs():
    from diffgait import chain, mujoco_sim, multibody, robots

    preset = robots.PRESETS["carangiform4"]
    body = multibody.preset_body(preset)
    h = multibody.gait_harmonics(preset, preset.gait_params(), "paper")
    ran = []
    with pytest.raises(ValueError, match="Hz needs at least"):
        mujoco_sim.run_trials(body, [(h, 2.0), (h, 1e-7)], seconds=None, progress=lambda i, r: ran.append(i))
    assert ran == [] and isinstance(h, chain.JointHarmonics)


@pytest.mark.slow
def test_the_whole_loop_suggest_rehearse_calibrate_suggest(tmp_path, capsys):
    """A first design for the serial robot, swum in MuJoCo, calibrated, then the next trials; the
    calibration lowers the error of the model's speeds on those next gaits (held out: the fit
    never saw them), swum in MuJoCo too."""
    import numpy as np

    from diffgait import calibrate, multibody, robots

    plan, measured, robot, nxt, held = (tmp_path / n for n in ("plan.csv", "trials.csv", "cal.toml", "next.csv",
                                                               "held.csv"))
    assert main(["suggest", "--preset", "carangiform4", "--n", "6", "--out", str(plan)]) == 0
    assert main(["simulate", "--preset", "carangiform4", "--trials", str(plan), "--out", str(measured)]) == 0
    assert main(["calibrate", "--preset", "carangiform4", "--trials", str(measured), "--out", str(robot)]) == 0
    capsys.readouterr()
    assert main(["suggest", "--robot", str(robot), "--n", "4", "--out", str(nxt), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["criterion"] == "c-optimal" and len(doc["coefficients"]) == 4  # the robot file's calibration
    now, after = doc["optimum"]["interval_now"], doc["optimum"]["interval_after"]
    assert after["high_m_s"] - after["low_m_s"] < now["high_m_s"] - now["low_m_s"]
    assert len(design.read_plan(nxt).trials) == 4
    assert main(["simulate", "--preset", "carangiform4", "--trials", str(nxt), "--out", str(held)]) == 0
    data = trials.read(held)
    mujoco = np.array([t.value("speed") for t in data.trials], dtype=float)
    file_pre, cal_pre = robots.get_preset("carangiform4"), robots.load(robot)
    err = {}
    for name, pre in (("file", file_pre), ("calibrated", cal_pre)):
        u = np.array([float(multibody.swim_gait(pre, calibrate.gait_of(pre, t)).speed) for t in data.trials])
        err[name] = float(np.median(np.abs(u / mujoco - 1)))
    assert err["calibrated"] < 0.5 * err["file"], err  # the file's coefficients are several times too fast
    assert err["calibrated"] < 0.3, err


@pytest.mark.slow
def test_a_fin_robots_loop_suggest_rehearse_calibrate(tmp_path, capsys):
    """knifefish8's first design swum in MuJoCo (hull and fin's plates) and calibrated on the fin
    model, the heading rates on its hull: each trial's heading model is the one its periodic
    state's stability at the file's coefficients says."""
    from diffgait import calibrate, finbody, robots

    plan, measured, robot = (tmp_path / n for n in ("plan.csv", "trials.csv", "cal.toml"))
    assert main(["suggest", "--preset", "knifefish8", "--n", "2", "--out", str(plan)]) == 0
    assert "heading_rate_rad_s" in plan.read_text()  # a fin's plan asks for the heading rate too
    # 10 s: the 6 beats a run needs at the design's slower gait (0.63 Hz), about 12 s of a core each
    assert main(["simulate", "--preset", "knifefish8", "--engine", "mujoco", "--trials", str(plan), "--out",
                 str(measured), "--seconds", "10"]) == 0
    capsys.readouterr()
    assert main(["calibrate", "--preset", "knifefish8", "--trials", str(measured), "--params", "drag_area_mm2",
                 "--out", str(robot), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    knife = robots.get_preset("knifefish8")
    data = trials.read(measured)
    for t, row in zip(data.trials, doc["rows"]):
        res = finbody.swim_gait(knife, calibrate.gait_of(knife, t))
        assert row["heading_model"] == ("periodic" if bool(res.ok) and float(res.multiplier) < 1 else "as_swum")
        assert row["heading_rate_rad_s"]["measured"] == t.value("heading_rate")
    (area,) = doc["parameters"]
    assert area["low"] < area["value"] < area["high"]
    assert robots.load(robot).drag_area * 1e6 == pytest.approx(area["value"], rel=1e-12)


def test_a_run_too_short_for_its_gait_is_refused_before_the_first_runs():
    from diffgait import mujoco_sim, multibody, robots

    preset = robots.PRESETS["carangiform4"]
    body = multibody.preset_body(preset)
    h = multibody.gait_harmonics(preset, preset.gait_params(), "paper")
    ran = []
    with pytest.raises(ValueError, match=r"run 2 at 0.5 Hz: seconds = 4 s .* give at least 12 s"):
        mujoco_sim.run_trials(body, [(h, 2.0), (h, 0.5)], seconds=4.0, progress=lambda i, r: ran.append(i))
    assert ran == []
