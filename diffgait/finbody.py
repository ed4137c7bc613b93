"""A fin robot swimming free: a rigid hull carrying the fin, moving in the plane (surge, sway, yaw).

The fin model of ``diffgait.hydro`` gives the loads of a fin whose base is held still in a
uniform stream; its self-propelled speed is a force balance of their means. Here the base is
a rigid hull that the fin's instantaneous loads push and turn, and the water resists by the
hull's added mass and quadratic drag, so a gait has a speed and a heading rate of its own (the
m-steering of ``diffgait.manoeuvre`` becomes a turning rate).

Frames and signs. The state is written in the user frame carried by the hull (as
``diffgait.multibody`` and ``docs/turning.md``): ``u`` the surge velocity along the heading
(m/s, > 0 forward), ``v`` the sway velocity to the robot's left (m/s), ``r`` the yaw rate
(rad/s, counter-clockwise seen from above, > 0 turning left), ``psi`` the heading. The fin's own
frame (``hydro``, ``manoeuvre``: x from the first ray toward the tail, y to the side the rays'
tips sweep at rest, z = x cross y the rays' rest direction, the robot heading toward -x) is
that frame turned half a turn about z: forward = -x, left = -y, and both share +z. So the fin's
thrust pushes the hull forward, its lateral force ``F_y`` pushes it by ``-F_y`` to its left,
and its yaw moment ``N`` about +z through the reference point (``Preset.reference``) turns it
by ``+N``. The hull's centre of mass and the point its added mass refers to are taken at that
reference point (a spheroid symmetric about it); its keel's lift acts at the keel's trailing edge
and its sway drag at its centre of lateral area, aft of it (below, "Hull").

Fin loads at an instant (``instant_loads``). The fin model's normal-force law on the membrane
(``hydro`` module doc, fin model) taken at one instant instead of averaged, with the hull's
motion in the relative flow: the axial flow is ``U = u - r Y`` (Y: the reference point's
lateral offset in the fin's frame; the yaw rate's axial flow over the span, ``r s sin theta``,
is neglected: second order in the angle), and the base line's lateral velocity relative to the
water, ``w(x) = -v + r (x - X)`` in the fin's +y, enters by a simple quasi-steady correction:
the element's normal velocity ``(s g + w cos theta) / q`` is replaced by ``s g_e / q`` with the
equivalent rate ``g_e = theta_t + U theta_x + w cos theta / s_e``, ``s_e = 2 r_i / 3`` (r_i the
local ray length), which is exact where a ray's side force and yaw moment are linear in w
(they weight the span by s^2, whose mean lever is 2 r / 3) and keeps the span integrals in
closed form (``hydro.span_integrals``). With ``v = r = 0`` the loads are the fin model's own
at the speed u, instant by instant; their mean over a beat is ``hydro.fin_loads``. The
actuators' power is ``(1/2) rho C_N |g_e| g_e theta_t I3`` (the work on the water at the
rays' own rate). The optional tangential term (C_T) is the fin model's at the axial flow U.
Like the fin model: quasi-steady (no fin added mass, no wake memory), rigid rays, no fin-hull
interaction.

Hull (``Hull``, ``preset_hull``; the robot file's ``[hydro]`` ``hull_*`` keys, else
``hull_defaults``). Kirchhoff's equations for a body of mass m with added masses a_u (surge),
a_v (sway), yaw inertia I and added yaw inertia a_r, ``M1 = m + a_u``, ``M2 = m + a_v``,
``J = I + a_r`` (Newman 1977, Marine Hydrodynamics, sec. 4.13; Fossen 2011, Handbook of
Marine Craft Hydrodynamics, ch. 6), with a keel's lift ``L`` and the sway drag ``D_v`` acting
aft of the reference point::

    M1 du/dt = X + M2 v r - D_u,                           D_u = (1/2) rho C_D S u |u|
    M2 dv/dt = Y - M1 u r + L - D_v,                       L   = -(pi/4) rho b^2 |u| (v + r x_t)
    J  dr/dt = N + (M1 - M2) u v + x_t L - x_c D_v - D_r,  D_v = (1/2) rho C_D S_v w |w|, w = v + r x_c
    dpsi/dt = r                                            D_r = (1/2) rho C_D S_v l^3 r |r|

(X, Y, N: the fin's surge force, sway force and yaw moment above; ``(M1 - M2) u v`` is Munk's
moment, which turns a slender hull broadside; x_t and x_c the keel's trailing edge and the
centre of lateral area, ahead of the reference point, so negative aft.) The keel's lift is
slender-body theory's: a slender body whose section ends in a trailing edge of span b sheds the
lateral momentum of its virtual mass ``(pi/4) rho b^2`` per length there, a side force
``-(pi/4) rho b^2 U w`` at the trailing edge, w its sideways velocity (Lighthill 1960, J Fluid
Mech 9:305; for a wing alone it is Jones's low-aspect-ratio lift, ``(pi/4) rho U^2 b^2 alpha``,
NACA Report 835, 1946; Newman 1977, sec. 7.7). A hull that ends in a point (the spheroid alone,
b = 0) sheds none, and nothing holds its heading against Munk's moment: its straight swimming is
unstable ("Stability"). The keel's own added mass (``(pi/4) rho b^2`` times its chord) is left
out: a thin keel of short chord, as the default's. ``|u|``: the lift acts where the flow leaves,
the same point swimming backward (a keel then ahead of the flow, destabilising, as it is).

Defaults (``hull_defaults``, from ``robots.hull_defaults``), chosen: a prolate spheroid as long
as the fin (first to last ray; at least as long as it is wide), centred at the reference point,
whose circular cross-section has the file's frontal ``drag_area`` S, so its diameter is ``d =
sqrt(4 S / pi)``, ending in a keel as deep as the hull (b = d) whose trailing edge is the
spheroid's aft end, ``robots.KEEL_CHORD`` d long. Its added masses and added yaw inertia are
Lamb's closed form (``diffgait.spheroid``; the same numbers as Tuckerman's integrals that
MuJoCo's fluid model uses, ``tests/test_spheroid.py``), the robot's own yaw inertia that of a
solid spheroid of the robot's mass, ``m (L^2 + d^2) / 20``; the sway drag acts on its side area,
the spheroid's ``pi L d / 4`` plus the keel's, with the file's ``drag_coefficient`` C_D, at the
centre of that area, and the yaw drag on the spheroid's side area spread along the length as the
ellipse's depth (strip theory: ``int h |xi|^3 dxi = d L^4 / 60``), so ``l^3 = L^3 / (15 pi)``. The
fin itself resists sway and yaw too, through the correction above (the larger part on the
presets). For knifefish8 (280 mm long, 71 mm across): a_u 0.063 kg, a_v 0.64 kg, I 0.0063 kg m^2,
a_r 0.0019 kg m^2, S_v 18,200 mm^2, l 77.5 mm, keel 71 mm deep with its trailing edge at the last
ray (140 mm aft of the reference point), centre of lateral area 17 mm aft of it.

Water coefficients given (``coefficients``, a ``hydro.Coefficients``: C_N, C_T, the drag area
S and C_D, possibly traced: ``diffgait.calibrate`` fits them). ``swim_gait``, ``as_swum``,
``transient`` and ``preset_hull`` take them in place of the robot file's, as the robot file
with those values in its ``[hydro]`` would swim: C_N and C_T in the fin's loads, C_D and S in
the surge drag, and the hull defaults of the ``hull_*`` keys the file leaves out taken at S
(``hull_defaults(preset, drag_area)``, traced through Tuckerman's integrals); the ``hull_*``
values a file gives stay as given.

Periodic steady state (``swim_gait``). The water is uniform, so the hull's dynamics do not
depend on where it is or which way it points, and the beat map ``(u, v, r)(0) -> (u, v, r)(T)``
has the steady swimming as its fixed point, the heading drifting at the mean yaw rate. RK4
with ``steps_per_beat`` (default 32) fixed steps per beat; the fin's kinematics are tabulated
at the half steps (``2 steps_per_beat`` instants, ``fin_tables``), so every Runge-Kutta stage
falls on a tabulated instant. The start is the force balance's speed
(``hydro.self_propelled_speed``) with no sway or yaw; ``relax`` (default 0) plain beats, then
``newton`` (default 12) Newton steps on ``R(y) = y(T) - y`` with the 3x3 Jacobian by forward
mode (one linearised beat), each step capped at half the surge plus 0.1 f L (a far guess
cannot throw it away). ``ok``: the state finite and the reported beat periodic to within
``rtol (|U| + 0.1 f L)`` (``RTOL`` 1e-8; the yaw rate in units of 1/L), and the two starts
below on the same periodic state to that tolerance. Derivatives come from
the implicit function theorem (``jax.lax.custom_root``), so the Newton iterations are not
differentiated; the result is jit-able and vmaps.

Mirror symmetry, by construction. ``W_{1/m}(t) = -W_m(t + T/2)`` exactly (the hump of eq 9
reversed in time is its own odd extension shifted by half a period, ``nonharmonic``), so the
gait 1/m is the gait m mirrored left to right and shifted by half a beat; so is the m = 1 gait
of itself. A solver started at one phase breaks that symmetry by however far it stops short
of the periodic state, so the solve is done twice, started at phase 0 and at half a beat (the
tables rolled by ``steps_per_beat`` instants, exactly), and the two reports averaged. The
mirror maps one start onto the other, so the gait 1/m gives the gait m's speed and power and
the opposite heading rate and sway to round-off, converged or not, and m = 1 a heading rate of
round-off (``tests/test_finbody.py``). It costs two solves. The mirror symmetry holds for a
fin and hull symmetric about the x-z plane (``Y = 0``); a bias's mirror is the opposite bias
(``-(W + b) = W(t + T/2) - b``), so a bias b and -b turn the robot opposite ways at one speed.

Stability. Newton finds a periodic state whether or not it attracts; ``multiplier`` is the
largest modulus of its Floquet multipliers (the eigenvalues of the beat map's Jacobian there),
above 1 where a disturbance grows. Started straight (no plain beats, ``relax = 0``), Newton
stays on the periodic state continued from straight swimming, and the two starts find the
same one. Measured (``tests/test_finbody.py``): with the default keel knifefish8's straight
swimming is stable (multiplier 0.75 at m = 1 and 1.5) and so is the manta's (0.63); without it
(``hull_keel_span_mm = 0``, the spheroid alone) knifefish8's is not (1.34 at m = 1, 1.30 at m =
1.5): its fin's side resistance is centred at the reference point, so nothing holds the heading
against the hull's Munk moment, and the model robot drifts into a turn of either sense. On an
unstable hull the steady turns are not those the fin's loads ask for (a bias whose yaw moment is
to the left turned it right), so ``check_stable`` refuses to plan a turn on it, in words, and
``optimize --objective turn`` never returns a turn the other way (``optimize_job``). On a stable
one a bias turns the robot the way its yaw moment asks (a property test over hulls and over
random fin robots). ``swim_gait`` reports the straight-continued state (odd in log m, zero at m =
1) and says whether it is stable; plain beats first (``relax > 0``) can land on another state.

What ``swim_gait`` reports (``FinSwim``), over the reported beat from the periodic state:
``heading_rate`` ``Omega = (psi(T) - psi(0)) / T``; ``speed`` the mean velocity along the
heading's trend ``phi(t) = phi_0 + Omega t`` (``phi_0`` the mean of ``psi - Omega t``):
``mean(u cos delta - v sin delta)``, ``delta = psi - phi``, the speed along the mean circular
path; ``sway`` the mean of ``u sin delta + v cos delta`` (side-slip, + left); ``yaw_recoil`` half
the peak-to-peak of delta (rad); ``power`` the mean actuator power (W, the energy integrated
with the state); ``efficiency`` the towed hull's drag times U over P (0 where U <= 0 or P <= 0);
``cost_of_transport`` ``P / (m g |U|)``.

Transient runs (``transient``). The hull swum from a given state (default: at rest at the
origin, heading 0) while the rays play a table of angles and rates at every RK4 half step
``k dt / 2`` (a schedule's servo table, ``diffgait.transient``): the ``FinTables`` of each row
built as ``fin_tables`` builds them (``tables_of``: the rays' angles, rates and lengths
interpolated linearly between neighbours, the slope their difference over the spacing), RK4
whose stages fall on rows 2i, 2i + 1, 2i + 2, the hull's ``rhs`` and the reference point's
kinematics in the user frame, ``dx/dt = u cos psi - v sin psi``, ``dy/dt = u sin psi + v cos
psi``; one ``lax.scan``, jitted and differentiable in the table, the step, the start and the hull.
Started from ``FinSwim.state`` with the gait's own table it swims the steady beat
(``tests/test_finbody.py``). The manta's table (``ray_columns``) gives its middle ray the
angle of the servo at its root, the chain's first joint: the undulation plus the flapping,
where ``swim_gait`` (``fin_tables``) plays the undulation alone, so a schedule on the manta
swims a little differently from the periodic solve of its gait. On an unstable hull (knifefish8
without its keel, "Stability") a transient from rest drifts into a turn within some beats,
whichever way its start's asymmetry pushes it (measured on that hull: the default gait from
rest, 12 s, -1.4 deg; m = 1.5, +37 deg, a left turn, where the periodic solve's unstable branch
turns right).

Locked sway and yaw (``locked=True``): the hull surges only (v = r = 0), the loads still
instantaneous. Its mean speed differs from the force balance (thrust of the mean loads at a
constant speed = drag) only by the loads' variation over the beat and the surge's oscillation
under a quadratic drag (measured: within 1 % on knifefish8 and the manta).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from diffgait import _aot, gaits, hydro, nonharmonic, robots

__all__ = ["Hull", "FinTables", "FinSwim", "FinState", "FinTransient", "STEPS_PER_BEAT", "NEWTON", "RELAX", "RTOL",
           "hull_defaults", "preset_hull", "check_fin_robot", "check_stable", "fin_tables", "instant_loads", "rhs", "swim_gait",
           "gait_objective", "ray_columns", "tables_of", "transient", "state_at", "as_swum", "FinAsSwum", "AS_SWUM_BEATS",
           "UNCONVERGED"]

STEPS_PER_BEAT = 32
"""Default RK4 steps per beat (the fin's kinematics tabulated at twice as many instants)."""
NEWTON = 12
"""Default Newton steps on the beat map (module doc)."""
RELAX = 0
"""Default plain beats from the force balance's speed before Newton (module doc, "Stability")."""
RTOL = 1e-8
"""Default relative tolerance behind ``FinSwim.ok``."""
UNCONVERGED = ("the hull's periodic steady state was not reached to the solver's tolerance for this gait; its numbers "
               "are approximate")
"""The one line the command line prints for a fin gait whose ``FinSwim.ok`` is False."""

_FIELDS = ("hull_added_mass_surge", "hull_added_mass_sway", "hull_inertia_yaw", "hull_added_inertia_yaw",
           "hull_sway_drag_area", "hull_yaw_drag_arm", "hull_keel_span", "hull_trailing_edge", "hull_lateral_centre")


class Hull(NamedTuple):
    """The hull's rigid-body and water coefficients, SI (module doc, "Hull").

    mass kg; added_surge, added_sway kg; inertia, added_inertia kg m^2 about z through the
    reference point; drag_factor, sway_drag_factor kg/m and yaw_drag_factor kg m^2: the
    ``(1/2) rho C_D S``, ``(1/2) rho C_D S_v`` and ``(1/2) rho C_D S_v l^3`` of the three drags;
    lift_factor kg/m the keel's ``(pi/4) rho b^2``; lift_arm and drag_arm m: where its lift and the
    sway drag act, ahead of the reference point (user frame: negative aft).
    """

    mass: float
    added_surge: float
    added_sway: float
    inertia: float
    added_inertia: float
    drag_factor: float
    sway_drag_factor: float
    yaw_drag_factor: float
    lift_factor: float = 0.0
    lift_arm: float = 0.0
    drag_arm: float = 0.0


class FinTables(NamedTuple):
    """The fin's kinematics at ``n = 2 steps_per_beat`` uniform instants over a beat, at the
    quadrature nodes along the fin (``hydro.fin_kinematics``, membrane "rays").

    theta, theta_t, theta_x: (n, n_q) rad, rad/s, rad/m; i3, j2, k4: the span integrals there
    (m^4, m^3, m^5, ``hydro.span_integrals``); span, weights, dx: (n_q,) m (the nodes' local
    ray length, quadrature weight, and x minus the reference point's x).
    """

    theta: jax.Array
    theta_t: jax.Array
    theta_x: jax.Array
    i3: jax.Array
    j2: jax.Array
    k4: jax.Array
    span: jax.Array
    weights: jax.Array
    dx: jax.Array


class FinSwim(NamedTuple):
    """Steady free swimming of a fin robot's hull (module doc, "What swim_gait reports").

    speed m/s (> 0 forward, along the mean path); heading_rate rad/s (> 0 counter-clockwise
    seen from above: left); sway m/s (mean side-slip, + left); yaw_recoil rad; power W;
    efficiency; cost_of_transport; residual (the reported beat's largest scaled periodicity
    error); ok (finite and periodic within ``RTOL``); multiplier (the largest modulus of the
    beat map's Floquet multipliers there: above 1 the steady swimming is unstable, module doc);
    state (3,) the periodic ``(u, v, r)`` (m/s, m/s, rad/s) at the gait's phase 0, the solve
    started there (the start of a ``transient`` that swims the steady beat, module doc).
    """

    speed: jax.Array
    heading_rate: jax.Array
    sway: jax.Array
    yaw_recoil: jax.Array
    power: jax.Array
    efficiency: jax.Array
    cost_of_transport: jax.Array
    residual: jax.Array
    ok: jax.Array
    multiplier: jax.Array
    state: jax.Array


# ---- the hull ---------------------------------------------------------------------------------


def check_fin_robot(preset) -> None:
    """``ValueError`` unless the robot has a fin of at least two parallel rays (a rays robot)."""
    if len(preset.ray_positions) < 2:
        raise ValueError(f"robot {preset.name!r} has {len(preset.ray_positions)} parallel ray(s): the free-swimming "
                         "hull carries a fin of at least 2 rays (a serial robot swims in diffgait.multibody)")


def check_stable(preset, swim: "FinSwim", what: str = "") -> None:
    """``ValueError`` in words where the hull's steady swimming is unstable (``swim.multiplier``
    >= 1, module doc "Stability"): its steady turns then need not follow the fin's yaw moment, so
    a turn is not planned on it. ``what`` names the gait in the message."""
    mult = float(swim.multiplier)
    if not mult < 1:
        raise ValueError(f"robot {preset.name!r}'s hull is unstable swimming straight (Floquet multiplier {mult:.3g} "
                         f"> 1{', ' + what if what else ''}): its steady turns need not follow its fin's yaw moment; "
                         "give the hull a keel ([hydro] hull_keel_span_mm) or move its centre of lateral area aft "
                         "(hull_lateral_centre_mm, hull_trailing_edge_mm)")


def hull_defaults(preset, drag_area=None) -> dict:
    """The default hull coefficients of a fin robot (module doc, "Hull"), by ``Preset`` field:
    ``hull_added_mass_surge``, ``hull_added_mass_sway`` (kg), ``hull_inertia_yaw``,
    ``hull_added_inertia_yaw`` (kg m^2), ``hull_sway_drag_area`` (m^2), ``hull_yaw_drag_arm`` (m).
    Plain floats, from the fin's length, the drag area, the mass and the water density
    (``robots.hull_defaults``: the robot file's loader writes them out); ``drag_area`` (m^2,
    possibly traced) in place of the robot's gives them at that area, traced where it is."""
    return robots.hull_defaults(preset, drag_area)


def preset_hull(preset, coefficients: hydro.Coefficients | None = None) -> Hull:
    """The robot's ``Hull``: its file's ``[hydro]`` ``hull_*`` values, the defaults elsewhere.

    ``coefficients``: the water coefficients to use instead of the file's (``hydro.Coefficients``,
    possibly traced: a calibration's fit): their drag area and C_D set the surge drag, and the
    defaults of the ``hull_*`` values the file leaves out are taken at that drag area, as the
    robot file with those coefficients would have them."""
    check_fin_robot(preset)
    hydro.check_hydro(preset)
    given = {f: getattr(preset, f) for f in _FIELDS}
    area = None if coefficients is None else coefficients.drag_area
    values = hull_defaults(preset, area) if any(v is None for v in given.values()) else {}
    values.update({f: float(v) for f, v in given.items() if v is not None})
    c_d = float(preset.drag_coefficient) if coefficients is None else coefficients.drag_coefficient
    half_rho_cd = 0.5 * float(preset.water_density) * c_d
    x_ref = float(preset.reference[0])  # the fin's frame runs toward the tail: forward is -x
    return Hull(mass=float(preset.mass), added_surge=values["hull_added_mass_surge"],
                added_sway=values["hull_added_mass_sway"], inertia=values["hull_inertia_yaw"],
                added_inertia=values["hull_added_inertia_yaw"],
                drag_factor=half_rho_cd * (float(preset.drag_area) if area is None else area),
                sway_drag_factor=half_rho_cd * values["hull_sway_drag_area"],
                yaw_drag_factor=half_rho_cd * values["hull_sway_drag_area"] * values["hull_yaw_drag_arm"] ** 3,
                lift_factor=math.pi / 4 * float(preset.water_density) * values["hull_keel_span"] ** 2,
                lift_arm=x_ref - values["hull_trailing_edge"], drag_arm=x_ref - values["hull_lateral_centre"])


# ---- the fin's loads at an instant ------------------------------------------------------------


def _check_steps(steps) -> int:
    if isinstance(steps, bool) or int(steps) != steps or steps < 4 or steps % 2:
        raise ValueError(f"steps_per_beat = {steps} must be an even whole number >= 4")
    return int(steps)


def fin_tables(preset, params: gaits.GaitParams, *, angle: str = "paper", steps_per_beat: int = STEPS_PER_BEAT,
               subdivisions: int = hydro.SUBDIVISIONS) -> FinTables:
    """The fin's kinematics at the ``2 steps_per_beat`` instants of a beat (``FinTables``)."""
    check_fin_robot(preset)
    n = 2 * _check_steps(steps_per_beat)
    rays = preset.rays()
    th, th_t, th_x, span, w = hydro.fin_kinematics(rays, params, angle=angle, membrane="rays", time_samples=n,
                                                   subdivisions=subdivisions)
    nodes = hydro._cell_nodes(rays.positions, subdivisions)[1]
    i3, j2 = hydro.span_integrals(span, th_x)
    k4 = hydro.span_moment_integral(span, th_x)
    return FinTables(th, th_t, th_x, i3, j2, k4, span, w, nodes - preset.reference[0])


def instant_loads(tables: FinTables, k, state, preset, coefficients: hydro.Coefficients | None = None):
    """The fin's loads on the hull at the tabulated instant ``k`` for the hull state ``state``
    ``(u, v, r, ...)`` (m/s, m/s, rad/s; module doc, "Fin loads at an instant"). ``coefficients``:
    the fin's C_N and C_T instead of the robot's (possibly traced; ``hydro.Coefficients``).

    Returns ``(X, Y, N, P)``: surge force (N, forward), sway force (N, to the left), yaw moment
    (N m, counter-clockwise seen from above, about the reference point) and actuator power (W).
    """
    th, tt, tx = tables.theta[k], tables.theta_t[k], tables.theta_x[k]
    i3, j2, k4 = tables.i3[k], tables.j2[k], tables.k4[k]
    u, v, r = state[0], state[1], state[2]
    _, Y, _ = preset.reference
    rho = float(preset.water_density)
    if coefficients is None:
        c_n, c_t = float(preset.fin_normal_coefficient), float(preset.fin_tangential_coefficient)
    else:
        c_n, c_t = coefficients.fin_normal_coefficient, coefficients.fin_tangential_coefficient
    flow = u - r * Y  # the axial flow past the fin (its +x), m/s
    lateral_velocity = -v + r * tables.dx  # the base line's velocity along the fin's +y, m/s
    sin, cos = jnp.sin(th), jnp.cos(th)
    g = tt + flow * tx + lateral_velocity * cos / (2 * tables.span / 3)
    fq = 0.5 * rho * c_n * jnp.abs(g) * g
    thrust = -fq * tx * i3
    lateral = -fq * cos * j2
    yaw = -fq * (tables.dx * cos * j2 + tx * sin * k4 - Y * tx * i3)
    power = fq * tt * i3
    if coefficients is not None or c_t != 0.0:  # the fin model's skin friction at the axial flow (hydro.fin_loads)
        node, wt = np.polynomial.legendre.leggauss(hydro.SPAN_NODES)
        s = tables.span[:, None] * jnp.asarray((node + 1) / 2, dtype=th.dtype)
        ds = tables.span[:, None] * jnp.asarray(wt / 2, dtype=th.dtype)
        txs, tts = tx[:, None], tt[:, None]
        vt = (s * s * tts * txs - flow) / jnp.sqrt(1 + (s * txs) ** 2)
        ft = 0.5 * rho * c_t * jnp.abs(vt) * vt * ds
        thrust = thrust + jnp.sum(ft, axis=-1)
        power = power + jnp.sum(ft * s * s * tts * txs, axis=-1)
        lateral = lateral - jnp.sum(ft * s * txs * cos[:, None], axis=-1)
        yaw = yaw + jnp.sum(-ft * s * txs * cos[:, None] * tables.dx[:, None] + ft * (s * sin[:, None] - Y), axis=-1)
    w = tables.weights
    return jnp.sum(thrust * w), -jnp.sum(lateral * w), jnp.sum(yaw * w), jnp.sum(power * w)


def rhs(tables: FinTables, k, state, preset, hull: Hull, locked: bool = False,
        coefficients: hydro.Coefficients | None = None):
    """``d/dt (u, v, r, psi, E)`` at the tabulated instant ``k`` (module doc, "Hull"): E the
    actuators' work (J). ``locked``: sway and yaw held at zero (their rates 0). ``coefficients``:
    the fin's, as ``instant_loads``."""
    u, v, r = state[0], state[1], state[2]
    X, Y, N, P = instant_loads(tables, k, state, preset, coefficients)
    M1, M2 = hull.mass + hull.added_surge, hull.mass + hull.added_sway
    J = hull.inertia + hull.added_inertia
    lift = -hull.lift_factor * jnp.abs(u) * (v + r * hull.lift_arm)  # the keel's, at its trailing edge
    w = v + r * hull.drag_arm  # the sway velocity at the centre of lateral area
    drag = hull.sway_drag_factor * w * jnp.abs(w)
    du = (X + M2 * v * r - hull.drag_factor * u * jnp.abs(u)) / M1
    dv = (Y - M1 * u * r + lift - drag) / M2
    dr = (N + (M1 - M2) * u * v + hull.lift_arm * lift - hull.drag_arm * drag - hull.yaw_drag_factor * r * jnp.abs(r)) / J
    if locked:
        dv, dr = jnp.zeros_like(dv), jnp.zeros_like(dr)
    return jnp.stack([du, dv, dr, r, P])


# ---- the beat map and its fixed point -----------------------------------------------------------


def _beat(tables, preset, hull, locked, dt, y0, record=False, coef=None):
    """One beat of RK4 from the 5-state ``y0``; with ``record`` the states at the step starts too."""
    steps = tables.theta.shape[0] // 2
    n = 2 * steps

    def f(k, y):
        return rhs(tables, k % n, y, preset, hull, locked, coef)

    def step(y, i):
        k = 2 * i
        k1 = f(k, y)
        k2 = f(k + 1, y + 0.5 * dt * k1)
        k3 = f(k + 1, y + 0.5 * dt * k2)
        k4 = f(k + 2, y + dt * k3)
        return y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), (y if record else None)

    return jax.lax.scan(step, y0, jnp.arange(steps))


def _full(x, like):
    return jnp.concatenate([x, jnp.zeros(2, like.dtype)])


def _solve_one(tables, preset, hull, locked, dt, u0, scale, relax, newton, coef=None):
    """The periodic state ``(u, v, r)`` at the tables' phase 0 (module doc), IFT-differentiable."""

    def residual(x):
        yT, _ = _beat(tables, preset, hull, locked, dt, _full(x, x), coef=coef)
        R = yT[:3] - x
        if locked:
            R = R.at[1:].set(-x[1:])
        return R

    def solve(res, x0):
        x = x0
        for _ in range(int(relax)):  # plain beats: the fast sway and yaw settle
            x = x + res(x)

        def body(_, x):
            R, J = res(x), jax.jacfwd(res)(x)
            ok = jnp.all(jnp.isfinite(J)) & (jnp.abs(jnp.linalg.det(J)) > 0)
            dx = -jnp.linalg.solve(jnp.where(ok, J, -jnp.eye(3, dtype=x.dtype)), R)
            cap = 0.5 * jnp.abs(x[0]) + scale
            size = jnp.max(jnp.abs(dx * weights))  # m/s, the yaw rate times L
            dx = dx * jnp.minimum(1.0, cap / jnp.where(size > 0, size, 1.0))
            x_new = x + dx
            return jnp.where(jnp.all(jnp.isfinite(x_new)), x_new, x)

        return jax.lax.fori_loop(0, int(newton), body, x)

    def tangent_solve(lin, y):
        J = jax.jacfwd(lin)(y)
        return jnp.linalg.solve(J, y)

    weights = jnp.asarray([1.0, 1.0, _length(preset)], dtype=u0.dtype)
    x0 = jnp.stack([u0, jnp.zeros_like(u0), jnp.zeros_like(u0)])
    return jax.lax.custom_root(residual, x0, solve, tangent_solve)


def _length(preset) -> float:
    return max(float(preset.body_length), 1e-3)


def _report(tables, preset, hull, locked, dt, x, coef=None):
    """The reported beat from the periodic state x (module doc): speed, heading rate, ..."""
    y0 = _full(x, x)
    yT, ys = _beat(tables, preset, hull, locked, dt, y0, record=True, coef=coef)
    steps = ys.shape[0]
    T = dt * steps
    t = dt * jnp.arange(steps, dtype=x.dtype)
    omega = yT[3] / T
    trend = ys[:, 3] - omega * t
    delta = trend - jnp.mean(trend)
    u, v = ys[:, 0], ys[:, 1]
    speed = jnp.mean(u * jnp.cos(delta) - v * jnp.sin(delta))
    sway = jnp.mean(u * jnp.sin(delta) + v * jnp.cos(delta))
    recoil = 0.5 * (jnp.max(delta) - jnp.min(delta))
    power = yT[4] / T
    L = _length(preset)
    err = (yT[:3] - x) * jnp.asarray([1.0, 1.0, L], dtype=x.dtype)
    # the Floquet multipliers: the beat map's Jacobian at the fixed point (one linearised beat)
    fixed = jax.lax.stop_gradient((tables, hull, dt, x, coef))  # a diagnostic: no derivative through it
    jac = jax.jacfwd(lambda z: _beat(fixed[0], preset, fixed[1], locked, fixed[2], _full(z, z),
                                     coef=fixed[4])[0][:3])(fixed[3])
    if locked:
        jac = jac[:1, :1]
    multiplier = jnp.max(jnp.abs(jnp.linalg.eigvals(jax.lax.stop_gradient(jac))))
    return speed, omega, sway, recoil, power, jnp.max(jnp.abs(err)), multiplier


@functools.partial(jax.jit, static_argnums=(0, 3, 4, 5, 6, 7, 8, 9))
def _swim(preset, params, hull, angle, steps, newton, relax, subdivisions, locked, rtol, coef):
    tables = fin_tables(preset, params, angle=angle, steps_per_beat=steps, subdivisions=subdivisions)
    f = params.frequency
    dt = 1.0 / (steps * f)
    # the start: the fin model's force balance (its mean loads at a constant speed)
    at = hydro.performance_fn(preset, params, model="fin", angle=angle, subdivisions=subdivisions, coefficients=coef)
    u0 = jax.lax.stop_gradient(hydro.self_propelled_speed_of(at, preset, coef))
    scale = 0.1 * f * _length(preset)

    def one(tb):
        x = _solve_one(tb, preset, hull, locked, dt, u0, jax.lax.stop_gradient(scale), relax, newton, coef)
        return _report(tb, preset, hull, locked, dt, x, coef) + (x,)

    rolled = jax.tree_util.tree_map(lambda a: jnp.roll(a, -steps, axis=0) if a.ndim == 2 else a, tables)
    both = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), tables, rolled)
    speed, omega, sway, recoil, power, err, multiplier, state = jax.vmap(one)(both)
    L = _length(preset)
    # the two starts must have found one periodic state (several exist where it is unstable)
    apart = jnp.maximum(jnp.abs(speed[0] - speed[1]), L * jnp.abs(omega[0] - omega[1]))
    speed, omega, sway, recoil, power = (jnp.mean(q) for q in (speed, omega, sway, recoil, power))
    err, multiplier = jnp.maximum(jnp.max(err), jax.lax.stop_gradient(apart)), jnp.max(multiplier)
    ok = jnp.isfinite(err) & (err <= rtol * (jnp.abs(speed) + scale))
    drag = hull.drag_factor * speed * jnp.abs(speed)
    good = (speed > 0) & (power > 0)
    eff = jnp.where(good, drag * speed / jnp.where(good, power, 1.0), 0.0)
    moving = jnp.abs(speed) > 0
    cot = jnp.where(moving, power / (hull.mass * hydro.GRAVITY * jnp.where(moving, jnp.abs(speed), 1.0)), jnp.inf)
    return FinSwim(speed, omega, sway, recoil, power, eff, cot, err, ok, multiplier, state[0])


def swim_gait(preset, params: gaits.GaitParams, *, angle: str = "paper", steps_per_beat: int = STEPS_PER_BEAT,
              newton: int = NEWTON, relax: int = RELAX, subdivisions: int = hydro.SUBDIVISIONS, locked: bool = False,
              hull: Hull | None = None, rtol: float = RTOL,
              coefficients: hydro.Coefficients | None = None) -> FinSwim:
    """Steady free swimming of a fin robot's hull playing a gait (module doc): ``FinSwim``.

    ``preset``: a rays robot (static); ``params``: its gait (leaves may be traced: jit, vmap,
    grad). ``hull``: the coefficients (default ``preset_hull``). ``locked``: sway and yaw held
    at zero (surge only). ``coefficients``: the water's (``hydro.Coefficients``: C_N, C_T, drag
    area, C_D; possibly traced, a calibration's fit) instead of the robot file's, in the fin's
    loads, the start's force balance and the default hull (``preset_hull(preset, coefficients)``):
    the numbers of the robot with those coefficients in its ``[hydro]``. The counts are static;
    ``ok`` says whether the solve converged.
    """
    check_fin_robot(preset)
    hydro.check_hydro(preset)
    gaits.check_gait(preset.rays(), params, angle)
    steps = _check_steps(steps_per_beat)
    for name, value in (("newton", newton), ("relax", relax)):
        if isinstance(value, bool) or int(value) != value or value < 0:
            raise ValueError(f"{name} = {value} must be a whole number >= 0")
    if not (isinstance(rtol, (int, float)) and rtol > 0 and math.isfinite(rtol)):
        raise ValueError(f"rtol = {rtol} must be a finite number > 0")
    f = nonharmonic._concrete(params.frequency)
    if f is not None and not (np.all(np.isfinite(f)) and np.all(f > 0)):
        raise ValueError(f"frequency = {float(np.ravel(f)[0]):g} Hz must be a finite number > 0")
    hull = preset_hull(preset, coefficients) if hull is None else hull
    statics = (angle, steps, int(newton), int(relax), int(subdivisions), bool(locked), float(rtol))

    def solve(p, h, c):
        return _swim(preset, p, h, *statics, c)

    args = (params, hull, coefficients)
    if any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(args)):
        return solve(*args)  # inside a trace (jit, grad, vmap): the program is the caller's
    # concrete: traced once per machine (diffgait._aot), the same numbers as the plain call
    return FinSwim(*_aot.call("finbody-swim", solve, args, static=f"{preset.fingerprint}|{statics}"))


OBJECTIVES = ("speed", "efficiency", "cost_of_transport", "turn")


def gait_objective(name: str, preset, params, *, unconverged=None):
    """A figure of merit of a fin robot's gait swimming free (larger is better): ``speed`` (m/s),
    ``efficiency``, ``cost_of_transport`` (minus P / (m g U), U floored at 1 mm/s) or ``turn``
    (the heading rate, rad/s, counter-clockwise). ``unconverged``: the value where ``ok`` is
    False (None keeps the figure)."""
    if name not in OBJECTIVES:
        raise ValueError(f"unknown objective {name!r} for the free-swimming fin; known: {', '.join(OBJECTIVES)}")
    res = swim_gait(preset, params)
    value = {"speed": res.speed, "efficiency": res.efficiency, "turn": res.heading_rate,
             "cost_of_transport": -res.power / (preset.mass * hydro.GRAVITY * jnp.maximum(res.speed, 1e-3))}[name]
    return value if unconverged is None else jnp.where(res.ok, value, jnp.asarray(unconverged, value.dtype))


# ---- transient runs from a table of ray angles ---------------------------------------------------


class FinState(NamedTuple):
    """The hull's pose and velocities, user frame (module doc, "Transient runs"): ``x``, ``y`` m
    the reference point's position, ``heading`` rad (counter-clockwise seen from above), ``u``
    surge and ``v`` sway m/s (forward, to the left), ``r`` yaw rate rad/s (> 0 left)."""

    x: jax.Array | float
    y: jax.Array | float
    heading: jax.Array | float
    u: jax.Array | float
    v: jax.Array | float
    r: jax.Array | float


class FinTransient(NamedTuple):
    """A transient run (``transient``): ``times`` (S + 1,) s, the step starts and the end; ``x``,
    ``y`` m (the reference point, user frame), ``heading`` rad, ``u``, ``v`` m/s, ``r`` rad/s and
    ``work`` J (the actuators' work since the start), (S + 1,) each."""

    times: jax.Array
    x: jax.Array
    y: jax.Array
    heading: jax.Array
    u: jax.Array
    v: jax.Array
    r: jax.Array
    work: jax.Array


def state_at(tr: FinTransient, k) -> FinState:
    """The run's ``FinState`` at its ``k``-th recorded instant (``-1``: the end)."""
    return FinState(tr.x[k], tr.y[k], tr.heading[k], tr.u[k], tr.v[k], tr.r[k])


def ray_columns(preset) -> list[int]:
    """The columns of the robot's rays (``preset.rays()``, in order) in its joint table
    (``chain.preset_joint_names``): a rays robot's are its columns; the manta's (a chain on ray k)
    are the rays before it, the carrying ray (the chain's first joint, the ray's own servo: its
    angle plays the undulation plus the flapping), then the rays after the chain's other joints."""
    check_fin_robot(preset)
    R = len(preset.ray_positions)
    if preset.kind == "parallel":
        return list(range(R))
    if preset.kind != "hybrid":
        raise ValueError(f"robot {preset.name!r} (kind {preset.kind!r}) has no rays' columns")
    k, n_chain = int(preset.chain_on_ray), len(preset.chain.joint_names)
    return list(range(k + 1)) + [k + n_chain + i for i in range(R - k - 1)]


def tables_of(preset, q, qd, *, subdivisions: int = hydro.SUBDIVISIONS) -> FinTables:
    """``FinTables`` at the rows of a table of ray angles ``q`` (n, R) rad and rates ``qd`` (n, R)
    rad/s: between neighbouring rays the angles, rates and lengths interpolated linearly and the
    slope ``theta_x`` their difference over the spacing, as ``hydro.fin_kinematics`` with
    ``membrane="rays"``; the span integrals at every row (module doc, "Transient runs")."""
    rays = preset.rays()
    xi, nodes, weights = hydro._cell_nodes(rays.positions, subdivisions)
    q, qd = jnp.asarray(q), jnp.asarray(qd)
    xi = xi.astype(q.dtype)

    def lerp(a):
        return (a[..., :-1, None] * (1 - xi) + a[..., 1:, None] * xi).reshape(a.shape[:-1] + (-1,))

    dx = jnp.diff(jnp.asarray(rays.positions, dtype=q.dtype))
    th_x = jnp.repeat(jnp.diff(q, axis=-1) / dx, int(subdivisions), axis=-1)
    span = lerp(jnp.asarray(rays.lengths, dtype=q.dtype))
    i3, j2 = hydro.span_integrals(span, th_x)
    k4 = hydro.span_moment_integral(span, th_x)
    return FinTables(lerp(q), lerp(qd), th_x, i3, j2, k4, span, weights.astype(q.dtype),
                     (nodes - preset.reference[0]).astype(q.dtype))


def _full_rhs(tables, k, y, preset, hull, coef=None):
    """``d/dt (u, v, r, psi, E, x, y)``: ``rhs`` and the position's kinematics in the user frame."""
    d = rhs(tables, k, y, preset, hull, coefficients=coef)
    c, s = jnp.cos(y[3]), jnp.sin(y[3])
    return jnp.concatenate([d, jnp.stack([y[0] * c - y[1] * s, y[0] * s + y[1] * c])])


@functools.partial(jax.jit, static_argnums=(0, 6))
def _transient(preset, q, qd, dt, y0, hull, subdivisions, coef):
    tables = tables_of(preset, q, qd, subdivisions=subdivisions)
    steps = (q.shape[0] - 1) // 2
    rows = 2 * jnp.arange(steps)[:, None] + jnp.arange(3)[None, :]  # (S, 3): the stages' instants
    per_step = tables._replace(**{f: getattr(tables, f)[rows] for f in ("theta", "theta_t", "theta_x", "i3", "j2",
                                                                        "k4")})
    fixed = {f: getattr(tables, f) for f in ("span", "weights", "dx")}

    def step(y, tb):
        tb = tb._replace(**fixed)
        k1 = _full_rhs(tb, 0, y, preset, hull, coef)
        k2 = _full_rhs(tb, 1, y + 0.5 * dt * k1, preset, hull, coef)
        k3 = _full_rhs(tb, 1, y + 0.5 * dt * k2, preset, hull, coef)
        k4 = _full_rhs(tb, 2, y + dt * k3, preset, hull, coef)
        y_next = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return y_next, y_next

    moving = per_step._replace(span=None, weights=None, dx=None)
    _, ys = jax.lax.scan(step, y0, moving)
    ys = jnp.concatenate([y0[None], ys])
    times = dt * jnp.arange(steps + 1, dtype=q.dtype)
    return FinTransient(times, ys[:, 5], ys[:, 6], ys[:, 3], ys[:, 0], ys[:, 1], ys[:, 2], ys[:, 4])


def transient(preset, q, qd, dt, *, initial: FinState | None = None, hull: Hull | None = None,
              subdivisions: int = hydro.SUBDIVISIONS, coefficients: hydro.Coefficients | None = None) -> FinTransient:
    """A fin robot's hull swum from ``initial`` (default: at rest at the origin, heading 0) while its
    rays play the table ``q`` (2S + 1, R) rad, ``qd`` (2S + 1, R) rad/s, the rays' angles and
    rates (``preset.rays()``'s order; ``ray_columns`` picks them from a joint table) at every RK4
    half step ``k dt / 2`` (module doc, "Transient runs"): ``FinTransient``. RK4 in one
    ``lax.scan``, jitted; differentiable in the table, ``dt``, the start and the hull.
    ``coefficients``: the water's instead of the robot file's, as ``swim_gait``'s."""
    check_fin_robot(preset)
    hydro.check_hydro(preset)
    R = len(preset.ray_positions)
    shape_q, shape_qd = tuple(np.shape(q)), tuple(np.shape(qd))
    if len(shape_q) != 2 or shape_q[1] != R or shape_q[0] < 3 or shape_q[0] % 2 == 0:
        raise ValueError(f"ray table of shape {shape_q} must be (2S + 1, {R}) with S >= 1 steps (one column a ray)")
    if shape_qd != shape_q:
        raise ValueError(f"ray rates of shape {shape_qd} must match the angles' {shape_q}")
    step = nonharmonic._concrete(dt)
    if step is not None and not (np.ndim(step) == 0 and math.isfinite(float(step)) and float(step) > 0):
        raise ValueError(f"dt = {step} s must be one finite number > 0")
    hull = preset_hull(preset, coefficients) if hull is None else hull
    q = jnp.asarray(q)
    dtype = q.dtype if jnp.issubdtype(q.dtype, jnp.floating) else jnp.result_type(float)
    q = q.astype(dtype)
    start = FinState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0) if initial is None else FinState(*initial)
    y0 = jnp.stack([jnp.asarray(v, dtype=dtype) for v in (start.u, start.v, start.r, start.heading, 0.0, start.x,
                                                          start.y)])
    hull = Hull(*(jnp.asarray(v, dtype=dtype) for v in hull))
    coef = None if coefficients is None else hydro.Coefficients(*(jnp.asarray(v, dtype=dtype) for v in coefficients))
    return _transient(preset, q, jnp.asarray(qd).astype(dtype), jnp.asarray(dt, dtype=dtype), y0, hull,
                      int(subdivisions), coef)


# ---- what a gait does as swum from rest ------------------------------------------------------------

AS_SWUM_BEATS = (6, 10)
"""``as_swum`` averages over beats 6 to 10 of a run from rest (the gait ramped in over the first
beat): the time scale on which a controller holds one gait (``diffgait.follow``)."""


class FinAsSwum(NamedTuple):
    """What a gait does swum from rest (``as_swum``): ``speed`` m/s (the reference point's mean
    speed over the averaged beats) and ``heading_rate`` rad/s (+ left) over the same beats."""

    speed: jax.Array
    heading_rate: jax.Array


def as_swum(preset, params: gaits.GaitParams, *, angle: str = "paper", beats=AS_SWUM_BEATS,
            steps_per_beat: int = 24, hull: Hull | None = None,
            coefficients: hydro.Coefficients | None = None) -> FinAsSwum:
    """A gait swum from rest by ``transient``, its ray table ramped in over the first beat
    (``theta s(t)``, ``s`` the quintic smoothstep of ``f t``): the mean speed and heading rate
    over beats ``beats[0]`` to ``beats[1]``, averaged over two starts half a beat apart (so the
    mirror gait, the same table negated half a beat on, as (1/m, -bias) is, swims the mirrored
    numbers exactly, and a harmonic gait with no bias swims straight). Where the periodic state is unstable (knifefish8,
    "Stability" above) the hull drifts from it, often into the opposite turn: this is what a
    controller that holds the gait a few beats sees. Traceable in ``params`` (jit, vmap).
    ``coefficients``: the water's instead of the robot file's, as ``swim_gait``'s (traceable)."""
    b0, b1 = (int(b) for b in beats)
    if not 0 <= b0 < b1:
        raise ValueError(f"beats = {beats} must be two whole numbers 0 <= first < last")
    S = _check_steps(steps_per_beat)
    f = jnp.asarray(params.frequency)
    f = f.astype(jnp.result_type(float)) if not jnp.issubdtype(f.dtype, jnp.floating) else f
    dt = 1.0 / (f * S)
    t = 0.5 * dt * jnp.arange(2 * S * b1 + 1, dtype=f.dtype)
    rays = preset.rays()

    k0, k1 = b0 * S, b1 * S
    span = (b1 - b0) / f

    def run(shift):  # the gait started ``shift`` of a beat into its cycle
        def table(tt):
            z = jnp.clip(f * tt, 0.0, 1.0)
            ramp = z ** 3 * (10 - 15 * z + 6 * z ** 2)
            return gaits.ray_angles(tt + shift / f, rays, params, angle) * ramp[:, None]

        q, qd = jax.jvp(table, (t,), (jnp.ones_like(t),))
        tr = transient(preset, q, qd, dt, hull=hull, coefficients=coefficients)
        rate = (tr.heading[k1] - tr.heading[k0]) / span
        speed = jnp.hypot(tr.x[k1] - tr.x[k0], tr.y[k1] - tr.y[k0]) / span
        return speed, rate

    (u0, r0), (u1, r1) = run(0.0), run(0.5)
    return FinAsSwum(0.5 * (u0 + u1), 0.5 * (r0 + r1))
