"""Least squares on a residual function, in numpy float64: Levenberg-Marquardt, and the ends of
a coefficient's profile interval.

``residuals(theta (p,)) -> (r (m,), J (m, p), extra)``: the scaled residuals, their Jacobian
and whatever the caller keeps of the evaluation (its predictions). The cost is ``P = r.r / 2``;
a residual vector with a NaN or an infinity costs ``inf`` (a step there is refused).

Profile interval (Bates and Watts 1988, *Nonlinear Regression Analysis and Its Applications*,
sec. 6.1; the profile-t interval): coefficient i's interval holds the values x at which the
profile cost ``P_i(x) = min over the others of P(theta | theta_i = x)`` is within ``q^2 / 2``
of the minimum (``q`` the normal's or Student's t quantile). It follows the curved valleys a
nonlinear model makes, where the quadratic (Laplace) interval reads the curvature at the
minimum alone, and it is unchanged by a reparametrisation. Each end is found directly as the
solution of ``dP/dtheta_j = 0 (j != i), P = P_min + q^2/2`` (Venzon and Moolgavkar 1988, Appl.
Statist. 37:87-94), by Newton steps on the Gauss-Newton model of P within a trust radius, one
evaluation a step; where that does not settle, by regula falsi on x with the others refitted
at each x (``levenberg_marquardt`` with ``free``).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["levenberg_marquardt", "profile_end", "PROFILE_STEPS", "PROFILE_CAP"]

PROFILE_STEPS = 16
"""Newton steps an end of a profile interval takes before the slower refitting search takes over."""
PROFILE_CAP = 20.0
"""The farthest an end is sought from the estimate (in theta's units: log coefficients, e^20)."""
_TOL_COST = 1e-5  # an end's cost within this of its target (q within 5e-6 for q = 1.96)
_TOL_INNER = 1e-5  # and the others' Gauss-Newton step would save less than this


def _cost(r) -> float:
    return 0.5 * float(r @ r) if np.all(np.isfinite(r)) else math.inf


def levenberg_marquardt(residuals, theta, iterations: int, free=None, max_step: float = 2.0):
    """Minimise ``P`` from ``theta`` over the coefficients ``free`` (a boolean mask; all where None),
    the others held. Returns ``(theta, r, J, extra, cost, steps)`` at the last accepted point.
    A step is at most ``max_step`` in any coefficient (a factor e^2 in a log coefficient)."""
    theta = np.array(theta, dtype=float)
    free = np.ones(theta.size, bool) if free is None else np.asarray(free, bool)
    r, J, extra = residuals(theta)
    cost, lam, steps = _cost(r), 1e-3, 0
    for steps in range(1, iterations + 1):
        Jf = J[:, free]
        g, H = Jf.T @ r, Jf.T @ Jf
        if not (np.all(np.isfinite(H)) and np.all(np.isfinite(g))):
            break
        gn = np.linalg.lstsq(H, -g, rcond=None)[0]
        gain = -float(g @ gn) - 0.5 * float(gn @ H @ gn)  # the cost a Gauss-Newton step would save
        if np.max(np.abs(gn), initial=0.0) < 1e-10 or gain <= 1e-12 * max(cost, 1e-300):
            break  # at the minimum, to round-off
        accepted = small = False
        for _ in range(12):
            step = np.clip(np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), -g), -max_step, max_step)
            trial = theta.copy()
            trial[free] += step
            r2, J2, e2 = residuals(trial)
            c2 = _cost(r2)
            if c2 < cost and np.all(np.isfinite(J2)):  # a point the model cannot differentiate is a failed step
                small = cost - c2 < 1e-14 * max(cost, 1e-30) or np.max(np.abs(step)) < 1e-10
                theta, r, J, extra, cost, lam, accepted = trial, r2, J2, e2, c2, max(lam / 10, 1e-12), True
                break
            lam *= 10
        if not accepted or small:
            break
    return theta, r, J, extra, cost, steps


def profile_end(residuals, theta, cost: float, cov, i: int, q: float, side: int, *,
                steps: int = PROFILE_STEPS, cap: float = PROFILE_CAP):
    """The end of coefficient ``i``'s profile interval on ``side`` (+1 above, -1 below the
    estimate ``theta``, whose cost is ``cost``, the minimum): the x where the profile cost reaches
    ``cost + q^2 / 2`` (module doc). ``cov``: the Gauss-Newton covariance at the minimum, the
    first guess (the Laplace end). Returns ``(x, converged)``; ``x`` is held within ``cap`` of
    the estimate (``converged`` False where the profile does not rise that far)."""
    theta = np.asarray(theta, dtype=float)
    target = cost + 0.5 * q * q
    o = np.arange(theta.size) != i
    sd = math.sqrt(max(float(cov[i, i]), 1e-300))
    th = theta + side * q * np.asarray(cov[:, i]) / sd  # the Laplace end, the others on their regression
    radius = 1.0
    r, J, _ = residuals(th)
    P = _cost(r)
    if math.isfinite(P):
        for _ in range(steps):
            g, H = J.T @ r, J.T @ J
            uv = np.linalg.solve(H[np.ix_(o, o)], np.column_stack([g[o], H[o, i]])) if o.any() else np.zeros((0, 2))
            u, v = uv[:, 0], uv[:, 1]  # the others' Newton step for a move s of coefficient i: -u - v s
            inner = float(g[o] @ u)
            if abs(P - target) < _TOL_COST and inner < _TOL_INNER and side * (th[i] - theta[i]) > 0:
                return float(th[i]), True
            c0, a = P - 0.5 * inner, g[i] - float(H[i, o] @ u)
            b = max(H[i, i] - float(H[i, o] @ v), 1e-300)  # the profile's curvature (a Schur complement)
            disc = a * a - 2 * b * (c0 - target)
            s = (-a + side * math.sqrt(disc)) / b if disc >= 0 else -a / b  # the outward root of the model
            d = np.zeros_like(th)
            d[i], d[o] = s, -u - v * s
            big = float(np.max(np.abs(d)))
            if big > radius:
                d *= radius / big
            model = P + float(g @ d) + 0.5 * float(d @ H @ d)
            trial = th + d
            if abs(trial[i] - theta[i]) > cap:
                break
            r2, J2, _ = residuals(trial)
            P2 = _cost(r2)
            if not math.isfinite(P2):
                radius /= 4
                continue
            good = abs(P2 - model) <= 0.25 * max(abs(model - P), _TOL_COST)
            th, r, J, P = trial, r2, J2, P2
            radius = min(2 * radius, 2.0) if good else max(radius / 4, 1e-4)
    return _refitted_end(residuals, theta, cost, i, q, side, sd, cap)


def _refitted_end(residuals, theta, cost, i, q, side, sd, cap):
    """``profile_end``'s slower search: the profile cost at x with the others refitted, bracketed
    outward from the estimate and then regula falsi (Illinois) on ``sqrt(2 (P_i(x) - cost)) - q``."""
    o = np.arange(theta.size) != i
    warm = theta.copy()

    def f(x):
        nonlocal warm
        start = warm.copy()
        start[i] = x
        th, *_, c, _ = levenberg_marquardt(residuals, start, 30, free=o)
        if math.isfinite(c):
            warm = th
        return math.sqrt(2 * max(c - cost, 0.0)) - q if math.isfinite(c) else math.inf

    x0, f0, step = float(theta[i]), -q, max(q * sd, 1e-3)
    x1 = x0 + side * min(step, cap)
    f1 = f(x1)
    while f1 < 0:  # bracket: double the distance until the profile rises past its target
        if abs(x1 - theta[i]) >= cap:
            return float(x1), False
        x0, f0, step = x1, f1, 2 * step
        x1 = float(theta[i]) + side * min(step, cap)
        f1 = f(x1)
    if not math.isfinite(f1):  # the model fails out there: bisect back to where it does not
        for _ in range(30):
            xm = 0.5 * (x0 + x1)
            fm = f(xm)
            if math.isfinite(fm) and fm >= 0:
                x1, f1 = xm, fm
                break
            if math.isfinite(fm):
                x0, f0 = xm, fm
            else:
                x1 = xm
        else:
            return float(x0), False
    last = 0
    for _ in range(40):
        x = x1 - f1 * (x1 - x0) / (f1 - f0)
        fx = f(x)
        if abs(fx) < 1e-4 or abs(x1 - x0) < 1e-8:
            return float(x), True
        if (fx > 0) == (f1 > 0):
            x1, f1 = x, fx
            if last == 1:
                f0 *= 0.5
            last = 1
        else:
            x0, f0 = x, fx
            if last == -1:
                f1 *= 0.5
            last = -1
    return float(x), abs(fx) < 1e-2
