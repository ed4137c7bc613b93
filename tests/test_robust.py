"""``optimize --robust``: the draws (posterior or default spread), the robust objective as the
mean of the robot's own objective over them, the report's robust and nominal optima, and the
refusals (bad --samples, a manoeuvre, the reactive model)."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import diffgait as dg
from diffgait import _budget, calibrate, hydro, optimize, optimize_job, robots, trials

import _cli

KF = dg.get_preset("knifefish8")
K = 4
# few steps, one start: the loop's programs are small; the robust and the ordinary run share them
CONFIG = optimize_job.JobConfig(preset="knifefish8", robust=True, robust_samples=K, steps=10, starts=1,
                                checkpoint_every=10)


_run, _one_line = _cli.run, _cli.one_line


def _calibrated(preset, cov):
    """``preset`` with a [calibration] record over the fin's three coefficients (log covariance ``cov``)."""
    keys = calibrate.DEFAULTS["fin"]
    robot = dataclasses.replace(preset, fin_tangential_coefficient=0.05)
    values = tuple(float(getattr(robot, calibrate.FIELDS[k][0])) * calibrate.FIELDS[k][1] for k in keys)
    cal = trials.Calibration(model="fin", parameters=keys, values=values,
                             log_covariance=tuple(np.asarray(cov, dtype=float).ravel()), trials=12, dof=9,
                             residual_sd=(("speed", 0.05),), source="tank.csv", source_sha256="0" * 64)
    return dataclasses.replace(robot, calibration=cal)


# ---- the draws ------------------------------------------------------------------------------


def test_a_calibrated_robot_draws_from_the_posterior_gaussian_in_the_log_coefficients():
    cov = np.array([[0.04, 0.01, -0.005], [0.01, 0.09, 0.0], [-0.005, 0.0, 0.0225]])
    robot = _calibrated(KF, cov)
    d = optimize_job.robust_draws(robot, "fin", 256, seed=3)
    assert d.source == "calibration" and "posterior" in d.note and "tank.csv" in d.note
    assert d.keys == calibrate.DEFAULTS["fin"] and d.values.shape == (256, 3)
    logs = np.log(d.values / np.asarray(d.center))
    # the sample mean within 4 standard errors of 0; the sample covariance within 25 % of the posterior's
    assert np.all(np.abs(logs.mean(axis=0)) < 4 * np.sqrt(np.diag(cov) / 256))
    assert np.allclose(np.cov(logs.T), cov, atol=0.25 * np.max(cov))
    same = optimize_job.robust_draws(robot, "fin", 256, seed=3)
    other = optimize_job.robust_draws(robot, "fin", 256, seed=4)
    assert np.array_equal(same.values, d.values) and not np.allclose(other.values, d.values)


def test_an_uncalibrated_robot_draws_within_a_factor_2_and_says_so():
    d = optimize_job.robust_draws(KF, "fin", 64, seed=0)
    assert d.source == "default"
    assert "not calibrated" in d.note and f"factor {optimize_job.ROBUST_FACTOR:g}" in d.note
    assert "fin_tangential_coefficient is 0" in d.note  # the robot file's 0 stays 0, said
    ratio = d.values / np.where(np.asarray(d.center) == 0, 1.0, d.center)
    live = np.asarray(d.center) > 0
    assert np.all(ratio[:, live] >= 0.5) and np.all(ratio[:, live] <= 2.0)
    assert np.all(d.values[:, ~live] == 0)
    assert np.min(ratio[:, live]) < 0.6 and np.max(ratio[:, live]) > 1.7  # spread over the range, not one value
    # a robot calibrated on another model falls back to the default spread, saying why
    other = dataclasses.replace(_calibrated(KF, np.eye(3) * 0.01), calibration=dataclasses.replace(
        _calibrated(KF, np.eye(3) * 0.01).calibration, model="multibody"))
    assert "calibrated on the multibody model" in optimize_job.robust_draws(other, "fin", 4, 0).note


def test_the_reactive_model_and_a_manoeuvre_are_refused_for_robust():
    with pytest.raises(ValueError, match="reactive model.*--model fin"):
        optimize_job.robust_draws(KF, "reactive", 4, 0)
    with pytest.raises(ValueError, match="manoeuvre"):
        optimize_job.JobConfig(objective="turn", robust=True)
    with pytest.raises(ValueError, match="robust_samples = 8 needs robust = true"):
        optimize_job.JobConfig(robust_samples=8)
    assert optimize_job.JobConfig(robust=True).draws == optimize_job.ROBUST_SAMPLES


def test_draws_times_starts_beyond_the_memory_are_refused_before_any_work(monkeypatch):
    monkeypatch.setattr(_budget, "available_memory", lambda: 1 << 24)
    with pytest.raises(ValueError, match=r"--samples 256 x --starts 256: .* at most about [\d,]+ coefficient sets"):
        optimize_job.build_problem(dataclasses.replace(CONFIG, robust_samples=256, starts=256))


# ---- the objective ----------------------------------------------------------------------------


@pytest.mark.slow
def test_the_robust_objective_is_the_mean_of_the_robots_own_objective_over_the_draws():
    _, problem, baseline, base_value = optimize_job.build_problem(CONFIG)
    draws, per_draw = problem.objective.robust
    p = KF.gait_params(frequency=1.3, wavelength=0.3)
    got = np.asarray(per_draw(p))
    # each draw as a robot of its own, through the ordinary (untraced) objective
    want = []
    for row in draws.values:
        robot = dataclasses.replace(KF, **dict(zip(draws.fields, map(float, row))))
        want.append(float(hydro.objective("speed", robot, p, model="fin")))
    np.testing.assert_allclose(got, want, rtol=1e-10)
    assert float(problem.objective(p)) == pytest.approx(np.mean(want), rel=1e-12)
    assert base_value == pytest.approx(float(jnp.mean(per_draw(baseline))), rel=1e-12)
    assert np.std(want) > 0.01 * abs(np.mean(want))  # the draws move the objective


@pytest.mark.slow
def test_a_robust_job_and_an_ordinary_one_never_share_a_program(monkeypatch):
    """A robust job's loop is its own program; the ordinary job it runs first is the ordinary job's."""
    keys, real = [], optimize.optimise

    class Stop(Exception):
        pass

    def capture(*args, cache_key=None, **kw):
        keys.append(cache_key)
        if "robust_samples" in cache_key or not robust:
            raise Stop
        return real(*args, **{**kw, "steps": 0})  # the nominal run inside a robust job: no steps

    monkeypatch.setattr(optimize, "optimise", capture)
    for robust, samples in ((True, K), (False, None), (True, K + 1)):
        with pytest.raises(Stop):
            optimize_job.run_job(dataclasses.replace(CONFIG, robust=robust, robust_samples=samples))
    nominal_in_k, robust_k, ordinary, nominal_in_k1, robust_k1 = keys
    assert nominal_in_k == ordinary == nominal_in_k1 and "robust" not in ordinary
    assert len({robust_k, robust_k1, ordinary}) == 3 and "robust_samples" in robust_k


def test_a_calibrated_robot_file_s_job_draws_from_its_posterior(tmp_path):
    cov = np.diag([0.01, 0.04, 0.0225])
    path = tmp_path / "fin.toml"
    path.write_text(robots.dump(_calibrated(KF, cov)))
    config = dataclasses.replace(CONFIG, preset=None, robot=str(path))
    _, problem, baseline, base_value = optimize_job.build_problem(config)
    draws, per_draw = problem.objective.robust
    assert draws.source == "calibration" and "posterior" in draws.note
    assert draws.values.shape == (K, 3) and np.all(draws.values[:, 1] > 0)  # C_T drawn about 0.05, not held at 0
    assert base_value == pytest.approx(float(np.mean(np.asarray(per_draw(baseline)))), rel=1e-12)


# ---- the nominal optimum as a start, and as the floor ------------------------------------------


def test_given_starts_take_the_last_places_and_leave_the_seeded_ones_as_they_were():
    space = optimize.GaitSpace.from_preset(KF, waveform="nonharmonic", harmonics=3)
    problem = optimize.Problem(space, objective=lambda p: p.frequency)
    start = space.from_gait(KF.gait_params())
    warm = space.from_gait(KF.gait_params(frequency=1.7, wavelength=0.25))
    also = jax.tree_util.tree_map(lambda a: jnp.asarray(a)[None], warm)
    opt = optimize.make_optimizer()
    plain = optimize.init(problem, opt, start, starts=3, seed=5)
    given = optimize.init(problem, opt, start, starts=3, seed=5, also=also)
    for a, b, w in zip(jax.tree_util.tree_leaves(plain.raw), jax.tree_util.tree_leaves(given.raw),
                       jax.tree_util.tree_leaves(warm)):
        np.testing.assert_array_equal(np.asarray(b)[:2], np.asarray(a)[:2])  # the seeded starts unchanged
        np.testing.assert_array_equal(np.asarray(b)[2], np.asarray(w))  # the last one is the given point
    alone = optimize.init(problem, opt, start, starts=1, seed=5, also=also)
    assert float(np.asarray(alone.raw.frequency)[0]) == float(np.asarray(warm.frequency))
    with pytest.raises(ValueError, match="2 given starts .* do not fit in starts = 1"):
        two = jax.tree_util.tree_map(lambda a: jnp.stack([a, a]), warm)
        optimize.init(problem, opt, start, starts=1, also=two)


class _Gait:
    def __init__(self, values):
        self.values = np.asarray(values, dtype=float)


def _choice(robust_values, nominal_values, start=0, starts=4):
    """``robust_choice`` on a problem whose per-draw objective reads each gait's own values."""
    problem = type("P", (), {})()
    problem.objective = type("O", (), {})()
    problem.objective.robust = (None, lambda g: g.values)
    result = type("R", (), {"final_loss": np.zeros(starts), "steps": 10, "start": start})()
    return optimize_job.robust_choice(problem, _Gait(robust_values), _Gait(nominal_values), result, True)


def test_the_robust_run_s_gait_is_kept_where_its_mean_is_at_least_the_nominal_s():
    c = _choice([1.0, 2.0, 3.0], [1.5, 1.5, 3.0], start=3)
    assert c["kept"] == "robust" and c["robust_run_mean"] == c["nominal_mean"] == 2.0  # a tie keeps the robust one
    assert c["from_nominal_start"] and "from its last start, the nominal optimum" in c["note"]
    c = _choice([1.0, 2.0, 3.1], [1.5, 1.5, 3.0], start=0)
    assert c["kept"] == "robust" and not c["from_nominal_start"] and "from start 0, the baseline;" in c["note"]


def test_the_nominal_optimum_is_returned_where_the_robust_run_ends_below_it_and_says_so():
    c = _choice([1.0, 2.0, 2.9], [1.5, 1.5, 3.0])
    assert c["kept"] == "nominal" and c["robust_run_mean"] < c["nominal_mean"]
    assert "scored below the nominal optimum" in c["note"] and "returned as the robust optimum" in c["note"]
    # a robust gait that gives no number on some draw loses to a nominal one that gives one on every draw
    assert _choice([np.nan, 9.0, 9.0], [1.0, 1.0, 1.0])["kept"] == "nominal"
    assert _choice([1.0, 1.0, 1.0], [np.nan, 9.0, 9.0])["kept"] == "robust"


# ---- the report ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def job():
    return optimize_job.run_job(CONFIG)


@pytest.mark.slow
def test_the_report_gives_both_optima_over_the_same_draws(job):
    doc = job["json"]
    r = doc["robust"]
    json.dumps(doc, allow_nan=False)
    assert r["samples"] == K and r["spread_source"] == "default" and "not calibrated" in r["spread"]
    _, per_draw = job["problem"].objective.robust
    for key, params in (("robust_optimum", job["final"]), ("nominal_optimum", None)):
        st = r[key]
        if params is not None:
            v = np.asarray(per_draw(params))
            assert st["mean"] == pytest.approx(float(np.mean(v))) and st["p10"] == pytest.approx(
                float(np.percentile(v, 10))) and st["sd"] == pytest.approx(float(np.std(v)))
        assert st["min"] <= st["p10"] <= st["mean"] <= st["max"] and st["sd"] > 0
    assert doc["optimised"]["objective"] == pytest.approx(r["robust_optimum"]["mean"])
    # the nominal optimum is a start and the floor: on these draws the robust mean is at least its own, exactly
    assert r["robust_optimum"]["mean"] >= r["nominal_optimum"]["mean"]
    assert r["choice"]["kept"] in ("robust", "nominal") and r["choice"]["robust_run_mean"] <= r["robust_optimum"]["mean"]
    v = np.asarray(per_draw(job["final"])) - np.asarray(per_draw(job["nominal"]["final"]))
    assert r["difference"]["mean"] == pytest.approx(float(np.mean(v)), abs=1e-12)
    assert r["difference"]["se"] == pytest.approx(float(np.std(v, ddof=1) / np.sqrt(K)), abs=1e-12)
    table = optimize_job.summary_table(doc)
    assert "robust optimum" in table and "nominal optimum" in table and "not calibrated" in table
    assert "robust - nominal" in table and "the same draws, paired" in table and "returned: " in table
    assert "averaged over 4 drawn sets" in doc["objective_label"]


FRESH = 64
"""Fresh draws (another seed) on which a calibrated robot's robust optimum is checked against the nominal one."""


@pytest.mark.slow
def test_on_a_calibrated_robot_the_robust_optimum_holds_up_on_fresh_draws(tmp_path):
    """On the draws it optimised the robust optimum is never below the nominal one (by construction);
    on FRESH (64) draws with another seed, its mean is within one standard error of the paired
    difference (robust - nominal, per draw) of the nominal's, or above it."""
    cov = np.diag([0.04, 0.09, 0.04])  # 20 %, 30 %, 20 % in the logs of C_N, C_T, S
    path = tmp_path / "fin.toml"
    path.write_text(robots.dump(_calibrated(KF, cov)))
    config = optimize_job.JobConfig(robot=str(path), robust=True, robust_samples=16, steps=20, starts=2,
                                    checkpoint_every=20)
    job = optimize_job.run_job(config)
    r = job["json"]["robust"]
    assert r["spread_source"] == "calibration"
    assert r["robust_optimum"]["mean"] >= r["nominal_optimum"]["mean"]
    fresh = optimize_job.robust_draws(job["preset"], "fin", FRESH, seed=config.seed + 1)
    assert not np.allclose(fresh.values[:16], job["problem"].objective.robust[0].values)
    per_fresh = optimize_job.robust_objective(config, job["preset"], fresh)
    d = np.asarray(per_fresh(job["final"])) - np.asarray(per_fresh(job["nominal"]["final"]))
    se = np.std(d, ddof=1) / np.sqrt(FRESH)
    assert np.all(np.isfinite(d)) and np.mean(d) >= -se, (np.mean(d), se)


# ---- the command line ---------------------------------------------------------------------


@pytest.mark.parametrize("argv,message", [
    (["--robust", "--samples", "1"], "--samples 1 must be a whole number from 2 to 256"),
    (["--robust", "--samples", "257"], "--samples 257 must be a whole number from 2 to 256"),
    (["--samples", "8"], "--samples 8 needs --robust"),
    (["--robust", "--objective", "turn"], "manoeuvre"),
])
def test_bad_robust_options_are_refused_in_one_line(capsys, argv, message):
    code, out, err = _run(capsys, "optimize", "--preset", "knifefish8", "--steps", "0", *argv)
    _one_line(code, err, message)


def test_robust_on_the_reactive_model_is_refused_before_any_work(capsys, tmp_path):
    cfg = tmp_path / "job.toml"
    cfg.write_text('model = "reactive"\nrobust = true\n')
    code, out, err = _run(capsys, "optimize", "--preset", "knifefish8", "--config", str(cfg))
    _one_line(code, err, "reactive model")
