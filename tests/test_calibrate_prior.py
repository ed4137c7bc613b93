"""The calibration's prior, what it holds, and its profile intervals (``diffgait.calibrate``,
``diffgait._lsq``): closed forms and an independent profile for the least squares, knifefish8's
fin model for what a prior holds (its thrust at rest does not see the drag area), and interval
coverage over 100 seeds on carangiform4's free-swimming body (slow)."""

import dataclasses
import json
import math

import numpy as np
import pytest

from diffgait import _lsq, calibrate, robots, trials
from diffgait.cli import main

KF = robots.get_preset("knifefish8")
GAITS = [(0.6, 280, 1.0), (0.8, 250, 1.0), (1.0, 280, 0.8), (1.2, 320, 1.0), (1.5, 280, 0.6), (0.9, 200, 1.1)]


# ----------------------------------------------------------------------------- _lsq against closed forms


def _linear(A, y, w=1.0):
    return lambda th: ((A @ th - y) * w, A * w, None)


def test_a_linear_models_profile_ends_are_the_laplace_ends():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(12, 3))
    y = A @ np.array([0.3, -1.0, 2.0]) + 0.1 * rng.normal(size=12)
    res = _linear(A, y, 10.0)
    theta, r, J, _, cost, _ = _lsq.levenberg_marquardt(res, np.zeros(3), 50)
    np.testing.assert_allclose(theta, np.linalg.lstsq(A, y, rcond=None)[0], atol=1e-10)
    cov = np.linalg.inv(J.T @ J)
    for i in range(3):
        for side in (-1, 1):
            x, ok = _lsq.profile_end(res, theta, cost, cov, i, 1.96, side)
            assert ok and x == pytest.approx(theta[i] + side * 1.96 * math.sqrt(cov[i, i]), abs=1e-6)


def test_a_curved_models_profile_ends_match_an_independent_profile():
    from scipy.optimize import brentq, minimize_scalar

    # y = a exp(-b t): a decay whose (a, b) valley curves; the profile of b by scipy's own minimiser
    t = np.linspace(0, 3, 8)
    y = 2.0 * np.exp(-1.3 * t) + np.array([0.05, -0.04, 0.03, 0.0, -0.02, 0.04, -0.03, 0.01])
    w = 1 / 0.05

    def res(th):
        a, b = th
        e = np.exp(-b * t)
        return (a * e - y) * w, np.column_stack([e, -a * t * e]) * w, None

    theta, r, J, _, cost, _ = _lsq.levenberg_marquardt(res, np.array([1.0, 1.0]), 100)
    cov = np.linalg.inv(J.T @ J)

    def profile_b(b):  # the best a for this b, in closed form (linear in a)
        e = np.exp(-b * t)
        a = float(e @ y / (e @ e))
        return 0.5 * float(np.sum(((a * e - y) * w) ** 2))

    assert minimize_scalar(profile_b, bracket=(1.0, 1.5)).fun == pytest.approx(cost, rel=1e-8)
    for side in (-1, 1):
        x, ok = _lsq.profile_end(res, theta, cost, cov, 1, 1.96, side)
        far = theta[1] + side * 3
        want = brentq(lambda b: profile_b(b) - cost - 1.96**2 / 2, theta[1], far)
        assert ok and x == pytest.approx(want, abs=1e-4 * abs(want - theta[1]))
        assert abs(x - theta[1]) != pytest.approx(1.96 * math.sqrt(cov[1, 1]), rel=1e-3)  # not the Laplace end


def test_the_slower_search_finds_the_same_end():
    t = np.linspace(0, 3, 8)
    y = 2.0 * np.exp(-1.3 * t)
    y = y + 0.05 * np.sin(7 * t)

    def res(th):
        e = np.exp(-th[1] * t)
        return (th[0] * e - y) * 20, np.column_stack([e, -th[0] * t * e]) * 20, None

    theta, r, J, _, cost, _ = _lsq.levenberg_marquardt(res, np.array([1.0, 1.0]), 100)
    cov = np.linalg.inv(J.T @ J)
    fast, ok = _lsq.profile_end(res, theta, cost, cov, 0, 1.96, 1)
    slow, ok_slow = _lsq.profile_end(res, theta, cost, cov, 0, 1.96, 1, steps=0)  # straight to the refitting search
    assert ok and ok_slow and slow == pytest.approx(fast, abs=1e-4)


# ----------------------------------------------------------------------------- the prior on a fin robot


def _thrust_trials(noise_seed=3):
    rows = [trials.Trial(row=i + 2, label=f"t{i}", frequency=f, wavelength=wl / 1e3, envelope_scale=s,
                         measured=(("thrust", 1.0),)) for i, (f, wl, s) in enumerate(GAITS)]
    names = ("fin_normal_coefficient", "drag_area_mm2")
    ev = calibrate._evaluator(KF, "fin", names, ("thrust",), "paper",
                              calibrate.check_trials(KF, trials.Trials(tuple(rows), "synthetic", ""), "fin"))
    logs = ev(np.log([2.1, 6000e-6]))[0] + 0.03 * np.random.default_rng(noise_seed).normal(size=(len(rows), 1))
    data = trials.Trials(tuple(dataclasses.replace(r, measured=(("thrust", float(np.exp(logs[i, 0]))),))
                               for i, r in enumerate(rows)), "synthetic", "0" * 64)
    return data, names


def test_what_the_trials_do_not_see_stays_at_its_prior_and_is_said_held():
    data, names = _thrust_trials()  # the thrust at rest sees C_N, not the drag area
    fit = calibrate.fit(KF, data, names=names)
    centre = calibrate.prior_centre(KF, names)
    assert centre[1] == KF.drag_area and centre[0] == 1.5  # the robot's area; the model's default C_N
    assert fit.held == ("drag_area_mm2",) and fit.directions == 1
    assert fit.values[1] == pytest.approx(KF.drag_area * 1e6, rel=1e-9)  # untouched: exactly the prior's centre
    assert fit.shrink[1] == pytest.approx(0.0, abs=1e-9) and fit.shrink[0] > 0.99
    q = fit.quantile
    assert fit.low[1] == pytest.approx(KF.drag_area * 1e6 / 3**q, rel=1e-4)  # the prior's own interval
    assert fit.high[1] == pytest.approx(KF.drag_area * 1e6 * 3**q, rel=1e-4)
    assert fit.values[0] == pytest.approx(2.1, rel=0.05) and fit.high[0] / fit.low[0] < 1.2  # C_N determined
    assert fit.p_eff == pytest.approx(1.0, abs=0.01) and fit.dof == len(GAITS) - 1
    wide = calibrate.fit(KF, data, names=names, prior_width=10.0, leave_one_out=False)
    assert wide.high[1] == pytest.approx(KF.drag_area * 1e6 * 10**wide.quantile, rel=1e-4)
    with pytest.raises(ValueError, match=r"do not determine drag_area_mm2 \(held by the prior.*drop --strict"):
        calibrate.fit(KF, data, names=names, strict=True)
    with pytest.raises(ValueError, match=r"prior_width 1.0 must be a factor above 1"):
        calibrate.fit(KF, data, names=names, prior_width=1.0)


def test_a_calibrated_files_values_are_not_the_next_prior(tmp_path):
    data, names = _thrust_trials()
    fit = calibrate.fit(KF, data, names=names, leave_one_out=False)
    once = calibrate.calibrated(KF, fit, data)
    assert once.fin_normal_coefficient != pytest.approx(1.5, rel=0.1)  # moved by the trials
    np.testing.assert_allclose(calibrate.prior_centre(once, names), calibrate.prior_centre(KF, names), rtol=1e-12)
    text = robots.dump(once)
    back = robots.loads(text, "calibrated")
    assert back.calibration.held == ("drag_area_mm2",) and back.calibration.prior_width == 3.0
    assert back.calibration.prior_centre == pytest.approx((1.5, KF.drag_area * 1e6), rel=1e-12)
    assert robots.dump(back) == text  # a fixed point
    # its recalibration on the same trials keeps the same prior: the same values, not the trials counted twice
    again = calibrate.fit(back, data, names=names, leave_one_out=False)
    np.testing.assert_allclose(again.values, fit.values, rtol=1e-6)


@pytest.mark.parametrize("key, line", [("prior_width", "prior_width = 0.5"),
                                       ("held_by_prior", 'held_by_prior = ["nope"]'),
                                       ("prior_centre", "prior_centre = [-1.0, 1.0]")])
def test_a_malformed_prior_record_is_refused(key, line):
    data, names = _thrust_trials()
    text = robots.dump(calibrate.calibrated(KF, calibrate.fit(KF, data, names=names, leave_one_out=False), data))
    old = next(x for x in text.splitlines() if x.startswith(key + " ="))
    with pytest.raises(ValueError, match=rf"\[calibration\] {key}"):
        robots.loads(text.replace(old, line), "bad")


def test_cli_says_what_the_prior_holds_and_refuses_a_bad_width(tmp_path, capsys):
    data, names = _thrust_trials()
    csv = tmp_path / "trials.csv"
    csv.write_text("trial,frequency_hz,wavelength_mm,envelope_scale,thrust_n\n" + "".join(
        f"{t.label},{t.frequency!r},{t.wavelength * 1e3!r},{t.envelope_scale!r},{t.value('thrust')!r}\n"
        for t in data.trials))
    out = tmp_path / "kf.toml"
    base = ["calibrate", "--preset", "knifefish8", "--trials", str(csv), "--params", ",".join(names), "--out", str(out)]
    assert main(base + ["--prior-width", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--prior-width 1.0 must be a factor above 1" in err and not out.exists()
    assert main(base + ["--strict"]) == 2
    assert "drag_area_mm2" in capsys.readouterr().err and not out.exists()
    assert main(base + ["--json", "--quiet"]) == 0
    doc = json.loads(capsys.readouterr().out)
    held = {p["name"]: p["held_by_prior"] for p in doc["parameters"]}
    assert held == {"fin_normal_coefficient": False, "drag_area_mm2": True} and doc["held_by_prior"] == ["drag_area_mm2"]
    assert doc["prior"]["width"] == 3.0 and "held_by_prior = [\"drag_area_mm2\"]" in out.read_text()
    assert main(base + ["--quiet"]) == 0
    table = capsys.readouterr().out
    row = next(line for line in table.splitlines() if line.startswith("drag_area_mm2"))
    assert "held by the prior" in row and "factor 3 at one sd" in table


# ----------------------------------------------------------------------------- coverage (slow)

TRUTH_FACTORS = (1.5, 0.7, 1.3, 0.6)  # of carangiform4's normal drag, tangential drag, added mass, edge flux
NOISE = (0.05, 0.01, 0.05)  # log speed, heading rate (rad/s), log power


def _coverage(seeds, trials_count=12):
    from diffgait import design

    pre = robots.get_preset("carangiform4")
    names = calibrate.DEFAULTS["multibody"]
    truth = np.array([getattr(pre, calibrate.FIELDS[n][0]) * f for n, f in zip(names, TRUTH_FACTORS)])
    rows = [dataclasses.replace(t, measured=(("speed", 1.0), ("heading_rate", 0.0), ("power", 1.0)),
                                power_kind="mechanical") for t in design.suggest(pre, trials_count).trials]
    q = ("speed", "heading_rate", "power")
    ev = calibrate._evaluator(pre, "multibody", names, q, "paper",
                              calibrate.check_trials(pre, trials.Trials(tuple(rows), "s", ""), "multibody"))
    logs = np.asarray(ev(np.log(truth))[0])  # the model's own predictions at the truth
    inside = np.zeros((2, len(names)))
    for seed in range(seeds):
        y = logs + np.random.default_rng(seed).normal(size=logs.shape) * np.array(NOISE)
        data = trials.Trials(tuple(dataclasses.replace(r, measured=(
            ("speed", float(np.exp(y[i, 0]))), ("heading_rate", float(y[i, 1])), ("power", float(np.exp(y[i, 2])))))
            for i, r in enumerate(rows)), f"seed {seed}", "0" * 64)
        fit = calibrate.fit(pre, data, names=names, leave_one_out=False)
        assert fit.method == ("profile",) * len(names)
        inside[0] += (fit.low <= truth) & (truth <= fit.high)
        lap = np.exp(np.log(fit.values) + np.outer([-1, 1], fit.quantile * np.sqrt(np.diag(fit.log_covariance))))
        inside[1] += (lap[0] <= truth) & (truth <= lap[1])
    return inside / seeds


@pytest.mark.slow
def test_the_95_percent_intervals_cover_the_truth_in_90_to_99_percent_of_100_seeds():
    profile, laplace = _coverage(100)
    print(f"coverage over 100 seeds, profile {profile.round(2).tolist()}, Laplace {laplace.round(2).tolist()}")
    assert np.all((0.90 <= profile) & (profile <= 0.99)), profile
    assert laplace[2] < 0.9 or laplace[3] < 0.9, laplace  # the quadratic interval under-covers the curved pair


def test_levenberg_marquardt_steps_around_a_point_the_model_cannot_differentiate():
    """A trial point whose Jacobian is not finite (the hull's solve failing far out) is a failed
    step: the damping grows and a shorter step is taken, so the fit ends at the finite minimum."""
    from diffgait import _lsq

    def residuals(theta):  # minimum at theta = 1; beyond 1.5 the model's derivative is NaN
        r = np.array([theta[0] - 1.0])
        J = np.array([[0.5 if theta[0] < 1.5 else np.nan]])  # half the slope: Gauss-Newton overshoots
        return r, J, None

    # from -5 the first step lands at 5, a lower cost (8 against 18) where the derivative is NaN
    theta, r, J, _, cost, _ = _lsq.levenberg_marquardt(residuals, np.array([-5.0]), 50, max_step=10.0)
    assert np.all(np.isfinite(J)) and theta[0] == pytest.approx(1.0, abs=1e-8) and cost < 1e-15
