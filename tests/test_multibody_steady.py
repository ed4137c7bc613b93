"""The free-swimming body's periodic steady state (diffgait.multibody) on random and mirrored gaits.

Oracles: the mirror image. The non-harmonic wave of shape 1/m is the wave of shape m mirrored
and shifted by half a period (``b_j(1/m) = (-1)^(j+1) b_j(m)``, checked below), so the two
gaits must swim at the same speed and turn at opposite rates; the solver starts the two from
states that are not mirror images of each other (its start is taken at t = 0 of each gait), so
only a truly converged state passes. And the honesty of ``ok``: every gait of a fixed sample of
200 that the servos can play (waves of 0.5 to 4 body lengths, m from 0.5 to 2) reaches the
steady state, and its mirror partner agrees with it.

The body is the README's fish4 (``tests/fixtures/robots/fish4.toml``) without its joint names,
called as tests/test_multibody.py calls ``swim`` (24 steps, a wavelength, three harmonics on
a five-segment body), so the whole suite compiles the solve once.
"""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from diffgait import chain, multibody, nonharmonic, robots

FISH4 = robots.load(Path(__file__).parent / "fixtures" / "robots" / "fish4.toml")
BODY = dataclasses.replace(multibody.preset_body(FISH4), joint_names=None)
L = FISH4.body_length  # m
X = np.cumsum(np.asarray(BODY.lengths))[:-1]  # the joints, m from the nose
H = 3
F = 1.0  # Hz
SWIM = dict(steps_per_cycle=24)


def wave_harmonics(lam, m, a):
    """Joint k swings as ``a (0.25 + 0.75 (x_k / L)^2) W_m(2 pi f t - 2 pi x_k / lam)`` with the
    three-term non-harmonic wave W_m (rad; lam m)."""
    b = np.asarray(nonharmonic.harmonic_coefficients(float(m), H), dtype=float)
    amp_k = a * (0.25 + 0.75 * (X / L) ** 2)
    phi = -2 * math.pi * X / lam
    j = np.arange(1, H + 1)
    amp = amp_k[:, None] * np.abs(b)[None, :]
    phase = j[None, :] * phi[:, None] + np.where(b < 0, math.pi, 0.0)[None, :]
    return chain.JointHarmonics(np.zeros(len(X)), amp, phase, None, None)


def joint_angles(h, t, rate=False):
    """(len(t), J): the joint angles (rad) of harmonics h (zero mean) at times t (s), or with
    ``rate`` their rates (rad/s)."""
    w = 2 * math.pi * F * np.arange(1, H + 1)
    arg = w * np.asarray(t)[:, None, None] + h.phase
    return np.sum(h.amplitude * (w * np.cos(arg) if rate else np.sin(arg)), axis=-1)


def playable(h) -> bool:
    """Whether fish4's servos play it: peak angle and rate within their limits (64 samples)."""
    t = np.arange(64) / (64 * F)
    q = joint_angles(h, t)
    qd = joint_angles(h, t, rate=True)
    return np.abs(q).max() <= FISH4.angle_limit and np.abs(qd).max() <= FISH4.speed_limit


def sample(n, seed=16):
    """n playable gaits (lam, m, a), lam 0.5 to 4 L, m 0.5 to 2, a up to what the servos play."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        g = (rng.uniform(0.5, 4.0) * L, rng.uniform(0.5, 2.0), rng.uniform(0.05, 0.6))
        if playable(wave_harmonics(*g)):
            out.append(g)
    return out


def swim_pairs(gaits):
    """(result, mirror's result) per gait, the mirror at 1/m."""
    out = []
    for lam, m, a in gaits:
        pair = [multibody.swim(BODY, wave_harmonics(lam, mm, a), F, wavelength=lam, **SWIM) for mm in (m, 1 / m)]
        out.append(tuple({k: np.asarray(v) for k, v in r._asdict().items()} for r in pair))
    return out


GRID = [(k * L, m, a) for k in (0.5, 1.0, 2.0, 4.0) for m in (0.6, 0.8) for a in (0.15, 0.35)]


@pytest.fixture(scope="module")
def grid():
    return swim_pairs(GRID)


@pytest.fixture(scope="module")
def random_pairs():
    return swim_pairs(sample(100))


def test_the_mirror_gait_is_the_wave_mirrored_half_a_period_later():
    """The premise of the oracle: the 1/m gait's joint angles are minus the m gait's half a
    period later, to round-off."""
    t = np.linspace(0, 1, 50)
    for lam, m, a in GRID[:4]:
        q = [joint_angles(wave_harmonics(lam, mm, a), tt) for mm, tt in ((m, t + 0.5), (1 / m, t))]
        np.testing.assert_allclose(q[1], -q[0], atol=1e-12)
        assert np.abs(q[0]).max() > 0.05  # the joints do move


def test_mirror_pairs_swim_alike_and_turn_opposite_on_a_grid(grid):
    """m in {0.6, 0.8} against 1/m at 0.5, 1, 2 and 4 body lengths and two amplitudes: the
    same speed to 1e-6 and opposite heading rates, every gait converged and turning."""
    for (lam, m, a), (r, s) in zip(GRID, grid):
        where = f"lambda {lam / L:g} L, m {m:g}, a {a:g} rad"
        assert bool(r["ok"]) and bool(s["ok"]), where
        assert float(r["speed"]) > 0, where  # a forward wave swims head first
        np.testing.assert_allclose(float(s["speed"]), float(r["speed"]), rtol=1e-6, err_msg=where)
        turn = abs(float(r["heading_rate"]))
        assert turn * L > 1e-4 * float(r["speed"]), where  # the skewed wave does turn the body
        assert abs(float(s["heading_rate"]) + float(r["heading_rate"])) <= 1e-6 * turn, where
        for k in ("power", "lateral_recoil", "yaw_recoil", "strouhal"):
            np.testing.assert_allclose(float(s[k]), float(r[k]), rtol=1e-5, err_msg=f"{k}, {where}")


def test_every_gait_of_a_fixed_random_sample_converges(random_pairs):
    """200 gaits (100 and their mirror images): all converge, and every mirror pair agrees."""
    ok = np.asarray([[bool(r["ok"]), bool(s["ok"])] for r, s in random_pairs])
    assert ok.mean() == 1.0, f"{ok.mean():.3f} of 200 gaits converged"
    speed = np.asarray([[float(r["speed"]), float(s["speed"])] for r, s in random_pairs])
    turn = np.asarray([[float(r["heading_rate"]), float(s["heading_rate"])] for r, s in random_pairs])
    scale = np.maximum(np.abs(speed[:, 0]), 1e-3 * F * L)  # m/s; a gait may make almost no thrust
    assert np.all(np.abs(speed[:, 1] - speed[:, 0]) <= 1e-6 * scale)
    assert np.all(np.abs(turn[:, 1] + turn[:, 0]) * L <= 1e-6 * scale)
    assert np.ptp(speed) > 0.05 and np.abs(turn).max() > 0.01  # the sample spans slow to fast, straight to turning


@pytest.mark.slow
def test_an_unconverged_gait_is_flagged_by_simulate_and_sweeps(monkeypatch, capsys):
    """With a tolerance no state meets (rtol = 0, the same compiled solve), simulate --engine
    multibody says so in its JSON and in one warning line, and a sweep's multibody objective
    gives no number for the point (its summary line counts it); with the default, neither."""
    from diffgait import sweep
    from diffgait.cli import main

    argv = ["simulate", "--engine", "multibody", "--preset", "carangiform4", "--json"]
    objective = sweep.make_objective("speed", "carangiform4")
    params = robots.get_preset("carangiform4").gait_params()
    assert main(argv) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["converged"] is True and multibody.UNCONVERGED not in out.err
    assert math.isfinite(float(objective(params)))
    real = multibody.swim
    monkeypatch.setattr(multibody, "swim", lambda *a, **k: real(*a, **{**k, "rtol": 0.0}))
    assert main(argv) == 0
    out = capsys.readouterr()
    doc = json.loads(out.out)
    assert doc["converged"] is False and doc["warnings"] == [multibody.UNCONVERGED]
    assert out.err.count("diffgait: warning:") == 1 and multibody.UNCONVERGED in out.err
    assert math.isnan(float(objective(params)))
