"""Synthetic recordings made from known wave parameters (test helper, numpy float64 only).

The body is the graph of the fit model (``diffgait.fit`` module doc) in a body frame, sampled
at points evenly spaced in arc length along it, then turned by a drifting heading, moved by a
drift velocity, jittered by noise, with points dropped.
"""

import math

import numpy as np


def unit_wave_np(theta, m, n):
    """Eq (10) partial sum in numpy, b_j from the closed form (nonharmonic module doc)."""
    h = 1.0
    a = m * h / (m + 1)
    g = h - a
    den = a * a * g * g
    c3 = (h - 2 * a) / den
    c2 = (3 * a * a - h * h) / den
    j = np.arange(1, n + 1)
    s = (-1.0) ** j
    b = 4 / (j * math.pi) ** 3 * (3 * c3 * s + c2 * (s - 1))
    return np.sin(np.asarray(theta)[..., None] * j) @ b


def wave_np(X, t, env, k, f, m, n, phi0, backward=False, offset=(0.0,)):
    d = -1.0 if backward else 1.0
    theta = 2 * math.pi * f * t - d * 2 * math.pi * k * X + phi0
    return np.polyval(np.asarray(env)[::-1], X) * unit_wave_np(theta, m, n) + np.polyval(np.asarray(offset)[::-1], X)


def make_points(*, frames=60, points=12, fps=50.0, L=0.2, env=(0.01, 0.02, 0.06), k=1.4, f=2.5, m=1.6, n=3,
                phi0=0.3, backward=False, turn_rate=0.2, velocity=(0.1, 0.03), noise=0.0, missing=0.0, seed=0):
    """(t (F,), xy (F, P, 2) in m with NaN for dropped points, body-frame truth (F, P, 2))."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    Xd = np.linspace(0.0, 1.3, 2601)
    body = np.empty((frames, points, 2))
    for i, ti in enumerate(t):
        Yd = wave_np(Xd, ti, env, k, f, m, n, phi0, backward)
        s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(Xd), np.diff(Yd)))])
        sp = np.linspace(0.0, 1.0, points)
        xp = np.interp(sp, s, Xd)
        body[i, :, 0] = xp * L
        body[i, :, 1] = wave_np(xp, ti, env, k, f, m, n, phi0, backward) * L
    head = 0.4 + turn_rate * t
    c, s_ = np.cos(head), np.sin(head)
    R = np.stack([np.stack([c, -s_], -1), np.stack([s_, c], -1)], -2)  # (F, 2, 2)
    xy = np.einsum("fij,fpj->fpi", R, body) + (np.asarray(velocity) * t[:, None])[:, None, :]
    xy = xy + noise * rng.standard_normal(xy.shape)
    if missing:
        drop = rng.random(xy.shape[:2]) < missing
        xy[drop] = np.nan
    return t, xy, body
