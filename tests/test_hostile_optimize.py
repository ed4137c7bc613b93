"""Hostile input to optimize and sweep: absurd targets, sizes and frequencies refused up front,
options that would be ignored, NaN and round-off results, a full disk, an early Ctrl-C."""

import errno
import json
import math
import os
from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np
import pytest

import diffgait as dg
from diffgait import _budget, _io, manoeuvre, optimize, optimize_job, sweep, sweep_run

import _cli

KF = dg.get_preset("knifefish8")


_run, _one_line = _cli.run, _cli.one_line


@pytest.mark.parametrize("argv,message", [
    (["optimize", "--objective", "force", "--target-lateral", "1e300", "--steps", "5", "--starts", "1"],
     "target lateral force 1e+300 N is beyond anything robot 'knifefish8' can push"),
    (["optimize", "--objective", "turn", "--required-thrust", "1e6"], "required thrust 1e+06 N is beyond anything"),
    (["sweep", "--preset", "knifefish8", "--grid", "m=0.5:2:3", "--objective", "force", "--target-thrust", "1e300"],
     "target thrust force 1e+300 N is beyond anything robot 'knifefish8' can push"),
    (["sweep", "--preset", "knifefish8", "--grid", "frequency_hz=1e6:1e7:3"],
     "frequency_hz 1e+07 Hz is beyond what robot 'knifefish8' can play"),
])
def test_absurd_targets_and_frequencies_are_refused_up_front(capsys, tmp_path, argv, message):
    if argv[0] == "sweep":
        argv = argv + ["--out", str(tmp_path / "s.npz")]
    code, out, err = _run(capsys, *argv)
    _one_line(code, err, message)
    assert list(tmp_path.iterdir()) == []


def test_the_force_ceiling_is_far_above_the_strongest_gait_and_a_fin_force_below_it_passes():
    # the most the servos allow: every ray at its reach margin, at the top of the frequency range
    params = KF.gait_params(frequency=KF.frequency_range[1], envelope=dg.ControlPointEnvelope(
        jnp.asarray(0.9 * np.asarray(KF.ray_lengths)), KF.ray_positions))
    perf = manoeuvre.loads(KF, params, 0.0)
    strongest = max(abs(float(perf.thrust)), abs(float(perf.lateral)), abs(float(perf.vertical)))
    ceiling = manoeuvre.force_ceiling(KF, 0.0)
    assert strongest > 0 and ceiling > 10 * strongest and math.isfinite(ceiling)
    manoeuvre.check_target(manoeuvre.Manoeuvre("hover", vertical=10 * strongest), KF)  # large, but passes
    with pytest.raises(ValueError, match="beyond anything robot"):
        manoeuvre.check_target(manoeuvre.Manoeuvre("hover", vertical=1.01 * ceiling), KF)


def test_a_grid_too_large_for_the_memory_is_refused_before_anything_is_built(monkeypatch):
    monkeypatch.setattr(_budget, "available_memory", lambda: 24 << 30)  # a 24 GB workstation
    with pytest.raises(ValueError, match=r"100,000,000 values need about .*at most about"):
        sweep.parse_axis("m=0.5:2:100000000")
    with pytest.raises(ValueError, match=r"the sweep: 100,000,000 points need about"):
        sweep.make_space(KF, ["m=0.5:2:10000", "wavelength_mm=200:300:10000"])
    sweep.parse_axis("m=0.5:2:1000")  # a real grid still passes


@pytest.mark.parametrize("argv,message", [
    (["optimize", "--objective", "speed", "--target-thrust", "1"], "--objective speed does not use --target-thrust"),
    (["optimize", "--objective", "speed", "--turn", "left"], "--objective speed does not use --turn"),
    (["optimize", "--speed", "0.2"], "--objective speed does not use --speed"),
    (["optimize", "--objective", "force", "--target-thrust", "0.01", "--required-thrust", "1"],
     "--objective force does not use --required-thrust"),
    (["optimize", "--objective", "hover", "--target-vertical", "0.01", "--target-lateral", "0"],
     "--objective hover does not use --target-lateral"),
    (["sweep", "--preset", "knifefish8", "--grid", "m=1,2", "--objective", "speed", "--turn", "right"],
     "--objective speed does not use --turn"),
    (["sweep", "--preset", "knifefish8", "--grid", "m=1,2", "--objective", "efficiency", "--target-vertical", "1"],
     "--objective efficiency does not use --target-vertical"),
    (["sweep", "--preset", "knifefish8", "--grid", "m=1,2", "--objective", "thrust", "--speed", "0.2"],
     "--objective thrust does not use --speed in a sweep"),
])
def test_options_the_objective_would_ignore_are_refused_naming_both(capsys, argv, message):
    code, out, err = _run(capsys, *argv)
    _one_line(code, err, message)


def test_a_config_file_option_the_objective_ignores_is_refused(tmp_path, capsys):
    cfg = tmp_path / "job.toml"
    cfg.write_text('objective = "efficiency"\ntarget_vertical_n = 0.1\n')
    code, out, err = _run(capsys, "optimize", "--config", str(cfg))
    _one_line(code, err, "objective = 'efficiency' does not use target_vertical_n")


def test_optimize_takes_a_nodal_point_fixed_or_as_the_start_of_a_tuned_one(capsys):
    from diffgait.cli import build_parser
    from diffgait.cli.optimize import config_of

    args = build_parser().parse_args(["optimize", "--nodal-point-mm", "140"])
    assert config_of(args).nodal_point_mm == 140.0
    code, out, err = _run(capsys, "optimize", "--nodal-point-mm", "900", "--steps", "1")
    _one_line(code, err, "nodal point 900 mm is off the fin")
    fixed = optimize.GaitSpace.from_preset(KF, nodal_fixed=0.14)
    raw = fixed.from_gait(KF.gait_params(nodal_point=0.14))
    assert raw.nodal.shape == (0,) and float(fixed.to_gait(raw).nodal_point) == pytest.approx(0.14)
    tuned = optimize.GaitSpace.from_preset(KF, nodal_point=True, nodal_fixed=0.14)
    raw = tuned.from_gait(KF.gait_params(nodal_point=0.2))
    assert tuned.nodal_fixed is None and float(tuned.to_gait(raw).nodal_point) == pytest.approx(0.2, abs=1e-6)


def test_a_turn_s_asks_are_checked_on_the_gait_not_assumed():
    base = KF.gait_params()
    ok, got = manoeuvre.reached(manoeuvre.Manoeuvre("turn", required_thrust=100.0), KF, base)
    assert not ok
    req = {r["what"]: r for r in got["requirements"]}
    assert req["thrust"]["value"] == got["thrust_N"] and req["thrust"]["required"] == 100.0
    assert not req["thrust"]["met"]
    assert not req["yaw moment to the left"]["met"]  # the straight gait's moment is round-off, not a turn
    taper = dg.ControlPointEnvelope(jnp.asarray(np.linspace(0.02, 0.05, 8)), KF.ray_positions)
    skewed = KF.gait_params(m=1.6, harmonics=3, envelope=taper)  # the side force off the reference: a moment
    _, g = manoeuvre.reached(manoeuvre.Manoeuvre("turn"), KF, skewed)
    _, g_right = manoeuvre.reached(manoeuvre.Manoeuvre("turn", turn="right"), KF, skewed)
    left, right = g["requirements"][1], g_right["requirements"][1]
    assert abs(g["yaw_moment_N_m"]) > 1e-6 and left["met"] != right["met"]  # a real moment turns one way only
    assert left["value"] == -right["value"] == g["yaw_moment_N_m"]


def test_the_share_of_m_is_only_a_fraction_where_it_means_one():
    share = optimize_job._share_of_m
    assert share(2.0, 1.0, 1.0, False) == (0.5, None)
    assert share(1e-9, -3.7e-8, 1.0, False)[0] is None  # the "3733 %" of a manoeuvre of about zero
    assert share(1.0, -0.5, 1.0, False)[0] is None and share(1.0, 2.0, 1.0, False)[0] is None
    assert "minimise" in share(-0.1, -0.2, 1.0, True)[1]


def test_a_sweep_whose_objective_is_nan_everywhere_is_an_error_and_writes_nothing(tmp_path):
    space = sweep.make_space(KF, ["m=0.8,1.2"])
    out = tmp_path / "s.npz"
    with pytest.raises(ValueError, match="gave no number .* at every one of the 2 points: nothing was written"):
        sweep_run.run_sweep(space, lambda p: jnp.nan * p.m, out=out, batch=4)
    assert list(tmp_path.iterdir()) == []
    res = sweep_run.run_sweep(space, lambda p: jnp.where(p.m > 1, jnp.nan, p.m), out=out, batch=4)
    rows = (tmp_path / "s.csv").read_text().splitlines()
    assert rows[2].endswith(",") and "nan" not in rows[2]  # no number: a blank cell, not "nan"
    summary = sweep_run.objective_summary(res)
    assert summary["n_missing"] == 1 and summary["low"] == summary["high"] == pytest.approx(0.8)


def test_a_round_off_spread_is_said_not_ranked(tmp_path, capsys):
    cols = {"index": np.arange(3), "objective": np.array([1e-19, -2e-19, 3e-19])}
    res = sweep_run.SweepResult(cols, {})
    assert sweep_run.objective_summary(res, scale=0.03)["flat"]  # a turn's 1e-19 N m against 0.03 N m
    assert not sweep_run.objective_summary(sweep_run.SweepResult({"objective": np.array([1.0, 1.1])}, {}))["flat"]
    # the RMS ray angle does not depend on the wavelength: the ranking would order round-off
    code, out, err = _run(capsys, "sweep", "--preset", "knifefish8", "--grid", "wavelength_mm=200,300,400",
                          "--objective", "rms_angle", "--out", str(tmp_path / "s.npz"))
    assert code == 0 and "does not vary beyond round-off" in out and "\nrank " not in out


def test_a_sweep_flags_the_points_that_outrun_the_servos(tmp_path, capsys):
    code, out, err = _run(capsys, "sweep", "--preset", "knifefish8", "--grid", "frequency_hz=1,40",
                          "--objective", "servo_margin", "--out", str(tmp_path / "s.npz"))
    assert code == 0
    rows = {line.split()[1]: line.split()[-1] for line in out.splitlines() if line.startswith("   ")}  # rank lines
    assert rows == {"40": "OVER", "1": "ok"}
    assert "1 of the 2 best points outrun the servos' 300 deg/s" in err


def test_a_chain_sweeps_its_turn_as_its_heading_rate(monkeypatch):
    from diffgait import multibody

    c4 = dg.get_preset("carangiform4")
    swim = SimpleNamespace(speed=jnp.asarray(0.15), power=jnp.asarray(0.2), heading_rate=jnp.asarray(0.3))
    monkeypatch.setattr(multibody, "swim_gait", lambda preset, params, *a, **k: swim)  # no simulation compiled
    sweep._cached_objective.cache_clear()
    try:
        obj = sweep.make_objective("turn", c4)
        assert obj.unit == "rad/s" and obj.scale == pytest.approx(0.15 / c4.body_length)
        assert float(obj(c4.gait_params())) == pytest.approx(0.3)  # the speed is held: no penalty
        with pytest.raises(ValueError, match="swims free .* sweep turn instead"):
            sweep.make_objective("hover", c4, manoeuvre.Manoeuvre("hover", vertical=0.1))
    finally:
        sweep._cached_objective.cache_clear()


def test_a_full_disk_leaves_no_output_folder_behind(tmp_path, monkeypatch):
    job = {"json": {"config": {"angle": "paper"}, "x": 1.0}, "preset": KF, "final": KF.gait_params()}
    real = _io.atomic_write_bytes
    calls = []

    def full(path, data):
        calls.append(path)
        if len(calls) == 2:  # the second file finds the disk full
            raise OSError(errno.ENOSPC, f"cannot write {path}: No space left on device")
        real(path, data)

    monkeypatch.setattr(_io, "atomic_write_bytes", full)
    out = tmp_path / "new" / "run"
    with pytest.raises(OSError, match="No space left"):
        optimize_job.write_outputs(job, out)
    assert list(tmp_path.iterdir()) == []  # neither run/ nor the new/ above it, nor a hidden stage
    old = tmp_path / "old"
    old.mkdir()
    (old / "result.json").write_text("{}\n")
    calls.clear()
    with pytest.raises(OSError):
        optimize_job.write_outputs(job, old)
    assert sorted(os.listdir(tmp_path)) == ["old"] and os.listdir(old) == ["result.json"]
    assert json.loads((old / "result.json").read_text()) == {}  # the earlier result is kept whole


def test_ctrl_c_before_the_first_checkpoint_does_not_offer_a_resume(tmp_path):
    from diffgait.cli import _resume_hint

    args = SimpleNamespace(command="optimize", checkpoint=str(tmp_path / "ck"))
    hint = _resume_hint(args, ["optimize", "--checkpoint", str(tmp_path / "ck")])
    assert "--resume" not in hint and "nothing was saved" in hint
    assert not optimize_job.checkpoint_exists(tmp_path / "ck")
    (tmp_path / "ck").mkdir()
    (tmp_path / "ck" / optimize.CHECKPOINT_NAME).write_bytes(b"x")
    assert optimize_job.checkpoint_exists(tmp_path / "ck")
    assert "--resume" in _resume_hint(args, ["optimize", "--checkpoint", str(tmp_path / "ck")])
