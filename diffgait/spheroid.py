"""Potential-flow added masses of a prolate spheroid, in closed form (the fin hull's defaults).

A prolate spheroid of semi-axes ``a`` (along its axis, x) and ``b`` (the other two), ``a >= b``,
moving in an ideal fluid of density ``rho`` carries the added masses (Lamb 1932, Hydrodynamics,
6th ed., sec. 114-115; Newman 1977, Marine Hydrodynamics, sec. 4.15)::

    e^2 = 1 - b^2 / a^2                                   (the eccentricity)
    alpha0 = 2 (1 - e^2) / e^3 (atanh(e) - e)
    beta0  = 1 / e^2 - (1 - e^2) / e^3 atanh(e)
    m_axial   = rho V alpha0 / (2 - alpha0)
    m_lateral = rho V beta0 / (2 - beta0)
    I_added   = rho V (a^2 + b^2) / 5  e^4 (beta0 - alpha0) / ((2 - e^2) (2 e^2 - (2 - e^2)(beta0 - alpha0)))

``V = 4 pi a b^2 / 3``; ``I_added`` is about a lateral axis through the centre (yaw). At
``e -> 0`` (a sphere) both coefficients tend to 2/3, the added masses to half the displaced mass
and the added inertia to 0; near there the closed forms cancel, so their series (``atanh(e) - e
= sum e^(2n+1) / (2n + 1)``) are summed instead.

Independent of any engine: ``tests/test_spheroid.py`` checks it against the general ellipsoid's
integrals (Tuckerman 1925) that MuJoCo's fluid model uses, and against the limits above.
Traceable: traced semi-axes (a fin hull's drag area in a calibration's Jacobian) give traced
arrays; plain floats give plain floats.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["added_mass", "SERIES_BELOW"]

SERIES_BELOW = 0.5
"""Eccentricity below which the series are summed (60 terms: 0.25^60 is far below round-off)."""
_TERMS = 60


def _coefficients(e, xp):
    """``(alpha0, beta0, (beta0 - alpha0) / e^2)`` at the eccentricity ``e`` (0 <= e < 1).

    Series (``atanh(e) - e = sum_n e^(2n+3) / (2n + 3)``, n >= 0): ``alpha0 = 2 (1 - e^2) sum_n
    e^(2n) / (2n + 3)``, ``beta0 = sum_n 2 e^(2n) / ((2n + 1)(2n + 3))`` and ``(beta0 - alpha0) / e^2
    = sum_n 6 e^(2n) / ((2n + 3)(2n + 5))`` (the constant terms, 2/3 each, cancel exactly)."""
    small = e < SERIES_BELOW
    es = xp.where(small, e, 0.0)  # the series' argument (safe where the closed form is used)
    el = xp.where(small, 0.75, e)  # the closed form's (safe where the series is used)
    n = xp.arange(_TERMS, dtype=float)
    powers = xp.asarray(es)[..., None] ** (2 * n)
    alpha_s = 2 * (1 - es**2) * xp.sum(powers / (2 * n + 3), axis=-1)
    beta_s = xp.sum(2 * powers / ((2 * n + 1) * (2 * n + 3)), axis=-1)
    diff_s = xp.sum(6 * powers / ((2 * n + 3) * (2 * n + 5)), axis=-1)
    at = xp.arctanh(el)
    alpha_l = 2 * (1 - el**2) / el**3 * (at - el)
    beta_l = 1 / el**2 - (1 - el**2) / el**3 * at
    diff_l = (beta_l - alpha_l) / el**2
    return xp.where(small, alpha_s, alpha_l), xp.where(small, beta_s, beta_l), xp.where(small, diff_s, diff_l)


def added_mass(a, b, density: float):
    """``(m_axial, m_lateral, I_added)`` of a prolate spheroid (module doc): kg, kg, kg m^2.

    ``a`` m the semi-axis along the body, ``b`` m the other two (``a >= b > 0``), ``density``
    kg/m^3. Plain floats in, plain floats out; a traced ``a`` or ``b`` gives JAX arrays.
    """
    traced = not all(isinstance(v, (int, float)) for v in (a, b))
    if traced:
        import jax.numpy as xp
    else:
        xp = np
        if not (0 < b <= a and math.isfinite(a)):
            raise ValueError(f"a prolate spheroid needs 0 < b <= a; got a = {a!r} m, b = {b!r} m")
    e = xp.sqrt(xp.maximum(1 - (b / a) ** 2, 0.0))
    alpha, beta, diff = _coefficients(e, xp)
    volume = 4 / 3 * math.pi * a * b * b
    rho_v = density * volume
    e2 = e * e
    inertia = rho_v * (a * a + b * b) / 5 * e2 * e2 * diff / ((2 - e2) * (2 - (2 - e2) * diff))
    out = (rho_v * alpha / (2 - alpha), rho_v * beta / (2 - beta), inertia)
    return tuple(float(v) for v in out) if not traced else out
