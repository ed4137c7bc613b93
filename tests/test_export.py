"""Servo export: round trips through CSV and the C header, limits, speed, quantisation, CLI."""

import csv
import dataclasses
import io
import json
import math
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from diffgait import chain as C
from diffgait import export as E
from diffgait import robots
from diffgait.cli import main

ROOT = Path(__file__).resolve().parents[1]
SERIAL = robots.get_preset("paper-serial")
MANTA = robots.get_preset("manta")


def synthetic(n=40, amp=(0.3, 1.2), f=0.5):
    """Two sinusoidal joints with known angles and exact speeds."""
    t = np.arange(n) / (n * f)
    w = 2 * np.pi * f
    a = np.stack([amp[0] * np.sin(w * t), amp[1] * np.sin(w * t + np.pi / 2)], axis=1)
    v = np.stack([amp[0] * w * np.cos(w * t), amp[1] * w * np.cos(w * t + np.pi / 2)], axis=1)
    return t, a, v


@given(st.floats(0.05, 3.0), st.floats(0.0, 180.0))
def test_quantised_commands_are_steps_near_the_angles(res, center):
    t, a, v = synthetic()
    lim = np.array([1.5, 1.5])
    tab = E.servo_table(("a", "b"), t, a, v, lim, 10.0, rate=20.0, center_deg=center, resolution_deg=res)
    np.testing.assert_allclose(tab.command_deg, tab.counts * res, atol=1e-9)
    assert np.max(np.abs(tab.command_deg - (center + np.degrees(a)))) <= res / 2 + 1e-9
    assert np.all(np.abs(tab.command_deg - center) <= np.degrees(lim) + 1e-9)
    assert tab.warnings == ()


def test_limits_clamp_with_a_warning_or_refuse():
    t, a, v = synthetic()
    lim = np.radians([30.0, 45.0])  # joint b peaks at 1.2 rad = 68.75 deg
    tab = E.servo_table(("a", "b"), t, a, v, lim, 10.0, rate=20.0, center_deg=90.0, resolution_deg=1.0)
    assert len(tab.warnings) == 1
    assert "joint b reaches 68.75 deg, 23.75 deg over its +-45.00 deg limit" in tab.warnings[0]
    assert np.max(tab.command_deg[:, 1]) == 135.0 and np.min(tab.command_deg[:, 1]) == 45.0
    np.testing.assert_allclose(tab.command_deg[:, 0], np.round(90 + np.degrees(a[:, 0])))
    with pytest.raises(ValueError, match="joint b reaches 68.75 deg, 23.75 deg over"):
        E.servo_table(("a", "b"), t, a, v, lim, 10.0, rate=20.0, limit_mode="error")
    # rounding never crosses a limit that is not a multiple of the resolution
    tab = E.servo_table(("a", "b"), t, a, v, np.radians([17.3, 40.6]), 10.0, rate=20.0, center_deg=90.0)
    assert np.max(tab.command_deg[:, 0]) == 107.0 and np.max(tab.command_deg[:, 1]) == 130.0
    # a limit narrower than the step about an off-grid centre has no command inside it: refused, not crossed
    with pytest.raises(ValueError, match="joint a: no multiple of the 1 deg resolution lies within"):
        E.servo_table(("a", "b"), t, a, v, np.radians([0.2, 40.0]), 10.0, rate=20.0, center_deg=90.5)


def test_speed_check_names_the_joint():
    t, a, v = synthetic()  # peak speeds 0.3 pi and 1.2 pi rad/s
    tab = E.servo_table(("a", "b"), t, a, v, np.array([2.0, 2.0]), 2.0, rate=20.0)
    assert len(tab.warnings) == 1 and tab.warnings[0].startswith("joint b needs 216.0 deg/s")
    r = {x["joint"]: x for x in tab.report}
    assert r["a"]["speed_ok"] and not r["b"]["speed_ok"]
    assert r["b"]["peak_speed_deg_s"] == pytest.approx(math.degrees(1.2 * math.pi), rel=1e-3)
    with pytest.raises(ValueError, match="joint b needs 216.0 deg/s"):
        E.servo_table(("a", "b"), t, a, v, np.array([2.0, 2.0]), 2.0, rate=20.0, limit_mode="error")


def test_bad_options():
    t, a, v = synthetic()
    for kw, msg in ((dict(resolution_deg=-1.0), "resolution"), (dict(center_deg=float("nan")), "centre"),
                    (dict(limit_mode="wrap"), "limits mode")):
        with pytest.raises(ValueError, match=msg):
            E.servo_table(("a", "b"), t, a, v, np.ones(2), 10.0, rate=20.0, **kw)
    tab = E.servo_table(("a", "b"), t, a, v, np.ones(2) * 2, 10.0, rate=20.0, resolution_deg=0.0)
    assert tab.counts is None
    with pytest.raises(ValueError, match="resolution > 0"):
        E.to_c_header(tab)


def test_preset_export_round_trips_csv_json_and_c_header():
    params = MANTA.gait_params()
    tab = E.preset_export(MANTA, params, rate=25.0, resolution_deg=0.5, center_deg=90.0)
    assert tab.joints == ("ray1", "ray2", "ray2_joint2", "ray3") and tab.warnings == ()
    assert tab.command_deg.shape == (50, 4)
    # the table is the library's angle table, centred and quantised
    ref = np.degrees(np.asarray(C.preset_angles(jnp.asarray(tab.time_s), MANTA, params, "paper")))
    assert np.max(np.abs(tab.command_deg - 90.0 - ref)) <= 0.25 + 1e-9
    joints, ts, cmd = E.read_csv(E.to_csv(tab))
    assert joints == list(tab.joints)
    np.testing.assert_allclose(ts, tab.time_s, atol=1e-6)
    np.testing.assert_array_equal(cmd, tab.command_deg)
    h = E.read_c_header(E.to_c_header(tab, {"preset": "manta"}))
    assert h["joints"] == list(tab.joints) and h["resolution_deg"] == 0.5 and h["center_deg"] == 90.0
    np.testing.assert_array_equal(h["counts"], tab.counts)
    np.testing.assert_array_equal(h["counts"] * h["resolution_deg"], cmd)
    assert h["sample_period_us"] == 40000 and h["sample_period_s"] == 0.04
    doc = json.loads(E.to_json(tab))
    np.testing.assert_allclose(doc["command_deg"], tab.command_deg)
    assert doc["sample_period_s"] == 0.04 and doc["limits_deg"]["ray2_joint2"] == 75.0


@pytest.mark.slow
def test_exported_speeds_are_the_time_derivative():
    params = SERIAL.gait_params()
    tab = E.preset_export(SERIAL, params, rate=50.0, angle="exact")
    f = float(params.frequency)
    t = jnp.asarray(C.cycle_times(f, 512))
    h = 1e-4
    fd = (np.asarray(C.preset_angles(t + h, SERIAL, params, "exact"))
          - np.asarray(C.preset_angles(t - h, SERIAL, params, "exact"))) / (2 * h)
    for j, r in enumerate(tab.report):
        assert r["peak_speed_deg_s"] == pytest.approx(math.degrees(np.max(np.abs(fd[:, j]))), rel=1e-6)


def test_preset_limits_are_enforced():
    tight = dataclasses.replace(SERIAL, chain=dataclasses.replace(SERIAL.chain, joint_limits=(math.radians(75), math.radians(20))))
    params = tight.gait_params()
    with pytest.raises(ValueError, match=r"joint joint2 reaches 22\.\d\d deg, 2\.\d\d deg over its \+-20\.00 deg limit"):
        E.preset_export(tight, params, limit_mode="error")
    tab = E.preset_export(tight, params)
    assert "joint2" in tab.warnings[0] and "clamped" in tab.warnings[0]
    assert np.max(np.abs(tab.command_deg[:, 1] - 90.0)) == 20.0


@pytest.mark.slow
def test_cli_export_files_and_check(tmp_path, capsys):
    out = tmp_path / "gait.h"
    assert main(["export", "--preset", "paper-serial", "--rate", "10", "--out", str(out)]) == 0
    h = E.read_c_header(out.read_text())
    assert h["joints"] == ["joint1", "joint2"] and h["counts"].shape == (36, 2) and h["sample_period_us"] == 100000
    out_csv = tmp_path / "gait.csv"
    assert main(["export", "--preset", "paper-serial", "--rate", "10", "--center-deg", "0", "--out", str(out_csv)]) == 0
    _, _, cmd = E.read_csv(out_csv.read_text())
    np.testing.assert_array_equal(cmd + 90.0, h["counts"])
    assert main(["export", "--preset", "manta", "--check"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["joint", "peak_deg", "limit_deg", "peak_deg_s", "limit_deg_s", "status"]
    assert [ln.split()[0] for ln in lines[1:]] == ["ray1", "ray2", "ray2_joint2", "ray3"]
    assert all(ln.split()[-1] == "ok" for ln in lines[1:])
    # at 3 Hz the manta's middle ray is too fast for a 0.2 s / 60 deg servo
    assert main(["export", "--preset", "manta", "--frequency", "3", "--check"]) == 1
    assert "SPEED OVER" in capsys.readouterr().out
    assert main(["export", "--preset", "manta", "--frequency", "3", "--limits", "error"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("diffgait: error: joint ray2 needs") and err.count("\n") == 1
    assert main(["export", "--preset", "manta", "--frequency", "3", "--rate", "60"]) == 0
    cap = capsys.readouterr()
    assert "diffgait: warning: joint ray2_joint2 needs" in cap.err
    assert main(["export", "--preset", "paper-serial", "--format", "c-header", "--resolution-deg", "0"]) == 2
    assert "resolution > 0" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_gait_serial_presets(capsys):
    assert main(["gait", "--preset", "manta", "--rate", "8", "--angle", "exact"]) == 0
    rows = list(csv.reader(io.StringIO(capsys.readouterr().out)))
    assert rows[0] == ["time_s", "ray1_deg", "ray2_deg", "ray2_joint2_deg", "ray3_deg"]
    table = np.array(rows[1:], float)
    ref = np.degrees(np.asarray(C.preset_angles(jnp.asarray(table[:, 0]), MANTA, MANTA.gait_params(), "exact")))
    np.testing.assert_allclose(table[:, 1:], ref, atol=1e-6)
    assert main(["gait", "--preset", "paper-serial", "--rate", "5", "--format", "json", "--backward"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["link_lengths_mm"] == [170.0, 120.0] and doc["angles_are"] == "relative"
    assert doc["joints"] == ["joint1", "joint2"] and len(doc["angles_deg"]) == 18
    assert doc["params"]["direction"] == "backward"


@pytest.mark.slow
def test_subprocess_export_check():
    r = subprocess.run([sys.executable, "-m", "diffgait", "export", "--preset", "paper-serial", "--check"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[1].split()[:2] == ["joint1", "9.57"]
