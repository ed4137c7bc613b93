"""Fit the paper's wave, eq (10)-(11), to recorded midlines; map it onto a robot.

The model, in body lengths (``X = x / L``, ``Y = y / L``, t in s), for one recording::

    Y(X, t) = E(X) W(theta) + O(X),
    theta   = 2 pi f t - d 2 pi P(X) + phi0,          d = +1 forward (tailward wave), -1 backward
    W       = sum_{j=1..n} b_j(m) sin(j theta)          eq (10), b_j from nonharmonic.harmonic_coefficients
    E(X)    = sum_k e_k X^k                             envelope per body length (a PolynomialEnvelope)
    P(X)    = sum_{j>=1} k_j X^j                        phase function (waves per body length);
                                                        degree 1 = constant wavelength L / k_1
    O(X)    = sum_k o_k X^k                             static bend (posture), not part of the gait

This is ``waves.body_wave`` (eq 1 with the non-harmonic waveform of eq 11) with a phase
offset, an optional phase curvature and a posture term. Each station is evaluated at its own
body-frame position ``x`` in each frame (a midline point at arc length s has moved to
``x <= s``), so the graph ``y = f(x, t)`` of eq (1) is what is fitted.

Fit, in two stages:

1. Initial guess from signal analysis (``initial_guess``): the dominant tail-beat frequency
   (``data.dominant_frequency``); at that frequency a least-squares sinusoid per station gives
   amplitude and phase; the wavelength from the slope of the unwrapped phase along the body
   (its sign gives the direction), the envelope from the amplitudes (divided by ``b_1`` at
   m = 1), the posture from the station means.
2. Gradient fit with optax (Adam, then L-BFGS, both under ``lax.scan``) of the masked mean
   squared residual over every parameter, from a few starts in m (vmapped); the best wins.
   m stays inside ``nonharmonic.M_RANGE`` by construction:
   ``m = exp(log 0.5 + log 4 sigmoid(u))`` (m = 1 at u = 0, symmetric in log m). Frequency
   and amplitudes are scaled so that one unit of each raw parameter moves the loss alike.

Goodness of fit: ``r2 = 1 - SS_res / SS_osc`` with ``SS_osc`` the sum of squares about each
station's own time mean (what the wave must explain; the posture is not credited), overall and
per station; RMS residual in body lengths and, for scaled data, in mm.

Parameter uncertainty from the curvature of the loss: the Gauss-Newton covariance
``s^2 (J^T J)^-1`` (J the Jacobian of the residuals in the natural parameters, s^2 the residual
variance), inflated by ``(1 + r_t)/(1 - r_t) * (1 + r_s)/(1 - r_s)`` with ``r_t``, ``r_s`` the
lag-1 autocorrelations of the residuals in time and along the body (an AR(1) effective-sample-size
correction: neighbouring residuals are not independent). Both are reported. And by
resampling cycles (``cycle_jackknife``): a delete-one-cycle jackknife, which also sees the
cycle-to-cycle variation of the real motion.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from diffgait import _aot
from diffgait import bodyframe as _pre
from diffgait import gaits, nonharmonic, waves

__all__ = [
    "WaveParams",
    "FitResult",
    "m_from_u",
    "u_from_m",
    "wave_model",
    "initial_guess",
    "fit_midlines",
    "fit_report",
    "phase_slope_estimate",
    "cycle_jackknife",
    "to_preset",
    "PresetGait",
]

_LOG_LO = math.log(nonharmonic.M_RANGE[0])
_LOG_SPAN = math.log(nonharmonic.M_RANGE[1] / nonharmonic.M_RANGE[0])


def m_from_u(u):
    """Bounded shape parameter ``m = exp(log 0.5 + log 4 sigmoid(u))``, strictly inside M_RANGE.

    ``m_from_u(-u) = 1 / m_from_u(u)`` (symmetric in log m) and ``m_from_u(0) = 1``.
    """
    return jnp.exp(_LOG_LO + _LOG_SPAN * jax.nn.sigmoid(u))


def u_from_m(m):
    """Inverse of ``m_from_u`` for m strictly inside M_RANGE."""
    nonharmonic.check_m(m)
    p = (jnp.log(m) - _LOG_LO) / _LOG_SPAN
    return jnp.log(p) - jnp.log1p(-p)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class WaveParams:
    """The fitted wave (module doc), in body lengths and seconds.

    Leaves: ``envelope`` (E+1,) coefficients of E(X) per body length; ``wavenumber`` (D,)
    coefficients k_1..k_D of P(X), waves per body length; ``frequency`` Hz; ``m``; ``phase0``
    rad; ``offset`` (O+1,) posture coefficients per body length.
    Static: ``harmonics`` (terms of eq 10), ``backward`` (wave travels headward).
    """

    envelope: jax.Array
    wavenumber: jax.Array
    frequency: jax.Array
    m: jax.Array
    phase0: jax.Array
    offset: jax.Array
    harmonics: int = dataclasses.field(default=3, metadata=dict(static=True))
    backward: bool = dataclasses.field(default=False, metadata=dict(static=True))

    @property
    def wavelength(self):
        """Mean wavelength in body lengths, ``1 / P(1)`` (= 1 / k_1 for a constant wavelength)."""
        return 1.0 / jnp.sum(self.wavenumber)

    def gait_envelope(self) -> waves.PolynomialEnvelope:
        """E(X) as a ``waves.PolynomialEnvelope`` (X and E in body lengths)."""
        return waves.PolynomialEnvelope(self.envelope)


_wave_model_jit = jax.jit(lambda p, X, t: wave_model(p, X, t))


def _poly(c, X):
    return jnp.polyval(c[::-1], X)


def wave_model(p: WaveParams, X, t, *, posture: bool = True):
    """Lateral displacement Y(X, t) / L of the module doc; X, t broadcast (X in body lengths, t in s)."""
    return _model(p, X, t, -1.0 if p.backward else 1.0, posture)


def _model(p: WaveParams, X, t, d, posture=True):
    """``wave_model`` with the direction ``d`` (+1 forward, -1 backward) as a value, not static."""
    X = jnp.asarray(X)
    t = jnp.asarray(t)
    j = jnp.arange(1, p.wavenumber.shape[0] + 1, dtype=p.wavenumber.dtype)
    spatial = jnp.sum(p.wavenumber * X[..., None] ** j, axis=-1)
    theta = 2 * math.pi * p.frequency * t - d * 2 * math.pi * spatial + p.phase0
    y = p.gait_envelope()(X) * waves.unit_waveform(theta, p.m, p.harmonics)
    return y + _poly(p.offset, X) if posture else y


# ----------------------------------------------------------------------------- initial guess


def _station_sinusoids(Y, M, t, f):
    """Per-station least-squares ``a cos + b sin + c`` at frequency f: amplitude, phase, mean.

    ``y = A sin(2 pi f t + psi) + c``; returns A (N,), psi (N,) rad, c (N,).
    """
    w = 2 * math.pi * f * t
    B = np.stack([np.cos(w), np.sin(w), np.ones_like(w)], axis=1)
    A, psi, c = [], [], []
    for k in range(Y.shape[1]):
        ok = M[:, k]
        if ok.sum() < 4:
            A.append(np.nan), psi.append(np.nan), c.append(np.nan)
            continue
        coef, *_ = np.linalg.lstsq(B[ok], Y[ok, k], rcond=None)
        A.append(math.hypot(coef[0], coef[1]))
        psi.append(math.atan2(coef[0], coef[1]))
        c.append(coef[2])
    return np.array(A), np.array(psi), np.array(c)


def phase_slope_estimate(Y, M, t, X, f):
    """Independent-style estimate: the phase slope along the body at frequency f.

    Returns ``(slope, intercept, amplitude, phase, mean)``: slope in rad per body length of
    the per-station phases psi(X) (unwrapped outward from the largest-amplitude station), fitted
    by weighted least squares (weights A^2). A tailward wave has slope ``-2 pi / wavelength``.
    """
    A, psi, c = _station_sinusoids(Y, M, t, f)
    ok = np.isfinite(A) & np.isfinite(X)
    if ok.sum() < 2:
        raise ValueError("fewer than two stations have enough valid frames to measure a wave")
    Xk, Ak, pk = X[ok], A[ok], psi[ok]
    k0 = int(np.argmax(Ak))
    un = np.empty_like(pk)
    un[k0:] = np.unwrap(pk[k0:])
    un[:k0 + 1] = np.unwrap(pk[:k0 + 1][::-1])[::-1] - (np.unwrap(pk[:k0 + 1][::-1])[::-1][k0] - un[k0])
    wts = Ak ** 2
    slope, intercept = np.polyfit(Xk, un, 1, w=np.sqrt(wts))
    phase = np.full(A.shape, np.nan)
    phase[ok] = un
    return float(slope), float(intercept), A, phase, c


def initial_guess(mid: _pre.Midlines, harmonics: int = 3, envelope_degree: int = 2, phase_degree: int = 1,
                  offset_degree: int = 2) -> WaveParams:
    """Signal-analysis starting point (module doc, stage 1), m = 1."""
    Y = np.where(mid.mask, mid.y, 0.0)
    f0 = _pre.dominant_frequency(mid.y, mid.mask, mid.fps)
    Xbar = np.array([np.mean(mid.x[mid.mask[:, k], k]) if mid.mask[:, k].any() else np.nan
                     for k in range(mid.x.shape[1])])
    slope, intercept, A, _, c = phase_slope_estimate(Y, mid.mask, mid.t, Xbar, f0)
    backward = slope > 0
    k1 = abs(slope) / (2 * math.pi)
    if not (k1 > 1e-3):
        raise ValueError(f"{mid.source}: no travelling wave found (phase slope {slope:.3g} rad per body length)")
    b1 = float(nonharmonic.harmonic_coefficients(1.0, 1)[0])
    ok = np.isfinite(A)
    cnt = mid.mask.sum(axis=0)[ok].astype(float)
    env = np.polyfit(Xbar[ok], A[ok] / b1, envelope_degree, w=np.sqrt(cnt))[::-1]
    off = np.polyfit(Xbar[ok], c[ok], offset_degree, w=np.sqrt(cnt))[::-1]
    wn = np.zeros(phase_degree)
    wn[0] = k1
    return WaveParams(envelope=jnp.asarray(env), wavenumber=jnp.asarray(wn), frequency=jnp.asarray(f0),
                      m=jnp.asarray(1.0), phase0=jnp.asarray(intercept), offset=jnp.asarray(off),
                      harmonics=int(harmonics), backward=bool(backward))


# ----------------------------------------------------------------------------- gradient fit


class _Raw(NamedTuple):
    envelope: jax.Array
    wavenumber: jax.Array
    dfreq: jax.Array
    u: jax.Array
    phase0: jax.Array
    offset: jax.Array


@functools.partial(jax.jit, static_argnames=("harmonics", "backward"))
def _natural(raw: _Raw, scale, harmonics, backward) -> WaveParams:
    amp, f0, T = scale
    return WaveParams(envelope=amp * raw.envelope, wavenumber=raw.wavenumber, frequency=f0 + raw.dfreq / T,
                      m=m_from_u(raw.u), phase0=raw.phase0, offset=amp * raw.offset,
                      harmonics=harmonics, backward=backward)


@jax.jit
def _raw(p: WaveParams, scale) -> _Raw:
    amp, f0, T = scale
    return _Raw(envelope=p.envelope / amp, wavenumber=p.wavenumber, dfreq=(p.frequency - f0) * T,
                u=u_from_m(p.m), phase0=p.phase0, offset=p.offset / amp)


def _loss(raw, scale, X, t, Y, W, harmonics, d):
    p = _natural(raw, scale, harmonics, False)
    r = (_model(p, X, t[:, None], d) - Y) / scale[0]
    return jnp.sum(W * r * r) / jnp.sum(W)


def _run(raw0, scale, X, t, Y, W, d, harmonics, adam_steps, lbfgs_steps, lr):
    def loss(z):
        return _loss(z, scale, X, t, Y, W, harmonics, d)

    adam = optax.adam(optax.cosine_decay_schedule(lr, max(adam_steps, 1)))

    def adam_step(carry, _):
        z, s = carry
        v, g = jax.value_and_grad(loss)(z)
        u, s = adam.update(g, s, z)
        return (optax.apply_updates(z, u), s), v

    (z, _), h1 = jax.lax.scan(adam_step, (raw0, adam.init(raw0)), None, length=adam_steps)
    lb = optax.lbfgs()
    vg = optax.value_and_grad_from_state(loss)

    def lb_step(carry, _):
        z, s = carry
        v, g = vg(z, state=s)
        u, s = lb.update(g, s, z, value=v, grad=g, value_fn=loss)
        return (optax.apply_updates(z, u), s), v

    (z, _), h2 = jax.lax.scan(lb_step, (z, lb.init(z)), None, length=lbfgs_steps)
    return z, loss(z), jnp.concatenate([h1, h2])


_run_starts = jax.jit(jax.vmap(_run, in_axes=(0, None, None, None, None, None, None, None, None, None, None)),
                      static_argnames=("harmonics", "adam_steps", "lbfgs_steps"))

_FRAME_BUCKET = 32


def _padded(a, rows):
    """``a`` padded with zero rows to ``rows`` (the loss weight of a padded row is 0), so that
    recordings of similar length share one compiled fit."""
    a = np.asarray(a, dtype=float)
    return np.concatenate([a, np.zeros((rows - a.shape[0],) + a.shape[1:])], axis=0)


@dataclasses.dataclass(frozen=True)
class FitResult:
    """A fitted recording: parameters, the initial guess, statistics and the data used.

    ``params``/``initial``: ``WaveParams``; ``stats``: dict of goodness of fit and uncertainty
    (see ``fit_report`` for the JSON form); ``midlines``: the data; ``history``: loss per step
    of the best start.
    """

    params: WaveParams
    initial: WaveParams
    stats: dict
    midlines: _pre.Midlines
    history: np.ndarray


def _natural_vector(p: WaveParams):
    """(names, flat vector) of the natural parameters used for the uncertainty."""
    names = (["frequency_hz", "m", "phase0_rad"] + [f"wavenumber_{j + 1}" for j in range(p.wavenumber.shape[0])]
             + [f"envelope_{k}" for k in range(p.envelope.shape[0])]
             + [f"offset_{k}" for k in range(p.offset.shape[0])])
    vec = jnp.concatenate([jnp.stack([p.frequency, p.m, p.phase0]), p.wavenumber, p.envelope, p.offset])
    return names, vec


def _from_vector(vec, like: WaveParams) -> WaveParams:
    D, E = like.wavenumber.shape[0], like.envelope.shape[0]
    return WaveParams(frequency=vec[0], m=vec[1], phase0=vec[2], wavenumber=vec[3:3 + D],
                      envelope=vec[3 + D:3 + D + E], offset=vec[3 + D + E:],
                      harmonics=like.harmonics, backward=like.backward)


def _lag1(r, ok, axis):
    a = np.moveaxis(r, axis, 0)
    o = np.moveaxis(ok, axis, 0)
    both = o[1:] & o[:-1]
    if both.sum() < 3:
        return 0.0
    x, y = a[1:][both], a[:-1][both]
    den = math.sqrt(float(np.sum(x * x) * np.sum(y * y)))
    return float(np.clip(np.sum(x * y) / den, -0.95, 0.95)) if den > 0 else 0.0


@jax.jit  # one compiled Jacobian (forward mode: a handful of parameters, many residuals)
def _residual_jacobian(vec, p, X, t, M, Y):
    def resid(v):
        q = _from_vector(v, p)
        return jnp.where(M, wave_model(q, X, t[:, None]) - Y, 0.0).ravel()

    return jax.jacfwd(resid)(vec)


def _statistics(p: WaveParams, mid: _pre.Midlines):
    X = jnp.asarray(np.where(mid.mask, mid.x, 0.0))
    Y = np.where(mid.mask, mid.y, 0.0)
    t = jnp.asarray(mid.t)
    M = mid.mask
    pred = np.asarray(_wave_model_jit(p, X, t[:, None]))
    res = np.where(M, pred - Y, 0.0)
    cnt = M.sum(axis=0)
    mean = np.where(cnt > 0, Y.sum(axis=0) / np.maximum(cnt, 1), 0.0)
    dev = np.where(M, Y - mean, 0.0)
    ss_res_k, ss_osc_k = (res ** 2).sum(axis=0), (dev ** 2).sum(axis=0)
    with np.errstate(all="ignore"):
        r2_k = np.where((cnt > 1) & (ss_osc_k > 0), 1 - ss_res_k / ss_osc_k, np.nan)
        rms_k = np.where(cnt > 0, np.sqrt(ss_res_k / np.maximum(cnt, 1)), np.nan)
    n = int(M.sum())
    r2 = float(1 - ss_res_k.sum() / ss_osc_k.sum())
    rms = float(math.sqrt(ss_res_k.sum() / n))

    names, vec = _natural_vector(p)

    J = np.asarray(_residual_jacobian(vec, p, X, t, jnp.asarray(M), jnp.asarray(Y)))[M.ravel()]
    dof = max(n - J.shape[1], 1)
    s2 = float((res ** 2).sum() / dof)
    JtJ = J.T @ J
    try:
        cov = s2 * np.linalg.pinv(JtJ, rcond=1e-12)
    except np.linalg.LinAlgError:
        cov = np.full(JtJ.shape, np.nan)
    rt, rs = _lag1(res, M, 0), _lag1(res, M, 1)
    infl = (1 + rt) / (1 - rt) * (1 + rs) / (1 - rs)
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    return {
        "r2": r2, "rms": rms, "n_residuals": n,
        "r2_per_point": r2_k, "rms_per_point": rms_k, "residuals": np.where(M, res, np.nan), "prediction": pred,
        "names": names, "values": np.asarray(vec), "stderr_naive": se, "stderr": se * math.sqrt(max(infl, 1.0)),
        "lag1_time": rt, "lag1_body": rs, "inflation": infl,
    }


def fit_midlines(mid: _pre.Midlines, *, harmonics: int = 3, envelope_degree: int = 2, phase_degree: int = 1,
                 offset_degree: int = 2, starts=(-1.5, 0.0, 1.5), adam_steps: int = 300, lbfgs_steps: int = 100,
                 learning_rate: float = 0.02, initial: WaveParams | None = None) -> FitResult:
    """Fit the wave of eq (10)-(11) to ``mid`` (module doc). Returns a ``FitResult``.

    Args:
      mid: preprocessed midlines (``data.preprocess``).
      harmonics: terms n of the sine series (static; the paper's MPF fish used 3).
      envelope_degree, phase_degree, offset_degree: polynomial degrees of E, P, O.
      starts: initial values of the raw shape parameter u (``m = m_from_u(u)``), fitted in parallel.
      adam_steps, lbfgs_steps, learning_rate: the optimiser (Adam with cosine decay, then L-BFGS;
        300 and 100 steps reach the same fit as 400 and 200 on the bundled recordings, to 1e-9).
      initial: a starting ``WaveParams`` instead of ``initial_guess`` (its m replaced by the starts).
    """
    for name, v, lo in (("harmonics", harmonics, 1), ("envelope_degree", envelope_degree, 0),
                        ("phase_degree", phase_degree, 1), ("offset_degree", offset_degree, 0)):
        if int(v) != v or v < lo:
            raise ValueError(f"{name} = {v} must be a whole number >= {lo}")
    if int(mid.mask.sum()) < 20:
        raise ValueError(f"{mid.source}: only {int(mid.mask.sum())} valid midline samples; too few to fit")
    p0 = initial if initial is not None else initial_guess(mid, harmonics, envelope_degree, phase_degree,
                                                           offset_degree)
    T = float(mid.t[-1] - mid.t[0]) + 1.0 / mid.fps
    amp = float(np.std(mid.y[mid.mask])) or 1.0
    scale = (jnp.asarray(amp), jnp.asarray(float(p0.frequency)), jnp.asarray(T))
    r0 = _raw(dataclasses.replace(p0, m=jnp.asarray(1.0)), scale)
    starts = jnp.asarray(np.asarray(starts, dtype=float))
    batch = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, starts.shape + jnp.shape(a)), r0)
    batch = batch._replace(u=starts)
    rows = -(-mid.t.size // _FRAME_BUCKET) * _FRAME_BUCKET
    X = jnp.asarray(_padded(np.where(mid.mask, mid.x, 0.0), rows))
    Y = jnp.asarray(_padded(np.where(mid.mask, mid.y, 0.0), rows))
    W = jnp.asarray(_padded(mid.mask, rows))
    t = jnp.asarray(_padded(mid.t, rows))
    d = jnp.asarray(-1.0 if p0.backward else 1.0)
    with jax.numpy_dtype_promotion("standard"):  # optax mixes int step counts with float decays
        statics = (p0.harmonics, int(adam_steps), int(lbfgs_steps))
        z, final, hist = _aot.call("fit_starts", lambda *a: _run_starts(*a[:7], *statics, a[7]),
                                   (batch, scale, X, t, Y, W, d, jnp.asarray(float(learning_rate))),
                                   static=repr(statics))
    final = np.asarray(final)
    best = int(np.nanargmin(np.where(np.isfinite(final), final, np.inf)))
    zb = jax.tree_util.tree_map(lambda a: jnp.asarray(np.asarray(a)[best]), z)
    p = _natural(zb, scale, p0.harmonics, p0.backward)
    stats = _statistics(p, mid)
    stats["loss_per_start"] = final
    stats["start_m"] = np.asarray(m_from_u(starts))
    return FitResult(params=p, initial=p0, stats=stats, midlines=mid, history=np.asarray(hist[best]))


_run_weights = jax.jit(jax.vmap(_run, in_axes=(None, None, None, None, None, 0, None, None, None, None, None)),
                       static_argnames=("harmonics", "adam_steps", "lbfgs_steps"))


def cycle_jackknife(res: FitResult, *, adam_steps: int = 150, lbfgs_steps: int = 100,
                    learning_rate: float = 0.005) -> dict:
    """Parameter spread by resampling cycles: a delete-one-cycle jackknife.

    The frames are cut into blocks of one tail-beat cycle at the fitted frequency (half a
    cycle when the record holds fewer than 4; a last partial block joins the one before);
    each block in turn gets zero weight and the fit is rerun from the best parameters (all
    blocks in parallel, vmapped). Standard error of a parameter:
    ``sqrt((K - 1) / K * sum_k (theta_k - mean)^2)`` over the K refits. Unlike the curvature,
    this sees cycle-to-cycle variation of the real motion. Needs at least 3 blocks.

    Returns a dict: ``blocks`` K, ``block_cycles`` (1 or 0.5), ``stderr`` per natural
    parameter name, plus ``wavelength_body_lengths`` and ``tail_amplitude_body_lengths``.
    """
    mid, p = res.midlines, res.params
    f = float(p.frequency)
    cycles = (mid.t[-1] - mid.t[0]) * f
    per = 1.0 if cycles >= 4 else 0.5  # half-cycle blocks for short records
    block = np.floor((mid.t - mid.t[0]) * f / per).astype(int)
    K = int(block.max())  # the last, partial block merges with the one before
    block = np.minimum(block, K - 1)
    if K < 3:
        raise ValueError(f"{mid.source}: {cycles:.2g} cycle(s) in the frames used; the jackknife needs at least 1.5")
    rows = -(-mid.t.size // _FRAME_BUCKET) * _FRAME_BUCKET
    T = float(mid.t[-1] - mid.t[0]) + 1.0 / mid.fps
    amp = float(np.std(mid.y[mid.mask])) or 1.0
    scale = (jnp.asarray(amp), jnp.asarray(f), jnp.asarray(T))
    W0 = _padded(mid.mask, rows)
    keep = _padded((block[:, None] != np.arange(K)[None, :]).astype(float), rows)  # (rows, K)
    Ws = jnp.asarray(np.moveaxis(W0[:, :, None] * keep[:, None, :], -1, 0))
    X = jnp.asarray(_padded(np.where(mid.mask, mid.x, 0.0), rows))
    Y = jnp.asarray(_padded(np.where(mid.mask, mid.y, 0.0), rows))
    t = jnp.asarray(_padded(mid.t, rows))
    d = jnp.asarray(-1.0 if p.backward else 1.0)
    with jax.numpy_dtype_promotion("standard"):
        z, _, _ = _run_weights(_raw(p, scale), scale, X, t, Y, Ws, d, p.harmonics, int(adam_steps),
                               int(lbfgs_steps), jnp.asarray(float(learning_rate)))
    names, _ = _natural_vector(p)
    vals, lam, tail = [], [], []
    for k in range(K):
        q = _natural(jax.tree_util.tree_map(lambda a: a[k], z), scale, p.harmonics, p.backward)
        vals.append(np.asarray(_natural_vector(q)[1]))
        lam.append(float(q.wavelength))
        tail.append(float(abs(q.gait_envelope()(1.0))) * nonharmonic.wave_peak(float(q.m), q.harmonics))
    V = np.column_stack([np.asarray(vals), lam, tail])
    se = np.sqrt((K - 1) / K * np.sum((V - V.mean(axis=0)) ** 2, axis=0))
    out = dict(zip(names + ["wavelength_body_lengths", "tail_amplitude_body_lengths"], (_f(v) for v in se)))
    return {"blocks": K, "block_cycles": per, "stderr": out}


# ----------------------------------------------------------------------------- report


def _f(x):
    x = float(x)
    return x if math.isfinite(x) else None


def fit_report(res: FitResult, source: str | None = None, jackknife: dict | None = None) -> dict:
    """The JSON-ready summary (keys as the ``diffgait fit`` CLI writes them).

    Lengths in body lengths and, for scaled data, mm (``None`` otherwise; ``body_length_px``
    is then given); frequency in Hz; the envelope per body length. ``jackknife``: the result
    of ``cycle_jackknife``, added under ``uncertainty``.
    """
    p, st, mid = res.params, res.stats, res.midlines
    L = mid.length
    mm = L * 1e3 if mid.unit == "m" else None
    lam = float(p.wavelength)
    m = float(p.m)
    peak = nonharmonic.wave_peak(m, p.harmonics)
    tail_amp = float(abs(p.gait_envelope()(1.0))) * peak
    se = dict(zip(st["names"], (_f(v) for v in st["stderr"])))
    se0 = dict(zip(st["names"], (_f(v) for v in st["stderr_naive"])))
    k_sum_se = se.get("wavenumber_1") if p.wavenumber.shape[0] == 1 else None
    lam_se = None if k_sum_se is None else k_sum_se * lam * lam
    rep = {
        "source": source or mid.source,
        "frequency_hz": float(p.frequency),
        "wavelength_body_lengths": lam,
        "wavelength_mm": None if mm is None else lam * mm,
        "body_length_mm": mm,
        "m": m,
        "harmonics": int(p.harmonics),
        "harmonic_coefficients": np.asarray(nonharmonic.harmonic_coefficients(m, p.harmonics)).tolist(),
        "direction": "backward" if p.backward else "forward",
        "envelope": {"form": "polynomial", "coeffs_per_body_length": np.asarray(p.envelope).tolist(),
                     "meaning": "A/L = sum_k c_k (x/L)^k, x from the head"},
        "phase_function": {"wavenumber_per_body_length": np.asarray(p.wavenumber).tolist(),
                           "meaning": "theta = 2 pi f t - d 2 pi sum_j k_j (x/L)^j + phase0_rad, d = +1 forward"},
        "phase0_rad": float(p.phase0),
        "posture": {"coeffs_per_body_length": np.asarray(p.offset).tolist(),
                    "meaning": "static bend y/L = sum_k o_k (x/L)^k, not part of the gait"},
        "tail_amplitude_body_lengths": tail_amp,
        "tail_amplitude_mm": None if mm is None else tail_amp * mm,
        "r2": st["r2"],
        "rms_body_lengths": st["rms"],
        "rms_mm": None if mm is None else st["rms"] * mm,
        "per_point": {"s_body_lengths": mid.s.tolist(),
                      "r2": [_f(v) for v in st["r2_per_point"]],
                      "rms_body_lengths": [_f(v) for v in st["rms_per_point"]],
                      "rms_mm": None if mm is None else [_f(v * mm) for v in st["rms_per_point"]]},
        "uncertainty": {"method": "Gauss-Newton curvature of the loss, inflated for lag-1 correlation of residuals "
                                  "in time and along the body",
                        "stderr": se, "stderr_naive": se0, "wavelength_body_lengths_stderr": lam_se,
                        "lag1_time": st["lag1_time"], "lag1_body": st["lag1_body"], "inflation": st["inflation"]},
        "initial_guess": {"frequency_hz": float(res.initial.frequency),
                          "wavelength_body_lengths": float(res.initial.wavelength), "m": 1.0},
        "frames_used": {"first": int(mid.frame[0]), "last": int(mid.frame[-1]), "count": int(mid.frame.size)},
        "fps": mid.fps,
        "n_points": int(mid.s.size),
        "notes": list(mid.notes),
    }
    if jackknife is not None:
        rep["uncertainty"]["jackknife"] = {"method": "delete-one-cycle jackknife", **jackknife}
    if mm is None:
        rep["body_length_px" if mid.unit == "px" else "body_length_units"] = L
    return rep


# ----------------------------------------------------------------------------- to a robot


@dataclasses.dataclass(frozen=True)
class PresetGait:
    """A fitted wave mapped onto a preset: the gait (SI), its table and what was scaled."""

    preset: object
    params: gaits.GaitParams
    t: np.ndarray
    angles: np.ndarray
    amplitude_factor: float
    frequency_factor: float
    notes: tuple


def _preset_span(preset):
    pos = np.asarray(preset.ray_positions)
    if preset.kind == "serial":
        return float(preset.chain.active_length)
    return float(pos[-1] - pos[0]) if pos.size > 1 else float(max(preset.ray_lengths))


def _preset_table(t, preset, params, angle):
    if preset.kind == "parallel":
        return np.asarray(gaits.ray_angles(t, preset.rays(), params, angle)), np.asarray(preset.ray_limits)
    try:
        from diffgait import chain
    except ImportError:  # pragma: no cover - the chain module ships with the package
        raise ValueError(f"preset {preset.name!r} has a serial chain, which needs diffgait.chain") from None
    return np.asarray(chain.preset_angles(t, preset, params, angle)), chain.preset_joint_limits(preset)


def to_preset(res: FitResult, preset, *, angle: str = "paper", rate: float = 50.0, cycles: float = 1.0,
              margin: float = 0.98) -> PresetGait:
    """Map the fitted wave onto a preset's rays (or serial chain), within its servo limits.

    Geometric similarity: the fish's body length maps onto the robot's length (the fin from
    first to last ray; for a serial preset the chain's active length R), so wavelength and
    envelope keep their per-length values; m, harmonics and direction carry over; the posture
    term is dropped. Then the envelope is scaled down (factor <= 1) until every joint's peak
    angle is within ``margin`` of its limit (``Preset.ray_limits``; a chain's joint limits),
    and the frequency lowered until the fastest joint's peak angular speed is within
    ``margin`` of ``Preset.speed_limit``. For parallel rays the amplitude factor is exact
    (eq 2: ``A_i = arcsin(f_e(x_i) / r_i)``, times the waveform's peak); for a chain, whose
    angles are not linear in the amplitude, it is found by a few proportional corrections.
    A hybrid preset (the manta) carries the fitted wave on its rays and keeps its own
    flapping chain wave (``chain.chain_params``).
    """
    p = res.params
    span = _preset_span(preset)
    m, n = float(p.m), int(p.harmonics)
    peak = nonharmonic.wave_peak(m, n)
    env_si = np.asarray(p.envelope) * span ** (1 - np.arange(p.envelope.shape[0]))
    k_amp = 1.0
    if preset.kind == "parallel":
        pos = np.asarray(preset.ray_positions)
        amp_rays = np.abs(np.polyval(env_si[::-1], pos))
        lengths = np.asarray(preset.ray_lengths)
        limits = np.asarray(preset.ray_limits) * margin
        if angle == "paper":
            allowed = lengths * np.sin(np.minimum(limits / peak, math.pi / 2))
        else:
            allowed = lengths * np.sin(limits) / peak
        with np.errstate(divide="ignore"):
            k_amp = min(1.0, float(np.min(np.where(amp_rays > 0, allowed / amp_rays, np.inf))))

    def make(k, freq):
        return gaits.GaitParams(envelope=waves.PolynomialEnvelope(jnp.asarray(env_si * k)),
                                wavelength=jnp.asarray(float(p.wavelength) * span), frequency=jnp.asarray(freq),
                                m=jnp.asarray(m), harmonics=n, backward=p.backward)

    f = float(p.frequency)
    fine = np.linspace(0.0, 1.0 / f, 256, endpoint=False)
    if preset.kind == "parallel":
        gaits.check_gait(preset.rays(), make(k_amp, f), angle)
    else:
        for _ in range(8):
            th, limits = _preset_table(fine, preset, make(k_amp, f), angle)
            ratio = float(np.max(np.abs(th).max(axis=0) / limits))
            if ratio <= margin:
                break
            k_amp *= 0.995 * margin / ratio
        else:  # a joint the envelope does not drive (a hybrid's own flapping chain) may stay over
            th, limits = _preset_table(fine, preset, make(k_amp, f), angle)
            over = np.abs(th).max(axis=0) / limits
            if over.max() > 1:
                from diffgait import chain

                j = int(np.argmax(over))
                raise ValueError(f"preset {preset.name!r}: joint {chain.preset_joint_names(preset)[j]} reaches "
                                 f"{math.degrees(np.abs(th[:, j]).max()):.2f} deg, over its "
                                 f"{math.degrees(limits[j]):.2f} deg limit, however far the fitted envelope is scaled")
    notes = []
    if k_amp < 1:
        notes.append(f"envelope scaled by {k_amp:.3f} to keep every joint within its angle limit")
    params = make(k_amp, f)
    th, limits = _preset_table(fine, preset, params, angle)
    speed = float(np.max(np.abs(np.gradient(th, fine, axis=0))))
    k_f = min(1.0, margin * preset.speed_limit / speed) if speed > 0 else 1.0
    if k_f < 1:
        notes.append(f"frequency lowered from {f:.4g} Hz to {f * k_f:.4g} Hz for the servo speed limit "
                     f"({math.degrees(preset.speed_limit):.0f} deg/s)")
        params = make(k_amp, f * k_f)
    pos = np.asarray(preset.ray_positions)
    if pos.size > 1 and float(params.wavelength) < 2 * float(np.max(np.diff(pos))):
        notes.append(f"wavelength {float(params.wavelength) * 1e3:.4g} mm is under two ray spacings "
                     f"({2e3 * float(np.max(np.diff(pos))):.4g} mm): the rays alias the wave")
    t = gaits.sample_times(float(params.frequency), rate, cycles)
    angles, _ = _preset_table(t, preset, params, angle)
    return PresetGait(preset=preset, params=params, t=t, angles=angles, amplitude_factor=k_amp,
                      frequency_factor=k_f, notes=tuple(notes))
