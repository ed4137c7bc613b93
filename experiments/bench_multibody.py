"""Performance of the free-swimming serial body (``diffgait.multibody.swim``).

    python experiments/bench_multibody.py [--quick] [--json] [--out DIR]

Measures, in float64 on whatever device JAX picks, every rate the best of a few repeats:

* ``evals_per_s``: steady-swimming evaluations (``swim``, its defaults: Newton steps until
  converged, at most 16, one reported period, 24 RK4 steps per period) per second under
  ``jax.jit(jax.vmap(swim))`` on a batch of ``batch`` gaits, against
  ``reference_evals_per_s``, the same evaluation jitted for one gait and called in a Python
  loop in the same process; ``batched_over_reference`` is their ratio (below 1 where a batch
  holds a gait that needs many steps: the batch runs until its slowest gait has converged,
  a lone gait stops at its own count). ``compile_s``: the batched program's first call.
* ``sweep_1e4_s``: a sweep of 10^4 gaits (``--quick``: 1024) run as consecutive calls of the
  compiled batched program, compile excluded (target < 60 s on two cores).
* ``fwd_over_forward``: the Jacobian of the speed with respect to the gait family's four
  parameters (amplitude, wavelength, frequency, envelope growth) in forward mode
  (``jax.jacfwd``) over the forward evaluation, both vmapped over the batch;
  ``rev_over_forward`` the same by reverse mode (``jax.grad``); ``grad_over_forward`` the
  cheaper of the two (target <= 5); ``grad_modes_agree``: the largest relative difference of
  the two gradients.
* ``fish``: what the model gives for a fish-like body (head 0.12 m + 4 links of 0.06 m,
  widths and heights tapering 40 to 12 mm, 0.45 kg) on a carangiform wave (envelope
  (0.02 - 0.0825 X + 0.1625 X^2) L, one wave per body, through ``chain.chain_harmonics``) at
  1, 1.5 and 2 Hz: stride length, Strouhal number, slip and the rest of ``SwimResult``.

* ``convergence``: the periodic steady state over a random sweep (``convergence``): on
  ``carangiform4`` and on the README's ``fish4.toml`` (``tests/fixtures/robots/fish4.toml``),
  ``gaits`` random gaits each (--quick: 60, three harmonics only) that the servos can play
  (wavelength 0.5 to 4 L, m 0.5 to 2, 1 to 5 harmonics, the robot's envelope scaled by 0.1 to
  1.5, kept when the peak joint angle and rate stay within the servos' limits), played as
  ``multibody.gait_harmonics`` plays them, each with its mirror image (m -> 1/m: the same
  wave mirrored half a period later). ``fraction_converged`` (target 1) counts the gaits
  ``swim`` reports ``ok``; ``mirror_speed_rel`` the largest ``|U(1/m) - U(m)| / |U(m)|`` and
  ``mirror_turn`` the largest ``|Omega(1/m) + Omega(m)|`` (rad/s) over the converged pairs.

The gait family for the timings: joint k at x_k from the nose swings with amplitude
``a (0.25 + 0.75 (x_k / L)^2)``, phase ``-2 pi x_k / lambda`` and a third harmonic of 5 %
(three harmonics in all), ``a``, ``lambda``, ``f`` and the growth drawn uniformly per gait.

``--quick`` shrinks every size (for tests); the numbers are then not the published ones.
Writes ``DIR/bench_multibody.json``; prints a table, or one JSON line with ``--json``.
``run(quick)`` returns the same dict, for the main benchmark.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

TARGETS = {"sweep_1e4_s": ("<", 60.0), "grad_over_forward": ("<=", 5.0), "fraction_converged": (">=", 1.0)}
ROBOTS = ("carangiform4", "fish4")
FISH4 = Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "robots" / "fish4.toml"
LENGTHS = (0.12, 0.06, 0.06, 0.06, 0.06)


def _best(fn, reps: int) -> float:
    """Smallest wall time of ``fn()`` (which must block) over ``reps`` runs, after one warm-up."""
    fn()
    best = math.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _setup():
    import jax.numpy as jnp

    from diffgait import chain, multibody

    body = multibody.SerialBody(np.asarray(LENGTHS), np.linspace(0.04, 0.012, 5), np.linspace(0.04, 0.012, 5),
                                np.asarray(0.45))
    L = sum(LENGTHS)
    x = np.cumsum(LENGTHS)[:-1]  # joint positions from the nose, m

    def family(p):
        """p = (a rad, lambda m, f Hz, growth): the joint harmonics of a travelling wave."""
        a, lam, f, growth = p[0], p[1], p[2], p[3]
        env = a * (0.25 + growth * (jnp.asarray(x) / L) ** 2)
        phi = -2 * math.pi * jnp.asarray(x) / lam
        amp = jnp.stack([env, 0 * env, 0.05 * env], axis=-1)
        phase = jnp.stack([phi, 2 * phi, 3 * phi], axis=-1)
        return chain.JointHarmonics(jnp.zeros_like(env), amp, phase, None, None), f

    return body, family, L


def _draw(n: int, L: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(0.05, 0.3, n), rng.uniform(0.6, 1.5, n) * L, rng.uniform(0.5, 2.5, n),
                     rng.uniform(0.25, 1.0, n)], axis=-1)


def bench_swim(batch: int, n_ref: int, n_sweep: int, reps: int) -> dict:
    import jax
    import jax.numpy as jnp

    from diffgait import multibody

    body, family, L = _setup()

    def evaluate(p):
        h, f = family(p)
        return multibody.swim(body, h, f)

    def speed(p):
        return evaluate(p).speed

    params = jnp.asarray(_draw(batch, L))
    forward = jax.jit(jax.vmap(evaluate))
    t0 = time.perf_counter()
    res = jax.block_until_ready(forward(params))
    compile_s = time.perf_counter() - t0
    t_fwd = _best(lambda: jax.block_until_ready(forward(params)), reps)

    one = jax.jit(evaluate)
    ref_params = [jnp.asarray(p) for p in _draw(n_ref, L, seed=1)]
    jax.block_until_ready(one(ref_params[0]))

    def loop():
        for p in ref_params:
            jax.block_until_ready(one(p))

    t_ref = _best(loop, max(1, reps // 2))

    fwd = jax.jit(jax.vmap(jax.jacfwd(speed)))
    rev = jax.jit(jax.vmap(jax.grad(speed)))
    g_fwd = jax.block_until_ready(fwd(params))
    g_rev = jax.block_until_ready(rev(params))
    t_jf = _best(lambda: jax.block_until_ready(fwd(params)), reps)
    t_jr = _best(lambda: jax.block_until_ready(rev(params)), reps)
    scale = np.maximum(np.abs(np.asarray(g_fwd)).max(axis=-1, keepdims=True), 1e-12)
    agree = float(np.max(np.abs(np.asarray(g_fwd) - np.asarray(g_rev)) / scale))

    sweep = jnp.asarray(_draw(n_sweep, L, seed=2))
    chunks = [sweep[i:i + batch] for i in range(0, n_sweep - batch + 1, batch)]
    t0 = time.perf_counter()
    ok = 0
    for c in chunks:
        ok += int(np.sum(np.asarray(forward(c).ok)))
    sweep_s = (time.perf_counter() - t0) * n_sweep / (len(chunks) * batch)
    return {
        "batch": batch, "compile_s": compile_s, "evals_per_s": batch / t_fwd,
        "reference_evals_per_s": n_ref / t_ref, "batched_over_reference": (batch / t_fwd) / (n_ref / t_ref),
        "sweep_gaits": n_sweep, "sweep_1e4_s": sweep_s * 1e4 / n_sweep, "sweep_s": sweep_s,
        "sweep_ok_fraction": ok / (len(chunks) * batch),
        "fwd_over_forward": t_jf / t_fwd, "rev_over_forward": t_jr / t_fwd,
        "grad_over_forward": min(t_jf, t_jr) / t_fwd, "grad_mode": "forward" if t_jf <= t_jr else "reverse",
        "grad_modes_agree": agree, "grad_finite": bool(np.all(np.isfinite(np.asarray(g_rev)))),
        "batch_ok_fraction": float(np.mean(np.asarray(res.ok))),
    }


def bench_fish() -> dict:
    import jax.numpy as jnp

    from diffgait import chain, gaits, multibody, waves

    body, _, L = _setup()
    ch = chain.Chain(jnp.asarray(LENGTHS[1:]), base=jnp.asarray(LENGTHS[0]))
    env = waves.PolynomialEnvelope(jnp.asarray([0.02 * L, -0.0825, 0.1625 / L]))
    out = {}
    for f in (1.0, 1.5, 2.0):
        params = gaits.GaitParams(env, jnp.asarray(L), jnp.asarray(f))
        r = multibody.swim(body, chain.chain_harmonics(ch, params, 5), f, wavelength=L)
        out[f"{f:g} Hz"] = {k: np.asarray(v).tolist() for k, v in r._asdict().items()}
    return out


def _robot(name: str):
    from diffgait import robots

    return robots.load(FISH4) if name == "fish4" else robots.get_preset(name)


def _harmonics_fn(preset, H: int):
    """Compiled ``(wavelength m, m, envelope scale) batches -> JointHarmonics`` of the robot's
    servos (``multibody.gait_harmonics``, the paper form) for H harmonics."""
    import jax

    from diffgait import multibody, sweep

    def one(lam, m, scale):
        p = preset.gait_params(wavelength=lam, m=m, harmonics=H, envelope=sweep.scale_envelope(preset.envelope, scale))
        return multibody.gait_harmonics(preset, p)

    return jax.jit(jax.vmap(one))


def _playable(preset, h, f) -> np.ndarray:
    """Per gait: the peak joint angle and rate (64 samples a period) within the servos' limits."""
    amp, phase = np.asarray(h.amplitude), np.asarray(h.phase)
    j = np.arange(1, amp.shape[-1] + 1)
    arg = 2 * np.pi * j * (np.arange(64) / 64)[None, :, None, None] + phase[:, None]
    q = np.asarray(h.mean)[:, None, :] + np.sum(amp[:, None] * np.sin(arg), axis=-1)
    qd = np.sum(amp[:, None] * 2 * np.pi * f * j * np.cos(arg), axis=-1)
    limits = np.asarray(preset.chain.joint_limits)
    return (np.abs(q) <= limits).all(axis=(1, 2)) & (np.abs(qd).max(axis=(1, 2)) <= preset.speed_limit)


def convergence(gaits: int = 1000, harmonics=(1, 2, 3, 4, 5), seed: int = 0) -> dict:
    """The periodic steady state over random sweeps on ``ROBOTS`` (module doc, ``convergence``):
    per robot ``gaits``, ``converged``, ``fraction_converged``, ``by_harmonics``, the mirror
    figures and the first unconverged gaits; overall ``fraction_converged`` and the worst
    mirror figures. One compiled batched ``swim`` per harmonic count, shared by the robots."""
    import dataclasses

    import jax
    import jax.numpy as jnp

    from diffgait import multibody

    def batch(body, h, f, lam):
        return multibody.swim(body, h, f, wavelength=lam)

    swim_batch = jax.jit(jax.vmap(batch, in_axes=(None, 0, None, 0)))
    out, total, ok_total, worst_u, worst_w = {}, 0, 0, 0.0, 0.0
    for name in ROBOTS:
        preset = _robot(name)
        body = dataclasses.replace(multibody.preset_body(preset), joint_names=None)
        L, f = preset.body_length, float(preset.frequency)
        rng = np.random.default_rng(seed)
        cand = 4 * gaits
        H = rng.choice(np.asarray(harmonics), cand)
        rows = np.stack([rng.uniform(0.5, 4.0, cand) * L, rng.uniform(0.5, 2.0, cand), rng.uniform(0.1, 1.5, cand)], -1)
        keep = np.zeros(cand, bool)
        hs = {}
        for k in harmonics:
            idx = np.nonzero(H == k)[0]
            fn = _harmonics_fn(preset, int(k))
            h = fn(*(jnp.asarray(c) for c in rows[idx].T))
            mirror = fn(jnp.asarray(rows[idx, 0]), jnp.asarray(1 / rows[idx, 1]), jnp.asarray(rows[idx, 2]))
            keep[idx] = _playable(preset, h, f)
            hs[int(k)] = (idx, h, mirror)
        chosen = np.nonzero(keep)[0][:gaits]
        ok = np.zeros(cand, bool)
        ok_m = np.zeros(cand, bool)
        du = np.zeros(cand)
        dw = np.zeros(cand)
        by_h = {}
        for k, (idx, h, mirror) in hs.items():
            sel = np.isin(idx, chosen)
            if not sel.any():
                continue
            take = jax.tree_util.tree_map(lambda x: None if x is None else x[sel], h)
            take_m = jax.tree_util.tree_map(lambda x: None if x is None else x[sel], mirror)
            lam = jnp.asarray(rows[idx[sel], 0])
            r = swim_batch(body, take, f, lam)
            rm = swim_batch(body, take_m, f, lam)
            i = idx[sel]
            ok[i], ok_m[i] = np.asarray(r.ok), np.asarray(rm.ok)
            u, um = np.asarray(r.speed), np.asarray(rm.speed)
            du[i] = np.abs(um - u) / np.maximum(np.abs(u), 1e-300)
            dw[i] = np.abs(np.asarray(rm.heading_rate) + np.asarray(r.heading_rate))
            by_h[str(k)] = {"gaits": int(sel.sum()), "converged": int(np.asarray(r.ok).sum())}
        both = ok[chosen] & ok_m[chosen]
        n_ok = int(ok[chosen].sum())
        bad = [dict(zip(("wavelength_mm", "m", "envelope_scale"), (1e3 * rows[i, 0], rows[i, 1], rows[i, 2])),
                    harmonics=int(H[i])) for i in chosen[~ok[chosen]][:5]]
        mu = float(du[chosen][both].max()) if both.any() else None
        mw = float(dw[chosen][both].max()) if both.any() else None
        out[name] = {"gaits": int(len(chosen)), "converged": n_ok, "fraction_converged": n_ok / max(len(chosen), 1),
                     "mirror_converged": int(ok_m[chosen].sum()), "by_harmonics": by_h,
                     "mirror_speed_rel": mu, "mirror_turn": mw, "unconverged": bad}
        total += len(chosen)
        ok_total += n_ok
        worst_u = max(worst_u, mu or 0.0)
        worst_w = max(worst_w, mw or 0.0)
    return {"robots": out, "gaits": total, "fraction_converged": ok_total / max(total, 1),
            "mirror_speed_rel": worst_u, "mirror_turn": worst_w, "harmonics": [int(k) for k in harmonics]}


def run(quick: bool) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    size = dict(batch=64, ref=4, sweep=1024, reps=2) if quick else dict(batch=256, ref=16, sweep=10_000, reps=3)
    t0 = time.perf_counter()
    res = bench_swim(size["batch"], size["ref"], size["sweep"], size["reps"])
    res["fish"] = bench_fish()
    t1 = time.perf_counter()
    res["convergence"] = convergence(60, (3,)) if quick else convergence(1000)
    res["convergence"]["seconds"] = time.perf_counter() - t1
    res["fraction_converged"] = res["convergence"]["fraction_converged"]
    dev = jax.devices()[0]
    res.update({
        "quick": quick,
        "device": dev.platform + (f", {os.cpu_count()} cores" if dev.platform == "cpu" else ""),
        "machine": platform.platform(), "jax": jax.__version__,
        "steps_per_cycle": _defaults()[0], "newton": _defaults()[1], "cycles": _defaults()[2],
        "targets": {k: f"{op} {v:g}" for k, (op, v) in TARGETS.items()},
        "targets_met": {k: _met(res[k], op, v) for k, (op, v) in TARGETS.items()},
        "total_s": time.perf_counter() - t0,
    })
    return res


def _e(x) -> str:
    return "n/a" if x is None else f"{x:.1e}"


def _met(value, op: str, target: float) -> bool:
    return bool({"<": value < target, "<=": value <= target, ">=": value >= target}[op])


def _defaults():
    from diffgait import multibody

    return multibody.STEPS_PER_CYCLE, multibody.NEWTON, multibody.CYCLES


def _table(res: dict) -> str:
    lines = [f"multibody.swim on {res['device']} (steps {res['steps_per_cycle']}, newton {res['newton']},"
             f" cycles {res['cycles']}{', quick' if res['quick'] else ''})",
             f"  batched evaluations/s      {res['evals_per_s']:10.1f}   (batch {res['batch']})",
             f"  one-gait loop evaluations/s {res['reference_evals_per_s']:9.1f}   "
             f"ratio {res['batched_over_reference']:.1f}",
             f"  10^4-gait sweep             {res['sweep_1e4_s']:9.1f} s (target < 60)",
             f"  gradient / forward          {res['grad_over_forward']:9.2f}   ({res['grad_mode']} mode; forward "
             f"{res['fwd_over_forward']:.2f}, reverse {res['rev_over_forward']:.2f}; target <= 5)",
             f"  compile (batched)           {res['compile_s']:9.1f} s",
             "  fish body, carangiform wave:"]
    conv = res["convergence"]
    for name, r in conv["robots"].items():
        lines.insert(-1, f"  steady state, {name:<12} {r['converged']}/{r['gaits']} random gaits converged; "
                         f"mirror pairs agree to {_e(r['mirror_speed_rel'])} in speed, {_e(r['mirror_turn'])} rad/s "
                         "in turn")
    for name, r in res["fish"].items():
        lines.append(f"    {name}: U {r['speed']:.3f} m/s, stride {r['stride_length']:.2f} L, St {r['strouhal']:.2f},"
                     f" slip {r['slip']:.2f}, P {r['power'] * 1e3:.2f} mW, CoT {r['cost_of_transport']:.4f},"
                     f" eta {r['efficiency']:.2f}, ok {r['ok']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes, for tests")
    ap.add_argument("--json", action="store_true", help="print one JSON line instead of the table")
    ap.add_argument("--out", default="results", metavar="DIR", help="where bench_multibody.json goes")
    args = ap.parse_args(argv)
    res = run(args.quick)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from diffgait._io import atomic_write_text

    atomic_write_text(out / "bench_multibody.json", json.dumps(res, indent=1) + "\n")
    print(json.dumps(res) if args.json else _table(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
