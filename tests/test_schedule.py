"""Gait schedules: continuous angles and speeds across every switch, each segment's own gait
once its transition is over, every servo limit checked, bad plans refused naming the segment."""

from pathlib import Path

import numpy as np
import pytest

import diffgait as dg
from diffgait import export, gaits, schedule
from diffgait.cli import main

FISH4 = Path(__file__).resolve().parent / "fixtures" / "robots" / "fish4.toml"

PLAN = """robot = "{robot}"
transition_s = 1.0
rate_hz = {rate}
[[segment]]
duration_s = 4
frequency_hz = 1.0
[[segment]]
duration_s = 3
m = 1.8
[[segment]]
duration_s = 3
backward = true
frequency_hz = 0.7
"""


def _plan(tmp_path, robot="knifefish8", rate=400, text=None):
    path = tmp_path / "plan.toml"
    path.write_text(text if text is not None else PLAN.format(robot=robot, rate=rate))
    return schedule.load_plan(path)


@pytest.mark.parametrize("robot", ["knifefish8", "manta", str(FISH4)], ids=["rays", "manta", "chain"])
def test_table_is_continuous_in_angle_and_speed_and_within_limits(robot, tmp_path):
    text = PLAN.format(robot=robot, rate=400)
    if robot == str(FISH4):  # its tail joint would outrun the servos at m = 1.8 and 1 Hz
        text = text.replace("m = 1.8", "m = 1.3\nfrequency_hz = 0.8")
    plan = _plan(tmp_path, text=text)
    tab = schedule.play(plan)
    dt = 1 / plan.rate
    # the speed is the angle's derivative (central differences at 400 Hz), everywhere, transitions included
    num = (tab.angles[2:] - tab.angles[:-2]) / (2 * dt)
    scale = np.max(np.abs(tab.speeds))
    assert np.max(np.abs(num - tab.speeds[1:-1])) < 0.02 * scale
    # no jump: a sample's step never exceeds what the peak speed allows, and the speed's own step stays small
    assert np.max(np.abs(np.diff(tab.angles, axis=0))) <= 1.05 * scale * dt
    assert np.max(np.abs(np.diff(tab.speeds, axis=0))) < 0.1 * scale
    from diffgait import chain

    assert np.all(np.abs(tab.angles) <= np.asarray(chain.preset_joint_limits(plan.preset)) + 1e-12)
    assert np.all(np.abs(tab.speeds) <= plan.preset.speed_limit * (1 + 1e-9))
    # from rest and to rest
    assert np.max(np.abs(tab.angles[0])) < 1e-12 and np.max(np.abs(tab.angles[-1])) < 1e-3


def test_each_segment_plays_its_own_gait_after_its_transition(tmp_path):
    plan = _plan(tmp_path)
    tab = schedule.play(plan)
    p = plan.preset
    sel = (tab.time_s >= 1.0) & (tab.time_s < 4.0)  # segment 1 after the start from rest, f = 1 Hz from t = 0
    ref = np.asarray(gaits.ray_angles(tab.time_s[sel], p.rays(), p.gait_params(frequency=1.0)))
    np.testing.assert_allclose(tab.angles[sel], ref, atol=1e-9)
    # segment 2 (m = 1.8) after its transition: the m = 1.8 gait at the accumulated phase
    sel = (tab.time_s >= 5.0) & (tab.time_s < 7.0)
    shift = tab.phase[sel][0] / (2 * np.pi) - tab.time_s[sel][0]  # phase offset in periods (f = 1 Hz)
    ref = np.asarray(gaits.ray_angles(tab.time_s[sel] + shift, p.rays(), p.gait_params(m=1.8, harmonics=3)))
    np.testing.assert_allclose(tab.angles[sel], ref, atol=1e-6)
    # the phase is continuous and increasing: 2 pi int f
    assert np.all(np.diff(tab.phase) > 0) and np.max(np.diff(tab.phase)) < 2 * np.pi * 1.0 / plan.rate * 1.001


def test_a_plan_over_a_limit_is_refused_naming_the_segment(tmp_path):
    text = PLAN.format(robot="knifefish8", rate=50).replace("frequency_hz = 0.7", "frequency_hz = 3.0")
    with pytest.raises(ValueError, match=r"^segment 3: joint ray\d turns at .* deg/s, over the servos' 300 deg/s"):
        schedule.play(_plan(tmp_path, text=text))


def test_a_segment_over_the_servo_speed_is_blamed_not_its_transition(tmp_path):
    """A segment whose own gait outruns the servos is named (a longer transition cannot help), not
    the transition into it, however long; a transition is named when the gaits on its ends pass."""
    text = ('robot = "knifefish8"\ntransition_s = 2.5\n[[segment]]\nduration_s = 6\n'
            '[[segment]]\nduration_s = 6\nname = "turn"\nfrequency_hz = 2.5\n')
    with pytest.raises(ValueError) as e:
        schedule.play(_plan(tmp_path, text=text))
    msg = str(e.value)
    assert msg.startswith("turn: joint ray") and "transition" not in msg.split(";")[0], msg
    assert "a longer transition_s cannot help" in msg
    # from rest to the full gait in 50 ms: the gaits pass, the start does not
    fast = text.replace("frequency_hz = 2.5", "").replace("transition_s = 2.5", "transition_s = 0.05\nrate_hz = 1000")
    with pytest.raises(ValueError, match=r"^the transition into segment 1: joint ray\d turns at "):
        schedule.play(_plan(tmp_path, text=fast))


@pytest.mark.parametrize("bad,message", [
    ("duration_s = -3", r"segment 2: duration_s = -3 must be a number in \(0"),
    ("colour = 2", r"segment 2: unknown gait key 'colour'; known: duration_s, frequency_hz"),
    ("m = 7.0", r"segment 2: shape parameter m = 7"),
    ("nodal_point_mm = 900", r"segment 2: nodal point 900 mm is off the fin"),
    ("duration_s = 0.5", r"segment 2 lasts 0.5 s, shorter than its transition"),
])
def test_bad_plans_are_one_line_and_exit_2(bad, message, tmp_path, capsys):
    key = bad.split(" = ")[0]
    lines = PLAN.format(robot="knifefish8", rate=50).splitlines()
    i = lines.index("m = 1.8")
    if key == "duration_s":
        lines[i - 1] = bad
    else:
        lines[i] = bad
    path = tmp_path / "plan.toml"
    path.write_text("\n".join(lines) + "\n")
    assert main(["schedule", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    import re

    assert re.search(message, err), err


def test_schedule_command_writes_every_format(tmp_path, capsys):
    path = tmp_path / "plan.toml"
    path.write_text(PLAN.format(robot="paper-serial", rate=50).replace("m = 1.8", "m = 1.8\nharmonics = 3"))
    assert main(["schedule", str(path), "--out", str(tmp_path / "s.h"), "--figure", str(tmp_path / "s.png")]) == 0
    header = export.read_c_header((tmp_path / "s.h").read_text())
    assert header["counts"].shape == (500, 2) and "once" in (tmp_path / "s.h").read_text()
    assert (tmp_path / "s.png").stat().st_size > 10_000
    assert main(["schedule", str(path), "--out", str(tmp_path / "s.csv")]) == 0
    rows = (tmp_path / "s.csv").read_text().splitlines()
    assert rows[0] == "time_s,joint1_cmd_deg,joint2_cmd_deg" and len(rows) == 501
    assert dg.get_preset("paper-serial").chain is not None
