"""diffgait.calibrate and ``diffgait calibrate``: recovery, interval coverage, the calibrated robot file.

Synthetic trials are made by diffgait itself at known coefficients (plus noise where said), on
knifefish8's fin model: one compiled residual function (``calibrate._predictor``) serves every
fit here, since the fin model always computes speed, thrust and power of a gait. A fin's
heading rate (its hull swimming free, ``diffgait.finbody``) costs a compile of its own, so the
fits on it are in the slow set.
"""

import dataclasses
import json
import math

import numpy as np
import pytest

from diffgait import calibrate, finbody, hydro, robots, trials
from diffgait.cli import main

KF = robots.get_preset("knifefish8")
NAMES = ("fin_normal_coefficient", "drag_area_mm2")
TRUTH = np.array([2.1, 6000.0])  # C_N, S in mm^2 (the robot file says 1.5 and 4000)
GAITS = [(0.6, 280, 1.0), (0.8, 250, 1.0), (1.0, 280, 0.8), (1.2, 320, 1.0), (1.5, 280, 0.6), (0.9, 200, 1.1)]


def _rows(quantities, gaits=GAITS):
    return [trials.Trial(row=i + 2, label=f"t{i}", frequency=f, wavelength=wl / 1e3, envelope_scale=s,
                         measured=tuple((q, 1.0) for q in quantities),
                         power_kind="mechanical" if "power" in quantities else None)
            for i, (f, wl, s) in enumerate(gaits)]


def _truth_log_predictions(quantities, gaits=GAITS):
    rows = _rows(quantities, gaits)
    ev = calibrate._evaluator(KF, "fin", NAMES, tuple(quantities), "paper",
                              calibrate.check_trials(KF, trials.Trials(tuple(rows), "synthetic", ""), "fin"))
    return rows, ev(np.log(TRUTH / np.array([1.0, 1e6])))[0]


def _data(rows, logs, quantities, rng=None, noise=0.0):
    y = logs + (noise * rng.normal(size=logs.shape) if noise else 0.0)
    out = [dataclasses.replace(r, measured=tuple((q, float(np.exp(y[i, k]))) for k, q in enumerate(quantities)))
           for i, r in enumerate(rows)]
    return trials.Trials(tuple(out), "synthetic", "0" * 64)


def test_t_quantile_is_students():
    from scipy import stats

    for dof in (1, 2, 5, 10, 11, 14, 30, 200):
        assert calibrate.t_quantile(dof) == pytest.approx(stats.t.ppf(0.975, dof), abs=2e-5)


@pytest.mark.slow
def test_recovers_known_coefficients_and_the_synthetic_trials_are_the_models():
    q = ("speed", "thrust")
    rows, logs = _truth_log_predictions(q)
    # the compiled predictor is the fin model of a robot with the true coefficients
    true_robot = dataclasses.replace(KF, fin_normal_coefficient=TRUTH[0], drag_area=TRUTH[1] / 1e6)
    g = calibrate.gait_of(KF, rows[1])
    assert math.exp(logs[1, 0]) == pytest.approx(float(hydro.self_propelled_speed(true_robot, g)), rel=1e-9)
    assert math.exp(logs[1, 1]) == pytest.approx(float(hydro.performance(true_robot, g, 0.0).thrust), rel=1e-9)
    fit = calibrate.fit(KF, _data(rows, logs, q), names=NAMES)
    np.testing.assert_allclose(fit.values, TRUTH, rtol=1e-5)  # the MAP: the prior pulls by (scatter / its sd)^2
    assert fit.dof == 2 * len(GAITS) - 2 and fit.estimated
    assert np.all(fit.high / fit.low < 1 + 1e-5)  # no scatter: the intervals close in on the truth
    assert fit.loo_error("speed")[1] < 1e-4  # noise-free: every trial is predicted from the others


@pytest.mark.slow
def test_intervals_cover_the_truth_about_95_percent_of_seeds():
    q = ("speed", "thrust")
    rows, logs = _truth_log_predictions(q)
    rng = np.random.default_rng(2026)
    inside = inside_half = total = 0
    for _ in range(12):
        fit = calibrate.fit(KF, _data(rows, logs, q, rng, noise=0.05), names=NAMES, leave_one_out=False)
        half_low = np.sqrt(fit.values * fit.low)  # half the interval's width in log space
        half_high = np.sqrt(fit.values * fit.high)
        inside += int(np.sum((fit.low <= TRUTH) & (TRUTH <= fit.high)))
        inside_half += int(np.sum((half_low <= TRUTH) & (TRUTH <= half_high)))
        total += len(TRUTH)
    assert inside / total >= 0.8  # 95 % nominal (docs/calibration.md: 0.95 and 0.97 over 100 seeds)
    assert inside_half / total <= 0.88  # and not too wide: half the width covers about 68 %


@pytest.mark.slow
def test_the_interval_scales_with_the_residual_scatter_of_one_quantity():
    # one measured quantity, no sd column: the scatter estimated from the residuals sets the width
    rows, logs = _truth_log_predictions(("speed", "thrust"))
    noise = 0.04 * np.random.default_rng(5).normal(size=(len(GAITS), 1))
    widths = []
    for k in (1.0, 2.0):
        data = _data(_rows(("speed",)), logs[:, :1] + k * noise, ("speed",))
        fit = calibrate.fit(KF, data, names=("drag_area_mm2",), leave_one_out=False)
        assert fit.residual_sd["speed"] == pytest.approx(k * fit_sd(noise), rel=0.05)
        widths.append(math.log(fit.high[0] / fit.low[0]))
    assert widths[1] / widths[0] == pytest.approx(2.0, rel=0.05)


def fit_sd(noise):
    r = noise - noise.mean()  # about the best drag area, the log-speed residuals are nearly the noise less its mean
    return float(np.sqrt(np.sum(r * r) / (r.size - 1)))


@pytest.mark.slow
def test_profile_intervals_agree_with_laplace_on_a_near_linear_fit_and_are_the_profiles_ends():
    q = ("speed", "thrust")
    rows, logs = _truth_log_predictions(q)
    data = _data(rows, logs, q, np.random.default_rng(11), noise=0.05)
    laplace = calibrate.fit(KF, data, names=NAMES, leave_one_out=False, profile=False)
    assert laplace.method == ("laplace", "laplace")
    prof = calibrate.fit(KF, data, names=NAMES, leave_one_out=False)
    assert prof.method == ("profile", "profile")
    np.testing.assert_allclose(prof.values, laplace.values, rtol=1e-12)
    assert np.all(prof.low < prof.values) and np.all(prof.values < prof.high)
    ratio = np.log(prof.high / prof.low) / np.log(laplace.high / laplace.low)
    assert np.all((0.8 < ratio) & (ratio < 1.25)), ratio
@pytest.mark.slow
def test_a_flat_direction_is_held_by_the_prior_and_the_combination_fitted():
    # speed alone: with C_T = 0 the self-propelled speed depends on C_N / S only
    q = ("speed",)
    rows, logs = _truth_log_predictions(("speed", "thrust"))
    data = _data(_rows(q), logs[:, :1], q)
    fit = calibrate.fit(KF, data, names=NAMES)
    assert fit.held == NAMES and fit.directions == 1  # neither alone, their ratio determined
    assert fit.values[0] / fit.values[1] == pytest.approx(TRUTH[0] / TRUTH[1], rel=1e-5)
    with pytest.raises(ValueError, match=r"do not determine fin_normal_coefficient, drag_area_mm2 \(held by the prior"):
        calibrate.fit(KF, data, names=NAMES, strict=True)


def test_more_parameters_than_trials_is_refused_before_any_work_when_strict():
    data = _data(_rows(("speed",), GAITS[:2]), np.log(np.full((2, 1), 0.1)), ("speed",))
    with pytest.raises(ValueError, match=r"2 trials for 3 parameters .*at most 2 of them.*drop --strict"):
        calibrate.fit(KF, data, strict=True)


def test_traced_fin_coefficients_give_the_robots_own_figures():
    import jax

    robot = dataclasses.replace(KF, fin_tangential_coefficient=0.05)
    g = robot.gait_params()
    static = hydro.performance_fn(robot, g)(0.1)
    traced = jax.jit(lambda c: hydro.performance_fn(robot, g, coefficients=c)(0.1))(hydro.coefficients(robot))
    for a, b in ((static.thrust, traced.thrust), (static.power, traced.power), (static.pitch_moment, traced.pitch_moment)):
        assert float(b) == pytest.approx(float(a), rel=1e-12)
    assert float(static.thrust) != pytest.approx(float(hydro.performance_fn(KF, g)(0.1).thrust), rel=1e-3)  # C_T counts


def test_trials_the_parameters_do_not_move_are_not_informative():
    # the thrust at rest does not see the body's drag area
    rows, logs = _truth_log_predictions(("speed", "thrust"))
    data = _data(_rows(("thrust",)), logs[:, 1:], ("thrust",))
    with pytest.raises(ValueError, match=r"0 informative trial\(s\) for 1 parameters \(drag_area_mm2\): the trials do "
                                         r"not determine"):
        calibrate.fit(KF, data, names=("drag_area_mm2",))


def test_more_trials_than_the_memory_holds_are_refused_saying_what_fits(monkeypatch):
    from diffgait import _budget

    monkeypatch.setattr(_budget, "available_memory", lambda: 100_000_000)  # 100 MB free: 6 trials fit
    data = _data(_rows(("speed",), GAITS * 3), np.log(np.full((18, 1), 0.1)), ("speed",))
    with pytest.raises(ValueError, match=r"18 trials need about 144 MB.*at most about 6 trials fit"):
        calibrate.fit(KF, data, names=("drag_area_mm2",))


def test_a_fin_heading_rate_file_is_sized_for_the_hull_model(monkeypatch):
    from diffgait import _budget

    monkeypatch.setattr(_budget, "available_memory", lambda: 100_000_000)  # 100 MB free: 2 hull trials fit
    data = _data(_rows(("speed",), GAITS[:3]), np.log(np.full((3, 1), 0.1)), ("speed",))
    data = dataclasses.replace(data, trials=tuple(dataclasses.replace(t, measured=t.measured + (("heading_rate", 0.1),))
                                                  for t in data.trials))
    per_trial = calibrate.BYTES_PER_TRIAL["fin_heading_rate"]
    assert per_trial > calibrate.BYTES_PER_TRIAL["fin"]
    with pytest.raises(ValueError, match=rf"3 trials need about {3 * per_trial / 1e6:.0f} MB.*at most about "
                                         rf"{int(50e6 // per_trial)} trials fit"):
        calibrate.fit(KF, data, names=("drag_area_mm2",))


def test_a_fin_template_asks_for_the_heading_rate(capsys):
    assert calibrate.PREDICTS["fin"] == calibrate.PREDICTS["multibody"]  # the hull turns: a fin predicts all four
    assert main(["calibrate", "--template", "--preset", "knifefish8"]) == 0
    header = next(line for line in capsys.readouterr().out.splitlines() if not line.startswith("#"))
    assert "heading_rate_rad_s" in header.split(",") and "thrust_n" in header.split(",")


def test_params_are_checked_against_the_model():
    assert calibrate.parameters("fin", "drag_area_mm2") == ("drag_area_mm2",)
    with pytest.raises(ValueError, match=r"'multibody_added_mass' is not a coefficient of the fin model \(a multibody"):
        calibrate.parameters("fin", "multibody_added_mass")
    with pytest.raises(ValueError, match="twice"):
        calibrate.parameters("fin", "drag_area_mm2,drag_area_mm2")


def _write_trials(path, rows, logs, quantities):
    cols = {"speed": "speed_m_s", "thrust": "thrust_n", "power": "power_w"}
    lines = ["trial,frequency_hz,wavelength_mm,envelope_scale," + ",".join(cols[q] for q in quantities)]
    for i, r in enumerate(rows):
        lines.append(f"{r.label},{r.frequency!r},{r.wavelength * 1e3!r},{r.envelope_scale!r},"
                     + ",".join(repr(float(np.exp(logs[i, k]))) for k in range(len(quantities))))
    path.write_text("\n".join(lines) + "\n")


def test_cli_writes_a_calibrated_robot_that_round_trips_and_changes_evaluate(tmp_path, capsys):
    q = ("speed", "thrust")
    rows, logs = _truth_log_predictions(q)
    rng = np.random.default_rng(7)
    noisy = logs + 0.02 * rng.normal(size=logs.shape)
    csv = tmp_path / "trials.csv"
    _write_trials(csv, rows, noisy, q)
    out = tmp_path / "kf_calibrated.toml"
    assert main(["calibrate", "--preset", "knifefish8", "--trials", str(csv), "--params", ",".join(NAMES),
                 "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    fitted = {p["name"]: p for p in doc["parameters"]}
    for name, truth in zip(NAMES, TRUTH):
        assert fitted[name]["low"] < fitted[name]["value"] < fitted[name]["high"]
        assert fitted[name]["value"] == pytest.approx(truth, rel=0.1)
    assert set(doc["leave_one_out_error"]) == {"speed_m_s", "thrust_n"} and len(doc["rows"]) == len(GAITS)
    text = out.read_text()
    robot = robots.loads(text, "calibrated")
    assert robots.dump(robot) == text  # a fixed point
    assert robot.calibration.parameters == NAMES and robot.calibration.trials == len(GAITS)
    assert robot.fin_normal_coefficient == pytest.approx(fitted["fin_normal_coefficient"]["value"], rel=1e-12)
    assert robot.drag_area * 1e6 == pytest.approx(fitted["drag_area_mm2"]["value"], rel=1e-12)
    # evaluate uses the fitted coefficients: the thrust at rest scales with C_N (C_T = 0)
    assert main(["evaluate", "--robot", str(out), "--speed", "0", "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    before = float(hydro.performance(KF, KF.gait_params(), 0.0).thrust)
    assert ev["thrust_N"] == pytest.approx(before * robot.fin_normal_coefficient / KF.fin_normal_coefficient, rel=1e-9)
    lo, hi = ev["thrust_N_interval"]
    assert lo < ev["thrust_N"] < hi and hi / lo < 1.5


def test_a_failed_calibration_writes_nothing(tmp_path, capsys):
    csv = tmp_path / "trials.csv"  # the first gait is beyond the servos (300 deg/s): 35 deg at 2 Hz is 440
    csv.write_text("frequency_hz,wavelength_mm,m,heading_rate_rad_s\n2,280,1.5,0.1\n1.2,280,1.5,0.2\n")
    out = tmp_path / "out.toml"
    assert main(["calibrate", "--preset", "knifefish8", "--trials", str(csv), "--params", "drag_area_mm2",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "line 2" in err and "peak joint speed" in err and "servos" in err
    assert not out.exists()


@pytest.mark.slow
def test_recovers_a_multibody_coefficient(tmp_path):
    pre = robots.get_preset("carangiform4")
    rows = [trials.Trial(row=i + 2, label=f"t{i}", frequency=f, wavelength=wl / 1e3, measured=(("speed", 1.0),))
            for i, (f, wl) in enumerate([(0.8, 400), (1.0, 320), (1.3, 480)])]
    names = ("multibody_added_mass",)
    ev = calibrate._evaluator(pre, "multibody", names, ("speed",), "paper",
                              calibrate.check_trials(pre, trials.Trials(tuple(rows), "s", ""), "multibody"))
    logs = ev(np.log([1.4]))[0]
    fit = calibrate.fit(pre, _data(rows, logs, ("speed",)), names=names)
    assert fit.values[0] == pytest.approx(1.4, rel=1e-5)


FIN_GAITS = [(0.8, 280, 1.5), (0.8, 280, 1 / 1.5), (0.7, 320, 1.2)]  # Hz, mm, m: a mirror pair and one more


def _fin_rows(quantities, gaits):
    return tuple(trials.Trial(row=i + 2, label=f"h{i}", frequency=f, wavelength=wl / 1e3, m=m,
                              measured=tuple((q, 1.0) for q in quantities)) for i, (f, wl, m) in enumerate(gaits))


def _as_measured(rows, pred, quantities):
    """The trials with the predictions (fit units: logs, the heading rate as is) as their measurements."""
    return trials.Trials(tuple(dataclasses.replace(r, measured=tuple(
        (q, float(pred[i, k] if q == "heading_rate" else np.exp(pred[i, k]))) for k, q in enumerate(quantities)))
        for i, r in enumerate(rows)), "synthetic", "0" * 64)


@pytest.mark.slow
def test_recovers_fin_coefficients_from_heading_rates_as_swum_by_the_hull():
    q = ("speed", "heading_rate")  # speed alone cannot tell C_N from S (test above): the heading rate does
    bare = dataclasses.replace(KF, hull_keel_span=0.0)  # knifefish8 without its keel: an unstable hull
    rows = _fin_rows(q, FIN_GAITS)
    ev, heading = calibrate._prepared(bare, "fin", NAMES, q, "paper", "synthetic", rows)
    gaits_ = calibrate.check_trials(bare, trials.Trials(rows, "synthetic", ""), "fin")
    # decided at the file's coefficients: the keel-less periodic state is unstable (finbody's Stability)
    assert heading == ("as_swum",) * 3
    assert min(float(finbody.swim_gait(bare, g).multiplier) for g in gaits_) > 1
    pred = ev(np.log(TRUTH / np.array([1.0, 1e6])))[0]
    true_robot = dataclasses.replace(bare, fin_normal_coefficient=TRUTH[0], drag_area=TRUTH[1] / 1e6)
    for i, g in enumerate(gaits_):  # finbody's own number for a robot file with those coefficients
        assert pred[i, 1] == pytest.approx(float(finbody.as_swum(true_robot, g).heading_rate), rel=1e-9, abs=1e-15)
    # the mirror: m and 1/m swim at one speed and turn opposite ways
    assert abs(pred[0, 1]) > 1e-2 and pred[1, 1] == pytest.approx(-pred[0, 1], rel=1e-9)
    assert pred[1, 0] == pytest.approx(pred[0, 0], rel=1e-12)
    wide = calibrate.fit(bare, _as_measured(rows, pred, q), names=NAMES, prior_width=1e3)
    np.testing.assert_allclose(wide.values, TRUTH, rtol=1e-5)  # the data alone: the truth
    fit = calibrate.fit(bare, _as_measured(rows, pred, q), names=NAMES)
    np.testing.assert_allclose(fit.values, TRUTH, rtol=1e-3)  # the default prior pulls a little (MAP)
    assert fit.heading == ("as_swum",) * 3
    np.testing.assert_allclose(wide.predicted[:, 1], pred[:, 1], rtol=1e-5)
    np.testing.assert_allclose(fit.predicted[:, 1], pred[:, 1], rtol=1e-3)


@pytest.mark.slow
def test_a_stable_fin_trial_is_predicted_on_the_hulls_periodic_state_and_mirrors():
    manta = robots.get_preset("manta")
    f, wl = manta.frequency, manta.wavelength * 1e3
    q = ("heading_rate",)
    rows = _fin_rows(q, [(f, wl, 1.5), (f, wl, 1 / 1.5)])
    names = ("drag_area_mm2",)
    ev, heading = calibrate._prepared(manta, "fin", names, q, "paper", "synthetic", rows)
    assert heading == ("periodic", "periodic")  # the manta's periodic state is stable (finbody's Stability)
    area = 1.3 * manta.drag_area
    pred = ev(np.log([area]))[0]
    g = calibrate.check_trials(manta, trials.Trials(rows, "synthetic", ""), "fin")
    res = finbody.swim_gait(dataclasses.replace(manta, drag_area=area), g[0])
    assert float(res.multiplier) < 1 and bool(res.ok)
    assert pred[0, 0] == pytest.approx(float(res.heading_rate), rel=1e-9)
    assert abs(pred[0, 0]) > 5e-3 and pred[1, 0] == pytest.approx(-pred[0, 0], rel=1e-9)  # the keel damps its yaw
    fit = calibrate.fit(manta, _as_measured(rows, pred, q), names=names)
    assert fit.values[0] == pytest.approx(area * 1e6, rel=1e-5) and fit.heading == ("periodic", "periodic")
