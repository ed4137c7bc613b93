"""``diffgait suggest``: a first design and the c-optimal next trials, within every servo limit."""

import dataclasses
import json
import math

import jax.numpy as jnp
import numpy as np
import pytest

from diffgait import calibrate, chain, design, robots, trials
from diffgait.cli import main

FIN = robots.PRESETS["knifefish8"]


def _within_every_limit(preset, t):
    """An independent check of one suggested trial: its gait reaches (``gait_of``), and on a
    dense table (1024 instants a period) every joint stays within its angle limit and its
    servo's speed (the rate by central differences)."""
    params = calibrate.gait_of(preset, t)
    n = 1024
    period = 1 / t.frequency
    times = jnp.asarray(np.arange(n + 2) * period / n)
    angles = np.asarray(chain.preset_angles(times, preset, params, "paper"))
    rate = (angles[2:] - angles[:-2]) / (2 * period / n)
    limits = np.asarray(preset.ray_limits)
    return bool(np.all(np.max(np.abs(angles), axis=0) <= limits) and np.max(np.abs(rate)) <= preset.speed_limit)


@pytest.mark.slow
def test_a_first_design_spreads_within_every_servo_limit(tmp_path, capsys):
    out = tmp_path / "plan.csv"
    assert main(["suggest", "--preset", "knifefish8", "--n", "6", "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["criterion"] == "first design" and len(doc["trials"]) == 6
    plan = design.read_plan(out)  # ready for simulate --trials or the tank
    got = plan.trials.trials
    assert [t.frequency for t in got] == [r["frequency_hz"] for r in doc["trials"]]
    for t in got:
        assert _within_every_limit(FIN, t), t
        lo, hi = FIN.frequency_range
        assert lo <= t.frequency <= hi and FIN.wavelength_bounds[0] <= t.wavelength <= FIN.wavelength_bounds[1]
    f = [t.frequency for t in got]
    assert max(f) / min(f) > 2 and len({t.m for t in got}) == 6  # spread, not clustered
    assert len({t.envelope_scale for t in got}) >= 4
    again = design.suggest(FIN, 6, seed=0)
    other = design.suggest(FIN, 6, seed=1)
    assert [t.frequency for t in again.trials] == f and [t.frequency for t in other.trials] != f


@pytest.mark.slow
def test_a_slower_servo_moves_the_design_within_it():
    slow = dataclasses.replace(FIN, speed_limit=math.radians(120.0))
    fast = design.suggest(FIN, 8)
    assert not all(_within_every_limit(slow, t) for t in fast.trials)  # the test can fail
    s = design.suggest(slow, 8)
    assert s.candidates < fast.candidates
    assert all(_within_every_limit(slow, t) for t in s.trials)


def _synthetic_trials(rows: int = 5) -> trials.Trials:
    """Speeds of the fin model at the robot's coefficients on the first design's gaits, with a
    seeded 3 % scatter."""
    first = design.suggest(FIN, rows, seed=3)
    rng = np.random.default_rng(0)
    lines = ["trial,frequency_hz,wavelength_mm,m,harmonics,envelope_scale,speed_m_s"]
    for t, u in zip(first.trials, first.speed):
        v = u * math.exp(0.03 * rng.standard_normal())
        lines.append(f"{t.label},{t.frequency:g},{t.wavelength * 1e3:g},{t.m:g},{t.harmonics},{t.envelope_scale:g},"
                     f"{v:.6g}")
    return trials.parse("\n".join(lines) + "\n", "synthetic")


@pytest.mark.slow
def test_the_next_trials_are_c_optimal_for_the_optimum_s_speed():
    data = _synthetic_trials()
    both = design.suggest(FIN, 3, data, names=("fin_normal_coefficient", "drag_area_mm2"))
    assert both.note == ""  # speed alone fixes C_N / S; calibrate's prior holds the rest (its posterior)
    assert both.after[1] - both.after[0] < both.before[1] - both.before[0]
    names = ("fin_normal_coefficient",)
    s = design.suggest(FIN, 3, data, names=names)
    assert s.note == ""
    assert s.criterion == "c-optimal" and len(s.trials) == 3
    lo0, hi0 = s.before
    lo1, hi1 = s.after
    assert lo0 < s.optimum_speed < hi0 and lo1 < s.optimum_speed < hi1 and hi1 - lo1 < hi0 - lo0
    old = {(t.frequency, t.wavelength, t.m, t.envelope_scale) for t in data.trials}
    assert not old & {(t.frequency, t.wavelength, t.m, t.envelope_scale) for t in s.trials}
    assert all(_within_every_limit(FIN, t) for t in s.trials)
    # the first pick, by direct inversion: no other candidate leaves the optimum's variance lower
    fit = calibrate.fit(FIN, data, names=names, leave_one_out=False, profile=False)
    base = calibrate.calibrated(FIN, fit, data)
    theta = np.log([float(getattr(base, calibrate.FIELDS[k][0])) for k in names])
    pool = design.candidates(FIN)
    gaits = [calibrate.gait_of(FIN, t) for t in pool]
    speed, jac, margin = design._evaluate(FIN, "fin", names, "paper", gaits, theta, design.CANDIDATES)
    g = jac[[i for i, t in enumerate(pool) if t.frequency == s.optimum.frequency and t.m == s.optimum.m][0]]
    info = np.linalg.inv(fit.log_covariance)
    var = {i: g @ np.linalg.inv(info + np.outer(jac[i], jac[i]) / s.scatter**2) @ g
           for i in range(len(pool)) if margin[i] >= design.HEADROOM and speed[i] > 0}
    first = [i for i, t in enumerate(pool) if (t.frequency, t.m) == (s.trials[0].frequency, s.trials[0].m)][0]
    assert var[first] == pytest.approx(min(var.values()), rel=1e-9)
    # a robot file calibrated on the same trials stands in for them
    same = design.suggest(base, 3)
    assert same.criterion == "c-optimal" and same.names == names
    assert [t.frequency for t in same.trials] == [t.frequency for t in s.trials]
    assert same.after == pytest.approx(s.after, rel=1e-6)


@pytest.mark.parametrize("argv, says", [(["--n", "0"], "--n 0 must be from 1 to 50"),
                                        (["--n", "51"], "--n 51 must be from 1 to 50"),
                                        (["--seed", "-1"], "--seed -1")])
def test_bad_options_are_refused_in_one_line(argv, says, capsys):
    assert main(["suggest", "--preset", "knifefish8", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err


def test_a_trials_file_that_fails_its_checks_is_refused_in_one_line(tmp_path, capsys):
    bad = tmp_path / "t.csv"
    bad.write_text("frequency_hz,wavelength_mm,speed_m_s\n1,400,0.1\n1.2,400,-0.1\n")
    assert main(["suggest", "--preset", "knifefish8", "--trials", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "row 2 (line 3), column speed_m_s" in err
