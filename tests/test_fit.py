"""The fit (diffgait.fit): bounded m, the model against numpy, recovery of known waves (exact
body frame; through the whole pipeline with drift, noise and gaps; backward), the lamprey
against an independent estimate, the mapping onto presets, and the ``fit`` CLI.

Every fit here has 20 stations and 65-96 frames, so all of them share one compiled optimiser.
"""

import dataclasses
import json
import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from jax.test_util import check_grads
from scipy import signal

import _synth
from diffgait import cli, data, datasets, fit, nonharmonic, bodyframe, robots

LAMPREY = datasets.path("lamprey")
TRUE = dict(env=(0.01, 0.02, 0.06), k=1.4, f=2.5, m=1.6, n=3, phi0=0.3)


@given(st.floats(-30, 30))
def test_m_bounded_symmetric_and_invertible(u):
    m = float(fit.m_from_u(jnp.asarray(u)))
    lo, hi = nonharmonic.M_RANGE
    assert lo <= m <= hi
    assert float(fit.m_from_u(jnp.asarray(-u))) == pytest.approx(1 / m, rel=1e-12)
    if abs(u) < 15:
        assert float(fit.u_from_m(jnp.asarray(m))) == pytest.approx(u, abs=1e-8)
    g = float(jax.grad(fit.m_from_u)(jnp.asarray(u)))
    assert math.isfinite(g) and g >= 0


def _params(backward=False, **kw):
    v = {**TRUE, **kw}
    return fit.WaveParams(envelope=jnp.asarray(v["env"]), wavenumber=jnp.asarray([v["k"]]),
                          frequency=jnp.asarray(v["f"]), m=jnp.asarray(v["m"]), phase0=jnp.asarray(v["phi0"]),
                          offset=jnp.asarray([0.01, -0.02, 0.0]), harmonics=v["n"], backward=backward)


@pytest.mark.parametrize("backward", [False, True])
def test_model_matches_numpy_closed_form(backward):
    X = np.linspace(0, 1, 9)
    t = np.linspace(0, 0.7, 11)
    got = np.asarray(fit.wave_model(_params(backward), X, t[:, None]))
    want = _synth.wave_np(X, t[:, None], TRUE["env"], TRUE["k"], TRUE["f"], TRUE["m"], 3, TRUE["phi0"], backward,
                          offset=(0.01, -0.02, 0.0))
    np.testing.assert_allclose(got, want, atol=1e-13)


def test_model_gradients():
    X = jnp.linspace(0, 1, 5)
    t = jnp.linspace(0, 0.5, 4)[:, None]

    @jax.jit
    def f(env, k, freq, m, phi):
        p = dataclasses.replace(_params(), envelope=env, wavenumber=k, frequency=freq, m=m, phase0=phi)
        return jnp.sum(fit.wave_model(p, X, t) ** 2)

    check_grads(f, (jnp.asarray(TRUE["env"]), jnp.asarray([1.4]), jnp.asarray(2.5), jnp.asarray(1.6),
                    jnp.asarray(0.3)), order=1, modes=("fwd", "rev"), atol=1e-6, rtol=1e-6)


def _mid_from_truth(frames=80, points=20, **kw):
    t, _, body = _synth.make_points(frames=frames, points=points, **kw)
    L = 0.2
    return bodyframe.Midlines(t=t, frame=np.arange(frames), s=np.linspace(0, 1, points), x=body[..., 0] / L,
                         y=body[..., 1] / L, mask=np.ones((frames, points), bool), length=L, unit="m", fps=50.0,
                         heading=np.zeros(frames), source="synthetic")


@pytest.mark.slow
def test_fit_recovers_exact_body_frame():
    mid = _mid_from_truth()
    res = fit.fit_midlines(mid)
    p = res.params
    assert float(p.frequency) == pytest.approx(TRUE["f"], rel=1e-5)
    assert float(p.wavelength) == pytest.approx(1 / TRUE["k"], rel=1e-4)
    assert float(p.m) == pytest.approx(TRUE["m"], abs=2e-3)
    np.testing.assert_allclose(np.asarray(p.envelope), TRUE["env"], atol=5e-4)
    assert res.stats["r2"] > 0.99999 and not p.backward
    rep = fit.fit_report(res)
    assert rep["rms_mm"] == pytest.approx(rep["rms_body_lengths"] * 200, rel=1e-9)
    assert rep["body_length_mm"] == pytest.approx(200.0)


@pytest.fixture(scope="module")
def pipeline_fit():
    t, xy, _ = _synth.make_points(frames=100, points=12, noise=0.0005, missing=0.05, turn_rate=0.25,
                                  velocity=(0.15, -0.05), seed=3)
    rec = data.Recording(t=t, frame=np.arange(t.size), xy=xy, mask=np.isfinite(xy).all(-1),
                         point_names=tuple(f"p{i}" for i in range(12)), unit="m", fps=50.0, source="synthetic")
    return fit.fit_midlines(bodyframe.preprocess(rec, steady=None))


@pytest.mark.slow
def test_fit_recovers_through_pipeline(pipeline_fit):
    # heading turning 0.5 rad, drift, 0.5 mm noise (0.25% L), 5% of points missing, m = 1.6
    res = pipeline_fit
    rep = fit.fit_report(res)
    assert rep["frequency_hz"] == pytest.approx(TRUE["f"], rel=5e-3)
    assert rep["wavelength_body_lengths"] == pytest.approx(1 / TRUE["k"], rel=0.03)
    assert rep["m"] == pytest.approx(TRUE["m"], abs=0.15)
    tail = sum(TRUE["env"]) * nonharmonic.wave_peak(TRUE["m"], 3)
    assert rep["tail_amplitude_body_lengths"] == pytest.approx(tail, rel=0.08)
    assert rep["r2"] > 0.97 and rep["direction"] == "forward"
    se = rep["uncertainty"]["stderr"]
    assert 0 < se["frequency_hz"] < 0.01 * TRUE["f"] and 0 < se["m"] < 0.3
    assert rep["uncertainty"]["stderr"]["m"] >= rep["uncertainty"]["stderr_naive"]["m"]


@pytest.mark.slow
def test_cycle_jackknife():
    # noise-free exact data: every delete-one-cycle refit recovers the truth, so the spread vanishes
    jk = fit.cycle_jackknife(fit.fit_midlines(_mid_from_truth()))
    assert jk["blocks"] == 7 and jk["block_cycles"] == 0.5  # 3.95 cycles: half-cycle blocks
    assert jk["stderr"]["frequency_hz"] < 1e-5 and jk["stderr"]["m"] < 1e-3
    assert jk["stderr"]["wavelength_body_lengths"] < 1e-4


@pytest.mark.slow
def test_cycle_jackknife_sees_noise(pipeline_fit):
    jk = fit.cycle_jackknife(pipeline_fit)
    se = jk["stderr"]
    assert jk["blocks"] == 7
    assert 1e-5 < se["frequency_hz"] < 0.02 and 1e-4 < se["m"] < 0.2
    assert abs(float(pipeline_fit.params.frequency) - TRUE["f"]) < 5 * se["frequency_hz"] + 2e-3


@pytest.mark.slow
def test_fit_detects_backward_wave():
    t, xy, _ = _synth.make_points(frames=100, points=12, backward=True, m=0.7, noise=0.0003, seed=5)
    rec = data.Recording(t=t, frame=np.arange(t.size), xy=xy, mask=np.isfinite(xy).all(-1),
                         point_names=tuple(f"p{i}" for i in range(12)), unit="m", fps=50.0, source="synthetic")
    rep = fit.fit_report(fit.fit_midlines(bodyframe.preprocess(rec, steady=None)))
    assert rep["direction"] == "backward"
    assert rep["wavelength_body_lengths"] == pytest.approx(1 / TRUE["k"], rel=0.03)
    assert rep["m"] == pytest.approx(0.7, abs=0.12)


@pytest.fixture(scope="module")
def lamprey():
    mid = bodyframe.preprocess(data.load(LAMPREY))
    return fit.fit_midlines(mid)


def _independent(mid):
    """Frequency: median over fully valid stations of the scipy periodogram peak (zero-padded);
    wavelength: complex demodulation at that frequency per station, phase slope by least squares
    over the stations with at least a quarter of the largest amplitude (the head barely moves)."""
    peaks = []
    for k in range(mid.y.shape[1]):
        if mid.mask[:, k].all():
            fr, pw = signal.periodogram(mid.y[:, k], fs=mid.fps, nfft=8192, detrend="linear", window="hann")
            peaks.append(fr[np.argmax(pw)])
    f_ind = float(np.median(peaks))
    M = mid.mask
    mean = np.where(M, mid.y, 0).sum(axis=0) / M.sum(axis=0)
    c = (np.where(M, mid.y - mean, 0.0) * np.exp(-2j * np.pi * f_ind * mid.t)[:, None]).sum(axis=0)
    use = np.abs(c) > 0.25 * np.abs(c).max()
    ph = np.unwrap(np.angle(c[use]))
    xbar = np.where(M, mid.x, 0).sum(axis=0)[use] / M.sum(axis=0)[use]
    slope = np.linalg.lstsq(np.stack([xbar, np.ones(use.sum())], axis=1), ph, rcond=None)[0][0]
    return f_ind, 2 * np.pi / abs(slope), slope


def test_lamprey_fit_against_independent_estimate(lamprey):
    rep = fit.fit_report(lamprey)
    assert rep["r2"] >= 0.8
    assert rep["body_length_mm"] == pytest.approx(155, abs=3)
    f_ind, lam_ind, slope = _independent(lamprey.midlines)
    assert rep["frequency_hz"] == pytest.approx(f_ind, rel=0.03)
    assert rep["wavelength_body_lengths"] == pytest.approx(lam_ind, rel=0.05)
    # y = A sin(w t + psi(x)) demodulates to angle psi - pi/2; a tailward wave has psi = -2 pi x / lambda
    assert rep["direction"] == "forward" and slope < 0


def test_zebrafish_fit_against_independent_estimate():
    # sparse SLEAP tracks with low-score points; 80 frames keep the compiled shape of the other fits
    mid = bodyframe.preprocess(datasets.load("zebrafish"), frames=(10, 90))
    assert mid.mask.mean() < 0.95  # gaps are masked, not zero
    rep = fit.fit_report(fit.fit_midlines(mid))
    f_ind, lam_ind, slope = _independent(mid)
    assert rep["frequency_hz"] == pytest.approx(f_ind, rel=0.02)
    assert rep["wavelength_body_lengths"] == pytest.approx(lam_ind, rel=0.1)
    assert rep["r2"] >= 0.5 and rep["direction"] == "forward" and slope < 0
    assert rep["body_length_mm"] is None and rep["body_length_px"] > 0 and rep["rms_mm"] is None


def test_to_preset_respects_limits(lamprey):
    preset = robots.get_preset("knifefish8")
    pg = fit.to_preset(lamprey, preset)
    lim = np.asarray(preset.ray_limits)
    assert np.all(np.abs(pg.angles) <= lim)
    assert float(pg.params.wavelength) == pytest.approx(float(lamprey.params.wavelength) * 0.28, rel=1e-12)
    assert pg.frequency_factor < 1  # 3.8 Hz is too fast for the servos
    speed = np.max(np.abs(np.gradient(pg.angles, pg.t, axis=0)))
    assert speed <= preset.speed_limit * 1.01
    # ten times the envelope must be scaled back to the limit exactly (eq 2 with the waveform peak)
    p10 = dataclasses.replace(lamprey.params, envelope=10 * lamprey.params.envelope)
    big = dataclasses.replace(lamprey, params=p10)
    pg = fit.to_preset(big, preset)
    peak = nonharmonic.wave_peak(float(big.params.m), 3)
    ratio = np.arcsin(np.abs(np.asarray(pg.params.envelope(preset.rays().positions))) / 0.08) * peak / lim
    assert pg.amplitude_factor < 1 and ratio.max() == pytest.approx(0.98, rel=1e-9)
    # exact ray angles: sin(theta_max) = f_e(x_i) * peak / r_i
    pg = fit.to_preset(big, preset, angle="exact")
    reach = np.abs(np.asarray(pg.params.envelope(preset.rays().positions))) * peak / 0.08
    assert np.arcsin(reach).max() / lim[0] == pytest.approx(0.98, rel=1e-9)
    assert np.abs(pg.angles).max() <= 0.98 * lim[0] * (1 + 1e-9)


def test_to_serial_preset_scales_into_joint_limits(lamprey):
    from diffgait import chain

    preset = robots.get_preset("paper-serial")
    big = dataclasses.replace(lamprey, params=dataclasses.replace(lamprey.params, envelope=4 * lamprey.params.envelope))
    pg = fit.to_preset(big, preset)
    lim = chain.preset_joint_limits(preset)
    ratio = np.abs(pg.angles).max(axis=0) / lim
    assert pg.amplitude_factor < 1 and ratio.max() <= 0.98 + 1e-3 and ratio.max() > 0.95
    assert float(pg.params.wavelength) == pytest.approx(float(lamprey.params.wavelength) * 0.3, rel=1e-12)
    # the manta's flapping chain keeps its own wave: a limit it breaks is an error, not an envelope scaled to nothing
    manta = robots.get_preset("manta")
    tight = dataclasses.replace(manta, chain=dataclasses.replace(manta.chain, joint_limits=(math.radians(60),
                                                                                          math.radians(10))))
    with pytest.raises(ValueError, match=r"joint ray2_joint2 reaches .* over its 10.00 deg limit, however far"):
        fit.to_preset(lamprey, tight)


@pytest.mark.slow
def test_cli_fit_json_and_files(lamprey, tmp_path, capsys):
    rc = cli.main(["fit", str(LAMPREY), "--json", "--to-preset", "knifefish8", "--out", str(tmp_path)])
    assert rc == 0
    rep = json.loads(capsys.readouterr().out)
    for key in ("frequency_hz", "wavelength_body_lengths", "wavelength_mm", "body_length_mm", "m", "harmonics",
                "envelope", "r2", "rms_mm", "rms_body_lengths", "frames_used", "source", "attribution"):
        assert key in rep
    assert rep["frequency_hz"] == pytest.approx(float(lamprey.params.frequency), rel=1e-9)
    assert rep["wavelength_mm"] == pytest.approx(rep["wavelength_body_lengths"] * rep["body_length_mm"], rel=1e-12)
    table = np.loadtxt(tmp_path / "gait_knifefish8.csv", delimiter=",", skiprows=1)
    assert table.shape[1] == 9 and np.abs(table[:, 1:]).max() <= 60
    assert json.loads((tmp_path / "fit.json").read_text())["to_preset"]["preset"] == "knifefish8"
    assert (tmp_path / "fit.png").stat().st_size > 10_000


def _err(argv, capsys):
    rc = cli.main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("diffgait: error: ") and err.count("\n") == 1, err
    return err


def test_cli_errors(tmp_path, capsys):
    assert "lamprey_midlines.csv: --fps 30 disagrees" in _err(["fit", str(LAMPREY), "--fps", "30"], capsys)
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert "empty.csv: is empty" in _err(["fit", str(empty)], capsys)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,frame,point,xmm,ymm\n0.02,1,1,x1,2\n")
    assert "bad.csv: line 2, column 'xmm'" in _err(["fit", str(bad)], capsys)
    nan = tmp_path / "nan.csv"
    nan.write_text("t,frame,point,xmm,ymm\n" + "".join(f"0.0{i},{i},{k},,\n" for i in range(1, 5) for k in (1, 2)))
    assert "nan.csv: every point is missing" in _err(["fit", str(nan)], capsys)
    assert "unknown preset 'nope'" in _err(["fit", str(LAMPREY), "--to-preset", "nope"], capsys)
    assert "--frames" in _err(["fit", str(LAMPREY), "--frames", "9:3"], capsys)


def test_cli_error_exit_code_names_the_line(tmp_path, capsys):
    p = tmp_path / "trunc.csv"
    p.write_text("track,frame_idx,instance.score,a.x,a.y,a.score,b.x,b.y,b.score\n,0,1,1,2,0.9,3,4,0.9\n,1,1,1\n")
    assert cli.main(["fit", str(p), "--fps", "50"]) == 2  # (the exit status of a process: tests/test_cli.py)
    assert capsys.readouterr().err.strip() == ("diffgait: error: trunc.csv: line 3 has 4 fields, the header has 9 "
                                               "(truncated file?)")


def test_experiment_quick(lamprey, tmp_path, capsys):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    import fit_recordings

    summary = fit_recordings.main(["--quick", "--out", str(tmp_path)])
    assert "lamprey" in capsys.readouterr().out
    e = summary["recordings"]["lamprey"]
    assert e["fit"]["r2"] == pytest.approx(lamprey.stats["r2"], rel=1e-9)
    assert json.loads((tmp_path / "fit_recordings.json").read_text())["attribution"].startswith("Recordings from")
    for name in ("fit_lamprey.png", "fit_envelopes.png", "fit_lamprey_knifefish8.csv"):
        assert (tmp_path / name).stat().st_size > 500
