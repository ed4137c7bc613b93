"""An independent physics check for the fin robots: the hull and its ribbon fin swimming in MuJoCo.

``diffgait.finbody`` drives a rigid hull in surge, sway and yaw by the fin model's loads
(``hydro``'s normal-force law, taken at each instant). This module builds the same robot as a
MuJoCo model, the fin as a row of thin plates under MuJoCo's ellipsoid fluid model, plays the
ray table as the targets of position servos and reports the swimming: an engine that shares
with ``finbody`` the robot's sizes and nothing of its hydrodynamics. MuJoCo is an optional
dependency, imported only inside the functions that need it; the helpers (``check_available``,
``ellipsoid_added_mass``, the size check, the settling test) are ``diffgait.mujoco_sim``'s.

Frames and signs. The MuJoCo world is the user frame (``docs/turning.md``): z up, the robot
starts at the origin swimming toward +x, +y to its left. The hull body's x axis is the robot's
heading (forward), y its left; its root joints are ``slide`` x, ``slide`` y and a ``hinge``
about z, so ``pose`` is ``(x, y, heading)`` of the reference point directly, the heading
counter-clockwise seen from above, positive turning left. The fin's own frame (``hydro``,
``finbody``: x from the first ray toward the tail, y the side a positive ray angle sweeps the
tips to, z the rays' rest direction) is the hull frame turned half a turn about z, forward = -x,
left = -y. Here the rays hang DOWN under the hull (the fin frame mirrored through the swimming
plane: a ray at angle theta points along ``(0, -sin theta, -cos theta)`` in the hull frame,
the tip swept to the robot's right for theta > 0, as in ``finbody``). The mirror through the
plane leaves every in-plane force and the yaw moment as they are (the yaw rate is a rotation in
the plane), so the planar dynamics are ``finbody``'s frame for frame; the forces along z are
held by the plane (the hull has no heave, pitch or roll).

The model (``mjcf``), every choice stated:

* Hull. A solid ellipsoid geom centred at the robot's reference point (``Preset.reference``:
  the fin's mid-base by default), as long as the fin (first to last ray, at least its width)
  with a circular section of the file's ``drag_area`` S, diameter ``d = sqrt(4 S / pi)``:
  ``finbody``'s default hull (``robots.hull_defaults``). Mass: the robot's less the fin's
  membrane, with a solid ellipsoid's inertia. Fluid coefficients ``(C_D / 2, 0, 1.5, 1, 1)``:
  MuJoCo writes drag as ``rho C A |v| v`` with no 1/2, so a blunt coefficient of ``C_D / 2`` on
  its projected area gives the file's surge drag ``(1/2) rho C_D S u |u|`` end on and
  ``finbody``'s sway drag on the side area ``pi L d / 4`` broadside; no slender (skin-friction)
  term, which the file's ``C_D`` already holds; MuJoCo's angular drag, Kutta and Magnus lift
  as ``mujoco_sim.FLUIDCOEF``. Its added masses are MuJoCo's (Tuckerman's ellipsoid), the
  values ``finbody``'s default hull has (from Lamb's closed form, ``diffgait.spheroid``).
* Keel. The robot file's keel (``hull_keel_span_mm``, ``hull_trailing_edge_mm``, or their
  defaults: the keel ``finbody`` swims, ``robots.hull_defaults``): a thin plate in the hull's
  x-z plane, ``b`` deep and ``robots.KEEL_CHORD b`` long, its trailing edge at the file's, standing
  on the hull's back (where along z changes no planar force), a body welded to the hull (no
  joint) so that the ``complete`` mode completes its added mass too; an ellipsoid geom of the
  plate's area, ``PLATE_THICKNESS`` thick, the fin plates' fluid coefficients; its mass the
  membrane's areal density times its area, out of the hull's. MuJoCo's own Kutta lift and
  added mass on it hold the heading, where ``finbody`` uses slender-body theory's lift at the
  trailing edge: the same keel, two models of its water. None where the span is 0.
* Fin. One thin plate per panel between neighbouring rays i and i + 1 (spacing ``dx``, mean
  ray length ``r``): an ellipsoid geom, ``fluidshape="ellipsoid"``, ``PLATE_THICKNESS`` (1 mm)
  thick, with semi-axes ``(dx / sqrt(pi), t / 2, r / sqrt(pi))`` so that its ellipse has the
  panel's area ``dx r`` (MuJoCo's fluid forces use the ellipse's areas), centred half a ray
  length down the panel's mid line. Fluid coefficients ``(C_N / 2, 0.01, 1.5, 1, 1)``: a blunt
  drag normal to the plate of the fin model's ``(1/2) rho C_N`` per area, skin friction
  ``C_f ~ 0.01`` on its two faces (Blasius at the fin's Reynolds number, ~ 2e4), MuJoCo's
  angular drag and lift. The base line runs along the hull's underside (z = -d / 2; where it
  sits along z changes no planar force), through the reference point's lateral offset.
* The panel's two hinges, in order (MuJoCo composes a body's joints in sequence): ``roll``
  about the fin's x axis (the hull's -x) through the base line, angle ``theta_p = (theta_i +
  theta_{i+1}) / 2``, the membrane's angle at the panel's middle; then ``twist`` about the
  panel's own radial axis (its local z, pointing from the tip toward the base), angle
  ``phi = atan(s_c theta_x)``, ``theta_x = (theta_{i+1} - theta_i) / dx``. Why: the membrane
  between two rays is the surface ``(x, s sin theta(x), s cos theta(x))`` (fin frame, s along
  the span, theta interpolated linearly, ``hydro``'s ``membrane="rays"``). Its tangent along
  the fin, ``e_x + s theta_x e_n`` (``e_n`` the normal of the ray plane, ``e_r`` the ray),
  leans into the side by ``atan(s theta_x)``; its normal ``(e_n - s theta_x e_x) / sqrt(1 +
  (s theta_x)^2)`` has the axial part ``-s theta_x``, which is the fin model's thrust (its
  normal force's axial component ``-theta_x``, span weighted). A rotation about ``e_r`` by
  ``phi`` turns ``e_x`` into ``cos phi e_x + sin phi e_n``: the plate at ``phi = atan(s_c
  theta_x)`` is tangent to the membrane at the span ``s_c``. ``s_c = SPAN_CENTRE r``, 2/3 of
  the mean ray length: ``int s^2 ds / int s ds``, where a normal load that grows linearly along
  the ray (the normal velocity ``s theta_t``) has its centre, the lever ``finbody`` weights
  the fin's side velocity by. ``panel_angles`` gives both; ``tests/test_mujoco_fin.py`` checks
  the plate's normal in MuJoCo against the membrane's in numpy.
* Membrane mass: ``MEMBRANE_DENSITY`` 0.5 kg/m^2 (a 0.5 mm sheet of silicone rubber), a thin
  rectangular plate's inertia; 11 g of knifefish8's 1.5 kg (its keel 1.3 g more). The rays' own mass is in the hull's.
* Servos. One ``<position>`` actuator per hinge, ``kp (target - q) - kv qdot``, the gain stated
  as a bandwidth as ``mujoco_sim`` does: ``kp = I (2 pi servo_hz)^2``, ``kv = 2 damping_ratio I
  2 pi servo_hz``, I the panel's inertia about the hinge with the water's added mass and
  inertia, which the servo carries, in both added-mass modes (the servos are the robot's, so
  the two modes differ in the water alone; sized on the membrane alone, a twist servo misses
  its target by 9 deg RMS in the shipped model). Defaults ``servo_hz`` 25, ``damping_ratio`` 0.5
  (``mujoco_sim``'s). The targets come from the ray table each step (``panel_angles``): MuJoCo
  plays the ray table.
* Water ``density`` 1000 kg/m^3 (the robot file's ``water_density`` by default), viscosity
  1e-3 Pa s; no gravity (neutrally buoyant), contacts off; ``implicitfast``; timestep
  ``min(1 ms, 1 / (50 servo_hz))``, in ``simulate`` shortened to a whole number per beat.
* Added mass, ``added_mass``. ``"mujoco"``: MuJoCo's fluid model as it ships, which keeps the
  added mass's velocity terms (force ``-omega x (M_A v)``, moment ``-omega x (I_A omega) - v x
  (M_A v)``, body frame) and drops its acceleration terms (``mujoco_sim`` module doc: the
  remainder has a mean that is not zero). ``"complete"`` (default) restores Kirchhoff's force
  ``-M_A dv/dt - omega x (M_A v)`` and moment ``-I_A domega/dt - omega x (I_A omega) - v x (M_A
  v)`` on every body (hull and plates), generalising ``mujoco_sim``'s planar completion to the
  plates' 3-D motion: the body's ``<inertial>`` carries an isotropic added mass ``m_a = max
  M_A`` and the added inertia ``I_A`` (plus ``C``, the least diagonal that keeps the triangle
  inequality MuJoCo asks of an inertia: a thin plate's added inertia breaks it), all in the
  mass matrix, implicit; each step ``FinModel`` applies the rest as a force and a moment at the
  body's centre (body frame; ``A`` the centre's acceleration from the last two steps, ``alpha``
  the angular one likewise): ``f = (m_a - M_A) A + M_A (omega x v)`` and ``t = C alpha + omega
  x ((I_A + C) omega)``. Explicit, with gains ``(m_a - M_A_k) / (m + m_a) < 1`` and ``C_k / (I
  + I_A + C)_k < 1``, so stable, as in ``mujoco_sim``. With it the plates' added mass does no
  mean work on the robot (it is the rate of change of the water's impulse); the fin model
  (quasi-steady) has no fin added mass at all.

What stays out: MuJoCo's fluid model is stateless and local, each geom in still water, so the
plates do not see each other's wake, nor the hull the fin's; the plates are flat where the
membrane is twisted (the twist taken at ``s_c``); a plate's drag uses its centre's velocity
(``r / 2`` down the ray) where the fin model integrates ``s^2`` along the span. These are why
the engines are expected to differ by a factor (what calibration is for); the signs and the
mirror symmetry are what must agree.

``simulate`` ramps the ray table in over the first beat (a raised cosine on every angle, from
rest), then steps until the beat-mean speed has settled (``mujoco_sim._settled``) and
averages the last ``average_cycles`` beats. ``speed`` is the mean velocity of the reference
point along the heading's trend over those beats (``finbody``'s definition: along the mean
circular path), ``heading_rate`` the heading's change over them per second. ``run_trials``
swims a plan of trials, one ``simulate`` per gait, every run's size checked before the first
(``diffgait simulate --trials``: MuJoCo rehearsing the tank).
"""

from __future__ import annotations

import math
from typing import NamedTuple
from xml.sax.saxutils import quoteattr

import numpy as np

from diffgait import mujoco_sim

__all__ = ["PLATE_THICKNESS", "MEMBRANE_DENSITY", "SPAN_CENTRE", "HULL_FLUIDCOEF", "panel_angles", "mjcf",
           "FinModel", "FinPlayed", "play_table", "FinMujocoResult", "check_size", "simulate", "gait_table",
           "run_trials"]

PLATE_THICKNESS = 1e-3
"""m, the fin plates' thickness (module doc)."""
MEMBRANE_DENSITY = 0.5
"""kg/m^2, the membrane's areal density (module doc)."""
SPAN_CENTRE = 2 / 3
"""The panel's centre of pressure along the span, as a fraction of its mean ray length (module doc)."""
HULL_FLUIDCOEF = (0.0, 1.5, 1.0, 1.0)
"""The hull's slender drag, angular drag, Kutta and Magnus lift; its blunt drag is ``C_D / 2`` (module doc)."""
PLATE_FLUIDCOEF = (0.01, 1.5, 1.0, 1.0)
"""The plates' slender drag (skin friction), angular drag, Kutta and Magnus lift; blunt ``C_N / 2``."""


# ---- geometry --------------------------------------------------------------------------------------


def _fin(preset):
    """Validated float64 ray positions and lengths (m) of a fin robot, and the hull's (L, d)."""
    from diffgait import finbody, hydro

    finbody.check_fin_robot(preset)
    hydro.check_hydro(preset)
    x = np.asarray(preset.ray_positions, dtype=np.float64)
    r = np.asarray(preset.ray_lengths, dtype=np.float64)
    if np.any(np.diff(x) <= 0) or np.any(~np.isfinite(r)) or np.any(r <= 0):
        raise ValueError(f"robot {preset.name!r}: ray positions {np.round(x * 1e3, 3).tolist()} mm must increase "
                         "and every ray length be > 0")
    d = math.sqrt(4 * float(preset.drag_area) / math.pi)
    return x, r, max(float(preset.body_length), d), d


def panel_angles(theta, positions, lengths):
    """The fin plates' hinge angles from the ray angles (module doc, "The panel's two hinges").

    theta: ``S + (R,)`` ray angles, rad; positions, lengths: (R,) m. Returns ``(roll, twist)``,
    each ``S + (R - 1,)`` rad: ``roll = (theta_i + theta_{i+1}) / 2`` and ``twist =
    atan(SPAN_CENTRE r_p (theta_{i+1} - theta_i) / dx)``, ``r_p`` the panel's mean ray length.
    """
    th = np.asarray(theta, dtype=np.float64)
    x = np.asarray(positions, dtype=np.float64)
    r = np.asarray(lengths, dtype=np.float64)
    dx = np.diff(x)
    s_c = SPAN_CENTRE * 0.5 * (r[:-1] + r[1:])
    roll = 0.5 * (th[..., :-1] + th[..., 1:])
    twist = np.arctan(s_c * np.diff(th, axis=-1) / dx)
    return roll, twist


def _plate_inertia(mass, a, b):
    """A thin rectangular plate's inertia (kg m^2) about its local (x chord a, y normal, z span b)."""
    return mass / 12 * np.array([b * b, a * a + b * b, a * a])


def _balanced(diag):
    """(the inertia with the least extra C on its smaller axes to meet A + B >= C, that extra C)."""
    d = np.array(diag, dtype=np.float64)
    extra = np.zeros(3)
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        short = d[k] - d[i] - d[j]
        if short > -1e-9 * d[k]:
            add = short + 1e-9 * d[k]
            small = i if d[i] <= d[j] else j
            d[small] += add
            extra[small] += add
    return d, extra


class _Part(NamedTuple):
    """One rigid body of the model (SI, its local frame): own mass and inertia; semi-axes; and
    in the ``complete`` model the added mass M_A (3,), inertia I_A (3,), isotropic m_a, balance C."""

    name: str
    mass: float
    inertia: np.ndarray
    semi: np.ndarray
    added_mass: np.ndarray
    added_inertia: np.ndarray
    m_a: float
    balance: np.ndarray


def _parts(preset, density):
    x, r, length, d = _fin(preset)
    dx = np.diff(x)
    rp = 0.5 * (r[:-1] + r[1:])
    area = dx * rp
    masses = MEMBRANE_DENSITY * area
    hull_mass = float(preset.mass) - float(np.sum(masses))
    if not hull_mass > 0:
        raise ValueError(f"robot {preset.name!r}: mass {float(preset.mass):g} kg is less than its fin's membrane "
                         f"({float(np.sum(masses)):.3g} kg at {MEMBRANE_DENSITY:g} kg/m^2)")
    span, chord, _ = _keel(preset)
    keel_mass = MEMBRANE_DENSITY * span * chord
    hull_mass -= keel_mass
    parts = []
    semi = np.array([length / 2, d / 2, d / 2])
    a2 = semi**2
    inertia = hull_mass / 5 * np.array([a2[1] + a2[2], a2[0] + a2[2], a2[0] + a2[1]])
    parts.append(("hull", hull_mass, inertia, semi))
    for p in range(dx.size):
        semi = np.array([dx[p] / math.sqrt(math.pi), PLATE_THICKNESS / 2, rp[p] / math.sqrt(math.pi)])
        own = _balanced(_plate_inertia(float(masses[p]), dx[p], rp[p]))[0]  # B = A + C: the margin MuJoCo needs
        parts.append((f"panel{p + 1}", float(masses[p]), own, semi))
    if span > 0:  # the keel: a plate in the hull's x-z plane (its normal the hull's y)
        semi = np.array([chord / math.sqrt(math.pi), PLATE_THICKNESS / 2, span / math.sqrt(math.pi)])
        own = _balanced(_plate_inertia(keel_mass, chord, span))[0]  # chord along x, normal y, span z
        parts.append(("keel", keel_mass, own, semi))
    out = []
    for name, mass, inertia, semi in parts:
        am, ai = mujoco_sim.ellipsoid_added_mass(semi, density)
        m_a = float(np.max(am))
        _, balance = _balanced(inertia + ai)
        out.append(_Part(name, mass, inertia, semi, am, ai, m_a, balance))
    return out, x, r, length, d


def _keel(preset):
    """The hull's keel (m): span, chord (``robots.KEEL_CHORD`` of the span) and the fin-frame x of
    its trailing edge, the robot file's ``hull_keel_span`` and ``hull_trailing_edge`` or their
    defaults (``robots.hull_defaults``: the same hull ``finbody`` swims)."""
    from diffgait import robots

    given = {"hull_keel_span": preset.hull_keel_span, "hull_trailing_edge": preset.hull_trailing_edge}
    if any(v is None for v in given.values()):
        given = {k: robots.hull_defaults(preset)[k] if v is None else v for k, v in given.items()}
    span = float(given["hull_keel_span"])
    return span, robots.KEEL_CHORD * span, float(given["hull_trailing_edge"])


def _f(v) -> str:
    return f"{float(v):.15g}"


def _vec(v) -> str:
    return " ".join(_f(c) for c in v)


def _servo(parts, x, r, complete, kp, kv, servo_hz, damping_ratio):
    """(kp, kv) per hinge, actuator order (panel 1 roll, panel 1 twist, ...); ``complete``: the
    inertia they are sized on holds the water's added mass (``mjcf`` passes True in both modes)."""
    w = 2 * math.pi * servo_hz
    inertia = []
    rp = 0.5 * (r[:-1] + r[1:])
    for p, part in enumerate(_panels(parts)):
        mass = part.mass + (part.m_a if complete else 0.0)
        own = part.inertia + ((part.added_inertia + part.balance) if complete else 0.0)
        inertia += [float(own[0] + mass * (rp[p] / 2) ** 2), float(own[2])]  # roll: about the base line
    inertia = np.asarray(inertia)
    n = inertia.size
    kp = inertia * w**2 if kp is None else mujoco_sim._per_joint("kp", kp, n, "N m/rad")
    kv = 2 * damping_ratio * inertia * w if kv is None else mujoco_sim._per_joint("kv", kv, n, "N m s/rad")
    if np.any(kp <= 0):
        raise ValueError(f"kp must be > 0 on every hinge, got {kp.tolist()} N m/rad")
    return kp, kv


def _options(preset, density, viscosity, servo_hz, damping_ratio, timestep, added_mass):
    mujoco_sim._check_added_mass(added_mass)
    density = mujoco_sim._check_number("density", float(preset.water_density) if density is None else density,
                                       "kg/m^3")
    viscosity = mujoco_sim._check_number("viscosity", viscosity, "Pa s", positive=False)
    servo_hz = mujoco_sim._check_number("servo_hz", servo_hz, "Hz")
    damping_ratio = mujoco_sim._check_number("damping_ratio", damping_ratio, positive=False)
    if timestep is None:
        timestep = min(mujoco_sim.MAX_TIMESTEP, 1 / (50 * servo_hz))
    timestep = mujoco_sim._check_number("timestep", timestep, "s")
    return density, viscosity, servo_hz, damping_ratio, timestep


def mjcf(preset, *, added_mass: str = "complete", density: float | None = None,
         viscosity: float = mujoco_sim.VISCOSITY, timestep: float | None = None,
         servo_hz: float = mujoco_sim.SERVO_HZ, damping_ratio: float = mujoco_sim.DAMPING_RATIO, kp=None, kv=None,
         torque_limit: float | None = None) -> str:
    """An MJCF model (XML text) of a fin robot swimming in the plane (module doc for every choice).

    ``preset``: a rays robot (at least two parallel rays). ``added_mass``: ``"complete"``
    (default; the bodies carry the water's added mass, ``FinModel`` applies the rest) or
    ``"mujoco"`` (as it ships). ``density`` kg/m^3 (default the robot file's water),
    ``viscosity`` Pa s, ``timestep`` s, the servos' ``servo_hz``, ``damping_ratio`` or ``kp``,
    ``kv`` (one number, or one per hinge: panel 1 roll, panel 1 twist, ...) and
    ``torque_limit`` N m. Bodies ``hull``, ``panel1`` ..; joints ``rootx``, ``rooty``,
    ``rootz``, ``panel{p}_roll``, ``panel{p}_twist``; one actuator per hinge, named like it.
    """
    density, viscosity, servo_hz, damping_ratio, timestep = _options(preset, density, viscosity, servo_hz,
                                                                     damping_ratio, timestep, added_mass)
    complete = added_mass == "complete"
    parts, x, r, length, d = _parts(preset, density)
    kp, kv = _servo(parts, x, r, True, kp, kv, servo_hz, damping_ratio)  # the same servos in both modes
    if torque_limit is not None:
        torque_limit = mujoco_sim._check_number("torque_limit", torque_limit, "N m")
    X, Y, _ = (float(v) for v in preset.reference)
    hull_coef = (0.5 * float(preset.drag_coefficient),) + HULL_FLUIDCOEF
    plate_coef = (0.5 * float(preset.fin_normal_coefficient),) + PLATE_FLUIDCOEF

    def inertial(part, pos):
        mass = part.mass + (part.m_a if complete else 0.0)
        diag = part.inertia + ((part.added_inertia + part.balance) if complete else 0.0)
        return f'<inertial pos="{pos}" mass="{_f(mass)}" diaginertia="{_vec(diag)}"/>'

    hull = parts[0]
    lines = [
        f"<mujoco model={quoteattr(str(preset.name))}>",
        "  <!-- written by diffgait.mujoco_fin: a fin robot swimming in the x-y plane; the hull's x is its heading,",
        "       y its left, the rays hang down under it; SI units, neutrally buoyant (no gravity). -->",
        '  <compiler angle="radian" autolimits="true"/>',
        (f'  <option timestep="{_f(timestep)}" integrator="implicitfast" gravity="0 0 0" '
         f'density="{_f(density)}" viscosity="{_f(viscosity)}">'),
        '    <flag contact="disable"/>',
        "  </option>",
        '  <visual><global offwidth="1280" offheight="720"/></visual>',
        "  <worldbody>",
        '    <light pos="0 0 2" dir="0 0 -1"/>',
        ('    <geom name="floor" type="plane" size="5 5 0.01" pos="0 0 -0.5" rgba="0.85 0.9 0.95 1" '
         'contype="0" conaffinity="0"/>'),
        '    <body name="hull" pos="0 0 0">',
        '      <joint name="rootx" type="slide" axis="1 0 0"/>',
        '      <joint name="rooty" type="slide" axis="0 1 0"/>',
        '      <joint name="rootz" type="hinge" axis="0 0 1"/>',
        (f'      <geom name="hull" type="ellipsoid" size="{_vec(hull.semi)}" mass="{_f(hull.mass)}" '
         f'fluidshape="ellipsoid" fluidcoef="{_vec(hull_coef)}" rgba="0.3 0.45 0.7 1"/>'),
        f"      {inertial(hull, '0 0 0')}",
    ]
    rp = 0.5 * (r[:-1] + r[1:])
    keel = [part for part in parts if part.name == "keel"]
    if keel:  # welded to the hull (no joint), a body of its own so that its added mass is completed too
        span, chord, trailing = _keel(preset)
        centre = f"{_f(X - (trailing - chord / 2))} {_f(Y)} {_f(d / 2 + span / 2)}"
        lines += [
            f'      <body name="keel" pos="{centre}">',
            (f'        <geom name="keel" type="ellipsoid" size="{_vec(keel[0].semi)}" mass="{_f(keel[0].mass)}" '
             f'fluidshape="ellipsoid" fluidcoef="{_vec(plate_coef)}" rgba="0.3 0.45 0.7 0.8"/>'),
            f"        {inertial(keel[0], '0 0 0')}",
            "      </body>",
        ]
    for p, part in enumerate(_panels(parts)):
        xc = X - 0.5 * (x[p] + x[p + 1])  # hull x of the panel's middle (forward = the fin's -x)
        centre = f"0 0 {_f(-rp[p] / 2)}"
        lines += [
            f'      <body name="{part.name}" pos="{_f(xc)} {_f(Y)} {_f(-d / 2)}">',
            f'        <joint name="{part.name}_roll" type="hinge" axis="-1 0 0"/>',
            f'        <joint name="{part.name}_twist" type="hinge" axis="0 0 1"/>',
            (f'        <geom name="{part.name}" type="ellipsoid" pos="{centre}" size="{_vec(part.semi)}" '
             f'mass="{_f(part.mass)}" fluidshape="ellipsoid" fluidcoef="{_vec(plate_coef)}" '
             'rgba="0.85 0.55 0.3 0.8"/>'),
            f"        {inertial(part, centre)}",
            "      </body>",
        ]
    lines += ["    </body>", "  </worldbody>", "  <actuator>"]
    limit = "" if torque_limit is None else f' forcerange="{_f(-torque_limit)} {_f(torque_limit)}"'
    for k, name in enumerate(_hinges(len(_panels(parts)))):
        lines.append(f'    <position name="{name}" joint="{name}" kp="{_f(kp[k])}" kv="{_f(kv[k])}"{limit}/>')
    lines += ["  </actuator>", "</mujoco>", ""]
    return "\n".join(lines)


def _panels(parts):
    return [part for part in parts if part.name.startswith("panel")]


def _hinges(n_panels):
    return [f"panel{p + 1}_{kind}" for p in range(n_panels) for kind in ("roll", "twist")]


# ---- the model stepped --------------------------------------------------------------------------


class _Completion:
    """The added-mass terms the ``complete`` model applies each step (module doc, "Added mass"):
    at each body's centre, body frame, ``f = (m_a - M_A) A + M_A (omega x v)`` and ``t = C
    alpha + omega x ((I_A + C) omega)``, set into ``xfrc_applied`` in the world frame."""

    def __init__(self, mujoco, m, parts, dt):
        self.mujoco = mujoco
        self.ids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, p.name) for p in parts])
        self.M = np.array([p.added_mass for p in parts])
        self.ma = np.array([p.m_a for p in parts])[:, None]
        self.C = np.array([p.balance for p in parts])
        self.IC = np.array([p.added_inertia + p.balance for p in parts])
        self.dt = float(dt)
        self.roots = np.asarray(m.body_rootid)[self.ids]
        self.gain = self.ma - self.M
        self.X = np.zeros((self.ids.size, 3, 4))
        self.F = np.zeros((self.ids.size, 3, 2))
        self.prev = np.zeros((self.ids.size, 3, 2))
        self.started = False

    def __call__(self, d):
        ids = self.ids
        R = d.ximat[ids].reshape(-1, 3, 3)  # body (inertial) frame to world
        vel = d.cvel[ids]  # [angular; linear] about subtree_com of the body's root, world frame
        X = self.X  # (B, 3, 4) columns: v, omega, A, alpha (world, then body frame)
        X[:, :, 1] = vel[:, :3]
        X[:, :, 0] = vel[:, 3:] + _cross(vel[:, :3], d.xipos[ids] - d.subtree_com[self.roots])
        if self.started:
            X[:, :, 2:] = (X[:, :, :2] - self.prev) / self.dt
        self.prev[:] = X[:, :, :2]
        self.started = True
        local = np.matmul(R.transpose(0, 2, 1), X)
        v, w = local[:, :, 0], local[:, :, 1]
        F = self.F
        F[:, :, 0] = self.gain * local[:, :, 2] + self.M * _cross(w, v)
        F[:, :, 1] = self.C * local[:, :, 3] + _cross(w, self.IC * w)
        world = np.matmul(R, F)
        d.xfrc_applied[ids, :3] = world[:, :, 0]
        d.xfrc_applied[ids, 3:] = world[:, :, 1]


_I, _J = [1, 2, 0], [2, 0, 1]


def _cross(a, b):
    """Row-wise cross product of (B, 3) arrays (numpy's own is slow for a handful of rows)."""
    return a[:, _I] * b[:, _J] - a[:, _J] * b[:, _I]


class FinModel:
    """A fin robot in MuJoCo, stepped one timestep at a time (the module's model, ``mjcf``).

    ``FinModel(preset, **model)``: ``model`` are ``mjcf``'s options. ``dt`` s; ``time`` s;
    ``step(ray_targets)`` one step toward the ray angles ``(R,)`` rad (the plates' hinge targets
    from ``panel_angles``); ``pose()`` the reference point's ``(x, y, heading)`` (m, m, rad) in
    the user frame (the start at the origin swimming toward +x, +y left, heading counter-clockwise
    seen from above); ``velocity()`` ``(u, v, r)`` surge, sway (+ left) and yaw rate in the hull
    frame (m/s, m/s, rad/s). ``model``/``data``: MuJoCo's ``MjModel``/``MjData``; ``xml``: the MJCF.
    """

    def __init__(self, preset, **model):
        mujoco = mujoco_sim.check_available()
        self.mujoco = mujoco
        self.preset = preset
        self.xml = mjcf(preset, **model)
        self.model = mujoco_sim._load(mujoco, self.xml)
        self.data = mujoco.MjData(self.model)
        density = model.get("density")
        density = float(preset.water_density) if density is None else float(density)
        parts, self.positions, self.lengths, _, _ = _parts(preset, density)
        self.n_rays = self.positions.size
        complete = model.get("added_mass", "complete") == "complete"
        self._push = _Completion(mujoco, self.model, parts, self.model.opt.timestep) if complete else None
        self._bad = [getattr(mujoco.mjtWarning, f"mjWARN_BAD{w}") for w in ("QPOS", "QVEL", "QACC", "CTRL")]
        mujoco.mj_forward(self.model, self.data)
        self._steps = 0

    @property
    def dt(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def targets(self, ray_angles) -> np.ndarray:
        """The hinge targets (rad, actuator order) for the ray angles ``(R,)`` rad."""
        th = np.asarray(ray_angles, dtype=np.float64)
        if th.shape != (self.n_rays,) or not np.all(np.isfinite(th)):
            raise ValueError(f"ray targets must be {self.n_rays} finite angles (rad), got shape {th.shape}")
        roll, twist = panel_angles(th, self.positions, self.lengths)
        return np.stack([roll, twist], axis=-1).reshape(-1)

    def set_speed(self, u: float) -> None:
        """Start the hull (and fin) moving forward at ``u`` m/s along its heading."""
        h = float(self.data.qpos[2])
        self.data.qvel[0], self.data.qvel[1] = u * math.cos(h), u * math.sin(h)
        self.mujoco.mj_forward(self.model, self.data)

    def step(self, ray_targets) -> None:
        """One timestep toward the ray angles ``ray_targets`` (R,) rad."""
        self.step_hinges(self.targets(ray_targets))

    def step_hinges(self, hinge_targets) -> None:
        """One timestep toward the hinge targets (2 (R - 1),) rad, actuator order (``targets``)."""
        d = self.data
        d.ctrl[:] = hinge_targets
        if self._push is not None:
            self._push(d)
        self.mujoco.mj_step(self.model, d)
        self._steps += 1
        if self._steps % 500 == 0:
            self.check()

    def check(self) -> None:
        """A one-line ``ValueError`` if the state turned non-finite or MuJoCo flagged it unstable."""
        d = self.data
        if (any(d.warning[w].number > 0 for w in self._bad) or not np.all(np.isfinite(d.qpos))
                or not np.all(np.abs(d.qvel) < 1e6)):
            raise ValueError(f"the MuJoCo state became non-finite or unstable by t = {d.time:.4g} s; lower the "
                             "timestep or the servo gains")

    def pose(self) -> tuple[float, float, float]:
        q = self.data.qpos
        return float(q[0]), float(q[1]), float(q[2])

    def velocity(self) -> tuple[float, float, float]:
        q, qd = self.data.qpos, self.data.qvel
        c, s = math.cos(q[2]), math.sin(q[2])
        return float(c * qd[0] + s * qd[1]), float(-s * qd[0] + c * qd[1]), float(qd[2])

    def hinge_power(self) -> float:
        """W, the servos' mechanical power now, ``sum tau qdot`` over the hinges."""
        return float(np.dot(self.data.actuator_force, self.data.qvel[3:]))


# ---- a ray table played from rest ---------------------------------------------------------------


class FinPlayed(NamedTuple):
    """A ray table played from rest (``play_table``), user frame: ``times`` (S,) s, the reference
    point's ``x``, ``y`` (S,) m and ``heading`` (S,) rad, the rays' targets ``angles`` (S, R) rad."""

    times: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    angles: np.ndarray


def _table(preset, times, angles):
    times = np.asarray(times, dtype=np.float64)
    angles = np.asarray(angles, dtype=np.float64)
    from diffgait import chain

    n_cols = len(chain.preset_joint_names(preset))
    if times.ndim != 1 or times.size < 2 or angles.shape != (times.size, n_cols):
        raise ValueError(f"the table must be (T,) times and (T, {n_cols}) angles (columns "
                         f"{', '.join(chain.preset_joint_names(preset))}) with T >= 2, got {times.shape} and "
                         f"{angles.shape}")
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(angles)) and np.all(np.diff(times) > 0)):
        raise ValueError("the table's times must increase and every time and angle be finite")
    from diffgait import finbody

    return times, angles[:, finbody.ray_columns(preset)]


def play_table(preset, times, angles, *, initial_speed: float = 0.0, **model) -> FinPlayed:
    """Swim a fin robot from rest in MuJoCo, its servos following a joint table: ``times`` (T,) s
    increasing, ``angles`` (T, J) rad in ``chain.preset_joint_names`` order (the ray columns are
    played, ``finbody.ray_columns``: the manta's carrying ray its column, flapping included; the
    chain's further joints are not in this model), interpolated linearly, held at the ends, until the last time.
    ``**model``: ``mjcf``'s options. Returns ``FinPlayed`` in the user frame, sampled each step."""
    times, rays = _table(preset, times, angles)
    fm = FinModel(preset, **model)
    dt = fm.dt
    steps = int(math.ceil(float(times[-1]) / dt - 1e-9))
    check_size(preset, 1.0 / max(float(times[-1]), dt), steps * dt, dt, need_cycles=1)  # one "beat": the table
    if initial_speed:
        fm.set_speed(float(initial_speed))
    t = np.arange(steps + 1) * dt
    target = np.stack([np.interp(t, times, rays[:, j]) for j in range(rays.shape[1])], axis=-1)
    pose = np.empty((steps + 1, 3))
    for k in range(steps + 1):
        pose[k] = fm.pose()
        if k < steps:
            fm.step(target[k])
    fm.check()
    return FinPlayed(t, pose[:, 0], pose[:, 1], pose[:, 2], target)


# ---- the periodic swimming of a gait ------------------------------------------------------------


class FinMujocoResult(NamedTuple):
    """What ``simulate`` measured over its last ``average_cycles`` beats (SI; module doc).

    speed m/s (the reference point along the heading's trend, > 0 forward); heading_rate rad/s
    (> 0 counter-clockwise seen from above: left); sway m/s (mean side-slip, + left); yaw_recoil
    rad (half the peak-to-peak of the heading about its trend); power W (the servos' mean
    mechanical power); tracking_rms_deg (2P,) per hinge (panel 1 roll, panel 1 twist, ...);
    settled (the beat-mean speed settled, ``mujoco_sim._settled``); seconds, timestep s;
    cycles beats; beat_speeds (the beat-mean speeds, m/s, from the second beat); warnings.
    """

    speed: float
    heading_rate: float
    sway: float
    yaw_recoil: float
    power: float
    tracking_rms_deg: np.ndarray
    settled: bool
    seconds: float
    timestep: float
    cycles: int
    beat_speeds: tuple[float, ...]
    warnings: tuple[str, ...]


def check_size(preset, frequency, seconds=None, timestep=None, servo_hz: float = mujoco_sim.SERVO_HZ,
               need_cycles: int = 6) -> None:
    """``simulate``'s size check before any work (``mujoco_sim.check_size``'s rules: at most
    ``mujoco_sim.MAX_STEPS`` steps, and arrays that fit in memory); ``ValueError`` saying what fits."""
    frequency = mujoco_sim._check_number("frequency", frequency, "Hz")
    seconds = _default_seconds(frequency) if seconds is None else mujoco_sim._check_number("seconds", seconds, "s")
    if timestep is None:
        timestep = min(mujoco_sim.MAX_TIMESTEP, 1 / (50 * mujoco_sim._check_number("servo_hz", servo_hz, "Hz")))
    n_hinges = 2 * (len(preset.ray_positions) - 1)
    mujoco_sim._check_size(seconds, 1 / frequency, mujoco_sim._check_number("timestep", timestep, "s"), n_hinges,
                           need_cycles)


def _default_seconds(frequency):
    return max(60.0, 40 / frequency)


def gait_table(preset, params, t, angle: str = "paper"):
    """The gait's ray angles (T, R) rad at the times t (s): ``gaits.ray_angles`` (bias included)."""
    from diffgait import gaits

    return np.asarray(gaits.ray_angles(np.asarray(t, dtype=np.float64), preset.rays(), params, angle),
                      dtype=np.float64)


def simulate(preset, params, *, seconds: float | None = None, added_mass: str = "complete", angle: str = "paper",
             min_cycles: int = 3, average_cycles: int = 2, rtol: float = 0.01, atol: float = 1e-4,
             timestep: float | None = None, initial_speed: float = 0.0, strict: bool = False,
             max_tracking_error_deg: float = mujoco_sim.MAX_TRACKING_ERROR_DEG, mjcf_out=None,
             **model) -> FinMujocoResult:
    """Swim a fin robot's gait in MuJoCo to its periodic steady state (module doc).

    ``params``: ``gaits.GaitParams`` (concrete); the ray table is ``gaits.ray_angles``, ramped in
    over the first beat. ``seconds``: the most simulated time (default the longer of 60 s and 40
    beats); the run stops earlier, after the ramp and at least ``min_cycles + average_cycles``
    beats, once the beat-mean speed has settled within ``rtol |speed| + atol`` (m/s).
    ``timestep`` s, the most per step (shortened to a whole number per beat); ``initial_speed``
    m/s forward at t = 0 (a guess near the answer shortens the run); ``strict``: a servo missing
    its table by over ``max_tracking_error_deg`` RMS, or an unsettled run, is a ``ValueError``;
    ``mjcf_out``: a path the model is written to; ``**model``: ``mjcf``'s other options.
    """
    from diffgait import nonharmonic

    f = nonharmonic._concrete(params.frequency)
    if f is None:
        raise ValueError("simulate needs a concrete gait (MuJoCo runs outside JAX)")
    frequency = mujoco_sim._check_number("frequency", float(np.ravel(f)[0]), "Hz")
    seconds = _default_seconds(frequency) if seconds is None else mujoco_sim._check_number("seconds", seconds, "s")
    for label, v in (("min_cycles", min_cycles), ("average_cycles", average_cycles)):
        if isinstance(v, bool) or int(v) != v or v < 1:
            raise ValueError(f"{label} = {v} must be a whole number >= 1")
    max_err = mujoco_sim._check_number("max_tracking_error_deg", max_tracking_error_deg, "deg")
    servo_hz = mujoco_sim._check_number("servo_hz", model.get("servo_hz", mujoco_sim.SERVO_HZ), "Hz")
    if timestep is None:
        timestep = min(mujoco_sim.MAX_TIMESTEP, 1 / (50 * servo_hz))
    timestep = mujoco_sim._check_number("timestep", timestep, "s")
    average_cycles, need = int(average_cycles), 1 + int(min_cycles) + int(average_cycles)
    check_size(preset, frequency, seconds, timestep, servo_hz, need)
    period = 1 / frequency
    steps = max(math.ceil(period / timestep - 1e-9), 16)
    dt = period / steps
    max_cycles = math.floor(seconds / period + 1e-9)
    if max_cycles < need:
        raise ValueError(f"seconds = {seconds:g} s holds {max_cycles} beat(s) of {period:.4g} s; at least {need} "
                         "(the ramp, min_cycles and average_cycles) are needed")
    fm = FinModel(preset, added_mass=added_mass, timestep=dt, **model)
    if mjcf_out is not None:
        mujoco_sim._write_atomic(mjcf_out, fm.xml)
    initial_speed = float(initial_speed)
    if not math.isfinite(initial_speed):
        raise ValueError(f"initial_speed = {initial_speed} m/s must be finite")
    if initial_speed:
        fm.set_speed(initial_speed)
    n_total = max_cycles * steps
    t_beat = np.arange(steps) * dt
    beat_table = gait_table(preset, params, t_beat, angle)  # the gait is periodic: one beat's table
    ramp = mujoco_sim._ramp(t_beat, period)[:, None]
    n_h = fm.model.nu
    qpos = np.empty((n_total + 1, fm.model.nq))
    qvel = np.empty((n_total + 1, fm.model.nv))
    ctrl = np.empty((n_total + 1, n_h))
    force = np.empty((n_total + 1, n_h))
    speeds = []
    k, cycles, settled = 0, 0, False
    d = fm.data
    while cycles < max_cycles:
        table = beat_table * ramp if cycles == 0 else beat_table
        for i in range(steps):
            qpos[k], qvel[k] = d.qpos, d.qvel
            fm.step(table[i])
            ctrl[k], force[k] = d.ctrl, d.actuator_force  # the servo's force over the step just taken
            k += 1
        cycles += 1
        fm.check()
        qpos[k], qvel[k] = d.qpos, d.qvel
        if cycles >= 2:  # past the ramp
            speeds.append(_beat_numbers(qpos[k - steps:k + 1], qvel[k - steps:k + 1], dt)[0])
        if cycles >= need and mujoco_sim._settled(speeds, rtol, atol):
            settled = True
            break
    a = k - average_cycles * steps
    speed, omega, sway, recoil = _beat_numbers(qpos[a:k + 1], qvel[a:k + 1], dt)
    power = float(np.mean(np.sum(force[a:k] * qvel[a:k, 3:], axis=1)))
    # the hinge angles after each step against the targets that step was given
    err = np.degrees(qpos[a + 1:k + 1, 3:] - ctrl[a:k])
    track = np.sqrt(np.mean(err**2, axis=0))
    values = (speed, omega, sway, recoil, power)
    if not all(math.isfinite(v) for v in values):
        raise ValueError("the MuJoCo run gave a non-finite result; lower the timestep or the servo gains")
    warnings = []
    worst = int(np.argmax(track))
    if track[worst] > max_err:
        warnings.append(f"hinge {_hinges(n_h // 2)[worst]}: the servo misses its target by {track[worst]:.3g} deg "
                        f"RMS, over the {max_err:g} deg threshold")
    if not settled:
        warnings.append(f"the beat-mean speed had not settled after {cycles * period:.4g} s (seconds = {seconds:g}); "
                        f"the speed is that of the last {average_cycles} beat(s)")
    if strict and warnings:
        raise ValueError(warnings[0])
    return FinMujocoResult(speed, omega, sway, recoil, power, track, settled, cycles * period, dt, cycles,
                           tuple(speeds), tuple(warnings))


def run_trials(preset, gait_list, *, seconds: float | None = None, progress=None, **options) -> tuple:
    """Swim a fin robot once per gait, as ``simulate`` does: a rehearsal of a plan of tank trials
    (``mujoco_sim.run_trials``'s for a serial body).

    ``gait_list``: concrete ``gaits.GaitParams``, one per trial. Every run's size is checked
    (``check_size``, and that ``seconds`` holds the ramp, settling and measuring beats) before
    the first starts, so a plan with one run too long or too short runs none. Each run starts
    from rest, ramps in over one beat, settles and measures over its last ``average_cycles``
    beats, stopping once settled or at ``seconds`` (default ``simulate``'s). ``progress(i,
    result)`` is called after run ``i``, in order. ``**options``: ``simulate``'s other keywords
    (``angle``, ``strict``, ``timestep``, ``torque_limit``, ...). Returns one
    ``FinMujocoResult`` per gait, in order; a run's ``ValueError`` stops the rehearsal.
    """
    from diffgait import nonharmonic

    gait_list = list(gait_list)
    if not gait_list:
        raise ValueError("no gaits to simulate: give at least one")
    need = 1 + int(options.get("min_cycles", 3)) + int(options.get("average_cycles", 2))
    for i, params in enumerate(gait_list):
        f = nonharmonic._concrete(params.frequency)
        if f is None:
            raise ValueError("run_trials needs concrete gaits (MuJoCo runs outside JAX)")
        frequency = float(np.ravel(f)[0])
        check_size(preset, frequency, seconds, options.get("timestep"), options.get("servo_hz", mujoco_sim.SERVO_HZ),
                   need)
        if seconds is not None and math.floor(float(seconds) * frequency + 1e-9) < need:
            raise ValueError(f"run {i + 1} at {frequency:g} Hz: seconds = {float(seconds):g} s holds fewer than the "
                             f"{need} beats a run needs (the ramp, settling and measuring); give at least "
                             f"{need / frequency:.3g} s")
    out = []
    for i, params in enumerate(gait_list):
        out.append(simulate(preset, params, seconds=seconds, **options))
        if progress is not None:
            progress(i, out[-1])
    return tuple(out)


def _beat_numbers(qpos, qvel, dt):
    """(speed, heading rate, sway, yaw recoil) over samples spanning whole beats (finbody's
    definitions: the velocity along and across the heading's linear trend)."""
    psi = qpos[:, 2]
    t = np.arange(psi.size) * dt
    omega = float((psi[-1] - psi[0]) / t[-1])
    trend = psi - omega * t
    phi = np.mean(trend[:-1]) + omega * t
    vx, vy = qvel[:, 0], qvel[:, 1]
    along = vx * np.cos(phi) + vy * np.sin(phi)
    across = -vx * np.sin(phi) + vy * np.cos(phi)
    delta = trend - np.mean(trend[:-1])
    return (float(np.mean(along[:-1])), omega, float(np.mean(across[:-1])), float(np.ptp(delta[:-1]) / 2))
