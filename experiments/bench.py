"""Performance benchmarks of the sweep engine and the fast gait-table formulation (issue 7).

    python experiments/bench.py [--quick] [--json] [--out DIR]

Measures, in one run on whatever device JAX picks (no code change for an accelerator). Every
rate is the best of several repeats (``reps``; the machine may be shared with other work):

* ``table_sets_per_s``: gait tables (8 rays x 256 samples x 3 harmonics per parameter set,
  eq 11, paper angle form) per second in float64 with the fastest correct formulation
  (``table_method``; ``gemm`` is ``diffgait.tables.gait_tables``), in calls of 1024 sets (the
  output recycled call to call, as a consumer streaming tables out would run), against
  ``numpy_sets_per_s``, a plain vectorised numpy implementation of eq (11) in the same process
  (calls of 256 sets), and ``table_over_numpy``, their ratio (target >= 10). ``table_methods``
  holds every formulation (a vmap of ``gait_table`` with matmul, direct or recurrence, and the
  single GEMM of ``gait_tables``) in float32 and float64 with its largest error against numpy
  float64.
* ``roofline_fraction``: the table kernel's bytes written per second over the write bandwidth
  of an array copy measured in the same run, of the size of one call's tables (the kernel's
  working set; the fastest of a numpy copy into an existing array, a numpy copy into a
  new one and a jitted negation; target >= 0.3). ``roofline_fraction_large_copy`` is the same
  against a copy of 512 MiB (32 MiB with --quick).
* ``grad_over_forward``: time of the gradient of the speed objective (``diffgait.hydro``)
  with respect to m, wavelength, frequency and envelope scale, over its forward time, on a
  vmapped batch (target <= 4).
* ``scan_steps_per_s`` and ``python_steps_per_s``: Adam steps (optax) of a small gait fit, in
  ``lax.scan`` (unrolled 2) against a Python loop calling the same jitted step (target ratio
  ``scan_over_python`` >= 20).
* ``compile_s_first`` and ``compile_s_cached``: compile time of a speed-objective sweep chunk in
  a fresh process with an empty persistent compilation cache, then in a second process with
  the cache the first one wrote (the CLI turns this cache on; ``diffgait._cache``).
* ``sweep_1e6_s`` and ``sweep_1e6_peak_rss_mb``: a sweep of 10^6 random parameter sets
  (``rms_angle`` objective, 256-sample tables, streamed to disk as the CLI does) in its own
  process, and the same at 2 x 10^5 to show the cost is linear (``sweep_linearity``: time per
  point at 10^6 over time per point at 2 x 10^5; target peak RSS < 2 GB). Each process runs the
  sweep three times: ``sweep_*_cold_s`` is the first run (compiling), ``sweep_*_s`` the better
  of the next two (the compiled code reused), the cost that scales with the number of points.

* ``multibody`` (full runs): ``experiments/bench_multibody.py``'s figures, the free-swimming
  serial body's evaluations per second under ``jit(vmap)``, a 10^4-gait serial sweep (target
  < 60 s on two cores) and the gradient over the forward time (target <= 5).
* ``import_s`` and ``command_s``: the wall time of ``import diffgait.cli`` and of each command
  a user types (``gait``, ``evaluate --self-propelled``, ``fit lamprey``, the README's main job
  ``optimize --preset knifefish8``, ...), each in a fresh process: ``cold`` with an empty
  persistent compilation cache, ``warm`` with the cache the cold run wrote (the best of two).
  Targets on two cores, warm: gait < 1.5 s, evaluate < 2 s, fit < 4 s, the main job < 4 s.
  The references in the same run: ``python -c pass`` (``python_s``), the interpreter's own
  start, and ``python_loop_1e7_s``, a 10^7-step Python loop (about 0.6 s on a current x86
  core): the machine's speed, to compare runs on different machines by.
* ``calibration`` (full runs): ``calibrate`` on 12 trials of ``carangiform4`` (the
  multibody model's four coefficients; the trials made by the model at known coefficients with
  5 % noise, ``calibration_trials``) and ``suggest --n 4`` with those trials, each in a fresh
  process, cold and warm cache. Targets on two cores, warm: calibrate < 60 s, suggest < 30 s.
* ``command_phases_s``: where the seconds of ``fit`` and the main job go, warm cache, in a
  fresh process: ``import_jax_s``, ``import_diffgait_and_parser_s``, then JAX's own timing
  events: ``tracing_s`` (Python tracing to a jaxpr), ``lowering_s`` (jaxpr to MLIR),
  ``compile_or_cache_load_s`` (XLA, or the persistent cache's load), and ``run_and_python_s``,
  the rest: running the compiled code and the Python around it (neither command draws a
  figure). The interpreter's start is ``python_s``. The fit and the optimiser's loop are traced
  once per machine (``diffgait._aot``), so their warm runs show little tracing.

``--only SECTIONS`` runs only the sections named (``SECTIONS``; ``core`` for the tables,
roofline, grad over forward, scan over Python and the sweeps, under 3 minutes on two cores), and
reports and checks only their figures. ``over_import_jax_s``: each phased command's seconds over a
bare ``import jax``; the main job's target is under ``MAIN_JOB_OVER_JAX_S`` (3 s), warm.

``--quick`` shrinks every size (for tests); the numbers are then not the published ones.
Writes ``DIR/bench.json`` and ``DIR/bench.png``; prints a table, or one JSON line with --json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

TARGETS = {
    "table_over_numpy": (">=", 10.0),
    "roofline_fraction": (">=", 0.3),
    "grad_over_forward": ("<=", 4.0),
    "scan_over_python": (">=", 20.0),
    "sweep_1e6_peak_rss_mb": ("<", 2000.0),
}

N_RAYS, N_SAMPLES, N_HARM = 8, 256, 3


def _best_time(fn, reps: int) -> float:
    """Smallest wall time of ``fn()`` (which must block) over ``reps`` runs, after one warm-up."""
    fn()
    best = math.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


# ---- numpy reference of eq (11) ----------------------------------------------------------------

def numpy_b(m, n):
    """Closed-form sine coefficients b_1..b_n of the unit wave (nonharmonic module doc), numpy float64."""
    a = m / (m + 1)  # h = 1
    g = 1 - a
    d = a * a * g * g
    c3 = (1 - 2 * a) / d
    c2 = (3 * a * a - 1) / d
    j = np.arange(1, n + 1)
    s = (-1.0) ** j
    return 4 / (j * np.pi) ** 3 * (3 * c3[..., None] * s + c2[..., None] * (s - 1))


def numpy_tables(x, r, amp, wl, m, n_samples=N_SAMPLES, n_harm=N_HARM, batch=256):
    """Eq (11), plain vectorised numpy: (N, K, n) ray angles, rad, for N parameter sets."""
    psi = 2 * np.pi * np.arange(n_samples) / n_samples
    j = np.arange(1, n_harm + 1)
    out = np.empty((len(m), n_samples, len(x)))
    for s in range(0, len(m), batch):
        e = slice(s, s + batch)
        a = np.arcsin(amp[e, None] / r)                       # (B, n), eq (2)
        phi = -2 * np.pi * x / wl[e, None]                    # (B, n), eq (3)
        b = numpy_b(m[e], n_harm)                             # (B, H)
        arg = j * (psi[None, :, None, None] + phi[:, None, :, None])  # (B, K, n, H)
        out[e] = a[:, None, :] * np.einsum("bknh,bh->bkn", np.sin(arg), b)
    return out


# ---- JAX measurements --------------------------------------------------------------------------

def bench_tables(batch: int, reps: int, seed: int = 0, numpy_batch: int = 256) -> dict:
    """Gait tables for random parameter sets, one call of ``batch`` sets at a time (the output
    buffers recycled, as a consumer streaming tables out runs, in bounded memory); numpy in calls
    of ``numpy_batch`` sets. Each rate is the best of ``reps`` calls (the machine may be shared)."""
    import jax
    import jax.numpy as jnp

    from diffgait import gaits, robots, tables, waves

    preset = robots.get_preset("knifefish8")
    rng = np.random.default_rng(seed)
    m = rng.uniform(0.5, 2.0, batch)
    wl = rng.uniform(0.15, 0.6, batch)
    amp = rng.uniform(0.01, 0.05, batch)
    x, r = np.asarray(preset.ray_positions), np.asarray(preset.ray_lengths)

    nb = min(batch, numpy_batch)
    t_np = _best_time(lambda: numpy_tables(x, r, amp[:nb], wl[:nb], m[:nb], batch=nb), reps)
    ref = numpy_tables(x, r, amp, wl, m)
    out = {"numpy_sets_per_s": nb / t_np, "methods": {}, "table_batch": batch, "numpy_batch": nb}
    for dtype in ("float64", "float32"):
        dt = jnp.dtype(dtype)
        rays = gaits.Rays(jnp.asarray(x, dt), jnp.asarray(r, dt))
        freq = jnp.asarray(1.0, dt)
        args = [jnp.asarray(v, dt) for v in (m, wl, amp)]

        def params(m_, wl_, a_):
            return gaits.GaitParams(waves.PolynomialEnvelope(a_[None]), wl_, freq, m_, harmonics=N_HARM)

        kernels = {f"vmap-{meth}": jax.jit(jax.vmap(lambda *a, meth=meth: tables.gait_table(
            rays, params(*a), N_SAMPLES, meth))) for meth in tables.TABLE_METHODS}
        # tables.gait_tables: one GEMM, (N, n, K) layout; transposed back for the error check only
        kernels["gemm"] = jax.jit(lambda *a: tables.gait_tables(rays, jax.vmap(params)(*a), N_SAMPLES))
        for name, fn in kernels.items():
            t = _best_time(lambda: fn(*args).block_until_ready(), reps)
            got = np.asarray(fn(*args), dtype=np.float64)
            got = got.transpose(0, 2, 1) if name == "gemm" else got
            out["methods"].setdefault(name, {})[dtype] = {
                "sets_per_s": batch / t, "max_abs_err_rad": float(np.max(np.abs(got - ref))),
                "bytes_per_s": batch * N_SAMPLES * N_RAYS * dt.itemsize / t}
    return out


def bench_copy(n_bytes: int, reps: int) -> dict:
    """Write bandwidth of copies of ``n_bytes``: numpy into an existing array, numpy into a new
    one, a jitted negation; ``copy_bytes_per_s`` is the fastest."""
    import jax
    import jax.numpy as jnp

    n = n_bytes // 8
    src = np.ones(n)
    dst = np.empty_like(src)
    t_np = _best_time(lambda: np.copyto(dst, src), reps)
    t_alloc = _best_time(lambda: src.copy(), reps)
    xj = jnp.ones(n)
    neg = jax.jit(lambda a: -a)
    t_j = _best_time(lambda: neg(xj).block_until_ready(), reps)
    rates = {"numpy_copyto_bytes_per_s": n * 8 / t_np, "numpy_copy_bytes_per_s": n * 8 / t_alloc,
             "jax_negate_bytes_per_s": n * 8 / t_j}
    return {**rates, "copy_bytes_per_s": max(rates.values()), "copy_bytes": n * 8}


def bench_grad(batch: int, reps: int) -> dict:
    import jax
    import jax.numpy as jnp

    from diffgait import robots, sweep

    preset = robots.get_preset("knifefish8")
    obj = sweep.make_objective("speed", preset)

    def f(m, wl, fr, s):
        p = preset.gait_params(m=m, wavelength=wl, frequency=fr, harmonics=N_HARM,
                               envelope=sweep.scale_envelope(preset.envelope, s))
        return obj(p)

    rng = np.random.default_rng(1)
    args = [jnp.asarray(v) for v in (rng.uniform(0.6, 1.8, batch), rng.uniform(0.2, 0.5, batch),
                                     rng.uniform(0.5, 2.0, batch), rng.uniform(0.5, 1.2, batch))]
    fwd = jax.jit(jax.vmap(f))
    grd = jax.jit(jax.vmap(jax.grad(f, argnums=(0, 1, 2, 3))))
    t_f = _best_time(lambda: fwd(*args).block_until_ready(), reps)
    t_g = _best_time(lambda: jax.block_until_ready(grd(*args)), reps)
    g = np.asarray(grd(*args))
    return {"grad_over_forward": t_g / t_f, "forward_s": t_f, "grad_s": t_g, "grad_batch": batch,
            "grad_finite": bool(np.all(np.isfinite(g)))}


def bench_steps(steps: int, reps: int, unroll: int = 2) -> dict:
    """Adam on a small gait fit: m and wavelength of a gait against a target gait.

    The loss is the mean square ray-angle difference over a period, computed in coefficient
    space by Parseval: with the table ``basis @ c`` (``diffgait.sweep``), the mean over
    ``psi`` of ``(theta - theta*)^2`` is ``sum (c - c*)^2 / 2`` per ray (exact; checked in
    ``tests/test_sweep.py``), so no table is built. The Python loop calls the same step, jitted,
    once per step, and syncs only at the end.
    """
    import jax
    import jax.numpy as jnp
    import optax

    from diffgait import robots, tables

    preset = robots.get_preset("knifefish8")
    rays = preset.rays()
    target = tables.ray_coefficients(rays, preset.gait_params(m=1.6, wavelength=0.35, harmonics=N_HARM))

    def loss(z):
        m = 0.5 + 1.5 * jax.nn.sigmoid(z[0])  # bounded in M_RANGE
        wl = 0.28 * jnp.exp(z[1])
        c = tables.ray_coefficients(rays, preset.gait_params(m=m, wavelength=wl, harmonics=N_HARM))
        return 0.5 * jnp.sum((c - target) ** 2) / c.shape[1]

    opt = optax.adam(1e-2)

    def step(state, _=None):
        z, s = state
        g = jax.grad(loss)(z)
        u, s = opt.update(g, s, z)
        return (optax.apply_updates(z, u), s), None

    z0 = jnp.zeros(2)
    s0 = (z0, opt.init(z0))
    scan = jax.jit(lambda s: jax.lax.scan(step, s, None, length=steps, unroll=unroll)[0])
    one = jax.jit(lambda s: step(s)[0])

    def python_loop():
        s = s0
        for _ in range(steps):
            s = one(s)
        return jax.block_until_ready(s)

    t_scan = _best_time(lambda: jax.block_until_ready(scan(s0)), reps)
    t_py = _best_time(python_loop, reps)
    final = float(loss(scan(s0)[0]))
    return {"scan_steps_per_s": steps / t_scan, "python_steps_per_s": steps / t_py, "steps": steps,
            "scan_unroll": unroll, "fit_loss_after_scan": final}


# ---- child processes: compile cache, sweeps at scale ---------------------------------------------

_CHILD_COMPILE = textwrap.dedent("""
    import json, sys, time
    import jax
    jax.config.update("jax_enable_x64", True)
    from diffgait import _cache
    _cache.enable_compilation_cache(sys.argv[1])
    from diffgait import sweep, sweep_run, tables
    space = sweep.make_space("knifefish8", ["m=0.5:2:4", "wavelength_mm=150:600:4"])
    obj = sweep.make_objective("speed", "knifefish8")
    t0 = time.perf_counter()
    sweep_run._chunk_fn(obj, space, 3, 512, tuple(jax.local_devices()), sweep_run.DEFAULT_BATCH)
    print(json.dumps({"compile_s": time.perf_counter() - t0}))
""")

_CHILD_SWEEP = textwrap.dedent("""
    import json, resource, sys, time
    import jax
    jax.config.update("jax_enable_x64", True)
    from diffgait import sweep, sweep_run, tables
    n, out = int(sys.argv[1]), sys.argv[2]
    space = sweep.make_space("knifefish8", ["m=0.5:2:2", "wavelength_mm=150:600:2", "amplitude_mm=10:50:2"],
                             random=n, seed=0)
    obj = sweep.make_objective("rms_angle", "knifefish8")
    t0 = time.perf_counter()
    sweep_run.run_sweep(space, obj, out=out + ".cold.npz", progress=False)  # compiles, then sweeps
    cold = time.perf_counter() - t0
    warm = []
    for k in range(2):  # same sweep, compiled code reused; the better of two (the machine may be shared)
        t1 = time.perf_counter()
        res = sweep_run.run_sweep(space, obj, out=out, progress=False)
        warm.append(time.perf_counter() - t1)
    try:  # VmHWM: this process's peak, reset at exec (ru_maxrss can carry the forking parent's)
        rss = [int(ln.split()[1]) / 1024 for ln in open("/proc/self/status") if ln.startswith("VmHWM")][0]
    except (OSError, IndexError):
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"sweep_s": min(warm), "cold_s": cold, "peak_rss_mb": rss, "chunk_size": res.meta["chunk_size"],
                      "n_chunks": res.meta["n_chunks"], "best": float(res.columns["objective"].max()),
                      "n": int(len(res.columns["objective"]))}))
""")


def _child(code: str, *argv, env=None) -> dict:
    e = dict(os.environ, **(env or {}))
    proc = subprocess.run([sys.executable, "-c", code, *map(str, argv)], capture_output=True, text=True, env=e,
                          timeout=1800)
    if proc.returncode != 0:
        raise RuntimeError(f"benchmark child failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_compile() -> dict:
    with tempfile.TemporaryDirectory() as cache:
        first = _child(_CHILD_COMPILE, cache)["compile_s"]
        cached = _child(_CHILD_COMPILE, cache)["compile_s"]
        entries = len(os.listdir(cache))
    return {"compile_s_first": first, "compile_s_cached": cached, "cache_entries": entries}


def bench_sweeps(n_big: int, n_small: int) -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in (n_small, n_big):
            out[n] = _child(_CHILD_SWEEP, n, Path(tmp) / f"s{n}.npz")
    big, small = out[n_big], out[n_small]
    return {"sweep_big_n": n_big, "sweep_small_n": n_small,
            "sweep_big_s": big["sweep_s"], "sweep_big_peak_rss_mb": big["peak_rss_mb"],
            "sweep_small_s": small["sweep_s"], "sweep_small_peak_rss_mb": small["peak_rss_mb"],
            "sweep_big_cold_s": big["cold_s"], "sweep_small_cold_s": small["cold_s"],
            "sweep_linearity": (big["sweep_s"] / n_big) / (small["sweep_s"] / n_small),
            "sweep_points_per_s": n_big / big["sweep_s"], "sweep_chunk_size": big["chunk_size"],
            "sweep_objective": "rms_angle"}


# ---- driver ------------------------------------------------------------------------------------

COMMANDS = {
    "gait": ["gait", "--preset", "knifefish8"],
    "evaluate": ["evaluate", "--preset", "knifefish8", "--self-propelled"],
    "fit": ["fit", "lamprey"],
    "main_job": ["optimize", "--preset", "knifefish8", "--quiet"],
    "export": ["export", "--preset", "manta", "--check"],
    "robot_check": ["robot", "check", "knifefish8"],
}
COMMAND_TARGETS = {"gait": 1.5, "evaluate": 2.0, "fit": 4.0, "main_job": 4.0}
MAIN_JOB_OVER_JAX_S = 3.0
"""The main job's target, warm: within this many seconds of a bare ``import jax`` (``command_phases_s``)."""


def _wall(argv, env, cwd) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(argv, env=env, cwd=cwd, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if proc.returncode not in (0, 1):  # export --check exits 1 when over a limit
        raise RuntimeError(f"{' '.join(argv)} failed: {proc.stderr[-500:]}")
    return dt


_CHILD_PHASES = r"""
import json, sys, time
t0 = time.perf_counter()
import jax
t_jax = time.perf_counter()
from jax import monitoring
from jax._src import dispatch
KIND = {dispatch.JAXPR_TRACE_EVENT: "tracing_s", dispatch.JAXPR_TO_MLIR_MODULE_EVENT: "lowering_s",
        dispatch.BACKEND_COMPILE_EVENT: "compile_or_cache_load_s"}
spans = {k: [] for k in KIND.values()}
def listen(event, duration, **kw):
    if event in KIND:
        end = time.perf_counter()
        spans[KIND[event]].append((end - duration, end))
monitoring.register_event_duration_secs_listener(listen)
from diffgait import cli
cli.build_parser()
t_cli = time.perf_counter()
import contextlib, io
with contextlib.redirect_stdout(io.StringIO()):
    status = cli.main(sys.argv[1:])
t_end = time.perf_counter()
def union(iv):  # nested traces (a jit inside a jit) counted once
    total, last = 0.0, -1e300
    for a, b in sorted(iv):
        a = max(a, last)
        if b > a:
            total, last = total + b - a, b
    return total
out = {"import_jax_s": t_jax - t0, "import_diffgait_and_parser_s": t_cli - t_jax,
       **{k: union(v) for k, v in spans.items()}}
jit = union([iv for v in spans.values() for iv in v])
out["run_and_python_s"] = (t_end - t_cli) - jit
out["total_in_process_s"] = t_end - t0
out["status"] = status
print(json.dumps(out))
"""


def bench_phases(names=("fit", "main_job")) -> dict:
    """Where a command's seconds go, warm cache, in a fresh process (module doc): the imports,
    JAX's tracing, lowering and compile-or-cache-load (from JAX's own timing events, overlaps
    counted once), and the rest (running the compiled code and the Python around it)."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        env = {"DIFFGAIT_CACHE_DIR": str(Path(tmp) / "cache")}
        for name in names:
            _child(_CHILD_PHASES, *COMMANDS[name], env=env)  # fills the caches
            runs = [_child(_CHILD_PHASES, *COMMANDS[name], env=env) for _ in range(2)]
            out[name] = min(runs, key=lambda r: r["total_in_process_s"])
    return out


def bench_commands(names=None) -> dict:
    """Each command's wall time in a fresh process, cold and warm cache (module doc)."""
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, DIFFGAIT_CACHE_DIR=str(Path(tmp) / "cache"))
        py = [sys.executable]
        loop = "s = 0\nfor i in range(10_000_000):\n    s += i"
        out = {"python_s": min(_wall(py + ["-c", "pass"], env, tmp) for _ in range(3)),
               "python_loop_1e7_s": min(_wall(py + ["-c", loop], env, tmp) for _ in range(2)),
               "import_s": min(_wall(py + ["-c", "import diffgait.cli"], env, tmp) for _ in range(3)),
               "command_s": {}}
        for name in names or COMMANDS:
            argv = py + ["-m", "diffgait"] + COMMANDS[name]
            cold = _wall(argv, env, tmp)
            warm = min(_wall(argv, env, tmp) for _ in range(2))
            out["command_s"][name] = {"cold": cold, "warm": warm, "target_warm": COMMAND_TARGETS.get(name)}
    return out


CALIBRATION_TARGETS = {"calibrate": 60.0, "suggest": 30.0}
CALIBRATION_ROBOT = "carangiform4"
CALIBRATION_FACTORS = (1.5, 0.7, 1.3, 0.6)  # the synthetic trials' truth over the robot file's coefficients


def calibration_trials(path: Path, n: int = 12, seed: int = 0) -> None:
    """A trials file of ``n`` suggested gaits on ``CALIBRATION_ROBOT``, measured by the multibody
    model itself at known coefficients (``CALIBRATION_FACTORS`` times the file's) with 5 % noise
    in speed and power and 0.01 rad/s in the heading rate: what a tank day gives, made in seconds."""
    import dataclasses

    from diffgait import calibrate, design, robots, trials

    preset = robots.get_preset(CALIBRATION_ROBOT)
    names = calibrate.DEFAULTS["multibody"]
    plan = design.parse_plan(design.plan_csv(preset, design.suggest(preset, n)), "bench plan")
    rows = tuple(dataclasses.replace(t, measured=(("speed", 1.0), ("heading_rate", 0.0), ("power", 1.0)),
                                     power_kind="mechanical") for t in plan.trials.trials)
    gaits = calibrate.check_trials(preset, trials.Trials(rows, "bench", ""), "multibody")
    ev = calibrate._evaluator(preset, "multibody", names, ("speed", "heading_rate", "power"), "paper", gaits)
    truth = [math.log(getattr(preset, calibrate.FIELDS[k][0]) * f) for k, f in zip(names, CALIBRATION_FACTORS)]
    logs = np.asarray(ev(np.asarray(truth))[0])
    y = logs + np.random.default_rng(seed).normal(size=logs.shape) * np.array([0.05, 0.01, 0.05])
    text, _ = design.measured_csv(plan, [(math.exp(a), b, math.exp(c)) for a, b, c in y], "bench trials")
    path.write_text(text)


def bench_calibration(n_trials: int = 12) -> dict:
    """``calibrate`` on ``n_trials`` trials and ``suggest --n 4`` with them, each in a fresh
    process, cold and warm cache (module doc; targets warm on two cores: calibrate < 60 s,
    suggest < 30 s)."""
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, DIFFGAIT_CACHE_DIR=str(Path(tmp) / "cache"))
        trials_path = Path(tmp) / "trials.csv"
        calibration_trials(trials_path, n_trials)
        py = [sys.executable, "-m", "diffgait"]
        argv = {"calibrate": ["calibrate", "--preset", CALIBRATION_ROBOT, "--trials", str(trials_path), "--out",
                              str(Path(tmp) / "calibrated.toml")],
                "suggest": ["suggest", "--preset", CALIBRATION_ROBOT, "--trials", str(trials_path), "--n", "4"]}
        out = {"trials": n_trials, "robot": CALIBRATION_ROBOT, "command_s": {}}
        for name, a in argv.items():
            cold = _wall(py + a, env, tmp)
            warm = min(_wall(py + a, env, tmp) for _ in range(2))
            out["command_s"][name] = {"cold": cold, "warm": warm, "target_warm": CALIBRATION_TARGETS[name]}
    return out


SECTIONS = ("tables", "roofline", "grad", "scan", "compile", "sweep", "commands", "calibration", "multibody")
"""What ``--only`` may name (module doc): the table kernel, its roofline (a copy of its working
set; needs the tables), grad over forward, scan over a Python loop, the compile cache, the
sweeps at scale, the commands' wall times and phases, calibration (full runs), the multibody
body (full runs)."""
CORE = ("tables", "roofline", "grad", "scan", "sweep")
"""``--only core``: the figures that come in under 3 minutes on two cores."""


def parse_only(text: str | None) -> tuple[str, ...]:
    """The sections ``--only`` names (comma-separated; ``core`` for ``CORE``), in run order."""
    if text is None:
        return SECTIONS
    names = set()
    for part in (p.strip() for p in text.split(",")):
        if part == "core":
            names.update(CORE)
        elif part in SECTIONS:
            names.add(part)
        else:
            raise SystemExit(f"bench.py: error: --only {part!r} is not a section; known: core, {', '.join(SECTIONS)}")
    if "roofline" in names:
        names.add("tables")  # the roofline is the tables' bytes over a copy's
    return tuple(n for n in SECTIONS if n in names)


def run(quick: bool, only: tuple[str, ...] = SECTIONS) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)

    size = dict(sets=512, reps=3, copy=32 << 20, grad=2, steps=200, big=10_000, small=2_000) if quick \
        else dict(sets=1024, reps=25, copy=512 << 20, grad=16, steps=500, big=1_000_000, small=200_000)
    t0 = time.perf_counter()
    sections = {}

    def timed(name, fn, *a):
        t = time.perf_counter()
        out = fn(*a)
        sections[name] = time.perf_counter() - t
        return out

    dev = jax.devices()[0]
    kind = getattr(dev, "device_kind", "")
    res = {
        "quick": quick,
        "sections": list(only),
        "device": dev.platform + (f" ({kind})" if kind and kind != dev.platform else "")
        + (f", {os.cpu_count()} cores" if dev.platform == "cpu" else ""),
        "device_count": jax.device_count(),
        "cpu_count": os.cpu_count(),
        "machine": platform.platform(),
        "jax": jax.__version__,
    }
    if "tables" in only:
        tables = timed("tables", bench_tables, size["sets"], size["reps"])
        methods = tables["methods"]
        ok = {k for k, v in methods.items()
              if v["float64"]["max_abs_err_rad"] < 1e-12 and v["float32"]["max_abs_err_rad"] < 1e-5}
        fastest = {dt: max(ok, key=lambda k: methods[k][dt]["sets_per_s"]) for dt in ("float64", "float32")}
        head = methods[fastest["float64"]]["float64"]
        res.update({
            "table_shape": [N_SAMPLES, N_RAYS, N_HARM],
            "table_method": fastest["float64"],
            "table_sets_per_s": head["sets_per_s"],
            "numpy_sets_per_s": tables["numpy_sets_per_s"],
            "table_over_numpy": head["sets_per_s"] / tables["numpy_sets_per_s"],
            "table_float32_sets_per_s": methods[fastest["float32"]]["float32"]["sets_per_s"],
            "fastest_method": fastest,
            "table_methods": methods,
            "table_batch": tables["table_batch"],
            "numpy_batch": tables["numpy_batch"],
            "table_bytes_per_s": head["bytes_per_s"],
        })
    if "roofline" in only:
        # the roofline: a copy of one call's tables (the kernel's working set), and a large one
        copy = timed("copy", bench_copy, res["table_batch"] * N_SAMPLES * N_RAYS * 8, size["reps"])
        big_copy = timed("large_copy", bench_copy, size["copy"], max(2, size["reps"] // 2))
        res.update({"roofline_fraction": res["table_bytes_per_s"] / copy["copy_bytes_per_s"],
                    "roofline_fraction_large_copy": res["table_bytes_per_s"] / big_copy["copy_bytes_per_s"],
                    **copy, "large_copy": big_copy})
    if "grad" in only:
        res.update(timed("grad", bench_grad, size["grad"], size["reps"]))
    if "scan" in only:
        steps = timed("steps", bench_steps, size["steps"], size["reps"])
        res.update({**steps, "scan_over_python": steps["scan_steps_per_s"] / steps["python_steps_per_s"]})
    if "compile" in only:
        res.update(timed("compile", bench_compile))
    if "sweep" in only:
        sw = timed("sweeps", bench_sweeps, size["big"], size["small"])
        res.update(sw)
        key = "1e6" if sw["sweep_big_n"] == 1_000_000 else "big"
        res[f"sweep_{key}_s"] = sw["sweep_big_s"]
        res[f"sweep_{key}_peak_rss_mb"] = sw["sweep_big_peak_rss_mb"]
        key = "2e5" if sw["sweep_small_n"] == 200_000 else "small"
        res[f"sweep_{key}_s"] = sw["sweep_small_s"]
        res[f"sweep_{key}_peak_rss_mb"] = sw["sweep_small_peak_rss_mb"]
    checks = {}
    for name, (op, target) in TARGETS.items():
        v = res.get("sweep_1e6_peak_rss_mb", res.get("sweep_big_peak_rss_mb")) if name == "sweep_1e6_peak_rss_mb" \
            else res.get(name)
        if v is None:  # a section --only left out
            continue
        checks[name] = {"value": v, "target": f"{op} {target:g}",
                        "met": bool(v >= target if op == ">=" else v <= target if op == "<=" else v < target)}
    if "commands" in only:
        t1 = time.perf_counter()
        res.update(bench_commands(["gait", "evaluate"] if quick else None))
        res["command_phases_s"] = bench_phases(("fit",) if quick else ("fit", "main_job"))
        sections["commands"] = time.perf_counter() - t1
        for name, c in res["command_s"].items():
            if c["target_warm"] is not None:
                checks[f"command_{name}_warm_s"] = {"value": c["warm"], "target": f"< {c['target_warm']:g}",
                                                     "met": bool(c["warm"] < c["target_warm"])}
        for name, ph in res["command_phases_s"].items():  # the main job's own target: within 3 s of a bare import
            over = ph["total_in_process_s"] - ph["import_jax_s"]
            res.setdefault("over_import_jax_s", {})[name] = over
            if name == "main_job":
                checks["main_job_over_import_jax_s"] = {"value": over, "target": f"< {MAIN_JOB_OVER_JAX_S:g}",
                                                        "met": bool(over < MAIN_JOB_OVER_JAX_S)}
    if "calibration" in only and not quick:  # six fresh processes of a minute or less each: full runs only
        t1 = time.perf_counter()
        res["calibration"] = bench_calibration(12)
        sections["calibration"] = time.perf_counter() - t1
        for name, c in res["calibration"]["command_s"].items():
            checks[f"{name}_{res['calibration']['trials']}_trials_warm_s"] = {
                "value": c["warm"], "target": f"< {c['target_warm']:g}", "met": bool(c["warm"] < c["target_warm"])}
    if "multibody" in only and not quick:  # the free-swimming serial body (its --quick alone for a check)
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import bench_multibody

        t1 = time.perf_counter()
        mb = bench_multibody.run(False)
        sections["multibody"] = time.perf_counter() - t1
        res["multibody"] = mb
        checks["multibody_sweep_1e4_s"] = {"value": mb["sweep_1e4_s"], "target": "< 60", "met": bool(mb["sweep_1e4_s"] < 60)}
        checks["multibody_grad_over_forward"] = {"value": mb["grad_over_forward"], "target": "<= 5",
                                                 "met": bool(mb["grad_over_forward"] <= 5)}
        # the steady state of every gait of a random 1000-gait sweep per robot (carangiform4, fish4)
        res["multibody_fraction_converged"] = mb["fraction_converged"]
        checks["multibody_fraction_converged"] = {"value": mb["fraction_converged"], "target": ">= 1",
                                                  "met": bool(mb["fraction_converged"] >= 1)}
    res["targets"] = checks
    res["bench_s"] = time.perf_counter() - t0
    res["section_s"] = sections
    return res


def plot(res: dict, path: Path) -> None:
    """The tables' throughput by method and the sweeps' wall time against size; only where both
    sections ran (``--only`` may leave them out: then no figure)."""
    if "table_methods" not in res or "sweep_big_n" not in res:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=110)
    methods = list(res["table_methods"])
    w = 0.38
    xs = np.arange(len(methods))
    for k, dt in enumerate(("float64", "float32")):
        a.bar(xs + (k - 0.5) * w, [res["table_methods"][mth][dt]["sets_per_s"] for mth in methods], w, label=f"JAX {dt}")
    a.axhline(res["numpy_sets_per_s"], color="k", linestyle="--", label="numpy float64 (eq 11)")
    a.set_xticks(xs, methods)
    a.set_yscale("log")
    a.set_ylabel("gait tables per second")
    a.set_title(f"{N_RAYS} rays x {N_SAMPLES} samples x {N_HARM} harmonics per set")
    a.legend(fontsize=8)
    ns = [res["sweep_small_n"], res["sweep_big_n"]]
    ts = [res["sweep_small_s"], res["sweep_big_s"]]
    cold = [res["sweep_small_cold_s"], res["sweep_big_cold_s"]]
    b.plot(ns, ts, "o-", label="compiled (second run in the process)")
    b.plot(ns, cold, "s--", color="gray", label="first run (compile included)")
    b.plot([0, ns[1]], [0, ts[0] / ns[0] * ns[1]], "k:", label="linear from the smaller run")
    for n, t, key, dx in zip(ns, ts, ("sweep_small_peak_rss_mb", "sweep_big_peak_rss_mb"), (8, -120)):
        b.annotate(f"{t:.2g} s, peak RSS {res[key]:.0f} MB", (n, t), textcoords="offset points", xytext=(dx, -22),
                   fontsize=8)
    b.set_xlabel("parameter sets in the sweep")
    b.set_ylabel("wall time, s")
    b.set_title(f"sweep ({res['sweep_objective']}), {res['device']}")
    b.set_xlim(0, ns[1] * 1.08)
    b.set_ylim(0, max(ts + cold) * 1.25)
    b.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    from diffgait._io import atomic_write_bytes
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _table(res: dict) -> str:
    def row(key, fmt, label=None):
        if key in res:
            rows.append((label or key, format(res[key], fmt)))

    rows = []
    for key, fmt in (("table_sets_per_s", ".4g"), ("numpy_sets_per_s", ".4g"), ("table_over_numpy", ".3g"),
                     ("roofline_fraction", ".3g"), ("grad_over_forward", ".3g"), ("scan_steps_per_s", ".4g"),
                     ("python_steps_per_s", ".4g"), ("scan_over_python", ".3g"), ("compile_s_first", ".3g"),
                     ("compile_s_cached", ".3g")):
        row(key, fmt)
    if "sweep_big_n" in res:
        for size in ("big", "small"):
            n = res[f"sweep_{size}_n"]
            row(f"sweep_{size}_s", ".3g", f"sweep_{n:.0e}_s")
            row(f"sweep_{size}_peak_rss_mb", ".4g", f"sweep_{n:.0e}_peak_rss_mb")
    if "multibody" in res:
        mb = res["multibody"]
        rows += [("multibody evals/s (batched)", f"{mb['evals_per_s']:.4g}"),
                 ("multibody 1e4-gait sweep, s", f"{mb['sweep_1e4_s']:.3g}"),
                 ("multibody grad / forward", f"{mb['grad_over_forward']:.3g}")]
    if "import_s" in res:
        rows.append(("import_s (python -c pass)", f"{res['import_s']:.3g} ({res['python_s']:.3g})"))
    for name, c in res.get("command_s", {}).items():
        rows.append((f"{name} warm / cold, s", f"{c['warm']:.3g} / {c['cold']:.3g}"))
    for name, ph in res.get("command_phases_s", {}).items():
        rows.append((f"{name} phases, s", ", ".join(f"{k.removesuffix('_s')} {v:.2f}" for k, v in ph.items()
                                                  if k not in ("status", "total_in_process_s"))))
    lines = [f"{k:32s} {v}" for k, v in rows]
    lines.append("targets: " + ", ".join(f"{k} {c['target']}: {'met' if c['met'] else 'MISSED'}"
                                         for k, c in res["targets"].items()))
    lines.append(f"sections: {', '.join(res['sections'])}; {res['bench_s']:.0f} s in all")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes, for tests")
    ap.add_argument("--json", action="store_true", help="print one JSON line instead of the table")
    ap.add_argument("--out", default="results", metavar="DIR", help="where bench.json and bench.png go")
    ap.add_argument("--only", metavar="SECTIONS", help="comma-separated sections to run (core = "
                    f"{','.join(CORE)}; known: {', '.join(SECTIONS)}); default all")
    args = ap.parse_args(argv)
    res = run(args.quick, parse_only(args.only))
    out = Path(args.out)
    from diffgait._io import atomic_write_text

    atomic_write_text(out / "bench.json", json.dumps(res, indent=1) + "\n")
    plot(res, out / "bench.png")
    print(json.dumps(res) if args.json else _table(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
