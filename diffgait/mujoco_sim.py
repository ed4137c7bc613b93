"""An independent physics check: the serial robotic fish swimming in MuJoCo's fluid model.

``diffgait.multibody`` integrates its own equations for a free-swimming serial body. This
module builds the same robot (a ``multibody.SerialBody``) as a MuJoCo model, plays a joint
table (``chain.JointHarmonics`` at a frequency, exactly ``chain.harmonic_drive``) as the
targets of position servos, runs the simulation to its periodic steady state and reports
speed, turning, servo torques and how well the servos followed the table. MuJoCo is an
optional dependency (``pip install 'diffgait[mujoco]'``), imported only inside the functions
that need it.

The model (``mjcf``), every choice stated:

* Plane. The head carries three root joints, ``slide`` along world x, ``slide`` along world
  y and a ``hinge`` about z (z up, out of the swimming plane), so the robot has exactly the
  planar degrees of freedom. No gravity: the robot is taken as neutrally buoyant, so weight
  and buoyancy cancel and neither is modelled. Contacts are off (segments touch at joints).
* Frame. Body x runs from the nose toward the tail, y lateral, z = x cross y; forward
  swimming (head first) is toward the body's -x. A positive joint angle turns the child link
  counter-clockwise about +z relative to its parent; the heading rate is positive
  counter-clockwise seen from +z. These are ``chain``'s conventions.
* Segments. Segment k (the head, then each link) is a solid ellipsoid geom of semi-axes
  ``(l_k / 2, w_k / 2, h_k / 2)`` centred half a length behind its proximal joint, with
  ``fluidshape="ellipsoid"``: MuJoCo's ellipsoid fluid model (added-mass Munk terms, blunt
  and slender quadratic drag, angular drag, Kutta and Magnus lift, Stokes resistance).
  Its mass is the body's mass shared by volume, as ``SerialBody`` says (in proportion to
  ``w h l``), with the inertia of a uniform solid ellipsoid of that mass.
* Water. ``<option density="1000" viscosity="0.001">`` (kg/m^3, Pa s: fresh water near
  20 C).
* Fluid coefficients ``fluidcoef = (blunt drag, slender drag, angular drag, Kutta lift,
  Magnus lift)``. MuJoCo writes drag as ``rho C A |v| v`` with no factor 1/2, so its
  coefficient is half the textbook one. Defaults (``FLUIDCOEF``): blunt 0.5 (a cross-flow
  C_D of 1.0 on the side area, an elliptic cylinder broadside on), slender 0.02 (the
  skin friction along the axis: C_f ~ 1.33 / sqrt(Re) ~ 0.01 at Re ~ 2e4, on a wetted area
  about (w + h) / h times the side area, halved), angular 1.5, Kutta 1.0 and Magnus 1.0
  (MuJoCo's defaults). MuJoCo's own default slender coefficient, 0.25, is about 12 times
  the skin friction of a streamlined segment; it can be passed back in.
* What MuJoCo's fluid model leaves out, and what ``added_mass="complete"`` (the default) puts
  back. MuJoCo keeps only the velocity terms of the added mass (its source passes no
  accelerations): per segment, in the segment's frame, ``-omega x (M_A v)`` and the Munk
  moment, but not ``-M_A dv/dt``. Kirchhoff's force on a body in potential flow is
  ``-d/dt(M_A v) - omega x (M_A v)``, the rate of change of the fluid's impulse ``R M_A v``,
  whose mean over a period is zero; without the acceleration term the remainder has a mean
  ``<R M_A dv/dt>`` that is not zero, and on tall, narrow segments (heights over widths, as in
  fish) it outweighs the drag and lift and drives a forward wave BACKWARD (robot (a) of
  ``experiments/validate_multibody.py`` swims tail first with every gait in MuJoCo as it
  ships). ``"complete"`` restores ``-M_A dv/dt`` for the planar motion: each segment's body
  carries its lateral added mass ``m_y`` and added yaw inertia ``I_z`` in the mass matrix
  (implicit, so stable whatever ``m_y`` is), and ``simulate`` applies the rest as forces on
  the segment's centre each step, ``f_axial = (m_y - m_x) a_axial - m_x omega v_lateral`` and
  ``f_lateral = m_y omega v_axial`` (segment frame; ``a_axial`` from the last two steps, an
  explicit term whose gain ``(m_y - m_x) / (m + m_y) < 1`` keeps it stable). The added masses
  are MuJoCo's own (Tuckerman's ellipsoid coefficients, ``ellipsoid_added_mass``, equal to
  ``geom_fluid`` within 1e-5). With drag and lift off, the completed model conserves the
  momentum of robot and water (``tests/test_mujoco_sim.py``); the shipped one does not.
  What stays out either way: MuJoCo's fluid model is stateless, with no wake and no
  interaction between segments (each ellipsoid sees still water), so the reactive thrust of
  Lighthill's slender-body theory (``diffgait.hydro``'s ``reactive`` model), carried by the
  water the tail sheds, is not in it. MuJoCo's thrust is the Kutta lift on each segment
  against its drag: an independent model in the literal sense, and where it and ``multibody``
  disagree that is the first suspect. Its drag uses MuJoCo's projected area, which for an
  elongated ellipsoid reaches nearly its side area a few degrees off its axis, so a segment
  moving obliquely is resisted almost as if broadside.
* Servos. One ``<position>`` actuator per joint, force (torque) ``kp (target - q) - kv qdot``.
  The gain is stated as a bandwidth: ``kp_i = I_i (2 pi servo_hz)^2``,
  ``kv_i = 2 damping_ratio I_i (2 pi servo_hz)``, with ``I_i`` the moment of inertia about
  joint i of every segment behind it (the body straight and rigid; with
  ``added_mass="complete"`` the water's lateral added mass and added yaw inertia too, which
  the servos carry). Defaults ``servo_hz = 25`` and ``damping_ratio = 0.5``: a second-order
  servo at natural frequency f_n lags a sine at f by about ``2 zeta f / f_n`` rad, 1.1 deg at
  0.5 Hz and 2.3 deg at 1 Hz, and leaves the 5th harmonic of a 1 Hz gait 5 times below
  resonance. ``kp`` and ``kv`` may also be given (N m / rad, N m s / rad; a number or one per
  joint). ``torque_limit`` (N m) clamps the servo torque like a stall torque.
* Timestep. ``implicitfast`` integration (MuJoCo's recommendation with fluid forces and
  damping: the velocity derivatives are implicit). The servo's stiffness is explicit, so
  the step resolves its natural period: ``dt <= 1 / (50 servo_hz)`` (0.8 ms at 25 Hz,
  ``omega_n dt <= 0.13``) and at most 1 ms, shortened in ``simulate`` to a whole number of
  steps per gait period. ``tests/test_mujoco_sim.py`` checks that halving it moves the speed
  by under 1 %.

MuJoCo 3.14 or newer (``MUJOCO_MIN``; ``check_available`` refuses older). Before 3.14 the
ellipsoid model formed its projected area and lift from dimensional products of order
``size^8 speed^2``, which for segments of centimetres moving at centimetres per second fall
under MuJoCo's ``mjMINVAL`` (1e-15) and are clamped: the drag and lift of this robot come out
wrong (the fish of ``tests/test_mujoco_sim.py`` swims a third as fast under 3.13, and its
backward wave forward). 3.14 normalises them; the tests check the speed-squared scaling.

The file ``mjcf_out`` opens in MuJoCo's viewer (``python -m mujoco.viewer --mjcf=FILE``); the
joint table and the completing forces are ``simulate``'s, so there the robot holds still.

``simulate`` ramps the table in over the first period (a raised cosine on every joint's
angle, from the straight body at rest), then steps until the per-period mean speed has
settled (geometric extrapolation of the last three period means within ``rtol``), and
averages the last ``average_cycles`` periods. Forward speed is the velocity of the centre
of mass along the head's heading (averaged over one period), positive head first.
"""

from __future__ import annotations

import math
import re
from typing import NamedTuple
from xml.sax.saxutils import quoteattr

import numpy as np

__all__ = [
    "ChainModel",
    "ADDED_MASS",
    "FLUIDCOEF",
    "SERVO_HZ",
    "DAMPING_RATIO",
    "MAX_TRACKING_ERROR_DEG",
    "MAX_STEPS",
    "check_size",
    "MUJOCO_MIN",
    "MujocoResult",
    "check_available",
    "ellipsoid_added_mass",
    "mjcf",
    "servo_gains",
    "joint_targets",
    "simulate",
    "run_trials",
    "Played",
    "play_table",
]

FLUIDCOEF = (0.5, 0.02, 1.5, 1.0, 1.0)
"""MuJoCo ``fluidcoef``: blunt drag, slender drag, angular drag, Kutta lift, Magnus lift (module doc)."""
SERVO_HZ = 25.0
"""Servo natural frequency on its distal links, Hz (sets ``kp``; module doc)."""
DAMPING_RATIO = 0.5
"""Servo damping ratio on its distal links (sets ``kv``)."""
MAX_TRACKING_ERROR_DEG = 3.0
"""RMS tracking error (deg) on any joint above which ``simulate`` warns (or, ``strict``, refuses)."""
ADDED_MASS = ("complete", "mujoco")
"""``complete``: MuJoCo's fluid model with the added mass's acceleration terms put back; ``mujoco``: as it ships."""
DENSITY = 1000.0
"""Water, kg/m^3."""
VISCOSITY = 1e-3
"""Water, Pa s."""
MAX_TIMESTEP = 1e-3
MAX_STEPS = 5_000_000  # per run: minutes of MuJoCo, a few hundred MB of trace
"""The longest step, s (module doc)."""
MUJOCO_MIN = "3.14"
"""The oldest MuJoCo accepted (module doc: before it the fluid model underflows for small, slow segments)."""


class MujocoResult(NamedTuple):
    """What ``simulate`` measured over the final ``average_cycles`` periods (SI units; angles as named).

    speed: m/s, centre-of-mass velocity along the heading, positive head first.
    heading_rate: rad/s, positive counter-clockwise seen from +z.
    yaw_recoil: rad, half the peak-to-peak of the head's yaw about its one-period mean.
    lateral_recoil: m, half the peak-to-peak of the nose's sideways excursion from the centre
      of mass, across the heading.
    power: W, mean mechanical power of the servos, ``sum_i tau_i qdot_i``.
    torque_peak, torque_rms: (J,) N m, from ``data.actuator_force``.
    tracking_rms_deg, tracking_peak_deg: (J,) deg, the joint angle minus the table.
    phase_lag_deg: (J,) deg, first-harmonic phase of the table minus that of the joint
      (positive: the joint lags); 0 for a joint the table does not move.
    amplitude_ratio: (J,) first-harmonic amplitude of the joint over the table's (1 for a
      joint the table does not move).
    converged: whether the period-mean speed settled within ``rtol`` before ``seconds``.
    seconds: s simulated; timestep: s; cycles: periods simulated.
    warnings: tuple of one-line messages (tracking over the threshold, not converged).
    trace: with ``keep_trace``, the run sampled at every step (``time_s``; ``qpos``, ``qvel``
      in the joint order rootx, rooty, rootz, joints; ``com_m`` (T, 2) the robot's centre of
      mass; ``segment_com_m`` (T, N, 2); ``target_rad`` (T, J); ``actuator_force`` (T, J)).
    """

    speed: float
    heading_rate: float
    yaw_recoil: float
    lateral_recoil: float
    power: float
    torque_peak: np.ndarray
    torque_rms: np.ndarray
    tracking_rms_deg: np.ndarray
    tracking_peak_deg: np.ndarray
    phase_lag_deg: np.ndarray
    amplitude_ratio: np.ndarray
    converged: bool
    seconds: float
    timestep: float
    cycles: int
    warnings: tuple[str, ...]
    trace: dict | None = None


def check_available():
    """The ``mujoco`` module; a one-line ``ValueError`` saying how to install it when it is missing
    or older than ``MUJOCO_MIN`` (module doc)."""
    try:
        import mujoco
    except ImportError:
        raise ValueError("MuJoCo is not installed; install it with: pip install 'diffgait[mujoco]'") from None
    version = str(getattr(mujoco, "__version__", "0"))
    if _version_tuple(version) < _version_tuple(MUJOCO_MIN):
        raise ValueError(f"MuJoCo {version} is older than {MUJOCO_MIN}, whose ellipsoid fluid model is wrong for small, "
                         f"slow segments; upgrade it with: pip install 'diffgait[mujoco]'")
    return mujoco


def _version_tuple(version: str) -> tuple[int, ...]:
    """``"3.14.0rc1"`` -> ``(3, 14, 0)``: the leading digits of the first three parts."""
    out = []
    for piece in version.split(".")[:3]:
        digits = re.match(r"\d*", piece).group()
        if not digits:
            break
        out.append(int(digits))
    return tuple(out)


# ---- geometry and gains ---------------------------------------------------------------------------


def _geometry(body):
    """Concrete float64 (lengths, widths, heights, masses per segment) after validation."""
    arrays = {}
    for name in ("lengths", "widths", "heights"):
        try:
            a = np.asarray(getattr(body, name), dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"body {name} must be numbers, got {getattr(body, name)!r}") from None
        if a.ndim != 1 or a.size < 2:
            raise ValueError(f"body {name} must be a 1-D array of at least 2 segments (head and a link), "
                             f"got shape {a.shape}")
        bad = ~np.isfinite(a) | (a <= 0)
        if np.any(bad):
            k = int(np.argmax(bad))
            raise ValueError(f"body {name}[{k}] = {a[k]:g} m (segment {_segment(k)}) must be a finite number > 0")
        arrays[name] = a
    n = {a.size for a in arrays.values()}
    if len(n) != 1:
        raise ValueError("body lengths, widths and heights must have one entry per segment, got sizes "
                         + ", ".join(f"{k} {v.size}" for k, v in arrays.items()))
    mass = np.asarray(body.mass, dtype=np.float64)
    if mass.shape != () or not math.isfinite(float(mass)) or float(mass) <= 0:
        raise ValueError(f"body mass = {mass.tolist()} kg must be one finite number > 0")
    vol = arrays["widths"] * arrays["heights"] * arrays["lengths"]
    masses = float(mass) * vol / vol.sum()
    return arrays["lengths"], arrays["widths"], arrays["heights"], masses


def _segment(k: int) -> str:
    return "0, the head" if k == 0 else f"{k}, link {k}"


_GAUSS = np.polynomial.legendre.leggauss(96)


def ellipsoid_added_mass(semi_axes, density: float = DENSITY):
    """Potential-flow added mass of solid ellipsoids (Tuckerman 1925), as MuJoCo's fluid model has it.

    ``semi_axes`` (..., 3) m; returns ``(mass (..., 3) kg, inertia (..., 3) kg m^2)``: the added
    mass along and the added moment of inertia about each semi-axis, ``m_i = rho V k_i / (2 - k_i)``,
    ``I_i = rho V / 5 (r_j^2 - r_k^2)^2 (k_k - k_j) / (2 (r_j^2 - r_k^2) + (r_j^2 + r_k^2) (k_j - k_k))``
    with ``k_i = int_0^inf r_i r_j r_k / sqrt((r_i^2 + s)^3 (r_j^2 + s) (r_k^2 + s)) ds``
    (Gauss-Legendre in ``t``, ``s = c t^2 / (1 - t)^2``; MuJoCo's ``geom_fluid`` holds the same
    numbers over the density, which ``tests/test_mujoco_sim.py`` checks). Traceable: semi-axes
    that are traced (a fin hull's drag area in a calibration's Jacobian, ``finbody.preset_hull``)
    give traced JAX arrays, the same numbers.
    """
    xp = np
    try:
        r = np.asarray(semi_axes, dtype=np.float64)
    except TypeError:  # a tracer among them (JAX's conversion errors are TypeErrors)
        import jax.numpy as jnp

        xp = jnp
        r = jnp.stack([jnp.asarray(a) for a in semi_axes], axis=-1) if isinstance(semi_axes, (list, tuple)) \
            else jnp.asarray(semi_axes)
    x, w = _GAUSS
    t = 0.5 * (x + 1)
    c = xp.prod(r, axis=-1, keepdims=True) ** (2 / 3)
    lam = c[..., None] * (t / (1 - t)) ** 2  # (..., 1, Q)
    dlam = c[..., None] * 2 * t / (1 - t) ** 3 * 0.5 * w
    r2 = r[..., :, None] ** 2  # (..., 3, 1)
    prod = xp.prod(r, axis=-1)[..., None, None]
    base = xp.prod(xp.sqrt(r2 + lam), axis=-2, keepdims=True)  # sqrt of the product of the three
    kappa = xp.sum(prod / (base * (r2 + lam)) * dlam, axis=-1)  # (..., 3)
    volume = 4 / 3 * math.pi * xp.prod(r, axis=-1)[..., None]
    mass = density * volume * kappa / (2 - kappa)
    inertia = []
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        a2, b2 = r[..., j] ** 2, r[..., k] ** 2
        num = (a2 - b2) ** 2 * (kappa[..., k] - kappa[..., j])
        den = 2 * (a2 - b2) + (a2 + b2) * (kappa[..., j] - kappa[..., k])
        ok = xp.abs(a2 - b2) > 1e-12 * (a2 + b2)
        inertia.append(xp.where(ok, density * volume[..., 0] / 5 * num / xp.where(ok, den, 1.0), 0.0))
    return mass, xp.stack(inertia, axis=-1)


def _added(lengths, widths, heights, density):
    """(N, 3) added masses and (N, 3) added inertias of the segments' ellipsoids."""
    return ellipsoid_added_mass(np.stack([lengths, widths, heights], axis=-1) / 2, density)


def _distal_inertia(lengths, widths, masses, lateral=None, yaw=None):
    """(J,) kg m^2: moment of inertia about each joint of the straight body behind it, with the
    water's lateral added mass and added yaw inertia when given (the ``complete`` model)."""
    x0 = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])  # proximal end of each segment
    centre = x0 + lengths / 2
    own = masses * (lengths**2 + widths**2) / 20  # solid ellipsoid about its z axis
    point = masses.copy()
    if lateral is not None:
        own = own + yaw
        point = point + lateral
    out = []
    for i in range(1, lengths.size):
        d = centre[i:] - x0[i]
        out.append(float(np.sum(own[i:] + point[i:] * d**2)))
    return np.asarray(out)


def _per_joint(name, value, n_joints, unit):
    v = np.asarray(value, dtype=np.float64)
    if v.ndim == 0:
        v = np.full(n_joints, float(v))
    if v.shape != (n_joints,) or np.any(~np.isfinite(v)) or np.any(v < 0):
        raise ValueError(f"{name} must be a finite number >= 0 {unit}, or {n_joints} of them (one per joint), "
                         f"got {np.asarray(value).tolist()}")
    return v


def servo_gains(body, *, kp=None, kv=None, servo_hz: float = SERVO_HZ, damping_ratio: float = DAMPING_RATIO,
                added_mass: str = "complete", density: float = DENSITY):
    """Position-servo gains ``(kp (J,) N m / rad, kv (J,) N m s / rad)`` (module doc).

    Defaults from the bandwidth: ``kp_i = I_i (2 pi servo_hz)^2``, ``kv_i = 2 damping_ratio
    I_i 2 pi servo_hz`` with ``I_i`` the inertia behind joint i (with the water's lateral added
    mass and added yaw inertia for ``added_mass="complete"``, which the servos then carry); a
    given ``kp`` or ``kv`` (a number or one per joint) replaces its default.
    """
    lengths, widths, heights, masses = _geometry(body)
    _check_number("servo_hz", servo_hz, "Hz")
    damping_ratio = _check_number("damping_ratio", damping_ratio, positive=False)
    _check_added_mass(added_mass)
    if added_mass == "complete":
        am, ai = _added(lengths, widths, heights, _check_number("density", density, "kg/m^3"))
        inertia = _distal_inertia(lengths, widths, masses, am[:, 1], ai[:, 2])
    else:
        inertia = _distal_inertia(lengths, widths, masses)
    w = 2 * math.pi * float(servo_hz)
    n = inertia.size
    kp = inertia * w**2 if kp is None else _per_joint("kp", kp, n, "N m/rad")
    kv = 2 * float(damping_ratio) * inertia * w if kv is None else _per_joint("kv", kv, n, "N m s/rad")
    if np.any(kp <= 0):
        raise ValueError(f"kp must be > 0 on every joint, got {kp.tolist()} N m/rad")
    return kp, kv


def _check_added_mass(added_mass):
    if added_mass not in ADDED_MASS:
        raise ValueError(f"added_mass = {added_mass!r} is not one of {', '.join(ADDED_MASS)}")


def _check_number(name, value, unit="", *, positive=True):
    """``float(value)``; a ``ValueError`` naming it unless finite and > 0 (``positive``) or >= 0."""
    bound = "> 0" if positive else ">= 0"
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} must be a number {bound}") from None
    if not math.isfinite(v) or v < 0 or (positive and v == 0):
        raise ValueError(f"{name} = {value!r}{(' ' + unit) if unit else ''} must be a finite number {bound}")
    return v


def _joint_names(body, n_joints):
    names = getattr(body, "joint_names", None)
    if names is None:
        return [f"joint{i + 1}" for i in range(n_joints)]
    names = [str(s) for s in names]
    if len(names) != n_joints:
        raise ValueError(f"body has {n_joints} joints but {len(names)} joint names: {names}")
    if len(set(names)) != n_joints or any(not s or s.startswith("root") for s in names):
        raise ValueError(f"joint names must be distinct, non-empty and not start with 'root', got {names}")
    return names


def _f(x) -> str:
    return f"{float(x):.10g}"


def mjcf(body, *, density: float = DENSITY, viscosity: float = VISCOSITY, fluidcoef=FLUIDCOEF, kp=None, kv=None,
         servo_hz: float = SERVO_HZ, damping_ratio: float = DAMPING_RATIO, torque_limit: float | None = None,
         timestep: float | None = None, added_mass: str = "complete", name: str = "diffgait_fish") -> str:
    """An MJCF model (XML text) of ``body`` swimming in the plane (module doc for every choice).

    Args:
      body: a ``multibody.SerialBody`` (lengths, widths, heights (N,) m head first; mass kg).
      density: kg/m^3, viscosity: Pa s, of the water (``<option>``).
      fluidcoef: the five coefficients of MuJoCo's ellipsoid fluid model, on every segment.
      kp, kv, servo_hz, damping_ratio: the position servos (``servo_gains``).
      torque_limit: N m, the servos' torque range ``+-torque_limit`` (None: unlimited).
      timestep: s (default ``min(1 ms, 1 / (50 servo_hz))``).
      added_mass: ``"complete"`` (default): each segment's ``<inertial>`` carries the
        water's lateral added mass and added yaw inertia on top of the robot's share (the
        acceleration terms MuJoCo's fluid model leaves out; ``simulate`` applies the rest as
        forces, module doc); ``"mujoco"``: MuJoCo's fluid model as it ships, geom masses.

    Bodies are ``head``, ``link1`` .. ``link{N-1}``; joints ``rootx``, ``rooty``, ``rootz`` and
    the body's joint names (default ``joint1`` ..); one actuator per joint, named like it.
    """
    lengths, widths, heights, masses = _geometry(body)
    n_joints = lengths.size - 1
    joints = _joint_names(body, n_joints)
    density = _check_number("density", density, "kg/m^3")
    viscosity = _check_number("viscosity", viscosity, "Pa s", positive=False)
    coef = np.asarray(fluidcoef, dtype=np.float64)
    if coef.shape != (5,) or np.any(~np.isfinite(coef)) or np.any(coef < 0):
        raise ValueError("fluidcoef must be five finite numbers >= 0 (blunt drag, slender drag, angular drag, "
                         f"Kutta lift, Magnus lift), got {np.asarray(fluidcoef).tolist()}")
    kp, kv = servo_gains(body, kp=kp, kv=kv, servo_hz=servo_hz, damping_ratio=damping_ratio, added_mass=added_mass,
                         density=density)
    am, ai = _added(lengths, widths, heights, density)
    if timestep is None:
        timestep = min(MAX_TIMESTEP, 1 / (50 * float(servo_hz)))
    timestep = _check_number("timestep", timestep, "s")
    if torque_limit is not None:
        torque_limit = _check_number("torque_limit", torque_limit, "N m")

    def inertial(k):
        # the robot's share (a uniform solid ellipsoid) plus the water's lateral added mass and
        # added yaw inertia, one rigid body; the geom then only shapes the fluid forces
        a2, b2, c2 = (lengths[k] / 2) ** 2, (widths[k] / 2) ** 2, (heights[k] / 2) ** 2
        own = masses[k] / 5 * np.array([b2 + c2, a2 + c2, a2 + b2])
        extra = float(ai[k, 2]) * np.array([0.5, 0.5, 1.0])  # x, y parts keep the triangle inequality
        return (f'<inertial pos="{_f(lengths[k] / 2)} 0 0" mass="{_f(masses[k] + am[k, 1])}" '
                f'diaginertia="{" ".join(_f(v) for v in own + extra)}"/>')

    def mass(k):
        return "" if added_mass == "complete" else f' mass="{_f(masses[k])}"'

    def geom(k):
        return (f'<geom name="seg{k}" type="ellipsoid" pos="{_f(lengths[k] / 2)} 0 0" '
                f'size="{_f(lengths[k] / 2)} {_f(widths[k] / 2)} {_f(heights[k] / 2)}"{mass(k)} '
                f'fluidshape="ellipsoid" fluidcoef="{" ".join(_f(c) for c in coef)}" rgba="{_rgba(k, n_joints)}"/>')

    lines = [
        f"<mujoco model={quoteattr(name)}>",
        "  <!-- written by diffgait.mujoco_sim: a serial robotic fish swimming in the x-y plane; body x from the",
        "       nose toward the tail (forward swimming is toward -x), SI units, neutrally buoyant (no gravity). -->",
        '  <compiler angle="radian" autolimits="true"/>',
        (f'  <option timestep="{_f(timestep)}" integrator="implicitfast" gravity="0 0 0" '
         f'density="{_f(density)}" viscosity="{_f(viscosity)}">'),
        '    <flag contact="disable"/>',
        "  </option>",
        '  <visual><global offwidth="1280" offheight="720"/></visual>',
        "  <worldbody>",
        '    <light pos="0 0 2" dir="0 0 -1"/>',
        ('    <geom name="floor" type="plane" size="5 5 0.01" pos="0 0 -0.2" rgba="0.85 0.9 0.95 1" '
         'contype="0" conaffinity="0"/>'),
        '    <body name="head" pos="0 0 0">',
        '      <joint name="rootx" type="slide" axis="1 0 0"/>',
        '      <joint name="rooty" type="slide" axis="0 1 0"/>',
        '      <joint name="rootz" type="hinge" axis="0 0 1"/>',
        f"      {geom(0)}",
    ]
    if added_mass == "complete":
        lines.append(f"      {inertial(0)}")
    indent = "      "
    for k in range(1, lengths.size):
        lines.append(f'{indent}<body name="link{k}" pos="{_f(lengths[k - 1])} 0 0">')
        indent += "  "
        lines.append(f'{indent}<joint name={quoteattr(joints[k - 1])} type="hinge" axis="0 0 1"/>')
        lines.append(f"{indent}{geom(k)}")
        if added_mass == "complete":
            lines.append(f"{indent}{inertial(k)}")
    for k in range(lengths.size - 1, 0, -1):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines += ["    </body>", "  </worldbody>", "  <actuator>"]
    for i, j in enumerate(joints):
        limit = "" if torque_limit is None else f' forcerange="{_f(-torque_limit)} {_f(torque_limit)}"'
        lines.append(f"    <position name={quoteattr(j)} joint={quoteattr(j)} kp=\"{_f(kp[i])}\" "
                     f"kv=\"{_f(kv[i])}\"{limit}/>")
    lines += ["  </actuator>", "</mujoco>", ""]
    return "\n".join(lines)


def _rgba(k, n_joints):
    s = k / max(n_joints, 1)
    return f"{0.2 + 0.6 * s:.3f} {0.45:.3f} {0.8 - 0.5 * s:.3f} 1"


# ---- the joint table --------------------------------------------------------------------------------


def _harmonics(harmonics, n_joints):
    mean = np.asarray(harmonics.mean, dtype=np.float64)
    amp = np.asarray(harmonics.amplitude, dtype=np.float64)
    phase = np.asarray(harmonics.phase, dtype=np.float64)
    if mean.shape != (n_joints,) or amp.ndim != 2 or amp.shape[0] != n_joints or phase.shape != amp.shape:
        raise ValueError(f"the body has {n_joints} joints: the harmonics need mean ({n_joints},) and amplitude, "
                         f"phase ({n_joints}, H), got {mean.shape}, {amp.shape}, {phase.shape}")
    for label, a in (("mean", mean), ("amplitude", amp), ("phase", phase)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"the joint harmonics' {label} is not finite")
    return mean, amp, phase


def joint_targets(t, harmonics, frequency):
    """The joint table, rad, shape ``S + (J,)``: ``mean + sum_j A_j sin(2 pi j f t + phi_j)``.

    The same series as ``chain.harmonic_drive(t, harmonics, frequency)``, in numpy float64
    (long simulated times keep their phase whatever JAX's precision).
    """
    mean = np.asarray(harmonics.mean, dtype=np.float64)
    amp = np.asarray(harmonics.amplitude, dtype=np.float64)
    phase = np.asarray(harmonics.phase, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    j = np.arange(1, amp.shape[-1] + 1, dtype=np.float64)
    arg = 2 * math.pi * float(frequency) * t[..., None, None] * j + phase
    return mean + np.sum(amp * np.sin(arg), axis=-1)


def _ramp(t, duration):
    """Raised-cosine ramp from 0 to 1 over ``duration`` s."""
    s = np.clip(np.asarray(t) / duration, 0.0, 1.0)
    return 0.5 * (1 - np.cos(math.pi * s))


# ---- simulation ---------------------------------------------------------------------------------------


def _write_atomic(path, text: str) -> None:
    """The MJCF file, atomically, with the mode a plain ``open`` gives (``diffgait._io``)."""
    from diffgait._io import atomic_write_text

    atomic_write_text(path, text)


def _load(mujoco, xml):
    try:
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ValueError(f"MuJoCo cannot build this body: {first}") from None


def _first_harmonic(x, t, frequency):
    """Complex first-harmonic coefficient of each column of x over whole periods."""
    e = np.exp(-2j * math.pi * frequency * t)
    return 2 * np.mean(x * e[:, None], axis=0)


def _period_speed(com, psi, a, b, period):
    """Forward speed (m/s, head first) over samples a..b (one whole period): the centre of mass's
    displacement along the period's mean heading."""
    heading = np.mean(psi[a:b])
    disp = com[b] - com[a]
    return -(disp[0] * math.cos(heading) + disp[1] * math.sin(heading)) / period


def _settled(u, rtol, atol) -> bool:
    """Whether the sequence of period means has settled: the remaining change, extrapolated
    geometrically from the last three, is within ``rtol |u| + atol``."""
    if len(u) < 3:
        return False
    d1, d2 = u[-2] - u[-3], u[-1] - u[-2]
    r = d2 / d1 if d1 != 0 else 0.0
    remaining = abs(d2) * r / (1 - r) if 0 <= r < 0.9 else 10 * abs(d2)
    return remaining <= rtol * abs(u[-1]) + atol


def _check_size(seconds, period, timestep, n_joints, need_cycles: int = 6) -> None:
    """Refuse, before any work, a run of more than ``MAX_STEPS`` steps or whose arrays the machine
    cannot hold (``_budget.check_memory``), saying what fits. ``need_cycles``: the fewest periods a
    run plays (the ramp, ``min_cycles`` and ``average_cycles``)."""
    from diffgait import _budget

    per = max(period / timestep, 16.0)  # steps per period (float: a huge period must not overflow an int)
    total = per * max(seconds / period, 1.0)
    if per * need_cycles > MAX_STEPS:
        slowest = need_cycles / (MAX_STEPS * timestep)
        raise ValueError(f"a gait of {1 / period:g} Hz needs at least {need_cycles} periods of {period:g} s, "
                         f"{per * need_cycles:g} steps of {timestep:g} s; at most {MAX_STEPS:g} steps: give a "
                         f"frequency of at least {slowest:.2g} Hz")
    if not total <= MAX_STEPS:
        raise ValueError(f"seconds = {seconds:g} s is {total:g} steps of {period / per:g} s; at most {MAX_STEPS:g} "
                         f"steps ({MAX_STEPS / per * period:g} s at {1 / period:g} Hz): lower seconds")
    _budget.check_memory(f"seconds = {seconds:g} s", int(total) + 1, 8 * (9 + 6 * n_joints), "steps")


def check_size(frequency, seconds=None, n_joints: int = 1, timestep=None, servo_hz: float = SERVO_HZ) -> None:
    """``simulate``'s size checks, before any work: the run (``seconds``, default as ``simulate``'s,
    at ``frequency`` Hz, ``timestep`` s, default ``mjcf``'s) must fit in ``MAX_STEPS`` steps and
    in memory; ``ValueError`` saying what fits."""
    frequency = _check_number("frequency", frequency, "Hz")
    seconds = max(60.0, 40 / frequency) if seconds is None else _check_number("seconds", seconds, "s")
    if timestep is None:
        timestep = min(MAX_TIMESTEP, 1 / (50 * _check_number("servo_hz", servo_hz, "Hz")))
    _check_size(seconds, 1 / frequency, _check_number("timestep", timestep, "s"), int(n_joints))


def simulate(body, harmonics, frequency, *, seconds: float | None = None, min_cycles: int = 3, average_cycles: int = 2,
             rtol: float = 0.01, atol: float = 1e-4, strict: bool = False,
             max_tracking_error_deg: float = MAX_TRACKING_ERROR_DEG, mjcf_out=None, timestep: float | None = None,
             initial_speed: float = 0.0, keep_trace: bool = False, **model) -> MujocoResult:
    """Swim ``body`` in MuJoCo with its joints playing the table; the periodic steady state.

    Args:
      body: a ``multibody.SerialBody``.
      harmonics: ``chain.JointHarmonics`` of the J = N - 1 joints (mean (J,), amplitude and
        phase (J, H), rad); the table is ``joint_targets`` (= ``chain.harmonic_drive``).
      frequency: Hz, of the table's first harmonic.
      seconds: the most simulated time, s (default the longer of 60 s and 40 periods). The
        run stops earlier, after the one-period ramp and
        at least ``min_cycles + average_cycles`` periods, once the period-mean speed has
        settled (the change still to come, extrapolated geometrically from the last three
        period means, within ``rtol |speed| + atol``, atol in m/s).
      average_cycles: periods the results average over (the last ones).
      strict: a tracking error over ``max_tracking_error_deg`` (RMS, deg, on any joint) or an
        unsettled run is a ``ValueError`` instead of an entry in ``warnings``.
      mjcf_out: a path: the model is written there (atomically) for MuJoCo's viewer.
      timestep: s, the most per step (default ``mjcf``'s); shortened to a whole number of
        steps per period.
      initial_speed: m/s, head first: the robot's velocity at t = 0 (a guess near the answer
        shortens the run; the settled speed does not depend on it).
      keep_trace: return the sampled run in ``MujocoResult.trace``.
      **model: the rest of ``mjcf``'s options (density, viscosity, fluidcoef, kp, kv,
        servo_hz, damping_ratio, torque_limit).

    Returns:
      ``MujocoResult``. A state that turns non-finite, or that MuJoCo flags as unstable, is a
      one-line ``ValueError``: no NaN speed comes back.
    """
    mujoco = check_available()
    frequency = _check_number("frequency", frequency, "Hz")
    seconds = max(60.0, 40 / frequency) if seconds is None else _check_number("seconds", seconds, "s")
    for label, v in (("min_cycles", min_cycles), ("average_cycles", average_cycles)):
        if int(v) != v or v < 1:
            raise ValueError(f"{label} = {v} must be a whole number >= 1")
    max_err = _check_number("max_tracking_error_deg", max_tracking_error_deg, "deg")
    lengths, widths, heights, _ = _geometry(body)
    n_joints = lengths.size - 1
    mean, amp, phase = _harmonics(harmonics, n_joints)
    table_h = _Table(mean, amp, phase)
    period = 1 / frequency
    if timestep is None:
        timestep = min(MAX_TIMESTEP, 1 / (50 * _check_number("servo_hz", model.get("servo_hz", SERVO_HZ), "Hz")))
    timestep = _check_number("timestep", timestep, "s")
    _check_size(seconds, period, timestep, n_joints, 1 + int(min_cycles) + int(average_cycles))
    steps = max(math.ceil(period / timestep - 1e-9), 16)
    dt = period / steps
    max_cycles = math.floor(seconds / period + 1e-9)
    average_cycles = int(average_cycles)
    need = 1 + int(min_cycles) + average_cycles
    if max_cycles < need:
        raise ValueError(f"seconds = {seconds:g} s holds {max_cycles} period(s) of {period:.4g} s; at least {need} "
                         "(the ramp, min_cycles and average_cycles) are needed")
    xml = mjcf(body, timestep=dt, **model)
    m = _load(mujoco, xml)
    if mjcf_out is not None:
        _write_atomic(mjcf_out, xml)
    d = mujoco.MjData(m)
    initial_speed = float(initial_speed)
    if not math.isfinite(initial_speed):
        raise ValueError(f"initial_speed = {initial_speed} m/s must be finite")
    d.qvel[0] = -initial_speed  # forward is the body's -x, which starts along the world's x
    seg = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "head")]
    seg += [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"link{i}") for i in range(1, n_joints + 1)]
    share = _geometry(body)[3] / float(body.mass)  # the robot's centre of mass, without the water's
    complete = model.get("added_mass", "complete") == "complete"
    am = _added(lengths, widths, heights, float(model.get("density", DENSITY)))[0] if complete else None

    n_total = max_cycles * steps
    t_all = np.arange(n_total + 1) * dt
    target = joint_targets(t_all, table_h, frequency) * _ramp(t_all, period)[:, None]
    qpos = np.empty((n_total + 1, m.nq))
    qvel = np.empty((n_total + 1, m.nv))
    xipos = np.empty((n_total + 1, len(seg), 2))
    force = np.empty((n_total + 1, m.nu))
    bad = [getattr(mujoco.mjtWarning, f"mjWARN_BAD{w}") for w in ("QPOS", "QVEL", "QACC", "CTRL")]
    push = _AddedMassForces(lengths, am, seg, dt) if complete else None
    speeds = []
    k = 0
    cycles = 0
    converged = False
    while cycles < max_cycles:
        for _ in range(steps):
            d.ctrl[:] = target[k]
            qpos[k] = d.qpos
            qvel[k] = d.qvel
            if push is not None:
                push(qpos[k], qvel[k], d.xfrc_applied)
            mujoco.mj_step(m, d)
            # mj_step computed positions and the servo forces at the state it started from
            xipos[k] = d.xipos[seg, :2]
            force[k] = d.actuator_force
            k += 1
        cycles += 1
        if (any(d.warning[w].number > 0 for w in bad) or not np.all(np.isfinite(d.qpos))
                or not np.all(np.abs(d.qvel) < 1e6)):
            raise ValueError(f"the MuJoCo state became non-finite or unstable by t = {cycles * period:.4g} s; "
                             "lower the timestep or the servo gains, or check the body's sizes and mass")
        d.ctrl[:] = target[k]
        mujoco.mj_forward(m, d)  # the state at the period's end, for the period's displacement
        qpos[k], qvel[k], xipos[k], force[k] = d.qpos, d.qvel, d.xipos[seg, :2], d.actuator_force
        if cycles >= 2:  # past the ramp
            com = share @ xipos[k - steps:k + 1]
            speeds.append(_period_speed(com, qpos[k - steps:k + 1, 2], 0, steps, period))
        if cycles >= need and _settled(speeds, rtol, atol):
            converged = True
            break
    com = np.einsum("s,ksx->kx", share, xipos[:k + 1])
    result = _summarise(n_joints, frequency, qpos, qvel, com, force, target, k, steps, dt, cycles, converged,
                        average_cycles, strict, max_err, seconds)
    if keep_trace:
        result = result._replace(trace={"time_s": t_all[:k + 1], "qpos": qpos[:k + 1], "qvel": qvel[:k + 1],
                                        "com_m": com, "segment_com_m": xipos[:k + 1], "target_rad": target[:k + 1],
                                        "actuator_force": force[:k + 1]})
    return result


class Played(NamedTuple):
    """A joint table played from rest (``play_table``): ``times`` (S,) s at every step's start,
    the robot's centre of mass ``com`` (S, 2) m and the head's ``heading`` (S,) rad (the
    ``rootz`` hinge: the body's +x axis from the world's, the body swimming toward its -x), in
    MuJoCo's world frame, and the ``joints``' angles (S, J) rad."""

    times: np.ndarray
    com: np.ndarray
    heading: np.ndarray
    joints: np.ndarray


class ChainModel:
    """A serial body in MuJoCo, stepped one timestep at a time (the module's model, ``mjcf``, with
    the completed added-mass forces unless ``added_mass="mujoco"``): ``play_table`` and
    ``diffgait.follow``'s MuJoCo engine share it.

    ``ChainModel(body, timestep, **model)``: ``model`` are ``mjcf``'s options. ``dt`` s;
    ``step(targets)`` one step with the joints' servo targets ``(J,)`` rad; ``com()`` the centre
    of mass ``(x, y)`` m and ``heading()`` the head's yaw (rad), both in MuJoCo's world (the body
    starts at the origin with its head toward +x, swimming toward -x); ``joints()`` the joint
    angles (J,) rad; ``check()`` a one-line ``ValueError`` for a state gone non-finite or flagged
    unstable. ``model``/``data``: MuJoCo's ``MjModel``/``MjData``; ``xml``: the MJCF."""

    def __init__(self, body, timestep: float, **model):
        mujoco = check_available()
        self.mujoco = mujoco
        lengths, widths, heights, masses = _geometry(body)
        self.n_joints = lengths.size - 1
        self.xml = mjcf(body, timestep=timestep, **model)
        self.model = _load(mujoco, self.xml)
        self.data = mujoco.MjData(self.model)
        self.segments = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "head")]
        self.segments += [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f"link{i}")
                          for i in range(1, self.n_joints + 1)]
        self.share = masses / float(body.mass)
        complete = model.get("added_mass", "complete") == "complete"
        am = _added(lengths, widths, heights, float(model.get("density", DENSITY)))[0] if complete else None
        self._push = _AddedMassForces(lengths, am, self.segments, timestep) if complete else None
        self._bad = [getattr(mujoco.mjtWarning, f"mjWARN_BAD{w}") for w in ("QPOS", "QVEL", "QACC", "CTRL")]
        self._steps = 0
        mujoco.mj_forward(self.model, self.data)

    @property
    def dt(self) -> float:
        return float(self.model.opt.timestep)

    def com(self) -> np.ndarray:
        return self.share @ self.data.xipos[self.segments, :2]

    def heading(self) -> float:
        return float(self.data.qpos[2])

    def joints(self) -> np.ndarray:
        return np.array(self.data.qpos[3:3 + self.n_joints])

    def step(self, targets) -> None:
        """One timestep with the servo targets ``targets`` (J,) rad."""
        d = self.data
        d.ctrl[:] = targets
        if self._push is not None:
            self._push(d.qpos.copy(), d.qvel.copy(), d.xfrc_applied)
        self.mujoco.mj_step(self.model, d)
        self._steps += 1
        if self._steps % 1000 == 0:
            self.check()

    def check(self) -> None:
        d = self.data
        if any(d.warning[w].number > 0 for w in self._bad) or not np.all(np.isfinite(d.qpos)):
            raise ValueError(f"the MuJoCo state became non-finite or unstable by t = {d.time:.4g} s; lower the "
                             "timestep or the servo gains, or check the body's sizes and mass")


def play_table(body, times, angles, *, timestep: float | None = None, **model) -> Played:
    """Swim ``body`` from rest in MuJoCo, its position servos following a joint table (a
    schedule's servo table: ``times`` (T,) s from 0, evenly spaced, ``angles`` (T, J) rad,
    linearly interpolated between the samples, held at the last) until its last time.

    ``timestep``: s, the most per step (default ``simulate``'s); ``**model``: ``mjcf``'s
    options (density, viscosity, fluidcoef, kp, kv, servo_hz, damping_ratio, torque_limit,
    added_mass). A state that turns non-finite is a one-line ``ValueError``."""
    check_available()
    times = np.asarray(times, dtype=float)
    angles = np.asarray(angles, dtype=float)
    lengths = _geometry(body)[0]
    n_joints = lengths.size - 1
    if times.ndim != 1 or times.size < 2 or angles.shape != (times.size, n_joints):
        raise ValueError(f"the table must be (T,) times and (T, {n_joints}) angles with T >= 2, got "
                         f"{times.shape} and {angles.shape}")
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(angles)) and np.all(np.diff(times) > 0)):
        raise ValueError("the table's times must increase and every time and angle be finite")
    if timestep is None:
        timestep = min(MAX_TIMESTEP, 1 / (50 * _check_number("servo_hz", model.get("servo_hz", SERVO_HZ), "Hz")))
    dt = _check_number("timestep", timestep, "s")
    steps = int(math.ceil(float(times[-1]) / dt - 1e-9))
    if steps > MAX_STEPS:
        raise ValueError(f"{float(times[-1]):g} s at {dt:g} s steps is {steps:,} steps; at most {MAX_STEPS:,} fit: "
                         "shorten the plan")
    chain = ChainModel(body, dt, **model)
    t_all = np.arange(steps + 1) * dt
    target = np.stack([np.interp(t_all, times, angles[:, j]) for j in range(n_joints)], axis=-1)
    com = np.empty((steps + 1, 2))
    heading = np.empty(steps + 1)
    joints = np.empty((steps + 1, n_joints))
    for k in range(steps + 1):
        com[k] = chain.com()
        heading[k] = chain.heading()
        joints[k] = chain.joints()
        if k == steps:
            break
        chain.step(target[k])
    if not (np.all(np.isfinite(com)) and np.all(np.isfinite(heading))):
        raise ValueError("the MuJoCo state became non-finite; lower the timestep or the servo gains")
    return Played(t_all, com, heading, joints)


def _run_one(job):
    """One run of ``run_trials`` in a worker process: (result or None, the error's line or None)."""
    body, harmonics, frequency, seconds, keep_going, options = job
    try:
        return simulate(body, harmonics, frequency, seconds=seconds, **options), None
    except ValueError as e:
        if not keep_going:
            raise
        return None, str(e)


def _portable(harmonics):
    """A ``chain.JointHarmonics`` of numpy arrays (a worker process needs no JAX to read it)."""
    return type(harmonics)(*(np.asarray(x) for x in harmonics))


def run_trials(body, runs, *, seconds: float | None = None, progress=None, workers: int = 1, keep_going: bool = False,
               **options) -> tuple[MujocoResult | None, ...]:
    """Swim ``body`` once per run, as ``simulate`` does: a rehearsal of a plan of tank trials.

    ``runs``: a sequence of ``(harmonics, frequency)`` (``chain.JointHarmonics``, Hz), one per
    trial. Every run's size is checked (``check_size``) before the first starts, so a plan with
    one run too long for the machine runs none. Each run starts from rest, ramps in over one
    period, settles and measures over its last ``average_cycles`` periods, stopping once settled
    or at ``seconds`` (default ``simulate``'s). ``progress(i, result)`` is called after run ``i``
    (in order). ``workers``: processes to run them in (each run is independent and MuJoCo's
    stepping is single-threaded; started with ``spawn``, so no JAX state is forked).
    ``keep_going``: a run that fails (``simulate``'s ``ValueError``: an unstable state, or
    ``strict``) gives None and ``progress(i, message)`` instead of stopping the rehearsal.
    ``**options``: ``simulate``'s other keywords (``strict``, ``timestep``, ``torque_limit``, ...).
    Returns one ``MujocoResult`` (or None) per run, in order.
    """
    runs = list(runs)
    if not runs:
        raise ValueError("no runs to simulate: give at least one (harmonics, frequency)")
    if isinstance(workers, bool) or int(workers) != workers or workers < 1:
        raise ValueError(f"workers = {workers} must be a whole number >= 1")
    n_joints = _geometry(body)[0].size - 1
    need = 1 + int(options.get("min_cycles", 3)) + int(options.get("average_cycles", 2))
    for i, (harmonics, frequency) in enumerate(runs):
        check_size(frequency, seconds, n_joints, options.get("timestep"), options.get("servo_hz", SERVO_HZ))
        if seconds is not None and math.floor(float(seconds) * float(frequency) + 1e-9) < need:
            raise ValueError(f"run {i + 1} at {float(frequency):g} Hz: seconds = {float(seconds):g} s holds fewer than "
                             f"the {need} periods a run needs (the ramp, settling and measuring); give at least "
                             f"{need / float(frequency):.3g} s")
    jobs = [(body, _portable(h), float(f), seconds, bool(keep_going), options) for h, f in runs]
    out = []

    def take(i, answer):
        result, error = answer
        out.append(result)
        if progress is not None:
            progress(i, result if error is None else error)

    if int(workers) == 1 or len(jobs) == 1:
        for i, job in enumerate(jobs):
            take(i, _run_one(job))
        return tuple(out)
    import concurrent.futures
    import multiprocessing

    with concurrent.futures.ProcessPoolExecutor(min(int(workers), len(jobs)),
                                                mp_context=multiprocessing.get_context("spawn")) as pool:
        for i, answer in enumerate(pool.map(_run_one, jobs)):
            take(i, answer)
    return tuple(out)


def _segment_velocities(qpos, qvel, lengths):
    """Planar kinematics of the segments' centres from the generalised state (module's joints).

    Returns ``(e (N, 2), n (N, 2), omega (N,), v (N, 2))``: each segment's axis (nose to tail)
    and its normal in the world, its angular velocity (rad/s) and its centre's velocity (m/s).
    """
    phi = qpos[2] + np.concatenate([[0.0], np.cumsum(qpos[3:])])
    om = qvel[2] + np.concatenate([[0.0], np.cumsum(qvel[3:])])
    e = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    n = np.stack([-e[:, 1], e[:, 0]], axis=1)
    swing = (lengths * om)[:, None] * n  # velocity of each segment's far end relative to its near end
    near = qvel[:2] + np.concatenate([np.zeros((1, 2)), np.cumsum(swing, axis=0)[:-1]])
    return e, n, om, near + 0.5 * swing


class _AddedMassForces:
    """The added-mass terms MuJoCo's fluid model leaves out, as forces on the segments (module doc).

    Called before each step with the state: sets ``xfrc_applied`` (world frame, at each
    segment's centre) to ``f_axial = (m_y - m_x) a_axial - m_x omega v_lateral`` and
    ``f_lateral = m_y omega v_axial`` in the segment's frame, with ``a_axial`` the axial
    acceleration of its centre from the last two steps. Plain floats: a handful of segments
    per step costs less in Python than in small numpy arrays.
    """

    def __init__(self, lengths, added, seg, dt):
        self.lengths = [float(v) for v in lengths]
        self.mx = [float(v) for v in added[:, 0]]
        self.my = [float(v) for v in added[:, 1]]
        self.seg = list(seg)
        self.dt = float(dt)
        self.v_prev = [(0.0, 0.0)] * len(self.lengths)

    def __call__(self, qpos, qvel, xfrc):
        q, qd = qpos.tolist(), qvel.tolist()
        phi, om = q[2], qd[2]
        nx, ny = qd[0], qd[1]  # velocity of the segment's near end (the nose first)
        for k, length in enumerate(self.lengths):
            if k:
                phi += q[2 + k]
                om += qd[2 + k]
            c, s = math.cos(phi), math.sin(phi)
            half = 0.5 * length * om
            vx, vy = nx - half * s, ny + half * c
            px, py = self.v_prev[k]
            self.v_prev[k] = (vx, vy)
            axial = ((vx - px) * c + (vy - py) * s) / self.dt
            v_ax, v_lat = vx * c + vy * s, -vx * s + vy * c
            fa = (self.my[k] - self.mx[k]) * axial - self.mx[k] * om * v_lat
            fl = self.my[k] * om * v_ax
            b = self.seg[k]
            xfrc[b, 0] = fa * c - fl * s
            xfrc[b, 1] = fa * s + fl * c
            nx, ny = nx - 2 * half * s, ny + 2 * half * c


class _Table(NamedTuple):
    mean: np.ndarray
    amplitude: np.ndarray
    phase: np.ndarray


def _summarise(n_joints, frequency, qpos, qvel, com, force, target, k, steps, dt, cycles, converged, average_cycles,
               strict, max_err, seconds) -> MujocoResult:
    period = steps * dt
    a, b = k - average_cycles * steps, k  # whole periods [a, b); b is the end state
    speed = float(np.mean([_period_speed(com, qpos[:, 2], a + c * steps, a + (c + 1) * steps, period)
                           for c in range(average_cycles)]))
    psi = qpos[:, 2]
    heading_rate = float((psi[b] - psi[a]) / (average_cycles * period))
    t = np.arange(a, b) * dt
    trend = psi[a] + heading_rate * (t - t[0])
    mean_psi = np.repeat([np.mean(psi[a + c * steps:a + (c + 1) * steps]) for c in range(average_cycles)], steps)
    yaw = psi[a:b] - trend
    yaw_recoil = float(np.ptp(yaw) / 2)
    rel = qpos[a:b, :2] - com[a:b]
    across = -rel[:, 0] * np.sin(mean_psi) + rel[:, 1] * np.cos(mean_psi)
    lateral_recoil = float(np.ptp(across) / 2)
    q = qpos[a:b, 3:]
    qd = qvel[a:b, 3:]
    tau = force[a:b]
    power = float(np.mean(np.sum(tau * qd, axis=1)))
    err = np.degrees(q - target[a:b])
    track_rms = np.sqrt(np.mean(err**2, axis=0))
    track_peak = np.max(np.abs(err), axis=0)
    c_q = _first_harmonic(q, t, frequency)
    c_t = _first_harmonic(target[a:b], t, frequency)
    moving = np.abs(c_t) > 1e-9
    safe = np.where(moving, c_t, 1.0)
    lag = np.where(moving, np.degrees(np.angle(safe / np.where(moving, c_q, 1.0))), 0.0)
    ratio = np.where(moving, np.abs(c_q) / np.abs(safe), 1.0)
    values = [speed, heading_rate, yaw_recoil, lateral_recoil, power]
    if not all(math.isfinite(v) for v in values) or not np.all(np.isfinite(force[a:b])):
        raise ValueError("the MuJoCo run gave a non-finite result; lower the timestep or the servo gains")
    warnings = []
    over = track_rms > max_err
    for i in np.flatnonzero(over):
        warnings.append(f"joint {i + 1}: the servo misses the table by {track_rms[i]:.3g} deg RMS "
                        f"({track_peak[i]:.3g} deg peak, lag {lag[i]:.3g} deg), over the {max_err:g} deg threshold")
    if not converged:
        warnings.append(f"the period-mean speed had not settled after {cycles * period:.4g} s (seconds = "
                        f"{seconds:g}); the speed is that of the last {average_cycles} period(s)")
    if strict and warnings:
        raise ValueError(warnings[0])
    return MujocoResult(speed, heading_rate, yaw_recoil, lateral_recoil, power,
                        np.max(np.abs(tau), axis=0), np.sqrt(np.mean(tau**2, axis=0)), track_rms, track_peak, lag,
                        ratio, converged, cycles * period, dt, cycles, tuple(warnings))
