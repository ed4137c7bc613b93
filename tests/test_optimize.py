"""Gait optimisation: bijections, soft harmonic count, recovery of a known optimum, seeds,
kill-and-resume, constraints, the analytic baseline, and the ``diffgait optimize`` command."""

import json
import math
import os
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import diffgait as dg
from diffgait import cli, losses, optimize, optimize_job, waves

PRESET = dg.get_preset("knifefish8")
SPACE = optimize.GaitSpace.from_preset(PRESET, waveform="nonharmonic", harmonics=3)
GATED = optimize.GaitSpace.from_preset(PRESET, waveform="gated", harmonics=5)
TRUE = dg.GaitParams(envelope=waves.ControlPointEnvelope(jnp.asarray(np.linspace(0.02, 0.05, 8)), SPACE.positions),
                     wavelength=jnp.asarray(0.35), frequency=jnp.asarray(1.2), m=jnp.asarray(1.5), harmonics=3)
TIMES = np.arange(0, 2.0, 1 / 25)
FIT = optimize.Problem(SPACE, fit=optimize.FitTerm(jnp.asarray(TIMES), dg.ray_angles(TIMES, SPACE.rays(), TRUE)))
START = SPACE.from_gait(PRESET.gait_params())


# ---- parametrisations ---------------------------------------------------------------------


@given(st.floats(-1e6, 1e6))
def test_bounded_maps_every_real_into_the_range_with_finite_gradients(u):
    for lo, hi in (dg.M_RANGE, PRESET.frequency_range, PRESET.wavelength_bounds):
        v = float(optimize.bounded(jnp.asarray(u), lo, hi))
        assert lo <= v <= hi
        g = float(jax.grad(lambda x: optimize.bounded(x, lo, hi))(jnp.asarray(u)))
        assert math.isfinite(g) and g >= 0


@given(st.floats(-8, 8))
def test_m_bijection_is_symmetric_in_log_m_and_invertible(u):
    m = float(optimize.bounded(jnp.asarray(u), *dg.M_RANGE))
    m_mirror = float(optimize.bounded(jnp.asarray(-u), *dg.M_RANGE))
    assert m * m_mirror == pytest.approx(1.0, rel=1e-12)
    assert float(optimize.unbounded(m, *dg.M_RANGE)) == pytest.approx(u, abs=1e-6)


def test_gates_are_nested_reach_zero_and_one_and_give_a_soft_count():
    raw = GATED.from_gait(PRESET.gait_params())
    for v, want in ((np.array([9.0, 9.0, 9.0, 9.0]), [1, 1, 1, 1, 1]), (np.array([9.0, -9.0, 9.0, 9.0]), [1, 1, 0, 0, 0]),
                    (np.array([-9.0, 9.0, 9.0, 9.0]), [1, 0, 0, 0, 0])):
        g = np.asarray(GATED.gates(optimize.RawParams(raw.envelope, raw.wavelength, raw.frequency, raw.m, jnp.asarray(v))))
        np.testing.assert_array_equal(g, want)
    g = np.asarray(GATED.gates(raw))  # from_gait: each factor 0.75
    np.testing.assert_allclose(g, 0.75 ** np.arange(5), rtol=1e-12)
    assert float(GATED.soft_count(raw)) == pytest.approx(np.sum(0.75 ** np.arange(5)), rel=1e-12)


def test_gated_series_with_open_gates_is_the_eq11_gait_and_rounding_keeps_a_prefix():
    raw = GATED.from_gait(TRUE)
    t = jnp.asarray(np.linspace(0, 1, 13))
    opened = optimize.RawParams(raw.envelope, raw.wavelength, raw.frequency, raw.m, jnp.full((4,), 20.0))
    gated = GATED.to_gait(opened)
    plain = dg.GaitParams(envelope=gated.envelope, wavelength=gated.wavelength, frequency=gated.frequency,
                          m=gated.m, harmonics=5)
    np.testing.assert_allclose(dg.ray_angles(t, GATED.rays(), gated), dg.ray_angles(t, GATED.rays(), plain), atol=1e-15)
    two = optimize.RawParams(raw.envelope, raw.wavelength, raw.frequency, raw.m, jnp.asarray([20.0, -20.0, 20.0, 20.0]))
    r = optimize.rounded_gait(GATED, two)
    assert isinstance(r, dg.GaitParams) and not isinstance(r, optimize.GatedGaitParams) and r.harmonics == 2
    np.testing.assert_allclose(dg.ray_angles(t, GATED.rays(), GATED.to_gait(two)), dg.ray_angles(t, GATED.rays(), r),
                               atol=1e-15)


def test_from_gait_round_trips_and_stays_inside_the_reach_margin():
    back = SPACE.to_gait(SPACE.from_gait(TRUE))
    for name in ("wavelength", "frequency", "m"):
        assert float(getattr(back, name)) == pytest.approx(float(getattr(TRUE, name)), rel=1e-9)
    np.testing.assert_allclose(back.envelope(SPACE.rays().positions), TRUE.envelope(SPACE.rays().positions), rtol=1e-9)
    huge = SPACE.to_gait(optimize.RawParams(jnp.full((8,), 1e6), jnp.asarray(0.0), jnp.asarray(0.0), jnp.asarray(0.0),
                                            jnp.zeros((0,))))
    np.testing.assert_array_less(huge.envelope(SPACE.rays().positions), 0.9 * np.asarray(SPACE.lengths) + 1e-15)


# ---- the optimiser on a known optimum -----------------------------------------------------


@pytest.mark.slow
def test_recovers_known_parameters_from_a_fit_to_their_wave():
    res = optimize.optimise(FIT, START, steps=400, starts=4, seed=0, learning_rate=0.05, chunk=100)
    p = res.params
    assert res.loss < 1e-12
    assert float(p.m) == pytest.approx(1.5, rel=1e-6)
    assert float(p.frequency) == pytest.approx(1.2, rel=1e-6)
    assert float(p.wavelength) == pytest.approx(0.35, rel=1e-6)
    np.testing.assert_allclose(p.envelope.values, TRUE.envelope.values, rtol=1e-6)
    assert res.history["loss"].shape == (400, 4) and res.steps == 400
    # the recorded loss of the best start ends at the optimum
    assert np.min(res.history["loss"][-1]) < 1e-12


@pytest.mark.slow
def test_m_stays_inside_m_range_at_every_step_even_with_a_wild_step_size():
    res = optimize.optimise(FIT, START, steps=100, starts=4, seed=3, optimizer="sgd", learning_rate=50.0, chunk=100)
    m = res.history["m"]
    assert m.shape == (100, 4) and np.all(np.isfinite(m))
    assert np.all((m >= dg.M_RANGE[0]) & (m <= dg.M_RANGE[1]))
    assert np.ptp(m) > 0.5  # the wild steps do roam across the range


@pytest.mark.slow
def test_same_seed_same_result_and_kill_after_k_steps_then_resume_is_the_uninterrupted_run(tmp_path):
    kw = dict(steps=60, starts=3, seed=7, learning_rate=0.05, chunk=20)
    full = optimize.optimise(FIT, START, **kw)
    again = optimize.optimise(FIT, START, **kw)
    for a, b in zip(jax.tree_util.tree_leaves(full.state), jax.tree_util.tree_leaves(again.state)):
        np.testing.assert_array_equal(a, b)
    other = optimize.optimise(FIT, START, **{**kw, "seed": 8})
    assert not np.array_equal(other.history["loss"][0], full.history["loss"][0])

    ck = tmp_path / "ck"
    part = optimize.optimise(FIT, START, **kw, checkpoint=ck, stop_after=20)
    assert part.steps == 20 and (ck / optimize.CHECKPOINT_NAME).exists()
    with pytest.raises(ValueError, match="already holds a checkpoint"):
        optimize.optimise(FIT, START, **kw, checkpoint=ck)
    with pytest.raises(ValueError, match="seed = 7, this run has seed = 8"):
        optimize.optimise(FIT, START, **{**kw, "seed": 8}, checkpoint=ck, resume=True)
    resumed = optimize.optimise(FIT, START, **kw, checkpoint=ck, resume=True)
    assert resumed.steps == 60
    for a, b in zip(jax.tree_util.tree_leaves(full.state), jax.tree_util.tree_leaves(resumed.state)):
        np.testing.assert_array_equal(a, b)
    for k in full.history:
        np.testing.assert_array_equal(full.history[k], resumed.history[k])


@pytest.mark.slow
def test_a_failed_checkpoint_write_leaves_the_previous_one_whole(tmp_path, monkeypatch):
    ck = tmp_path / "ck"
    kw = dict(steps=60, starts=3, seed=7, learning_rate=0.05, chunk=20, checkpoint=ck)
    optimize.optimise(FIT, START, **kw, stop_after=20)
    before = (ck / optimize.CHECKPOINT_NAME).read_bytes()

    def broken(fd):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", broken)
    with pytest.raises(OSError, match="disk full"):
        optimize.optimise(FIT, START, **kw, resume=True, stop_after=40)
    monkeypatch.undo()
    assert (ck / optimize.CHECKPOINT_NAME).read_bytes() == before
    assert sorted(p.name for p in ck.iterdir()) == [optimize.CHECKPOINT_NAME]  # no temporary left behind
    assert optimize.optimise(FIT, START, **kw, resume=True).steps == 60


def test_foreign_corrupt_and_other_version_checkpoints_are_refused(tmp_path):
    ck = tmp_path / "ck"
    ck.mkdir()
    path = ck / optimize.CHECKPOINT_NAME
    path.write_bytes(b"not an npz")
    kw = dict(steps=20, starts=3, seed=7, learning_rate=0.05, chunk=20, checkpoint=ck, resume=True)
    with pytest.raises(ValueError, match="not a readable diffgait checkpoint"):
        optimize.optimise(FIT, START, **kw)
    optimize.optimise(FIT, START, **{**kw, "resume": False, "checkpoint": tmp_path / "good"}, stop_after=20)
    with np.load(tmp_path / "good" / optimize.CHECKPOINT_NAME) as z:
        data = {k: z[k] for k in z.files}
    meta = json.loads(str(data["meta"]))
    meta["version"] = 99
    data["meta"] = np.asarray(json.dumps(meta))
    np.savez(path, **data)
    with pytest.raises(ValueError, match="checkpoint version 99"):
        optimize.optimise(FIT, START, **kw)
    with pytest.raises(ValueError, match="no checkpoint to resume"):
        optimize.optimise(FIT, START, **{**kw, "checkpoint": tmp_path / "empty"})


def test_bad_optimiser_names_and_settings_are_clear_errors():
    with pytest.raises(ValueError, match="unknown optimiser 'adamm'; known: adam"):
        optimize.make_optimizer("adamm")
    with pytest.raises(ValueError, match="learning rate -1"):
        optimize.make_optimizer("adam", -1.0)
    with pytest.raises(ValueError, match="waveform 'square'"):
        optimize.GaitSpace.from_preset(PRESET, waveform="square")
    with pytest.raises(ValueError, match="needs an objective or a waveform-fitting term"):
        optimize.Problem(SPACE)
    problem = optimize.Problem(SPACE, fit=optimize.FitTerm(jnp.zeros(2), jnp.ones((2, 8))))
    with pytest.raises(ValueError, match=r"seed = 18446744073709551616 must be a whole number in"):
        optimize.init(problem, optimize.make_optimizer(), SPACE.from_gait(PRESET.gait_params()), seed=2**64)


@pytest.mark.slow
def test_projection_meets_every_limit_exactly_scaled():
    # a gait far over the limits: after projection every margin is >= 0 and the binding one ~ 0
    limits = losses.ServoLimits(angle=(math.radians(20),) * 8, speed=2.0)
    loud = dg.GaitParams(envelope=waves.ControlPointEnvelope(jnp.full((8,), 0.06), SPACE.positions),
                         wavelength=jnp.asarray(0.3), frequency=jnp.asarray(1.5), m=jnp.asarray(1.4), harmonics=3)
    for angle in ("paper", "exact"):
        p = optimize.project_to_limits(SPACE.rays(), loud, limits, angle=angle)
        mg = losses.constraint_margins(SPACE.rays(), p, limits, samples=1024, angle=angle)
        assert all(float(np.min(v)) >= 0 for v in mg.values())
        dense = losses.constraint_margins(SPACE.rays(), p, limits, samples=1 << 16, angle=angle)
        assert all(float(np.min(v)) >= 0 for v in dense.values())  # between the samples too
        binding = np.minimum(np.asarray(mg["angle"]) / limits.angle[0], np.asarray(mg["angular_velocity"]) / 2.0)
        assert float(np.max(binding)) < 1e-3 if angle == "paper" else float(np.min(binding)) < 0.05


def test_projection_bisects_a_power_budget():
    limits = losses.ServoLimits(angle=(1.2,) * 8, speed=50.0, power=1e-3)
    power = jax.jit(lambda p: jnp.sum(p.envelope(jnp.asarray(SPACE.positions)) ** 2))  # W, grows with amplitude
    loud = dg.GaitParams(envelope=waves.ControlPointEnvelope(jnp.full((8,), 0.04), SPACE.positions),
                         wavelength=jnp.asarray(0.3), frequency=jnp.asarray(1.0))
    assert float(power(loud)) > limits.power
    p = optimize.project_to_limits(SPACE.rays(), loud, limits, power_fn=power)
    assert 0.999 * limits.power <= float(power(p)) <= limits.power


class _Terminal:
    """A stand-in stderr that says it is a terminal and keeps what is written."""

    def __init__(self):
        self.text = ""

    def isatty(self):
        return True

    def write(self, s):
        self.text += s

    def flush(self):
        pass


@pytest.mark.parametrize("quiet", [False, True])
def test_progress_bar_on_a_terminal_only_and_never_when_quiet(monkeypatch, quiet):
    from diffgait import _progress

    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    with _progress.Progress("optimize", quiet=quiet) as bar:
        optimize.optimise(FIT, START, steps=40, starts=3, seed=7, learning_rate=0.05, chunk=20, progress=bar)
    assert ("diffgait optimize" in term.text and "40/40" in term.text) if not quiet else term.text == ""


@pytest.mark.slow
def test_harmonic_count_experiment_quick(tmp_path):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "experiments" / "harmonic_count.py"
    spec = importlib.util.spec_from_file_location("harmonic_count", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    doc = mod.main(["--quick", "--out", str(tmp_path)])
    assert (tmp_path / "harmonic_count.png").stat().st_size > 10_000
    saved = json.loads((tmp_path / "harmonic_count.json").read_text())
    fits = [d["fit"] for d in saved["fit"]["discrete"]]
    assert fits[1] < 0.1 * fits[0]  # the second harmonic captures the asymmetry of m = 1.8
    for s in saved["fit"]["soft"]:
        assert 1 <= s["rounded_n"] <= saved["fit"]["n_max"]
        assert s["rounded_n"] == sum(g >= 0.5 for g in s["gates"])
        assert s["rounded_n"] == s["discrete_n"] == 2  # at a cost of 1e-4 the second harmonic pays for itself
        assert s["regret_polished"] < 1e-4 * s["discrete_total"] + 1e-6  # polished, as good as the discrete best
        assert s["polished_total"] <= s["rounded_total"]
    assert doc["fit"]["soft"][0]["cost"] == 1e-4


# ---- the command and the analytic baseline ------------------------------------------------


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("opt")
    code = cli.main(["optimize", "--preset", "knifefish8", "--out", str(out), "--quiet"])
    return code, out


@pytest.mark.slow
def test_default_run_beats_the_analytic_baseline_within_every_constraint(default_run, capsys):
    code, out = default_run
    assert code == 0
    doc = json.loads((out / "result.json").read_text())
    for side in ("baseline", "optimised"):
        assert set(doc[side]["params"]) >= {"m", "harmonics", "frequency_hz", "wavelength_mm"}
        assert math.isfinite(doc[side]["objective"])
    assert doc["baseline"]["params"]["m"] is None and doc["baseline"]["params"]["harmonics"] is None
    assert doc["baseline"]["params"]["frequency_hz"] == PRESET.frequency
    assert doc["optimised"]["objective"] >= doc["baseline"]["objective"]
    assert doc["improvement"]["absolute"] == pytest.approx(doc["optimised"]["objective"] - doc["baseline"]["objective"])
    assert doc["steps"] == 200 and doc["seed"] == 0
    cons = doc["constraints"]
    assert cons["satisfied"]
    for name in ("angle_deg", "angular_velocity_deg_s", "reach_mm"):
        assert min(cons[name]["margin"]) >= 0
    np.testing.assert_allclose(cons["angle_deg"]["limit"], np.degrees(PRESET.ray_limits))
    p = doc["optimised"]["params"]
    lo, hi = PRESET.frequency_range
    assert lo <= p["frequency_hz"] <= hi and dg.M_RANGE[0] <= p["m"] <= dg.M_RANGE[1]
    lo, hi = PRESET.wavelength_bounds
    assert 1000 * lo <= p["wavelength_mm"] <= 1000 * hi
    assert p["bounds"]["wavelength_mm"] == pytest.approx([1000 * lo, 1000 * hi])
    assert set(p["at_bound"]) <= {"frequency_hz", "wavelength_mm", "m"}
    # the CSV is the optimised gait in degrees, and matches the library's table
    rows = np.loadtxt(out / "gait.csv", delimiter=",", skiprows=1)
    final = dg.GaitParams(envelope=waves.ControlPointEnvelope(jnp.asarray(np.asarray(p["envelope_at_rays_mm"]) / 1000),
                                                              SPACE.positions),
                          wavelength=jnp.asarray(p["wavelength_mm"] / 1000), frequency=jnp.asarray(p["frequency_hz"]),
                          m=jnp.asarray(p["m"]), harmonics=p["harmonics"])
    np.testing.assert_allclose(rows[:, 1:], np.degrees(dg.ray_angles(rows[:, 0], SPACE.rays(), final)), atol=1e-5)
    for png in ("loss.png", "gait.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    _steps_0_is_the_baseline_unchanged_and_says_so(capsys)  # here, beside the fixture's compiled problem


def _steps_0_is_the_baseline_unchanged_and_says_so(capsys):
    """The same job with no steps (the same compiled problem, nothing new to compile): the baseline itself."""
    assert cli.main(["optimize", "--preset", "knifefish8", "--steps", "0", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["steps"] == 0 and doc["improvement"]["absolute"] == 0.0 and doc["improvement"]["relative"] == 0.0
    assert doc["optimised"]["objective"] == doc["baseline"]["objective"]
    assert doc["optimised"]["params"]["m"] is None and doc["optimised"]["params"]["harmonics"] is None
    assert doc["objective_label"] == "maximise the self-propelled speed (m/s)"
    assert cli.main(["optimize", "--preset", "knifefish8", "--steps", "0"]) == 0
    out = capsys.readouterr().out
    assert "no steps: the result is the baseline, unchanged" in out and "%" not in out
    assert out.startswith("knifefish8: maximise the self-propelled speed (m/s); 0 steps")


def test_the_table_says_what_is_minimised_in_its_units_and_no_percent_of_about_zero():
    doc = {"preset": "p", "objective_name": "cost_of_transport", "objective_unit": "", "objective_minimised": True,
           "objective_label": "minimise the cost of transport P/(M g U) at the self-propelled speed (dimensionless)",
           "steps": 3, "starts": 1, "seed": 0, "constraints": {"satisfied": True},
           "baseline": {"objective": -0.3, "params": {"m": None, "harmonics": None, "frequency_hz": 1.0,
                                                       "wavelength_mm": 280.0, "peak_joint_angles_deg": [20.0]}},
           "optimised": {"objective": -0.2, "params": {"m": 1.2, "harmonics": 3, "frequency_hz": 1.0,
                                                        "wavelength_mm": 280.0, "peak_joint_angles_deg": [20.0]}},
           "improvement": {"absolute": 0.1, "relative": 1 / 3}}
    text = optimize_job.summary_table(doc)
    assert text.startswith("p: minimise the cost of transport P/(M g U) at the self-propelled speed (dimensionless)")
    rows = {line.split()[0]: float(line.split()[1]) for line in text.splitlines()[2:4]}
    assert rows == {"baseline": 0.3, "optimised": 0.2}  # the cost itself, lower is better
    assert "improvement +0.1 (+33.3 %)" in text
    doc["improvement"]["relative"] = None
    assert "no percentage: the baseline's score is about zero" in optimize_job.summary_table(doc)
    doc.update(objective_scale=0.03, baseline={**doc["baseline"], "objective": 1e-19},
               optimised={**doc["optimised"], "objective": 3e-19}, improvement={"absolute": 2e-19, "relative": 2.0})
    text = optimize_job.summary_table(doc)  # a turn's 1e-19 N m against a scale of 0.03 N m
    assert "no change beyond round-off (+2e-19)" in text and "%" not in text


def _cli(capsys, *argv):
    code = cli.main(list(argv))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


@pytest.mark.parametrize("body,message", [
    ("stepz = 3\n", "unknown key 'stepz'"),
    ("steps = 'many'\n", "steps must be an integer, got str 'many'"),
    ("learning_rate = true\n", "learning_rate must be a number, got bool True"),
    ("optimizer = 'adamm'\n", "unknown optimiser 'adamm'"),
    ("frequency_range_hz = [2.0, 1.0]\n", "must be [low, high] with 0 < low < high"),
    ("steps = [\n", "not valid TOML"),
])
def test_bad_config_files_are_one_line_errors(tmp_path, capsys, body, message):
    cfg = tmp_path / "job.toml"
    cfg.write_text(body)
    code, out, err = _cli(capsys, "optimize", "--config", str(cfg), "--quiet")
    assert code == 2 and out == ""
    assert err.startswith("diffgait: error: ") and message in err and err.count("\n") == 1


@pytest.mark.parametrize("argv,message", [
    (["--objective", "sped"], "unknown objective 'sped'; known objectives: speed, thrust, efficiency"),
    (["--robot", "missing.toml"], "robot file missing.toml: No such file or directory"),
    (["--preset", "nope"], "unknown preset 'nope'"),
    (["--resume"], "--resume needs --checkpoint DIR"),
])
def test_bad_command_lines_are_one_line_errors(capsys, argv, message):
    code, out, err = _cli(capsys, "optimize", *argv, "--quiet")
    assert code == 2 and message in err and err.count("\n") == 1


@pytest.mark.slow
def test_killed_process_resumes_to_the_uninterrupted_result(tmp_path, capsys):
    """A real kill: a subprocess is SIGKILLed after its first checkpoint, then resumed here."""
    cfg = tmp_path / "job.toml"
    cfg.write_text("starts = 2\ncheckpoint_every = 5\nharmonics = 3\n")
    ck = tmp_path / "ck"
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    # float64 switched on before diffgait is imported, as in this test process (conftest), so that
    # the presets' arrays are built in the same precision on both sides
    code = ("import sys, jax; jax.config.update('jax_enable_x64', True); from diffgait import cli; "
            "sys.exit(cli.main(sys.argv[1:]))")
    proc = subprocess.Popen([sys.executable, "-c", code, "optimize", "--config", str(cfg), "--steps", "100000",
                             "--checkpoint", str(ck), "--quiet"], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 120
        while not (ck / optimize.CHECKPOINT_NAME).exists():
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.time() < deadline
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
    with np.load(ck / optimize.CHECKPOINT_NAME) as z:
        leaves = [z[k] for k in sorted(z.files) if k.startswith("leaf")]
    killed_at = int(leaves[-2])  # OptState.step (then the key)
    assert killed_at >= 5 and killed_at % 5 == 0
    total = str(killed_at + 20)  # the kill lands wherever the child was: resume 20 steps past it
    code, out, err = _cli(capsys, "optimize", "--config", str(cfg), "--steps", total, "--checkpoint", str(ck),
                          "--resume", "--json", "--quiet")
    assert code == 0, err
    resumed = json.loads(out)
    code, out, err = _cli(capsys, "optimize", "--config", str(cfg), "--steps", total, "--json", "--quiet")
    assert code == 0, err
    whole = json.loads(out)
    code, _, err = _cli(capsys, "optimize", "--config", str(cfg), "--preset", "manta", "--checkpoint", str(ck),
                        "--resume", "--quiet")
    assert code == 2 and 'written with preset = "knifefish8", this run has preset = "manta"' in err
    assert err.count("\n") == 1
    assert resumed["steps"] == whole["steps"] == int(total)
    assert resumed["optimised"] == whole["optimised"] and resumed["final_loss_per_start"] == whole["final_loss_per_start"]


def test_fit_target_tables_from_diffgait_gait_load_alike_and_enter_the_problem(tmp_path, capsys):
    for suffix in ("json", "csv"):
        assert cli.main(["gait", "--preset", "knifefish8", "--m", "1.4", "--out", str(tmp_path / f"g.{suffix}")]) == 0
    tj, aj = optimize_job._load_target(str(tmp_path / "g.json"), 8)
    tc, ac = optimize_job._load_target(str(tmp_path / "g.csv"), 8)
    np.testing.assert_allclose(tj, tc, atol=1e-6)
    np.testing.assert_allclose(aj, ac, atol=1e-7)
    ref = dg.ray_angles(tj, PRESET.rays(), PRESET.gait_params(m=1.4, harmonics=3))
    np.testing.assert_allclose(aj, ref, atol=1e-8)
    with pytest.raises(ValueError, match="needs 3 joint columns"):
        optimize_job._load_target(str(tmp_path / "g.json"), 3)
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="is not a gait table"):
        optimize_job._load_target(str(tmp_path / "bad.json"), 8)
    text = (tmp_path / "g.csv").read_text()
    (tmp_path / "blank.csv").write_text(text + "\n")  # a trailing blank line is no row
    np.testing.assert_array_equal(optimize_job._load_target(str(tmp_path / "blank.csv"), 8)[1], ac)
    lines = text.splitlines()
    (tmp_path / "nan.csv").write_text("\n".join(lines[:3] + [lines[3].rsplit(",", 1)[0] + ",nan"] + lines[4:]))
    with pytest.raises(ValueError, match="not finite"):  # a NaN would make every loss NaN
        optimize_job._load_target(str(tmp_path / "nan.csv"), 8)
    (tmp_path / "zero.json").write_text(json.dumps({"time_s": [0, 0.1], "angles_deg": [[0.0] * 8] * 2}))
    with pytest.raises(ValueError, match="every angle zero"):  # the fit term divides by its size
        optimize_job._load_target(str(tmp_path / "zero.json"), 8)
    cfg = optimize_job.JobConfig(fit_target=str(tmp_path / "g.json"), fit_weight=2.0)
    _, problem, _, _ = optimize_job.build_problem(cfg)
    assert problem.fit.weight == 2.0 and np.shape(problem.fit.target) == np.shape(ref)
