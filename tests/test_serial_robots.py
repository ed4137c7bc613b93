"""Serial-bodied robots through the commands: the free-swimming model's report, MuJoCo's check,
sweeps on a chain, and the errors a chain robot file can cause."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

import diffgait as dg
from diffgait import hydro, multibody, sweep, sweep_run
from diffgait.cli import main

FISH4 = Path(__file__).resolve().parent / "fixtures" / "robots" / "fish4.toml"
KEYS = ("self_propelled_speed_m_s", "heading_rate_rad_s", "joint_torque_peak_n_m", "power_w", "cost_of_transport",
        "stride_length_body_lengths", "strouhal", "slip")


def test_evaluate_multibody_reports_every_key(capsys):
    assert main(["evaluate", "--preset", "carangiform4", "--model", "multibody", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    for key in KEYS:
        assert key in doc, key
    assert doc["self_propelled_speed_m_s"] > 0 and len(doc["joint_torque_peak_n_m"]) == 4
    assert abs(doc["heading_rate_rad_s"]) < 1e-6  # a symmetric gait swims straight
    assert doc["slip"] == pytest.approx(doc["self_propelled_speed_m_s"] / 0.4, rel=1e-6)  # U / (lambda f), 1 Hz
    assert doc["strouhal"] > 0 and doc["converged"] is True
    assert min(doc["torque_margin_n_m"]) > 0  # within the 0.6 N m stall torque
    # the default model for a chain robot with a head, widths and heights is the free-swimming one
    assert hydro.default_model(dg.get_preset("carangiform4")) == "multibody"
    assert hydro.default_model(dg.get_preset("paper-serial")) == "reactive"


@pytest.mark.slow
def test_a_mean_bend_turns_the_body_the_documented_way(capsys):
    """With the joints bent to +y on average the tail sits on the body's +y side and the body turns
    clockwise (heading rate < 0, the sign convention of the JSON: + is counter-clockwise)."""
    p = dg.get_preset("carangiform4")
    params = p.gait_params()
    h = multibody.gait_harmonics(p, params)
    bent = h._replace(mean=h.mean + 0.1)
    res = multibody.swim(multibody.preset_body(p), bent, params.frequency)
    mirror = multibody.swim(multibody.preset_body(p), h._replace(mean=h.mean - 0.1), params.frequency)
    assert float(res.heading_rate) < 0 < float(mirror.heading_rate)
    assert float(res.speed) == pytest.approx(float(mirror.speed), rel=1e-6)


@pytest.mark.slow
def test_chain_robot_without_sections_is_a_clear_error(tmp_path, capsys):
    text = FISH4.read_text().replace("widths_mm  = [40, 36, 30, 22, 12]\n", "")
    (tmp_path / "bare.toml").write_text(text)
    assert main(["evaluate", "--robot", str(tmp_path / "bare.toml"), "--model", "multibody"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the multibody model needs [chain] widths_mm" in err
    # without them the reactive model still serves the robot
    assert main(["evaluate", "--robot", str(tmp_path / "bare.toml"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["model"] == "reactive"
    # a fin robot's multibody model is its hull swimming free (diffgait.finbody): its own speed, no --speed
    assert main(["evaluate", "--preset", "knifefish8", "--model", "multibody", "--speed", "0.1"]) == 2
    assert "takes no --speed" in capsys.readouterr().err


@pytest.mark.slow
def test_sweep_on_a_chain_robot():
    space = sweep.make_space("carangiform4", ["wavelength_mm=300:800:3", "m=0.8,1.25"])
    res = sweep_run.run_sweep(space, sweep.make_objective("speed", "carangiform4"))
    speed = res.columns["objective"]
    assert speed.shape == (6,) and np.all(np.isfinite(speed)) and np.all(speed > 0)
    one = float(hydro.objective("speed", dg.get_preset("carangiform4"),
                                dg.get_preset("carangiform4").gait_params(wavelength=0.3, m=0.8, harmonics=3)))
    assert speed[0] == pytest.approx(one, rel=1e-9)
    with pytest.raises(ValueError, match="statistic of fin rays"):
        sweep.make_objective("rms_angle", "carangiform4")


def test_simulate_mujoco_writes_a_loadable_model_and_swims_forward(tmp_path, capsys):
    import mujoco

    xml = tmp_path / "c4.xml"
    assert main(["simulate", "--preset", "carangiform4", "--seconds", "10", "--mjcf", str(xml), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    model = mujoco.MjModel.from_xml_path(str(xml))
    assert model.nu == 4 and model.njnt == 3 + 4  # slide x, slide y, hinge z, then the four joints
    assert doc["engine"] == "mujoco" and doc["speed_m_s"] > 0 and math.isfinite(doc["heading_rate_rad_s"])
    assert max(doc["tracking_rms_deg"]) < 3.0  # the servos follow the table
    assert main(["simulate", "--preset", "paper-serial"]) == 2  # a chain with no widths: no body to swim
    assert "paper-serial" in capsys.readouterr().err


def test_m_and_its_mirror_turn_a_free_body_opposite_ways_at_the_same_speed():
    p = dg.get_preset("carangiform4")
    a = multibody.swim_gait(p, p.gait_params(m=1.6, harmonics=3))
    b = multibody.swim_gait(p, p.gait_params(m=1 / 1.6, harmonics=3))
    assert float(a.heading_rate) < 0 < float(b.heading_rate)
    assert float(a.heading_rate) == pytest.approx(-float(b.heading_rate), rel=1e-6)
    assert float(a.speed) == pytest.approx(float(b.speed), rel=1e-6)
