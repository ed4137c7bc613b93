"""Serial chains on the body wave: geometry against a root finder, kinematics, harmonics, gradients."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from jax.test_util import check_grads
from scipy.optimize import brentq

import diffgait as dg
from diffgait import chain as C
from diffgait import robots

SERIAL = robots.get_preset("paper-serial")
MANTA = robots.get_preset("manta")
N = 64  # samples per period in most tests: one compiled shape


def serial_params(**kw):
    return SERIAL.gait_params(**kw)


def serial_chain(lengths=None, R=0.300):
    lengths = SERIAL.chain.link_lengths if lengths is None else lengths
    return C.Chain(jnp.asarray(lengths), jnp.asarray(R), ("joint1", "joint2", "joint3", "joint4")[: len(lengths)])


WAVES = {
    "sine-forward": dict(),
    "sine-backward": dict(backward=True),
    "nonharmonic-3": dict(m=1.5, harmonics=3),
    "spline-backward": dict(m=0.7, backward=True),
}


def _numpy_wave(params):
    """float64 numpy version of the body wave (sine, or the gait's own unit waveform)."""
    coeffs = np.asarray(params.envelope.coeffs, dtype=float)
    lam, f = float(params.wavelength), float(params.frequency)
    d = -1.0 if params.backward else 1.0

    def wave(x, t):
        ph = 2 * np.pi * f * t - d * 2 * np.pi * x / lam
        w = np.sin(ph) if params.m is None else float(params.waveform(jnp.asarray(ph)))
        return np.polynomial.polynomial.polyval(x, coeffs) * w

    return wave


@pytest.mark.parametrize("name", list(WAVES))
def test_joints_on_wave_and_links_kept_forward_kinematics(name):
    params = serial_params(**WAVES[name])
    ch = serial_chain()
    t = C.cycle_times(float(params.frequency), N)
    pts = C.chain_joints(t, ch, params)
    r = np.asarray(ch.link_lengths)
    # the solve: every joint on the wave, every link its length
    y_wave = C.chain_wave(params)(pts[..., 0], t[:, None])
    np.testing.assert_allclose(pts[..., 1], y_wave, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(np.diff(pts, axis=-2), axis=-1), np.broadcast_to(r, (N, 2)), rtol=1e-12)
    # forward kinematics of the relative angles from P_0 reproduces the joints, on the wave
    rel = C.relative_angles(pts)
    fk = C.forward_kinematics(rel, ch.link_lengths, base=pts[:, 0])
    np.testing.assert_allclose(fk, pts, atol=1e-9 * r.min())
    y_fk = C.chain_wave(params)(fk[..., 0], t[:, None])
    assert np.max(np.abs(fk[..., 1] - y_fk)) < 1e-6 * r.min()
    np.testing.assert_allclose(np.linalg.norm(np.diff(fk, axis=-2), axis=-1), np.broadcast_to(r, (N, 2)), rtol=1e-12)


@pytest.mark.parametrize("name", ["sine-forward", "nonharmonic-3"])
def test_joints_match_an_independent_root_finder(name):
    params = serial_params(**WAVES[name])
    wave = _numpy_wave(params)
    ch = serial_chain()
    t = C.cycle_times(float(params.frequency), N)
    pts = np.asarray(C.chain_joints(t, ch, params))
    for k in (0, 7, 23, 40, 51):
        x0, y0 = 0.0, wave(0.0, t[k])
        for i, r in enumerate(np.asarray(ch.link_lengths)):
            x = brentq(lambda x: (x - x0) ** 2 + (wave(x, t[k]) - y0) ** 2 - r**2, x0 + 1e-12, x0 + r, xtol=1e-15)
            assert pts[k, i + 1, 0] == pytest.approx(x, abs=1e-12)
            x0, y0 = x, wave(x, t[k])


def test_first_crossing_is_taken_on_a_wiggly_wave():
    # a short wave with a large envelope leaves and re-enters the first link's circle
    params = dg.GaitParams(dg.PolynomialEnvelope(jnp.asarray([0.05])), jnp.asarray(0.08), jnp.asarray(1.0))
    ch = C.Chain(jnp.asarray([0.1, 0.1]))
    t = C.cycle_times(1.0, N)
    pts = np.asarray(C.chain_joints(t, ch, params))
    wave = _numpy_wave(params)
    for k in (0, 9, 33):
        x0, y0 = 0.0, wave(0.0, t[k])
        xs = np.linspace(x0, x0 + 0.1, 20001)
        g = (xs - x0) ** 2 + (wave(xs, t[k]) - y0) ** 2 - 0.01
        first = xs[np.argmax(g >= 0)]
        assert pts[k, 1, 0] == pytest.approx(first, abs=2e-5)


def test_small_amplitude_relative_angles_are_slope_differences():
    # as the envelope -> 0 the chain lies along x with joints at X_i = r_1 + ... + r_i and link
    # i at the chord slope (y(X_i) - y(X_{i-1})) / r_i; relative angles are their differences
    lengths = np.array([0.05, 0.04, 0.03])
    X = np.concatenate([[0.0], np.cumsum(lengths)])
    ch = C.Chain(jnp.asarray(lengths))
    t = C.cycle_times(1.0, N)
    errs = []
    for eps in (1e-3, 1e-4):
        params = dg.GaitParams(dg.PolynomialEnvelope(jnp.asarray([eps, 0.0, 10 * eps])), jnp.asarray(0.4), jnp.asarray(1.0))
        y = np.asarray(C.chain_wave(params)(jnp.asarray(X), t[:, None]))
        slope = np.diff(y, axis=-1) / lengths
        expect = np.diff(np.concatenate([np.zeros((N, 1)), slope], axis=-1), axis=-1)
        rel = np.asarray(C.chain_angles(t, ch, params))
        errs.append(np.max(np.abs(rel - expect)) / np.max(np.abs(expect)))
    assert errs[1] < 1e-5
    assert errs[1] < errs[0] / 50  # the relative error falls like eps^2


@pytest.mark.parametrize("m, harmonics", [(None, None), (1.5, 3)])
def test_backward_mirrors_forward_in_phase(m, harmonics):
    ch = serial_chain()
    fwd = serial_params(m=m, harmonics=harmonics)
    bwd = serial_params(m=m, harmonics=harmonics, backward=True)
    t = C.cycle_times(float(fwd.frequency), N)
    a_f = np.asarray(C.chain_angles(t, ch, fwd))
    a_b = np.asarray(C.chain_angles(-t, ch, bwd))
    np.testing.assert_allclose(a_b, -a_f, atol=1e-12)
    h_f = C.joint_harmonics(a_f, 3)
    h_b = C.joint_harmonics(np.asarray(C.chain_angles(t, ch, bwd)), 3)
    np.testing.assert_allclose(h_b.amplitude, h_f.amplitude, atol=1e-12)
    big = np.asarray(h_f.amplitude) > 1e-6
    wrap = lambda a: np.angle(np.exp(1j * a))
    np.testing.assert_allclose(wrap(np.asarray(h_b.phase) + np.asarray(h_f.phase))[big], 0.0, atol=1e-9)


def test_even_harmonics_vanish_only_for_half_wave_symmetric_waves():
    ch = serial_chain()
    sine = C.chain_harmonics(ch, serial_params(), n_harmonics=4, samples=N)
    np.testing.assert_allclose(sine.amplitude[:, 1::2], 0.0, atol=1e-12)
    np.testing.assert_allclose(sine.mean, 0.0, atol=1e-12)
    skew = C.chain_harmonics(ch, serial_params(m=1.5, harmonics=3), n_harmonics=4, samples=N)
    assert np.all(np.asarray(skew.amplitude[:, 1]) > 1e-3 * np.asarray(skew.amplitude[:, 0]))
    # the joint angles are not sinusoids: higher harmonics carry a measurable share
    assert np.all((np.asarray(sine.higher_fraction) > 1e-6) & (np.asarray(sine.higher_fraction) < 0.05))


def test_joint_harmonics_against_numpy_fft():
    rng = np.random.default_rng(3)
    n = 48
    sig = rng.normal(size=(n, 3))
    h = C.joint_harmonics(sig, 5)
    c = np.fft.rfft(sig, axis=0) / n
    np.testing.assert_allclose(h.mean, c[0].real, atol=1e-13)
    np.testing.assert_allclose(h.amplitude.T, 2 * np.abs(c[1:6]), atol=1e-13)
    # A sin(w t + phi) = A cos(phi) sin + A sin(phi) cos  <->  rfft coefficient (A/2)(sin phi - i cos phi)
    z = 2 * c[1:6]
    np.testing.assert_allclose(h.phase.T, np.arctan2(z.real, -z.imag), atol=1e-12)
    var = sig.var(axis=0)
    np.testing.assert_allclose(h.higher_fraction, 1 - (2 * np.abs(c[1])) ** 2 / (2 * var), atol=1e-12)


@given(st.floats(0.01, 1.0), st.floats(-3.0, 3.0), st.floats(0.0, 0.5), st.floats(-3.0, 3.0), st.floats(-0.2, 0.2))
def test_harmonic_drive_inverts_joint_harmonics(a1, p1, a3, p3, c):
    f = 0.5
    t = C.cycle_times(f, 32)
    sig = c + a1 * np.sin(2 * np.pi * f * t + p1) + a3 * np.sin(3 * 2 * np.pi * f * t + p3)
    h = C.joint_harmonics(sig[:, None], 3)
    assert float(h.amplitude[0, 0]) == pytest.approx(a1, abs=1e-12)
    assert float(h.amplitude[0, 2]) == pytest.approx(a3, abs=1e-12)
    np.testing.assert_allclose(C.harmonic_drive(t, h, f)[:, 0], sig, atol=1e-12)
    one = np.asarray(C.harmonic_drive(t, h, f, n_terms=1)[:, 0])
    assert np.max(np.abs(sig - one)) == pytest.approx(float(h.first_harmonic_error[0]), abs=1e-12)


def test_harmonic_drive_refuses_more_terms_than_given():
    h = C.joint_harmonics(np.sin(2 * np.pi * C.cycle_times(1.0, 16))[:, None], 3)
    for n in (0, 4, 1.5):
        with pytest.raises(ValueError, match=f"n_terms = {n} must be a whole number from 1 to 3"):
            C.harmonic_drive(jnp.asarray([0.1]), h, 1.0, n_terms=n)


def _angles_of(params_leaf, which):
    """Chain angles at three instants as a function of one wave parameter (for check_grads)."""
    t = jnp.asarray([0.1, 1.3, 2.9])
    ch = serial_chain()

    def fn(v, method="implicit"):
        kw = dict(envelope=dg.PolynomialEnvelope(jnp.stack([0.0 * v, 0.0 * v, v]) if which == "env" else SERIAL.envelope.coeffs),
                  wavelength=v if which == "lam" else jnp.asarray(1.2),
                  frequency=v if which == "f" else jnp.asarray(1 / 3.6), m=None)
        if which == "m":
            kw.update(m=v)
            return C.chain_angles(t, ch, dg.GaitParams(**kw, harmonics=3), method=method)
        return C.chain_angles(t, ch, dg.GaitParams(**kw), method=method)

    return fn


@pytest.mark.parametrize("which, value", [("env", 1.0), ("lam", 1.2), ("f", 0.3),
                                          pytest.param("m", 1.4, marks=pytest.mark.slow)])  # the largest compile
def test_implicit_gradients_pass_check_grads(which, value):
    fn = _angles_of(value, which)
    check_grads(fn, (jnp.asarray(value),), order=1, modes=("fwd", "rev"), eps=1e-5, atol=1e-7, rtol=1e-6)


@pytest.mark.slow
def test_gradients_in_link_lengths_and_time():
    params = serial_params()
    check_grads(lambda r: C.chain_angles(jnp.asarray([0.4, 2.0]), C.Chain(r), params), (jnp.asarray([0.17, 0.12]),),
                order=1, modes=("fwd", "rev"), eps=1e-6, atol=1e-7, rtol=1e-6)
    check_grads(lambda t: C.chain_angles(t, serial_chain(), params), (jnp.asarray([0.4, 2.0]),),
                order=1, modes=("fwd", "rev"), eps=1e-6, atol=1e-7, rtol=1e-6)


@pytest.mark.slow
def test_implicit_beats_a_short_unrolled_newton():
    # central differences of the converged solve are the oracle; the implicit derivative
    # matches them, an unrolled 1-step Newton differentiates an unconverged approximation
    fn = _angles_of(1.2, "lam")
    v, h = 1.2, 1e-5
    fd = (np.asarray(fn(jnp.asarray(v + h))) - np.asarray(fn(jnp.asarray(v - h)))) / (2 * h)
    implicit = np.asarray(jax.jacfwd(fn)(jnp.asarray(v)))
    np.testing.assert_allclose(implicit, fd, rtol=1e-6, atol=1e-9)
    short = np.asarray(jax.jacfwd(lambda u: fn(u, method="newton"))(jnp.asarray(v)))
    params = dataclasses.replace(serial_params(), wavelength=jnp.asarray(v))
    t = jnp.asarray([0.1, 1.3, 2.9])
    newton1 = np.asarray(C.chain_joints(t, serial_chain(), params, method="newton", newton_steps=1))
    exact = np.asarray(C.chain_joints(t, serial_chain(), params))
    assert np.max(np.abs(newton1 - exact)) > 1e-8  # one step from the chord guess has not converged
    newton1_grad = np.asarray(jax.jacfwd(
        lambda u: C.relative_angles(C.chain_joints(t, serial_chain(), dataclasses.replace(params, wavelength=u),
                                                   method="newton", newton_steps=1)))(jnp.asarray(v)))
    assert np.max(np.abs(newton1_grad - fd)) > 1e3 * np.max(np.abs(implicit - fd))
    np.testing.assert_allclose(short, fd, rtol=1e-5, atol=1e-8)  # 4 steps do converge here


def test_bad_links_and_a_chain_too_long_for_the_wave():
    params = serial_params()
    with pytest.raises(ValueError, match=r"joint 2 \(joint2\).*length 0 mm"):
        C.chain_joints(jnp.asarray([0.0]), serial_chain([0.17, 0.0]), params)
    with pytest.raises(ValueError, match=r"joint 1 \(joint1\).*-5 mm"):
        C.check_chain(serial_chain([-0.005, 0.12]), params)
    with pytest.raises(ValueError, match=r"joint 2 \(joint2\) would sit at x = .* beyond the active length R = 300 mm"):
        C.check_chain(serial_chain([0.17, 0.14]), params)
    C.check_chain(serial_chain(), params)  # 290 mm of links on R = 300 mm fits
    with pytest.raises(ValueError, match="method"):
        C.chain_joints(jnp.asarray([0.0]), serial_chain(), params, method="bisect")


def test_preset_tables_serial_and_manta():
    t = jnp.asarray(C.cycle_times(1 / 3.6, N))
    params = serial_params()
    exact = np.asarray(C.preset_angles(t, SERIAL, params, "exact"))
    np.testing.assert_allclose(exact, C.chain_angles(t, serial_chain(), params), atol=1e-14)
    paper = np.asarray(C.preset_angles(t, SERIAL, params, "paper"))
    h = C.joint_harmonics(exact, 3)
    np.testing.assert_allclose(paper, C.harmonic_drive(t, h, 1 / 3.6, n_terms=1), atol=1e-9)
    assert np.max(np.abs(paper - exact)) == pytest.approx(float(np.max(h.first_harmonic_error)), rel=1e-6)
    # the non-harmonic gait's drive keeps as many harmonics of the exact angles as the gait has terms
    nh = serial_params(m=1.5, harmonics=3)
    h3 = C.joint_harmonics(np.asarray(C.chain_angles(t, serial_chain(), nh)), 3)
    np.testing.assert_allclose(C.preset_angles(t, SERIAL, nh, "paper"), C.harmonic_drive(t, h3, 1 / 3.6), atol=1e-9)

    assert C.preset_joint_names(MANTA) == ["ray1", "ray2", "ray2_joint2", "ray3"]
    mp = MANTA.gait_params()
    tm = jnp.asarray(C.cycle_times(float(mp.frequency), N))
    table = np.asarray(C.preset_angles(tm, MANTA, mp, "exact"))
    rays = np.asarray(dg.ray_angles(tm, MANTA.rays(), mp, "exact"))
    # the flapping chain: links 170, 120 mm on eq (12), 0.001 x^2 (mm) with lambda = 1200 mm, sharing f
    eq12 = dg.GaitParams(dg.PolynomialEnvelope(jnp.asarray([0.0, 0.0, 1.0])), jnp.asarray(1.2), mp.frequency)
    flap = np.asarray(C.chain_angles(tm, C.Chain(jnp.asarray([0.170, 0.120])), eq12))
    np.testing.assert_allclose(table[:, [0, 3]], rays[:, [0, 2]], atol=1e-14)
    np.testing.assert_allclose(table[:, 1], rays[:, 1] + flap[:, 0], atol=1e-14)
    np.testing.assert_allclose(table[:, 2], flap[:, 1], atol=1e-14)
    lim = C.preset_joint_limits(MANTA)
    assert lim[1] == min(MANTA.ray_limits[1], MANTA.chain.joint_limits[0]) and lim.shape == (4,)


@pytest.mark.slow
def test_paper_serial_example_quick(tmp_path, capsys):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "experiments" / "paper_serial_example.py"
    spec = importlib.util.spec_from_file_location("paper_serial_example", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main(["--quick", "--out", str(tmp_path)])
    for name in ("fig11_serial_chain.png", "serial_joint_angles.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    doc = json_load(tmp_path / "paper_serial_example.json")
    # each printed number is reproduced, to its printed rounding, by its closed-form reading
    for key, printed in doc["printed"].items():
        assert doc["reconstruction"][key]["value"] == pytest.approx(printed, abs=0.005), key
    ours = doc["ours_eq12_as_printed"]
    fwd = doc["ours_forward"]
    # the exact chain: relative amplitudes well below the printed second one, phases mirrored by direction
    assert 9.0 < ours["relative_A_deg"][0] < 10.0 and 20.0 < ours["relative_A_deg"][1] < 25.0
    np.testing.assert_allclose(fwd["relative_A_deg"], ours["relative_A_deg"], rtol=1e-9)
    np.testing.assert_allclose(fwd["relative_phi_deg"], [-p for p in ours["relative_phi_deg"]], atol=1e-6)
    gaps = ours["joint_off_wave_max_mm"]
    assert gaps["exact"] < 1e-6 and gaps["first_harmonic"] < 5.0 < 50.0 < gaps["printed"]
    assert "reconstructed" in capsys.readouterr().out


def json_load(path):
    import json

    return json.loads(path.read_text())


@given(st.lists(st.floats(0.02, 0.15), min_size=3, max_size=3), st.floats(0.0, 0.03), st.floats(0.0, 0.5),
       st.floats(0.3, 2.0), st.floats(0.2, 3.0))
def test_property_joints_on_wave_for_random_chains(lengths, a0, a2, lam, f):
    params = dg.GaitParams(dg.PolynomialEnvelope(jnp.asarray([a0, 0.0, a2])), jnp.asarray(lam), jnp.asarray(f))
    ch = C.Chain(jnp.asarray(lengths))
    t = jnp.asarray(C.cycle_times(f, N))
    pts = np.asarray(C.chain_joints(t, ch, params))
    compiled = C._joints_implicit._cache_size()
    y = np.asarray(C.chain_wave(params)(jnp.asarray(pts[..., 0]), t[:, None]))
    r = np.asarray(lengths)
    assert np.max(np.abs(pts[..., 1] - y)) < 1e-9 * r.min()
    np.testing.assert_allclose(np.linalg.norm(np.diff(pts, axis=-2), axis=-1), np.broadcast_to(r, (N, 3)), rtol=1e-10)
    assert np.all(np.diff(pts[..., 0], axis=-1) > 0)
    fk = np.asarray(C.forward_kinematics(C.relative_angles(jnp.asarray(pts)), r, pts[:, 0]))
    np.testing.assert_allclose(fk, pts, atol=1e-9 * r.min())
    # new values of the same shapes reuse the compiled solve
    C.chain_joints(t * 0.5, C.Chain(jnp.asarray(lengths) * 0.9), dataclasses.replace(params, wavelength=jnp.asarray(lam * 1.1)))
    assert C._joints_implicit._cache_size() == compiled
