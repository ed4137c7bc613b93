"""Sweeps: fast gait tables against numpy eq (11), points against direct evaluation, invariance
to chunk size and device count, resume after a kill, memory budgets, fit files, the CLI."""

import json
import math
import os
import socket
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from jax.test_util import check_grads
from scipy.integrate import quad

import diffgait as dg
from diffgait import cli, gaits, hydro, plot, robots, sweep, sweep_run, tables

PRESET = robots.get_preset("knifefish8")
RAYS = PRESET.rays()
K = 32
B = 4  # micro-batch of the test sweeps: small, so chunk sizes 8, 12, 20 are all legal (>= 2 B)


# ---- independent oracles -----------------------------------------------------------------------

def b_quad(m, n):
    """b_1..b_n by quadrature of the hump through the four conditions of Fig. 8 (h = 1)."""
    a = m / (m + 1)
    rows = [[0, 0, 0, 1], [a**3, a**2, a, 1], [3 * a**2, 2 * a, 1, 0], [1, 1, 1, 1]]
    c = np.linalg.solve(np.array(rows, float), np.array([0, 1, 0, 0], float))
    return np.array([2 * quad(lambda u: np.polyval(c, u) * np.sin(j * np.pi * u), 0, 1)[0] for j in range(1, n + 1)])


def numpy_table(amp, phi, b, n_samples):
    """Eq (11), paper angle form, plain numpy float64: (K, n)."""
    psi = 2 * np.pi * np.arange(n_samples) / n_samples
    j = np.arange(1, len(b) + 1)
    return amp * np.sum(b * np.sin(j * (psi[:, None, None] + phi[None, :, None])), axis=-1)


def preset_arrays(amplitude_mm=None, wavelength_mm=None, backward=False):
    x = np.asarray(PRESET.ray_positions)
    r = np.asarray(PRESET.ray_lengths)
    env = np.full_like(x, 0.035) if amplitude_mm is None else np.full_like(x, amplitude_mm / 1000)
    wl = PRESET.wavelength if wavelength_mm is None else wavelength_mm / 1000
    d = -1.0 if backward else 1.0
    return np.arcsin(env / r), -d * 2 * np.pi * x / wl


# ---- fast formulation --------------------------------------------------------------------------

TABLE = jax.jit(tables.gait_table, static_argnames=("n_samples", "method"))
_TABLES = {meth: jax.jit(lambda m, wl, meth=meth: tables.gait_table(
    RAYS, PRESET.gait_params(m=m, wavelength=wl, harmonics=3), K, meth)) for meth in tables.TABLE_METHODS}


@given(st.floats(0.5, 2.0), st.floats(0.12, 0.9))
def test_table_methods_equal_numpy_eq11(m, wl):
    amp, phi = preset_arrays(wavelength_mm=wl * 1000)
    ref = numpy_table(amp, phi, np.asarray(dg.harmonic_coefficients(m, 3)), K)
    for meth, fn in _TABLES.items():
        np.testing.assert_allclose(fn(m, wl), ref, rtol=0, atol=1e-14, err_msg=meth)


def test_table_is_ray_angles_on_the_phase_grid_and_sine_and_backward():
    for params in (PRESET.gait_params(), PRESET.gait_params(m=0.7, harmonics=4, backward=True)):
        t = np.arange(K) / (K * float(params.frequency))
        ref = np.asarray(gaits.ray_angles(t, RAYS, params))
        for meth in tables.TABLE_METHODS:
            np.testing.assert_allclose(TABLE(RAYS, params, n_samples=K, method=meth), ref, atol=1e-14, err_msg=meth)
    with pytest.raises(ValueError, match="table method"):
        tables.gait_table(RAYS, PRESET.gait_params(), K, "fft")
    with pytest.raises(ValueError, match="finite number of harmonics"):
        tables.gait_table(RAYS, PRESET.gait_params(m=1.0), K)


def test_batched_tables_are_one_product_of_the_single_tables():
    m = jnp.asarray([0.6, 1.0, 1.9])
    wl = jnp.asarray([0.2, 0.28, 0.5])
    batch = jax.vmap(lambda m, wl: PRESET.gait_params(m=m, wavelength=wl, harmonics=3))(m, wl)
    out = jax.jit(tables.gait_tables, static_argnums=2)(RAYS, batch, K)
    assert out.shape == (3, 8, K)
    for s in range(3):
        amp, phi = preset_arrays(wavelength_mm=float(wl[s]) * 1000)
        ref = numpy_table(amp, phi, b_quad(float(m[s]), 3), K)
        np.testing.assert_allclose(out[s].T, ref, atol=1e-13)


def test_parseval_mean_square_in_coefficient_space():
    """The bench's fit loss: mean over a period of (theta - theta*)^2 = sum (c - c*)^2 / 2 per ray."""
    p, q = PRESET.gait_params(m=0.8, wavelength=0.3, harmonics=3), PRESET.gait_params(m=1.7, wavelength=0.4, harmonics=3)
    dc = np.asarray(tables.ray_coefficients(RAYS, p) - tables.ray_coefficients(RAYS, q))
    mse = np.mean((np.asarray(TABLE(RAYS, p, n_samples=K, method="matmul") - TABLE(RAYS, q, n_samples=K, method="matmul"))) ** 2)
    assert mse == pytest.approx(0.5 * np.sum(dc**2) / dc.shape[1], rel=1e-12) and mse > 1e-4


def test_table_float32_close_to_float64():
    f32 = jnp.float32
    rays = gaits.Rays(RAYS.positions.astype(f32), RAYS.lengths.astype(f32))
    p = gaits.GaitParams(dg.PolynomialEnvelope(jnp.asarray([0.035], f32)), jnp.asarray(0.3, f32),
                         jnp.asarray(1.0, f32), jnp.asarray(1.4, f32), harmonics=3)
    amp, phi = preset_arrays(wavelength_mm=300)
    ref = numpy_table(amp, phi, np.asarray(dg.harmonic_coefficients(1.4, 3)), K)
    for meth in tables.TABLE_METHODS:
        out = TABLE(rays, p, n_samples=K, method=meth)
        assert out.dtype == f32
        np.testing.assert_allclose(out, ref, atol=2e-6, err_msg=meth)


def test_table_gradients():
    f = jax.jit(lambda m, wl: jnp.sum(jnp.sin(3 * tables.gait_table(RAYS, PRESET.gait_params(m=m, wavelength=wl, harmonics=3), K))))
    check_grads(f, (1.3, 0.31), order=1, modes=("rev",))


# ---- parsing and the space ---------------------------------------------------------------------

def test_parse_axis_and_memory():
    assert sweep.parse_axis("m=0.5:2:4") == ("m", (0.5, 1.0, 1.5, 2.0))
    assert sweep.parse_axis("wavelength_mm=100,250") == ("wavelength_mm", (100.0, 250.0))
    assert sweep.parse_axis("harmonics=3,1,3") == ("harmonics", (1, 3))
    for bad, msg in (("m", "NAME=LO:HI:N"), ("speed=1:2:3", "unknown parameter"), ("m=1:2:x", "LO:HI:N"),
                     ("m=1:2:0", "LO:HI:N"), ("m=nan", "finite"), ("harmonics=1.5", "whole numbers")):
        with pytest.raises(ValueError, match=msg):
            sweep.parse_axis(bad)
    assert sweep_run.parse_memory("1GB") == 10**9
    assert sweep_run.parse_memory("512MiB") == 512 * 2**20
    assert sweep_run.parse_memory("2e3") == 2000
    for bad in ("lots", "-1GB", "1XB"):
        with pytest.raises(ValueError, match="memory size"):
            sweep_run.parse_memory(bad)


def test_space_validation():
    with pytest.raises(ValueError, match="shape parameter m = 2.5"):
        sweep.make_space(PRESET, ["m=1:2.5:3"])
    with pytest.raises(ValueError, match="amplitude too large"):
        sweep.make_space(PRESET, ["amplitude_mm=10:90:3"])  # the rays are 80 mm
    with pytest.raises(ValueError, match="wavelength_mm"):
        sweep.make_space(PRESET, ["wavelength_mm=0,100"])
    assert sweep.make_space("paper-serial", ["m=1,2"]).n_points == 2  # a serial chain sweeps too
    with pytest.raises(ValueError, match="given twice"):
        sweep.make_space(PRESET, ["m=1,2", "m=1"])
    with pytest.raises(ValueError, match="random = 0"):
        sweep.make_space(PRESET, ["m=1,2"], random=0)
    with pytest.raises(ValueError, match=r"seed = 18446744073709551616 must be a whole number in"):
        sweep.make_space(PRESET, ["m=1,2"], random=2, seed=2**64)  # was an OverflowError at run time
    s = sweep.make_space(PRESET, ["wavelength_mm=200,300", "m=1,2", "harmonics=1,3"])
    assert s.names == ("m", "wavelength_mm") and s.groups == (1, 3) and s.n_points == 8
    assert sweep.make_space(PRESET, ["frequency_hz=1,2"]).harmonics is None  # pure sine
    assert sweep.make_space(PRESET, ["m=1"]).harmonics == (3,)


# ---- the engine --------------------------------------------------------------------------------

GRID = sweep.make_space(PRESET, ["m=0.5,1.25,2", "wavelength_mm=150:450:3", "amplitude_mm=20,40", "harmonics=1,3"])
RMS = sweep.make_objective("rms_angle", PRESET)


@pytest.fixture(scope="module")
def grid_result():
    return sweep_run.run_sweep(GRID, RMS, chunk_size=8, batch=B)


def test_sweep_equals_direct_evaluation(grid_result):
    cols = grid_result.columns
    n = GRID.group_size
    assert np.array_equal(cols["index"], np.arange(2 * n))
    mm, ww, aa = np.meshgrid([0.5, 1.25, 2.0], [150.0, 300.0, 450.0], [20.0, 40.0], indexing="ij")
    for name, v in (("m", mm), ("wavelength_mm", ww), ("amplitude_mm", aa)):
        np.testing.assert_array_equal(cols[name], np.tile(v.ravel(), 2))  # C order, first axis slowest
    np.testing.assert_array_equal(cols["harmonics"], np.repeat([1, 3], n))
    for i in range(2 * n):
        h = int(cols["harmonics"][i])
        b = b_quad(cols["m"][i], h)
        amp = np.arcsin(cols["amplitude_mm"][i] / 80.0)  # constant envelope, 80 mm rays
        parseval = math.sqrt(amp**2 * np.sum(b**2) / 2)  # exact on K >= 2H + 1 samples
        assert cols["objective"][i] == pytest.approx(parseval, rel=1e-10)
        row = [cols[c][i] for c in GRID.names]
        direct = RMS(sweep.point_params(GRID, jnp.asarray(row), h))
        assert cols["objective"][i] == pytest.approx(float(direct), rel=1e-13)
    best = grid_result.best(1)[0]
    assert best["objective"] == pytest.approx(float(np.max(cols["objective"])))


def test_map_cells_hold_their_points_for_unsorted_axis_values(tmp_path, monkeypatch):
    import matplotlib.axes

    space = sweep.make_space(PRESET, ["m=2,0.5,1.25", "wavelength_mm=450:150:3"], random=None)
    res = sweep_run.run_sweep(space, RMS, chunk_size=8, batch=B)
    seen = {}
    real = matplotlib.axes.Axes.pcolormesh

    def spy(self, x, y, c, **kw):
        seen.setdefault("map", (np.asarray(x), np.asarray(y), np.asarray(c)))  # the map; later calls: colour bar
        return real(self, x, y, c, **kw)

    monkeypatch.setattr(matplotlib.axes.Axes, "pcolormesh", spy)
    plot.sweep_map(res, tmp_path / "map.png")
    cols = res.columns
    x, y, c = seen["map"]
    assert np.all(np.diff(x) > 0) and np.all(np.diff(y) > 0)
    for i in range(len(cols["objective"])):
        xi = np.searchsorted(x, cols["m"][i]) - 1
        yi = np.searchsorted(y, cols["wavelength_mm"][i]) - 1
        assert c[yi, xi] == cols["objective"][i]


def test_chunk_size_and_batch_layout_do_not_change_numbers(grid_result):
    for chunk in (3, 12, None):  # 3 rounds up to the smallest chunk, 2 B
        other = sweep_run.run_sweep(GRID, RMS, chunk_size=chunk, batch=B)
        for c in grid_result.columns:
            np.testing.assert_array_equal(other.columns[c], grid_result.columns[c], err_msg=f"{c}, chunk {chunk}")


def test_random_points_are_seeded_and_chunk_independent():
    space = sweep.make_space(PRESET, ["m=0.6:1.8:2", "wavelength_mm=150:450:2", "harmonics=2,3"], random=10, seed=7)
    a = sweep_run.run_sweep(space, RMS, chunk_size=8, batch=B)
    b = sweep_run.run_sweep(space, RMS, chunk_size=12, batch=B)
    for c in a.columns:
        np.testing.assert_array_equal(a.columns[c], b.columns[c])
    m, wl = a.columns["m"], a.columns["wavelength_mm"]
    assert np.all((m >= 0.6) & (m <= 1.8)) and np.all((wl >= 150) & (wl <= 450))
    assert len(np.unique(m[:10])) == 10
    np.testing.assert_array_equal(m[:10], m[10:])  # every harmonic group sees the same points
    c = sweep_run.run_sweep(dataclasses_replace(space, seed=8), RMS, chunk_size=8, batch=B)
    assert not np.any(c.columns["m"] == m)


def dataclasses_replace(obj, **kw):
    import dataclasses

    return dataclasses.replace(obj, **kw)


def test_killed_sweep_resumes_without_redoing_or_losing_chunks(tmp_path, grid_result):
    out = tmp_path / "s.npz"

    class Killed(Exception):
        pass

    def kill_after_two(k):
        if k == 1:
            raise Killed

    with pytest.raises(Killed):
        sweep_run.run_sweep(GRID, RMS, out=out, chunk_size=8, batch=B, on_chunk=kill_after_two)
    parts = tmp_path / "s.npz.parts"
    assert sorted(p.name for p in parts.glob("chunk_*.npz")) == ["chunk_000000.npz", "chunk_000001.npz"]
    assert not out.exists()
    (parts / ".chunk_000002.npz.tmp").write_bytes(b"half a chunk")  # what a kill mid-write leaves
    with pytest.raises(ValueError, match="different sweep"):
        sweep_run.run_sweep(GRID, sweep.make_objective("servo_margin", PRESET), out=out, chunk_size=8, batch=B, resume=True)
    res = sweep_run.run_sweep(GRID, RMS, out=out, chunk_size=12, batch=B, resume=True)  # stored chunk size wins
    assert res.meta["chunk_size"] == 8
    assert res.computed == tuple(range(2, res.meta["n_chunks"]))
    for c in grid_result.columns:
        np.testing.assert_array_equal(res.columns[c], grid_result.columns[c])
    assert not parts.exists()
    disk = sweep_run.load_result(out)
    for c in grid_result.columns:
        np.testing.assert_array_equal(disk.columns[c], grid_result.columns[c])
    again = sweep_run.run_sweep(GRID, RMS, out=out, chunk_size=8, batch=B, resume=True)
    assert again.computed == ()
    csv = (tmp_path / "s.csv").read_text().splitlines()
    assert csv[0] == "index,m,wavelength_mm,amplitude_mm,harmonics,objective" and len(csv) == 1 + GRID.n_points
    # parts whose chunking differs from the plan resumed (another device count rounds the stored
    # chunk size to another multiple) are recomputed, not joined as if they held the plan's points
    out.unlink()
    with pytest.raises(Killed):
        sweep_run.run_sweep(GRID, RMS, out=out, chunk_size=8, batch=B, on_chunk=kill_after_two)
    manifest = json.loads((parts / "manifest.json").read_text())
    (parts / "manifest.json").write_text(json.dumps(dict(manifest, chunk_size=12)))
    res = sweep_run.run_sweep(GRID, RMS, out=out, batch=B, resume=True)
    assert res.meta["chunk_size"] == 12 and 1 in res.computed
    for c in grid_result.columns:
        np.testing.assert_array_equal(res.columns[c], grid_result.columns[c])


def test_memory_budget():
    with pytest.raises(ValueError, match="too small"):
        sweep_run.run_sweep(GRID, RMS, max_memory="100B", batch=B)
    big = sweep.make_space(PRESET, ["m=0.5:2:64", "wavelength_mm=150:450:64"])
    budget = 200_000
    res = sweep_run.run_sweep(big, RMS, max_memory=budget, batch=B)
    chunk = res.meta["chunk_size"]
    compiled, _ = sweep_run._chunk_fn(RMS, big, 3, chunk, tuple(jax.local_devices()), B)
    assert sweep_run._footprint(compiled) <= budget
    assert res.meta["n_chunks"] > 1 and len(res.columns["objective"]) == big.n_points
    with pytest.raises(ValueError, match="too small"):
        sweep_run.run_sweep(GRID, RMS, max_memory="100B", chunk_size=8, batch=B)


def test_servo_margin_against_numpy():
    space = sweep.make_space(PRESET, ["m=0.6,1.7", "frequency_hz=0.5,2"])
    res = sweep_run.run_sweep(space, sweep.make_objective("servo_margin", PRESET), batch=B)
    for m, f, v in zip(res.columns["m"], res.columns["frequency_hz"], res.columns["objective"]):
        amp, phi = preset_arrays()
        b = b_quad(m, 3)
        psi = 2 * np.pi * np.arange(256) / 256
        j = np.arange(1, 4)
        rate = amp * np.sum(b * j * 2 * np.pi * f * np.cos(j * (psi[:, None, None] + phi[None, :, None])), axis=-1)
        assert v == pytest.approx(PRESET.speed_limit - np.max(np.abs(rate)), rel=1e-10)


def test_hydro_objectives_are_wired():
    assert set(hydro.OBJECTIVES) <= set(sweep.objective_names())
    obj = sweep.make_objective("thrust", PRESET)
    assert obj is sweep.make_objective("thrust", "knifefish8") and obj.unit == "N"
    space = sweep.make_space(PRESET, ["m=0.8,1.6", "wavelength_mm=200,400"])
    res = sweep_run.run_sweep(space, obj, batch=B)
    for i in range(space.n_points):
        p = PRESET.gait_params(m=res.columns["m"][i], wavelength=res.columns["wavelength_mm"][i] / 1000, harmonics=3)
        assert res.columns["objective"][i] == pytest.approx(float(hydro.objective("thrust", PRESET, p)), rel=1e-12)
    with pytest.raises(ValueError, match="unknown objective"):
        sweep.make_objective("beauty", PRESET)


# ---- fitting a target file ---------------------------------------------------------------------

def test_fit_objective_recovers_the_gait_file(tmp_path, capsys):
    target = tmp_path / "target.json"
    assert cli.main(["gait", "--preset", "knifefish8", "--m", "1.5", "--harmonics", "3", "--wavelength", "350",
                     "--rate", "40", "--out", str(target)]) == 0
    assert cli.main(["gait", "--preset", "knifefish8", "--m", "1.5", "--harmonics", "3", "--wavelength", "350",
                     "--rate", "40", "--out", str(tmp_path / "target.csv")]) == 0
    doc = json.loads(target.read_text())
    t, goal = np.asarray(doc["time_s"]), np.radians(np.asarray(doc["angles_deg"]))
    space = sweep.make_space(PRESET, ["m=1,1.5,2", "wavelength_mm=280,350,420"])
    res = sweep_run.run_sweep(space, sweep.make_objective(f"fit:{target}", PRESET), batch=B)
    best = res.best(1)[0]
    assert (best["m"], best["wavelength_mm"]) == (1.5, 350.0) and -1e-7 < best["objective"] <= 0
    x, r = np.asarray(PRESET.ray_positions), np.asarray(PRESET.ray_lengths)
    for m, wl, v in zip(res.columns["m"], res.columns["wavelength_mm"], res.columns["objective"]):
        b = b_quad(m, 3)
        ph = 2 * np.pi * t[:, None, None] - 2 * np.pi * x[None, :, None] / (wl / 1000)
        theta = np.arcsin(0.035 / r) * np.sum(b * np.sin(np.arange(1, 4) * ph), axis=-1)
        assert v == pytest.approx(-np.sqrt(np.mean((theta - goal) ** 2)), rel=1e-9, abs=1e-12)
    res_csv = sweep_run.run_sweep(space, sweep.make_objective(f"fit:{tmp_path / 'target.csv'}", PRESET), batch=B)
    np.testing.assert_allclose(res_csv.columns["objective"], res.columns["objective"], atol=1e-12)
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,ray1_deg\n0,1\n")
    with pytest.raises(ValueError, match="not the joints"):
        sweep.make_objective(f"fit:{bad}", PRESET)
    with pytest.raises(ValueError, match=r"target .*missing.json: No such file"):
        sweep.make_objective(f"fit:{tmp_path / 'missing.json'}", PRESET)
    bad.write_text("t,a\n")
    with pytest.raises(ValueError, match="not a gait CSV"):
        sweep.read_target(bad)


# ---- command line ------------------------------------------------------------------------------

CLI_ARGS = ["sweep", "--preset", "knifefish8", "--grid", "m=0.5:2:4", "--grid", "wavelength_mm=150:450:5",
            "--objective", "rms_angle", "--top", "3"]


def test_cli_sweep(tmp_path, capsys, monkeypatch):
    out = tmp_path / "s.npz"
    assert cli.main(CLI_ARGS + ["--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "20 points (grid), objective rms_angle (rad)" in text and "rank" in text
    assert len([ln for ln in text.splitlines() if ln.strip()[:1].isdigit() and ln.split()[0] in "123"]) == 3
    for suffix in (".npz", ".csv", ".png"):
        assert out.with_suffix(suffix).stat().st_size > 0
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for bad, msg in ((["--grid", "m=3"], "shape parameter"), ([], "nothing to sweep"),
                     (["--grid", "m=1", "--objective", "fit:/nonexistent.json"], "target /nonexistent.json: No such file"),
                     (["--grid", "m=1", "--max-memory", "10B"], "too small")):
        assert cli.main(["sweep", "--preset", "knifefish8", "--out", str(tmp_path / "x.npz")] + bad) == 2
        err = capsys.readouterr().err
        assert err.startswith("diffgait: error: ") and msg in err and err.count("\n") == 1


def _cli_env(**extra):
    return dict(os.environ, JAX_PLATFORMS="cpu", **extra)


@pytest.mark.slow
def test_two_devices_in_a_subprocess_give_the_same_numbers(tmp_path):
    out = tmp_path / "two.npz"
    env = _cli_env(XLA_FLAGS="--xla_force_host_platform_device_count=2")
    proc = subprocess.run([sys.executable, "-m", "diffgait"] + CLI_ARGS + ["--out", str(out), "--chunk", "600"],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "2 device(s)" in proc.stdout
    two = sweep_run.load_result(out)
    assert two.meta["chunk_size"] == 1024  # 600 rounded up to 2 x 256 points per device
    assert len(jax.local_devices()) == 1
    one = sweep_run.run_sweep(sweep.make_space(PRESET, CLI_ARGS[4:7:2]), RMS, chunk_size=512)
    for c in one.columns:
        np.testing.assert_array_equal(two.columns[c], one.columns[c])


@pytest.mark.slow
def test_two_processes_with_jax_distributed(tmp_path):
    """The README's several-machines recipe, on one machine: two processes, each its own chunks."""
    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    out = tmp_path / "dist.npz"
    args = ["sweep", "--preset", "knifefish8", "--grid", "m=0.5:2:16", "--grid", "wavelength_mm=150:450:80",
            "--objective", "rms_angle", "--chunk", "512", "--out", str(out), "--coordinator", f"localhost:{port}",
            "--num-processes", "2"]
    procs = [subprocess.Popen([sys.executable, "-m", "diffgait"] + args + ["--process-id", str(i)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_cli_env())
             for i in (0, 1)]
    outs = [p.communicate(timeout=150) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs[0][1][-800:] + outs[1][1][-800:]
    assert "2 computed now" in outs[0][0] and "process 1: 1 chunk(s) written" in outs[1][0]
    res = sweep_run.load_result(out)
    assert res.meta["n_chunks"] == 3 and not (tmp_path / "dist.npz.parts").exists()
    one = sweep_run.run_sweep(sweep.make_space(PRESET, args[4:7:2]), RMS, chunk_size=512)
    for c in one.columns:
        np.testing.assert_array_equal(res.columns[c], one.columns[c])


@pytest.mark.slow
def test_sigkilled_cli_sweep_resumes(tmp_path):
    """A real kill (SIGKILL mid-sweep), then --resume: finished chunks kept, the rest computed."""
    target = tmp_path / "slow.json"  # a long target file makes each point cost about a millisecond
    assert cli.main(["gait", "--preset", "knifefish8", "--m", "1.2", "--harmonics", "3", "--rate", "1000",
                     "--cycles", "2", "--out", str(target)]) == 0
    out = tmp_path / "k.npz"
    args = ["sweep", "--preset", "knifefish8", "--grid", "m=0.6:1.8:12", "--grid", "wavelength_mm=200:400:256",
            "--objective", f"fit:{target}", "--chunk", "512", "--out", str(out), "--no-progress"]
    proc = subprocess.Popen([sys.executable, "-m", "diffgait"] + args, env=_cli_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first = tmp_path / "k.npz.parts" / "chunk_000000.npz"
    deadline = time.time() + 120
    while not first.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    proc.kill()
    proc.wait()
    assert first.exists() and not out.exists(), "the sweep finished before it could be killed"
    kept = sorted(p.name for p in first.parent.glob("chunk_*.npz"))
    space = sweep.make_space(PRESET, args[4:7:2])
    objective = sweep.make_objective(f"fit:{target}", PRESET)
    res = sweep_run.run_sweep(space, objective, out=out, resume=True)
    assert len(res.computed) == res.meta["n_chunks"] - len(kept) and not set(res.computed) & {int(p[6:12]) for p in kept}
    whole = sweep_run.run_sweep(space, objective, chunk_size=512)
    for c in whole.columns:
        np.testing.assert_array_equal(res.columns[c], whole.columns[c])
