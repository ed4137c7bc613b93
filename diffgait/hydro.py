"""Surrogate hydrodynamics: thrust, power, Froude efficiency and self-propelled speed.

The paper stops at kinematics ("dynamics and energy-efficiency" are left to future work). Two
cheap, differentiable stand-ins for the water are offered; both are surrogates, not CFD.

Frame and signs. x runs along the body from the head end toward the tail (``diffgait.waves``);
the robot swims head first, i.e. toward -x, at the signed speed ``U`` (m/s, > 0 forward).
In the body's frame the water streams past at ``+U`` along x. ``thrust`` is the mean force on
the robot along its heading (-x), so it is > 0 when it pushes the robot forward; a negative
``U`` or thrust means backward. ``power`` is the mean rate of work the actuators do on the
water (W). The Froude efficiency is ``eta = thrust U / power`` where ``power > 0`` and the
model is inside its assumptions, else 0 (no useful propulsion is then defined).

Reactive model (``model="reactive"``): Lighthill's small-amplitude elongated-body theory
(Lighthill 1960, J Fluid Mech 9:305; 1970, J Fluid Mech 44:265). For the lateral motion
``h(x, t)`` evaluated at the trailing edge, with the virtual mass per length
``m = pi rho s^2 / 4`` (``s``: span at the trailing edge, ``Preset.tail_span``)::

    T = (m / 2) [ <h_t^2> - U^2 <h_x^2> ]          P = m U < h_t (h_t + U h_x) >

(``< >``: the mean over one period). ``h_x`` is the full slope, so a growing envelope's slope
enters (it lowers T at U > 0 and leaves P unchanged, so it lowers eta; Cheng and Blickhan 1994,
J Exp Biol 192:169). For ``h = a sin(k x - w t)`` and ``V = w / k``:
``T = (m a^2 w^2 / 4)(1 - U^2/V^2)``, ``P = (m U a^2 w^2 / 2)(1 - U/V)``, ``eta = (1 + U/V)/2``.
Direction: T depends on V^2 and does not see which way the wave runs. The theory assumes the
wave sheds at the end it travels toward. Chosen treatment: the trailing edge is the end the
wave travels toward (the tail for a forward gait, the head for ``backward=True``), and the
formulas are applied in the mirrored frame there, so with ``d = +1`` (forward) or ``-1``::

    T = d (m / 2) [ <h_t^2> - U^2 <h_x^2> ]        P = d m U < h_t (h_t + U h_x) >

(the mirror flips x, so ``h_x``, ``U`` and the force all change sign; ``U h_x`` does not). A
backward gait therefore pushes backward at U = 0 and its self-propelled speed is < 0, never
forward. The theory holds for ``d U >= 0``; for a speed the other way the thrust formula is
extended as is (even in U) and the efficiency is 0.

Where h comes from. A parallel-ray fin: the ideal body wave ``f(x, t)`` (eq 1, 10) at the
trailing ray (an elongated-body reading of a ribbon fin whose tips follow the wave; crude, the
ray's base does not move). A serial chain (``paper-serial``): the chain's ACTUAL tip
(``diffgait.chain.chain_joints``): ``h_t`` the tip's lateral velocity, ``h_x = tan psi`` with
psi the last link's absolute angle (``reactive_tip``); a backward gait sheds at the chain's
base (x = 0). The manta's chain flaps along its ray's span (``diffgait.chain``, module doc),
not along the swimming direction, so it is not an elongated body: the manta is evaluated on
its undulating fin.

Fin model (``model="fin"``): a quasi-steady resistive blade-element model of the membrane swept
by the parallel rays. Ray i (base at ``x_i`` on the fin's base line, length ``r_i``) turns by
``theta_i(t)`` about the x axis (eq 4 / 11, ``gaits.ray_angles``). Between rays the membrane's
ray angle ``theta(x, t)`` and span ``r(x)`` are interpolated linearly in x (``membrane="rays"``,
the robot's membrane; its difference from the ruled surface between the ray tips is second
order in the angle step between rays), or taken from the continuous gait at every x
(``membrane="wave"``, the limit of many rays). With ``e_r = (0, sin theta, cos theta)`` (base to
tip) and ``e_th = (0, cos theta, -sin theta)``, the point at distance ``s`` along the local ray
is ``P = (x, s sin theta, s cos theta)``, so::

    P_t = s theta_t e_th,    P_x = e_x + s theta_x e_th,    P_s = e_r,
    n = (e_th - s theta_x e_x) / q,    q = sqrt(1 + s^2 theta_x^2),    dA = q dx ds.

Relative to the water the element moves at ``P_t - U e_x``; its normal velocity is
``v_n = s g / q`` with ``g = theta_t + U theta_x`` (rad/s; the resistive analogue of Lighthill's
``h_t + U h_x``: the ray's angular rate, the wave's slope along the fin and the speed). The
quadratic normal-force law ``dF = -(1/2) rho C_N |v_n| v_n n dA`` (``C_N``:
``Preset.fin_normal_coefficient``) gives per length of fin, the span integrated in closed form
(``I3 = int_0^r s^3 / (1 + theta_x^2 s^2) ds``, ``J2 = int_0^r s^2 / (1 + theta_x^2 s^2) ds``)::

    thrust   (-x)             = -(1/2) rho C_N |g| g theta_x I3
    power    (-dF . P_t)      =  (1/2) rho C_N |g| g theta_t I3
    lateral  (+y, tip sweep)  = -(1/2) rho C_N |g| g cos(theta) J2
    vertical (+z, base to tip)=  (1/2) rho C_N |g| g sin(theta) J2

An optional tangential term ``dF_t = -(1/2) rho C_T |v_t| v_t t dA`` (``t = P_x / q``,
``v_t = (s^2 theta_t theta_x - U) / q``; ``Preset.fin_tangential_coefficient``, default 0) adds
skin friction; its span integral is done by Gauss-Legendre quadrature. Identities that the
tests check: ``power - thrust U = int (1/2) rho (C_N |v_n|^3 + C_T |v_t|^3) dA >= 0``, so
``eta <= 1``; ``g = 0`` everywhere when a constant-amplitude wave travels at ``V = U``
(continuous membrane), so the thrust vanishes there; at ``U = 0``, ``g = theta_t ~ f``, so the
thrust scales as ``f^2``; reversing the wave reverses ``theta_x`` and the thrust (a resistive
fin has no preferred end). Assumptions: quasi-steady forces (no added mass, no wake memory,
no interaction between elements or with the body), rigid straight rays, one fin, no fin-body
gap. The manta's middle ray also flaps through its 2-link chain (``diffgait.chain``); a bent
ray is outside this model, so the manta's fin is evaluated on the undulation of its three rays
(eq 4 / 11) only.

Resolution and convergence. The time mean uses ``time_samples`` uniform instants per period
(the periodic trapezoid rule); the fin length uses ``subdivisions`` midpoint cells per ray
spacing. The x integrand ``|g| g ...`` is only C^1 (its second derivative jumps where g
changes sign), so the midpoint rule is second order in the cell size; the time rule converges
much faster (at 32 instants its error was at most about 3e-4 in the gaits tried). Doubling both
resolutions shrinks the change about 4 times (observed order 2.0, ``tests/test_hydro.py`` and
``experiments/surrogate_maps.py``). The defaults, ``TIME_SAMPLES = 32`` and
``SUBDIVISIONS = 16``, are within 3e-4 (thrust) and 1e-3 (power) of the converged values for
the knifefish8 and manta default gaits at their nominal speeds, 8e-4 and 4e-3 at a short wave
(200 mm, m = 1.6), and 1e-3 and 5e-3 at knifefish8's shortest wavelength (4 ray spacings)
with m = 2; halving the cells quadruples these errors.

Symmetries worth knowing (tested). Both models give ``thrust(m) = thrust(1/m)`` on an evenly
spaced fin of equal rays: ``W_{1/m}(phi) = W_m(pi - phi)`` is the (x, t) -> (-x, -t) image of
the wave, which flips ``theta_t``, ``theta_x`` and ``g`` together and leaves the quadratic law's
thrust (and Lighthill's means) unchanged; so the paper's forward (m > 1) / backward (m < 1)
waveform asymmetry is invisible to these surrogates. Both thrust laws have the form
``f^2 F(U / f)``, so against quadratic drag the self-propelled speed is proportional to the
frequency and the efficiency there does not depend on it.

Self-propelled speed: the U where thrust equals the body drag ``D = (1/2) rho C_D S U |U|``
(``Preset.drag_coefficient``, ``Preset.drag_area``). ``g(U) = thrust(U) - D(U)`` is strictly
decreasing on the bracket ``[0, sqrt(thrust(0) / c)]`` (or its mirror for thrust(0) < 0, with
``c = rho C_D S / 2``): the fin's thrust decreases in U everywhere (``d thrust / dU =
-rho C_N int |g| theta_x^2 I3 <= 0``), Lighthill's as ``-U^2`` for d U >= 0. A safeguarded
Newton-bisection finds the root, wrapped in ``jax.lax.custom_root`` so gradients come from the
implicit function theorem, ``dU = -(dg/dparams) / (dg/dU)``. A gait with no net thrust at U = 0
gets U = 0 (and efficiency 0), never NaN. Cost of transport: ``power / (mass g U)``.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from diffgait import gaits, nonharmonic, robots, waves

__all__ = [
    "OBJECTIVES",
    "MODELS",
    "MEMBRANES",
    "TIME_SAMPLES",
    "SUBDIVISIONS",
    "SPAN_NODES",
    "GRAVITY",
    "Performance",
    "Coefficients",
    "coefficients",
    "virtual_mass",
    "lighthill",
    "reactive_tip",
    "reactive_wave",
    "span_integrals",
    "fin_loads",
    "fin_kinematics",
    "body_drag",
    "check_hydro",
    "check_speed",
    "default_model",
    "performance_fn",
    "performance",
    "solve_self_propelled",
    "self_propelled_speed_of",
    "self_propelled_speed",
    "evaluate",
    "cost_of_transport",
    "objective",
]

OBJECTIVES = ("speed", "thrust", "efficiency", "cost_of_transport")
"""Names ``objective`` accepts; larger is better for each."""
MODELS = ("reactive", "fin", "multibody")
SURROGATES = ("reactive", "fin")
"""This module's two surrogates; ``MODELS`` adds the free-swimming serial body (``diffgait.multibody``)."""
MEMBRANES = ("rays", "wave")
TIME_SAMPLES = 32
"""Default instants per period (time mean)."""
SUBDIVISIONS = 16
"""Default midpoint cells per ray spacing (fin-length integral)."""
SPAN_NODES = 8
"""Gauss-Legendre nodes across the span for the optional tangential term."""
GRAVITY = 9.80665
"""m/s^2, for the cost of transport."""


class Performance(NamedTuple):
    """Mean loads over one period at the speed ``speed``.

    thrust: N along the heading (-x). power: W, actuators on the water. efficiency: Froude,
    ``thrust speed / power`` (0 where undefined). speed: m/s along the heading (the U used).
    roll_moment, pitch_moment, yaw_moment: N m, mean moments about +x, +y, +z through the
    robot's reference point (``Preset.reference_point``; fin model only, else ``None``).
    lateral, vertical: N, mean side force (+y, the rays' tip sweep at rest) and force along the
    rays' rest direction (+z, base to tip); ``None`` for the reactive model.
    """

    thrust: jax.Array
    power: jax.Array
    efficiency: jax.Array
    speed: jax.Array
    lateral: jax.Array | None = None
    vertical: jax.Array | None = None
    roll_moment: jax.Array | None = None
    pitch_moment: jax.Array | None = None
    yaw_moment: jax.Array | None = None


# ---- validation ------------------------------------------------------------------------------


def _check_nonnegative(name, value, unit):
    v = nonharmonic._concrete(value)
    if v is None:
        return
    if np.any(~np.isfinite(v) | (v < 0)):
        raise ValueError(f"{name} = {float(np.ravel(v)[0]):g}{(' ' + unit) if unit else ''} must be a finite number >= 0")


MAX_SPEED = robots.MAX_SPEED
"""m/s: no swimming robot or fish comes near it (the fastest fish reach about 10 m/s); the robot
loader's bound on a nominal speed too."""


def check_speed(speed) -> None:
    """``ValueError`` unless a concrete speed (m/s, signed) is finite and within ``MAX_SPEED``;
    traced values pass."""
    v = nonharmonic._concrete(speed)
    if v is not None and np.any(~np.isfinite(v)):
        raise ValueError(f"speed = {float(np.ravel(v)[0])} m/s must be a finite number")
    if v is not None and np.any(np.abs(v) > MAX_SPEED):
        raise ValueError(f"speed = {float(np.ravel(v)[np.argmax(np.abs(np.ravel(v)))]):g} m/s is beyond any swimming "
                         f"robot; give at most {MAX_SPEED:g} m/s either way")


_UNITS = {"water_density": "kg/m^3", "drag_area": "m^2", "tail_span": "m", "nominal_speed": "m/s", "mass": "kg",
          "hull_added_mass_surge": "kg", "hull_added_mass_sway": "kg", "hull_inertia_yaw": "kg m^2",
          "hull_added_inertia_yaw": "kg m^2", "hull_sway_drag_area": "m^2", "hull_yaw_drag_arm": "m",
          "hull_keel_span": "m", "hull_trailing_edge": "m", "hull_lateral_centre": "m"}


def check_hydro(preset) -> None:
    """``ValueError`` naming the first bad hydrodynamic field of a preset (module doc), by the same
    rule the robot loader applies (``robots.HYDRO_BOUNDS``): for a preset made in Python (e.g.
    ``dataclasses.replace``); one read from a robot file already passed it."""
    for field, bound in robots.HYDRO_BOUNDS.items():
        name, value, unit = f"preset {preset.name!r} {field}", getattr(preset, field), _UNITS.get(field, "")
        if value is None:  # a fin robot's hull coefficient left to its default (diffgait.finbody)
            continue
        if bound == "pos":
            waves.check_positive(name, value, unit)
        elif bound == "nonneg":
            _check_nonnegative(name, value, unit)
        elif bound == "position":
            if not (math.isfinite(value) and abs(value) <= robots.MAX_LENGTH_MM * 1e-3):
                raise ValueError(f"{name} = {value!r} {unit} must be a finite position within "
                                 f"{robots.MAX_LENGTH_MM * 1e-3:g} m either way")
        else:
            check_speed(value)


def default_model(preset) -> str:
    """``"fin"`` for a robot with parallel rays; for a serial body ``"multibody"`` (the free-swimming
    model, ``diffgait.multibody``) when its file gives a head, widths and heights, else ``"reactive"``."""
    if len(preset.ray_positions) >= 2:
        return "fin"
    ch = preset.chain
    if ch is not None and ch.head_length > 0 and ch.widths is not None and ch.heights is not None:
        return "multibody"
    return "reactive"


def _model(preset, model):
    model = default_model(preset) if model is None else model
    if model not in MODELS:
        raise ValueError(f"hydrodynamic model {model!r} is not one of {', '.join(MODELS)}")
    if model == "fin" and len(preset.ray_positions) < 2:
        raise ValueError(f"preset {preset.name!r} has {len(preset.ray_positions)} parallel ray(s); "
                         "the fin model needs at least 2 (use --model reactive)")
    if model == "multibody":
        from diffgait import multibody

        multibody.preset_body(preset)  # a serial body with a head, widths and heights, or a clear error
    return model


def _float(x, like=None):
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float) if like is None else like.dtype)
    return x


def _efficiency(thrust, speed, power, valid=True):
    """``thrust speed / power`` where power > 0 and ``valid``, else 0 (gradient-safe)."""
    ok = (power > 0) & valid
    return jnp.where(ok, thrust * speed / jnp.where(ok, power, 1.0), 0.0)


# ---- reactive model (Lighthill) ---------------------------------------------------------------


def virtual_mass(span, density):
    """Lighthill's virtual mass per length ``m = pi rho s^2 / 4`` (kg/m), span s in m."""
    waves.check_positive("span", span, "m")
    waves.check_positive("water density", density, "kg/m^3")
    return _virtual_mass(span, density)


def _virtual_mass(span, density):
    return math.pi * density * jnp.asarray(span) ** 2 / 4


def lighthill(h_t, h_x, speed, mass, direction: int = 1) -> Performance:
    """Lighthill's mean thrust, power and efficiency from trailing-edge samples.

    Args:
      h_t: lateral velocity of the trailing edge, m/s, shape ``(..., n)``: n instants spread
        uniformly over one period (the mean is the periodic trapezoid rule).
      h_x: slope of the lateral motion there (dimensionless), same shape.
      speed: U, m/s along the heading; broadcasts with the leading axes.
      mass: virtual mass per length, kg/m (``virtual_mass``).
      direction: +1 if the wave travels toward +x (the trailing edge is at the tail), -1 if it
        travels toward the head (module doc, mirrored frame).

    Returns:
      ``Performance`` (thrust N, power W, efficiency, speed), ``lateral``/``vertical`` None.
    """
    d = float(direction)
    if d not in (1.0, -1.0):
        raise ValueError(f"direction = {direction} must be +1 or -1")
    check_speed(speed)
    h_t = jnp.asarray(h_t)
    h_x = jnp.asarray(h_x)
    u = _float(speed, h_t)
    ht2 = jnp.mean(h_t * h_t, axis=-1)
    hx2 = jnp.mean(h_x * h_x, axis=-1)
    htx = jnp.mean(h_t * h_x, axis=-1)
    thrust = d * mass / 2 * (ht2 - u * u * hx2)
    power = d * mass * u * (ht2 + u * htx)
    eff = _efficiency(thrust, u, power, valid=d * u >= 0)
    return Performance(thrust, power, eff, u * jnp.ones_like(thrust))


def reactive_tip(tip_velocity, tip_slope, speed, mass, direction: int = 1) -> Performance:
    """Lighthill on a serial chain's tip: lateral tip velocity (m/s) and the last link's slope
    ``tan psi`` over one period (shape ``(n,)``, uniform instants). Same as ``lighthill``."""
    return lighthill(tip_velocity, tip_slope, speed, mass, direction)


def _check_count(name, value) -> None:
    """``ValueError`` unless a resolution count is a whole number >= 1."""
    if isinstance(value, bool) or int(value) != value or value < 1:
        raise ValueError(f"{name} = {value} must be a whole number >= 1")


def _period_times(frequency, samples: int):
    _check_count("time_samples", samples)
    return _times(frequency, samples)


def _times(frequency, samples: int):
    f = _float(frequency)
    return jnp.arange(int(samples), dtype=f.dtype) / (int(samples) * f)


def reactive_wave(h: Callable, trailing_edge, frequency, speed, mass, *, direction: int = 1,
                  samples: int = TIME_SAMPLES) -> Performance:
    """Lighthill on a differentiable lateral motion ``h(x, t)`` (m; elementwise in x and t).

    ``h_t`` and ``h_x`` at ``x = trailing_edge`` (m) come from forward-mode autodiff at
    ``samples`` instants over one period ``1 / frequency`` (Hz); the rest as ``lighthill``.
    """
    t = _period_times(frequency, samples)
    x = jnp.full_like(t, trailing_edge)
    ones = jnp.ones_like(t)
    h_t = jax.jvp(lambda tt: h(x, tt), (t,), (ones,))[1]
    h_x = jax.jvp(lambda xx: h(xx, t), (x,), (ones,))[1]
    return lighthill(h_t, h_x, speed, mass, direction)


# ---- fin model (resistive blade elements) ------------------------------------------------------

_SERIES_TERMS = 12
_SMALL_Z = 0.1


def _series(z, denom):
    n = np.arange(_SERIES_TERMS)
    c = ((-1.0) ** n / denom(n)).tolist()
    out = jnp.zeros_like(z) + c[-1]
    for ck in reversed(c[:-1]):  # Horner over a fixed, static term count (not a data loop)
        out = out * z + ck
    return out


def span_integrals(span, slope):
    """The span integrals of the fin model, in closed form (module doc).

    ``I3 = int_0^r s^3 / (1 + a s^2) ds = r^4 (z - log1p z) / (2 z^2)`` and
    ``J2 = int_0^r s^2 / (1 + a s^2) ds = r^3 (sqrt z - arctan sqrt z) / z^(3/2)`` with
    ``a = slope^2`` (slope = theta_x, rad/m), ``r = span`` (m), ``z = a r^2``; power series
    below ``z = 0.1`` keep them accurate (and differentiable) at small slope. Returns
    ``(I3 m^4, J2 m^3)``, broadcast shapes.
    """
    r = jnp.asarray(span)
    z = (slope * r) ** 2
    small = z < _SMALL_Z
    zs = jnp.where(small, 1.0, z)
    phi = jnp.where(small, _series(z, lambda n: 2.0 * (n + 2)), (zs - jnp.log1p(zs)) / (2 * zs * zs))
    rz = jnp.sqrt(zs)
    psi = jnp.where(small, _series(z, lambda n: 2.0 * n + 3), (rz - jnp.arctan(rz)) / (zs * rz))
    return r**4 * phi, r**3 * psi


def span_moment_integral(span, slope):
    """``K4 = int_0^r s^4 / (1 + a s^2) ds = r^5 [1/(3z) - 1/z^2 + arctan(sqrt z) / z^(5/2)]``
    (``a = slope^2``, ``z = a r^2``; the series ``r^5 sum_n (-z)^n / (2n + 5)`` below ``z = 0.1``), m^5.
    The lever arm of the normal force along the span, for the fin's moments (module doc)."""
    r = jnp.asarray(span)
    z = (slope * r) ** 2
    small = z < _SMALL_Z
    zs = jnp.where(small, 1.0, z)
    rz = jnp.sqrt(zs)
    chi = jnp.where(small, _series(z, lambda n: 2.0 * n + 5), 1 / (3 * zs) - 1 / (zs * zs) + jnp.arctan(rz) / (zs * zs * rz))
    return r**5 * chi


def fin_loads(theta, theta_t, theta_x, span, weights, speed, *, density, normal_coefficient,
              tangential_coefficient: float = 0.0, span_nodes: int = SPAN_NODES, nodes=None,
              reference=(0.0, 0.0, 0.0)) -> Performance:
    """Mean loads of a resistive fin from its angle field (module doc, fin model).

    Args:
      theta, theta_t, theta_x: membrane ray angle (rad), its rate (rad/s) and its slope along
        the fin (rad/m) at the quadrature nodes, shape ``(n_t, n_q)``: n_t uniform instants over
        one period, n_q nodes along the fin.
      span: local ray length r(x), m, shape ``(n_q,)``; weights: quadrature weights along x, m.
      speed: U, m/s along the heading (scalar).
      density: kg/m^3. normal_coefficient: C_N. tangential_coefficient: C_T (a concrete 0 skips
        the term; either may be traced, as a calibration's Jacobian does).
      nodes: x of the quadrature nodes along the base line, m, ``(n_q,)``; with it the mean
        moments about ``reference`` (x, y, z in m, the fin's frame) are returned too.

    Returns:
      ``Performance``: thrust N, power W, efficiency, speed, lateral N, vertical N, and with
      ``nodes`` the roll, pitch and yaw moments (N m about +x, +y, +z through ``reference``).
    """
    check_speed(speed)
    theta = jnp.asarray(theta)
    u = _float(speed, theta)
    g = theta_t + u * theta_x
    i3, j2 = span_integrals(span, theta_x)
    fq = 0.5 * density * normal_coefficient * jnp.abs(g) * g
    thrust = -fq * theta_x * i3
    power = fq * theta_t * i3
    lateral = -fq * jnp.cos(theta) * j2
    vertical = fq * jnp.sin(theta) * j2
    moments = nodes is not None
    if moments:  # M = (P - R) x dF over the span, in closed form (module doc, fin moments)
        X, Y, Z = (jnp.asarray(v, dtype=theta.dtype) for v in reference)
        k4 = span_moment_integral(span, theta_x)
        dx = jnp.asarray(nodes, dtype=theta.dtype) - X
        sin, cos = jnp.sin(theta), jnp.cos(theta)
        roll = fq * (i3 - (Y * sin + Z * cos) * j2)
        pitch = fq * (theta_x * cos * k4 - Z * theta_x * i3 - dx * sin * j2)
        yaw = -fq * (dx * cos * j2 + theta_x * sin * k4 - Y * theta_x * i3)
    c_t = nonharmonic._concrete(tangential_coefficient)  # a traced C_T (a fit's Jacobian) keeps the term
    if c_t is None or float(c_t) != 0.0:
        node, wt = np.polynomial.legendre.leggauss(int(span_nodes))
        sig = jnp.asarray((node + 1) / 2, dtype=theta.dtype)
        ws = jnp.asarray(wt / 2, dtype=theta.dtype)
        r = jnp.asarray(span)
        s = r[..., None] * sig  # (n_q, n_s)
        ds = r[..., None] * ws
        tx = theta_x[..., None]
        tt = theta_t[..., None]
        vt = (s * s * tt * tx - u) / jnp.sqrt(1 + (s * tx) ** 2)
        ft = 0.5 * density * (float(c_t) if c_t is not None else tangential_coefficient) * jnp.abs(vt) * vt * ds
        thrust = thrust + jnp.sum(ft, axis=-1)
        power = power + jnp.sum(ft * s * s * tt * tx, axis=-1)
        lateral = lateral - jnp.sum(ft * s * tx * jnp.cos(theta)[..., None], axis=-1)
        vertical = vertical + jnp.sum(ft * s * tx * jnp.sin(theta)[..., None], axis=-1)
        if moments:  # the tangential force F = ft (-1, -s theta_x cos, s theta_x sin)
            sn, cs, dxs = jnp.sin(theta)[..., None], jnp.cos(theta)[..., None], dx[..., None]
            roll = roll + jnp.sum(ft * s * tx * (s - Y * sn - Z * cs), axis=-1)
            pitch = pitch + jnp.sum(-ft * (s * cs - Z) - ft * dxs * s * tx * sn, axis=-1)
            yaw = yaw + jnp.sum(-ft * s * tx * cs * dxs + ft * (s * sn - Y), axis=-1)
    w = jnp.asarray(weights)

    def mean(q):
        return jnp.mean(jnp.sum(q * w, axis=-1), axis=0)

    thrust, power, lateral, vertical = mean(thrust), mean(power), mean(lateral), mean(vertical)
    extra = (mean(roll), mean(pitch), mean(yaw)) if moments else (None, None, None)
    return Performance(thrust, power, _efficiency(thrust, u, power), u, lateral, vertical, *extra)


def _cells(positions, subdivisions: int):
    """Midpoint cells along the fin: ``(xi, nodes, weights)``: the cells' fractions within a ray
    spacing ``(subdivisions,)``, and the node positions and weights ``((n - 1) * subdivisions,)``
    in m, segment by segment. ``positions`` (n,) increasing, m."""
    _check_count("subdivisions", subdivisions)
    return _cell_nodes(positions, subdivisions)


def _cell_nodes(positions, subdivisions: int):
    x = jnp.asarray(positions)
    n_sub = int(subdivisions)
    xi = (jnp.arange(n_sub, dtype=x.dtype) + 0.5) / n_sub  # (n_sub,)
    dx = jnp.diff(x)  # (n_seg,)
    nodes = (x[:-1, None] + dx[:, None] * xi).reshape(-1)
    weights = jnp.repeat(dx / n_sub, n_sub)
    return xi, nodes, weights


def fin_kinematics(rays: gaits.Rays, params: gaits.GaitParams, *, angle: str = "paper",
                   membrane: str = "rays", time_samples: int = TIME_SAMPLES,
                   subdivisions: int = SUBDIVISIONS):
    """The fin's angle field at the quadrature nodes: ``(theta, theta_t, theta_x, span, weights)``.

    ``theta`` etc. have shape ``(time_samples, (n_rays - 1) * subdivisions)`` (rad, rad/s,
    rad/m); ``span`` and ``weights`` ``(n_q,)`` in m. ``membrane="rays"`` interpolates the rays'
    angles (and rates, lengths) linearly between neighbours; ``"wave"`` evaluates the gait's
    angle law at every node (the continuous fin). Ray positions must increase.
    """
    if membrane not in MEMBRANES:
        raise ValueError(f"membrane {membrane!r} is not one of {', '.join(MEMBRANES)}")
    gaits.check_gait(rays, params, angle)
    pos = nonharmonic._concrete(rays.positions)
    if pos is not None and (pos.size < 2 or np.any(np.diff(pos) <= 0)):
        raise ValueError(f"ray positions {np.round(pos * 1e3, 3).tolist()} mm must be at least two, increasing")
    _check_count("time_samples", time_samples)
    _check_count("subdivisions", subdivisions)
    return _fin_kinematics(rays, params, angle, membrane, time_samples, subdivisions)


def _fin_kinematics(rays, params, angle, membrane, time_samples, subdivisions):
    """``fin_kinematics`` of values already checked (``performance_fn`` checks them once)."""
    t = _times(params.frequency, time_samples)
    ones = jnp.ones_like(t)
    xi, nodes, weights = _cell_nodes(rays.positions, subdivisions)
    lengths = jnp.asarray(rays.lengths)
    if membrane == "rays":
        th, th_t = jax.jvp(lambda tt: gaits._ray_angles(tt, rays, params, angle), (t,), (ones,))

        def lerp(q):
            return (q[..., :-1, None] * (1 - xi) + q[..., 1:, None] * xi).reshape(q.shape[:-1] + (-1,))

        dx = jnp.diff(jnp.asarray(rays.positions))
        th_x = jnp.repeat(jnp.diff(th, axis=-1) / dx, int(subdivisions), axis=-1)
        return lerp(th), lerp(th_t), th_x, lerp(lengths), weights
    positions = jnp.asarray(rays.positions)

    def field(x, tt):  # the public ray_angles: its reach check at every node is a check of its own
        r = jnp.interp(x, positions, lengths)
        return gaits.ray_angles(tt, gaits.Rays(x, r), params, angle)

    th, th_t = jax.jvp(lambda tt: field(nodes, tt), (t,), (ones,))
    th_x = jax.jvp(lambda x: field(x, t), (nodes,), (jnp.ones_like(nodes),))[1]
    return th, th_t, th_x, jnp.interp(nodes, positions, lengths), weights


# ---- presets: thrust(U), drag, self-propulsion -----------------------------------------------


def body_drag(speed, preset):
    """Body drag ``(1/2) rho C_D S U |U|`` in N, opposing the signed speed U (m/s)."""
    return 0.5 * preset.water_density * preset.drag_coefficient * preset.drag_area * speed * jnp.abs(speed)


def _chain_tip(preset, params, samples):
    """Lateral tip velocity and last-link slope of the preset's serial chain over one period."""
    from diffgait import chain as chain_mod

    ch = chain_mod.preset_chain(preset)
    cp = chain_mod.chain_params(preset, params)
    chain_mod.check_chain(ch, cp)  # the one check of this gait on this chain
    t = _times(params.frequency, samples)
    joints, d_joints = jax.jvp(lambda tt: chain_mod._chain_joints(tt, ch, cp), (t,), (jnp.ones_like(t),))
    tip_velocity = d_joints[:, -1, 1]
    link = joints[:, -1, :] - joints[:, -2, :]
    return tip_velocity, link[:, 1] / link[:, 0]


class Coefficients(NamedTuple):
    """The fin model's water coefficients as values a Jacobian can trace (a calibration's fit):
    ``fin_normal_coefficient`` C_N, ``fin_tangential_coefficient`` C_T, ``drag_area`` S (m^2),
    ``drag_coefficient`` C_D. ``coefficients(preset)`` gives the robot's own."""

    fin_normal_coefficient: jax.Array | float
    fin_tangential_coefficient: jax.Array | float
    drag_area: jax.Array | float
    drag_coefficient: jax.Array | float


def coefficients(preset) -> Coefficients:
    """The robot's own ``Coefficients`` (Python floats: the results are those of the preset)."""
    return Coefficients(preset.fin_normal_coefficient, preset.fin_tangential_coefficient, preset.drag_area,
                        preset.drag_coefficient)


def performance_fn(preset, params: gaits.GaitParams, *, model: str | None = None, angle: str = "paper",
                   membrane: str = "rays", time_samples: int = TIME_SAMPLES,
                   subdivisions: int = SUBDIVISIONS, coefficients: Coefficients | None = None) -> Callable:
    """``U -> Performance`` for a preset and gait: the kinematics are computed once, the
    hydrodynamics per speed (cheap), so a root finder can call it often.

    ``model``: ``"reactive"``, ``"fin"`` or None (``default_model``). The other options set the
    fin's angle form, membrane and the resolution (module doc). ``coefficients``: the fin's
    C_N and C_T to use instead of the preset's (possibly traced; ``Coefficients``).
    """
    check_hydro(preset)
    model = _model(preset, model)
    if model == "multibody":
        raise ValueError("the multibody model swims free (its speed is not a thrust-drag balance): use "
                         "hydro.objective or multibody.swim_gait")
    rho = preset.water_density
    if model == "fin":
        th, th_t, th_x, span, w = fin_kinematics(preset.rays(), params, angle=angle, membrane=membrane,
                                                 time_samples=time_samples, subdivisions=subdivisions)

        nodes = _cell_nodes(preset.rays().positions, subdivisions)[1]  # subdivisions: checked just above
        reference = preset.reference

        coef = _coefficients(preset, coefficients)

        def at(speed):
            return fin_loads(th, th_t, th_x, span, w, speed, density=rho,
                             normal_coefficient=coef.fin_normal_coefficient,
                             tangential_coefficient=coef.fin_tangential_coefficient, nodes=nodes,
                             reference=reference)

        return at
    if params.nodal_point is not None:
        raise ValueError("the reactive model sheds one travelling wave at one end; counter-propagating waves "
                         "(a nodal point) need the fin model (--model fin)")
    mass = _virtual_mass(preset.tail_span, rho)  # span and density: check_hydro above
    d = -1 if params.backward else 1
    _check_count("time_samples", time_samples)
    if preset.kind == "serial" and not params.backward:
        h_t, h_x = _chain_tip(preset, params, time_samples)
    else:
        gaits.check_gait(preset.rays(), params, "paper")  # the gait's one check (no rays: its values only)
        if preset.kind == "serial":
            edge = 0.0
        else:
            edge = min(preset.ray_positions) if params.backward else max(preset.ray_positions)

        def h(x, t):
            return waves._body_wave(x, t, params.envelope, params.wavelength, params.frequency,
                                    m=params.m, harmonics=params.harmonics, backward=params.backward)

        t = _times(params.frequency, time_samples)
        x = jnp.full_like(t, edge)
        ones = jnp.ones_like(t)
        h_t = jax.jvp(lambda tt: h(x, tt), (t,), (ones,))[1]
        h_x = jax.jvp(lambda xx: h(xx, t), (x,), (ones,))[1]

    def at(speed):
        return lighthill(h_t, h_x, speed, mass, d)

    return at


def performance(preset, params: gaits.GaitParams, speed=None, *, model: str | None = None,
                **options) -> Performance:
    """Mean loads at the signed speed (m/s; default ``preset.nominal_speed``)."""
    speed = preset.nominal_speed if speed is None else speed
    check_speed(speed)
    return performance_fn(preset, params, model=model, **options)(speed)


def solve_self_propelled(thrust: Callable, drag_factor, *, iterations: int = 8):
    """The U (m/s) with ``thrust(U) = drag_factor U |U|``, differentiable by the IFT.

    ``thrust``: ``U -> N``, non-increasing on the bracket (module doc); ``drag_factor``:
    ``(1/2) rho C_D S`` in kg/m, > 0. The root lies in ``[0, sqrt(thrust(0) / c)]`` (or its
    mirror). ``iterations`` (static) safeguarded Newton steps refine it, taken in
    ``s = U |U|`` (in which Lighthill's residual is exactly linear, and the fin's nearly so)
    from the bracket's end away from 0: a Newton step that leaves the current bracket is
    replaced by bisection, and the bracket shrinks on the sign of each residual. A fixed count
    (no data-dependent loop) keeps the cost predictable under vmap. (Plain Newton in U from
    the midpoint stalled, bisecting only, where the root sits near either end of the bracket:
    0.2 % off at a 10 um envelope, up to 50 % at a low drag; ``tests/test_hydro.py``.) 8
    steps reach float64 precision there and for the presets' gaits; the worst case found, a
    fin with 5000 times less drag and an envelope near the ray length, is within 4e-6.
    ``jax.lax.custom_root`` supplies the gradient. ``thrust(0) = 0`` gives U = 0 exactly, with
    finite (zero) gradients.
    """
    waves.check_positive("drag factor", drag_factor, "kg/m")

    def g(u):
        return thrust(u) - drag_factor * u * jnp.abs(u)

    def solve(f, u0):
        f0 = f(jnp.zeros_like(u0))
        bound = jnp.sqrt(jnp.abs(f0) / drag_factor)
        sgn = jnp.where(f0 >= 0, 1.0, -1.0)
        # f decreasing: f(lo) >= 0 >= f(hi)
        lo = jnp.minimum(0.0, sgn * bound)
        hi = jnp.maximum(0.0, sgn * bound)

        def body(_, state):
            a, b, u = state
            fu, du = jax.jvp(f, (u,), (jnp.ones_like(u),))
            a = jnp.where(fu >= 0, u, a)
            b = jnp.where(fu >= 0, b, u)
            # Newton in s = u |u| (ds/du = 2 |u|): thrust and drag are both near quadratic in U
            s_new = u * jnp.abs(u) - 2 * jnp.abs(u) * fu / jnp.where(du < 0, du, -1.0)
            newton = jnp.sign(s_new) * jnp.sqrt(jnp.abs(s_new))
            inside = (du < 0) & (u != 0) & (newton >= a) & (newton <= b)
            return a, b, jnp.where(inside, newton, 0.5 * (a + b))

        _, _, u = jax.lax.fori_loop(0, int(iterations), body, (lo, hi, sgn * bound))
        return jnp.where(bound > 0, u, 0.0)

    def tangent_solve(lin, y):
        slope = lin(jnp.ones_like(y))
        ok = slope < 0
        return jnp.where(ok, y / jnp.where(ok, slope, -1.0), 0.0)

    dt = jax.eval_shape(thrust, jnp.zeros(())).dtype
    return jax.lax.custom_root(g, jnp.zeros((), dtype=dt), solve, tangent_solve)


def self_propelled_speed(preset, params: gaits.GaitParams, *, model: str | None = None, **options):
    """Self-propelled speed (m/s, signed along the heading): thrust = body drag (module doc)."""
    return self_propelled_speed_of(performance_fn(preset, params, model=model, **options), preset)


def self_propelled_speed_of(at: Callable, preset, coefficients: Coefficients | None = None):
    """The self-propelled speed (m/s) of a ``performance_fn`` result: thrust = body drag (its C_D
    and area from ``coefficients`` where given, possibly traced, else the preset's)."""
    coef = _coefficients(preset, coefficients)
    c = 0.5 * preset.water_density * coef.drag_coefficient * coef.drag_area
    return solve_self_propelled(lambda u: at(u).thrust, c)


def _coefficients(preset, given):
    return coefficients(preset) if given is None else given



def evaluate(preset, params: gaits.GaitParams, *, speed=None, self_propelled: bool = False,
             model: str | None = None, **options) -> Performance:
    """``Performance`` at ``speed`` (default nominal), or at the self-propelled speed."""
    at = performance_fn(preset, params, model=model, **options)
    if self_propelled:
        return at(self_propelled_speed_of(at, preset))
    speed = preset.nominal_speed if speed is None else speed
    check_speed(speed)
    return at(speed)


def cost_of_transport(perf: Performance, mass):
    """Dimensionless ``power / (mass g |U|)``; ``inf`` at U = 0 (mass in kg)."""
    waves.check_positive("mass", mass, "kg")
    u = jnp.abs(perf.speed)
    return jnp.where(u > 0, perf.power / (mass * GRAVITY * jnp.where(u > 0, u, 1.0)), jnp.inf)


def objective(name: str, preset, params: gaits.GaitParams, *, model: str | None = None, speed=None,
              coefficients: Coefficients | None = None):
    """A scalar figure of merit for an optimiser or a sweep; larger is better.

    Args:
      name: ``"speed"`` (self-propelled speed, m/s along the heading), ``"thrust"`` (mean
        thrust, N, at ``speed``, default ``preset.nominal_speed``), ``"efficiency"`` (Froude
        efficiency at the self-propelled speed) or ``"cost_of_transport"`` (minus P / (M g U)
        there, so larger is better).
      preset: a ``robots.Preset`` (static: close over it, do not trace it).
      params: a ``gaits.GaitParams``; its leaves may be traced (jit, vmap, grad).
      model: ``"reactive"``, ``"fin"``, ``"multibody"`` (a serial body swimming free,
        ``diffgait.multibody.gait_objective``) or None (``default_model``).
      coefficients: the fin model's water coefficients instead of the robot's (possibly traced,
        ``Coefficients``; the reactive model takes its drag from them).

    Fixed resolution (``TIME_SAMPLES``, ``SUBDIVISIONS``), no Python loop under jit.
    """
    if name not in OBJECTIVES:
        raise ValueError(f"unknown objective {name!r}; known objectives: {', '.join(OBJECTIVES)}")
    if _model(preset, model) == "multibody":
        from diffgait import multibody

        return multibody.gait_objective(name, preset, params, speed=speed)
    at = performance_fn(preset, params, model=model, coefficients=coefficients)
    if name == "thrust":
        u = preset.nominal_speed if speed is None else speed
        check_speed(u)
        return at(u).thrust
    u = self_propelled_speed_of(at, preset, coefficients)
    if name == "speed":
        return u
    if name == "cost_of_transport":  # minus P / (M g U): larger is better, U floored at 1 mm/s
        perf = at(u)
        return -perf.power / (preset.mass * GRAVITY * jnp.maximum(u, 1e-3))
    return at(u).efficiency
