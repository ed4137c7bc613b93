"""A planar free-swimming serial body: head plus links, prescribed joint motion, fluid forces.

The robot is a chain of N rigid segments (the head, then N - 1 links) in the horizontal plane.
The N - 1 relative joint angles are PRESCRIBED by the gait (``chain.JointHarmonics``: angles,
rates and accelerations are analytic from the sine series, ``chain.harmonic_drive``); the
head's position and heading are FREE, so the body recoils (surge, sway, yaw) and swims. The
water acts through strip-theory added mass, quadratic drag and Lighthill's flux term where the
flow leaves the body. ``swim`` returns the steady swimming over one period (speed, turning
rate, recoil, joint torques, power, efficiency, cost of transport, Strouhal number, slip);
``trajectory`` gives the body's points over time for animations; ``towed`` the mean loads on a
body towed head first with no recoil; ``fluid_loads`` the loads for a given motion.

Frame and signs. The body's x axis runs from the nose toward the tail (diffgait's convention),
y lateral, z = x cross y. ``heading`` theta is the angle of the head's nose-to-tail axis from
the world's +x axis, so the body swims head first toward ``heading + pi`` (the body's -x).
A positive relative joint angle turns a link counter-clockwise about +z relative to its
parent; a positive heading rate is counter-clockwise seen from +z. A positive mean bend puts
the tail on the body's +y side, which is the fish's right-hand side when it swims toward -x,
and the body turns toward it: clockwise, heading rate < 0 (like a rudder; tested).

Kinematics. Segment i (i = 0 the head) has length l_i, lateral width w_i and dorso-ventral
height h_i; its absolute angle is ``psi_i = theta + q_1 + ... + q_i`` (q_k the joint angle
between segments k - 1 and k), ``tau_i = (cos psi_i, sin psi_i)``, ``n_i = z x tau_i``. From
the nose P_0: ``P_{i+1} = P_i + l_i tau_i`` (P_N the tail tip), centre ``c_i = P_i + l_i tau_i / 2``,

    dc_i/dt = dP_0/dt + sum_{k<i} l_k dpsi_k/dt n_k + (l_i / 2) dpsi_i/dt n_i,
    d2c_i/dt2 = d2P_0/dt2 + d2theta/dt2 z x (c_i - P_0) + b_i,

with b_i the joint accelerations' and the centripetal terms (``_kinematics``). The mass is
shared by volume, ``m_i = m V_i / sum V``, ``V_i = pi w_i h_i l_i / 4`` (an elliptic
cylinder), ``I_i = m_i (l_i^2 / 12 + w_i^2 / 16)`` about its centre and z.

Fluid loads on a segment (``_loads``, ``fluid_loads``). Along the segment, s in [-l/2, l/2]
from its centre, the section moves relative to still water with the axial velocity
``u = dc/dt . tau`` (the same all along a rigid segment) and the normal velocity
``w(s) = v + omega s``, ``v = dc/dt . n``, omega = dpsi/dt.

(F1) Added mass, strip theory. Per unit length, the 2-D added mass of an elliptic section of
depth h moving across the axis (in the plane) is ``m' = C_a rho pi h^2 / 4`` (potential flow,
exact for an ellipse: rho pi b^2 with b = h / 2 the semi-axis across the motion; Newman 1977,
Marine Hydrodynamics, sec. 4.13). The segment's added-mass tensor in its own frame is
``diag(m_u, m_v)`` with ``m_v = m' l`` and ``m_u = C_x rho V`` (motion along the axis:
slender-body theory neglects it, O((h / l)^2), as Lighthill 1971 and Porez, Boyer and
Ijspeert 2014 do; default C_x = 0), and its added moment of inertia about z is the strip
integral ``I_a = int m' s^2 ds = m_v l^2 / 12`` (rotation: each strip moves sideways at
omega s; the section adds nothing of its own about z). Kirchhoff's equations for this body give

    F = -d/dt (m_u u tau + m_v v n) = -A d2c/dt2 - omega (m_u - m_v) (v tau + u n),
    M = -I_a domega/dt - (m_v - m_u) u v                     (about the centre; Munk's moment)

with ``A = m_u tau tau^T + m_v n n^T``. This is Lighthill's (1971) reactive force
``-d/dt int m' w n ds`` over the segment's material strips, plus the moment of his fluid
angular momentum ``int r x m' w n ds``, whose rate has the extra term ``int dr/dt x m' w n ds
= int m' u w ds``: for a rigid segment ``m' l u v``, Munk's moment.

(F2) Resistive drag, quadratic (the resistive theory of Taylor 1952, Proc R Soc A 214:158; the
form of Kelasidi et al. 2016 for swimming snake robots and of McMillen and Holmes 2006 for
the lamprey): normal ``dF = -(1/2) rho C_n h |w| w n ds`` on the side area h ds, integrated
exactly over the segment although w may change sign inside it (``_normal_drag``: Simpson's
rule on each side of the zero is exact), which gives a force and a moment; tangential
``F = -(1/2) rho C_t P l |u| u tau`` on the wetted area P l, P the section's perimeter
(Ramanujan's formula).

(F3) Flux where the flow leaves the body (Lighthill 1971, large-amplitude elongated-body
theory, eq. for the reactive force; Boyer's reconstructed models and Porez et al. 2014 apply
it at the tail): at an end with outward tangent e (tau at the tail tip, -tau at the nose),
velocity V_e, ``u_e = V_e . e``, ``w_e = V_e . n`` and virtual mass ``m_e = m'`` of the end
segment,

    F_e = gamma m_e w_e (u_e n - w_e e / 2),      gamma = (1 + tanh(-u_e / u_g)) / 2.

The lateral momentum ``m_e w_e n`` of the fluid carried past the edge leaves the body's
region at the rate ``-u_e`` and the pressure of the cross-flow adds ``-m_e w_e^2 e / 2``
(Lighthill's thrust term). It applies where the fluid leaves (``u_e < 0``: gamma ~ 1) and not
where undisturbed water arrives (gamma ~ 0); u_g = ``Fluid.edge_gate`` keeps the switch
smooth (the results change by less than 1e-5 between 0.005 and 0.02 m/s). Lighthill applies
the term at the tail only, which presumes the body moves head first; the gate generalises
that, and decides it from the motion: in small-amplitude terms the tail's u is
``-U + h_t h_x``, below 0 for a forward wave even at rest, while a backward wave makes the flow
leave at the nose, so a backward wave swims backward (``hydro`` makes the same choice: the
trailing edge is the end the wave travels toward). Small amplitude check: with
``u = -U``, ``w = h_t + U h_x`` at the tail, the mean surge force of F3 is Lighthill's
``(m / 2) [<h_t^2> - U^2 <h_x^2>]`` (F1 is a time derivative and averages to zero); the tests
compare it with ``towed`` (relative error O(amplitude^2): 3e-3 at 0.1 rad of joint motion).

Coefficients (``Fluid``; every value chosen before any result was looked at):

* ``density`` 1000 kg/m^3: fresh water.
* ``added_mass`` C_a = 1: exact for an ellipse in 2-D potential flow (above); also sets m_e.
* ``axial_added_mass`` C_x = 0 (fraction of the segment's displaced mass): slender-body theory.
* ``normal_drag`` C_n = 1.2 on h dl: a circular cylinder in cross-flow at subcritical Reynolds
  numbers, 10^3 to 2 10^5 (Hoerner 1965, Fluid-Dynamic Drag, ch. 3); the sections of a robot
  fish are near-circular and ``|w| h / nu`` is 10^3 to 10^4.
* ``tangential_drag`` C_t = 0.01 on P dl: flat-plate friction at the body's Reynolds number
  ``U L / nu ~ 10^5`` is 0.004 (laminar, 1.328 Re^-1/2) to 0.007 (turbulent, 0.074 Re^-1/5);
  undulation thins the boundary layer and raises it by a factor of about 1.5 to 3 (Ehrenstein
  and Eloy 2013, J Fluid Mech 718:321). Held constant (no Reynolds-number dependence).
* ``edge_flux`` 1: Lighthill's term as derived (0 switches F3 off).
* ``edge_gate`` u_g = 0.01 m/s: numerical smoothing of the switch in F3, far below swimming speeds.

Equations of motion (Newton-Euler with prescribed shape; Porez et al. 2014 write the same for a
serial fish robot with a recursive algorithm, McMillen and Holmes 2006 for a continuous
body). Each segment obeys ``m_i d2c_i/dt2 = F_i + joint forces`` and ``I_i d2psi_i/dt2 = M_i
+ joint moments``; in the sum over segments of the forces, and of the moments about the nose,
the joint forces and torques cancel. Moving the added-mass terms of F1 to the left (so the
accelerations appear only there and nothing is solved iteratively) and writing F^v, M^v for
the velocity-dependent rest (gyroscopic part of F1, F2):

    sum_i M_i d2c_i/dt2                                   = sum_i F^v_i + F_nose + F_tail
    sum_i [r_i x M_i d2c_i/dt2 + I'_i d2psi_i/dt2]        = sum_i [r_i x F^v_i + M^v_i] + (P_N - P_0) x F_tail

with ``M_i = m_i 1 + A_i``, ``I'_i = I_i + I_a,i``, ``r_i = c_i - P_0``. With the accelerations
above this is a 3x3 symmetric positive-definite system ``M(q) (d2P_0/dt2, d2theta/dt2) =
rhs(q, dq/dt, d2q/dt2, dP_0/dt, dtheta/dt)``. The joint torques follow by inverse dynamics:
the moment about joint k of what the distal part (segments k .. N-1) needs,

    tau_k = sum_{i>=k} [(c_i - P_k) x (M_i d2c_i/dt2 - F^v_i) + I'_i d2psi_i/dt2 - M^v_i] - (P_N - P_k) x F_tail,   (T)

the torque the actuator at joint k applies to link k, counter-clockwise positive; the
mechanical power is ``sum_k tau_k dq_k/dt``. With the fluid off the total momentum is
conserved (the centre of mass stays put), and the torques of (T) match a numpy Newton-Euler
balance fed with finite-difference kinematics (both tested).

Integration (``_rhs``, ``_integrate``). In the head's frame, every shape-dependent quantity (the
segments' directions and centres, the mass matrix and its inverse, the shape's inertial
terms, which are quadratic in the heading rate w) depends only on time, so it is tabulated
once per gait at the Runge-Kutta stage times; the right-hand side is then the loads plus a
3x3 product. The state is (nose x, y, heading, head-frame nose velocity u, v, heading rate w).
Classic RK4 with ``steps_per_cycle`` steps per period (default 24): the loads are smooth
(C^1: ``|w| w`` and the gate) and not stiff at robot-fish scales (the largest damping rate of
the free motion, ``rho C_n h l |w| / (m_i + m_v)``, is about 15 1/s for the fish body below,
``lambda dt ~ 0.4`` at 24 steps and 1.5 Hz, and it scales with f like the step; RK4 is
stable to ``lambda dt ~ 2.8``), and the forcing is a few harmonics. A step too large blows
the state up: ``swim`` checks for a state that is not finite or exceeds 1000 body lengths per
cycle and raises ``ValueError`` when called eagerly, or returns ``ok = False`` under jit and
vmap. Convergence in the steps (the fish body below, carangiform wave at 1.5 Hz, five joint
harmonics, steady state; peaks refined by a parabola through the largest sample and its
neighbours, so they converge like the integration rather than like the sampling):

    steps_per_cycle            12        16        24        32        48        96
    speed, m/s           0.151225  0.151227  0.151236  0.151237  0.151237  0.151237
    mean power, mW         2.4514    2.4524    2.4522    2.4523    2.4523    2.4523
    peak torque 2, mN m     4.494     4.565     4.597     4.595     4.596     4.596
    Strouhal               0.6608    0.6601    0.6587    0.6589    0.6591    0.6590

24 steps keep the speed and power within 1e-5 and the peaks within 0.1 % of the converged
values, at half the cost of 48.

Finding the periodic state. The surge relaxes slowly: its time constant is
``m / (dD/dU) = m / (rho C_t P L U)``, about 15 cycles for the fish body, and integrated from
rest it reaches 98 % of the steady speed after 48 cycles and is 0.7 % short after 60 (0.1 %
would take about 80). The water is uniform, so the dynamics do not depend on where the body
is or which way it points, and the period map in the head frame, ``nu(0) -> nu(T)`` with
``nu = (u, v, w)``, has the steady state as its fixed point. ``swim`` starts from the
impulse-free rest state (``rest_state``) plus a surge guess (half the speed at which the
straight body's friction would balance the mean surge force the gait makes at rest),
integrates one plain period (the fast sway and yaw settle; the guess knows nothing of a
turn), then takes Newton steps on ``R(nu) = nu(T) - nu`` with a forward-difference Jacobian
(the period integrated from nu and three perturbed states at once) until the correction is
below ``TOLERANCE f L`` (1e-9 f L) or ``newton`` (default 16) steps are spent, then
``cycles - 1`` (default 0) chord steps with the last Jacobian, and reports the next period.
The largest correction (m/s, or rad/s times L), after the plain period and each Newton step:
a straight gait 2e-2, 8e-4, 3e-6, 8e-11 (three steps); a turning one (0.1 rad of mean bend)
4e-2, 5e-3, 1e-4, 4e-8, 5e-15 (four). Cost: 1 + 4 (k + 1) + 1 periods of RK4 for k steps, 18
to 22 for most gaits. A batch under vmap runs until its slowest gait has converged: on the
benchmark's random batches of 256 gaits, which hold a few hard ones (below), that costs about
three times the same gaits solved one at a time (215 against 660 evaluations per second on two
busy CPU cores), and a sweep of 10^4 gaits 40 s.

Newton alone fails where the surge is nearly undamped. Quadratic drag has no slope at U = 0, so
for a gait that makes almost no thrust the surge residual is nearly flat, and it can dip to a
small positive minimum short of its root (the ghost of a fold: a body started from rest lingers
there for thousands of cycles before it settles); full Newton steps then jump about that
minimum, for 5 to 30 steps or for ever (about 2 % of the benchmark's random gaits: waves of 0.6
to 0.7 body lengths, which four joints barely resolve). A solve stopped short also breaks the
mirror symmetry: the gaits m and 1/m are one wave mirrored and shifted by half a period, so the
solve starts them from states that are not mirror images, and short of convergence they differ
(by 1 % in speed on a four-link fish, with turns of the same sign). The degeneracy lies in the
surge: sway and yaw are damped by the beating body's normal drag even at rest. So each step is
safeguarded along the surge (``_safeguarded_step``): eliminating sway and yaw from the
linearised equations leaves the surge residual r and its slope s; once sway and yaw have
settled (their correction below the surge's), a surge with r > 0 lies below the steady one (the
period map raises it) and one with r < 0 above, which brackets it. Newton's surge step is taken
where s < 0 (the surge relaxes there) and it stays inside the bracket; otherwise the bracket's
midpoint, or, before both sides are known, a step of ``EXPANSION f L`` (0.05 f L), doubling at
each retry, the way the surge relaxes; sway and yaw follow by their Newton equations. Steps
that Newton would take are unchanged, so the step counts above hold; the hard gaits take 5 to
10 steps. Over random sweeps on two robots
(``experiments/bench_multibody.py``, ``convergence``: carangiform4 and the README's fish4, 1000
gaits each, wavelength 0.5 to 4 L, m 0.5 to 2, 1 to 5 harmonics, within the servos' limits)
every gait converges, and so do their mirror images. Derivatives come from the implicit
function theorem (``_steady``, a ``jax.custom_jvp``): ``dnu = -(dR/dnu)^-1 dR/dp dp`` with
dR/dnu by forward differences at the solution (four periods) and dR/dp dp one linearised
period, so the Newton iterations are not differentiated. ``ok`` says the state is finite and
the reported period periodic to within ``rtol (|U| + 0.1 f L)`` (``RTOL``, default 1e-6: the
next Newton correction from the reported period's residual, continued as a geometric series at
the observed contraction), so a gait and its mirror image both ``ok`` agree in speed to about
1e-6 (measured: at most 8e-8 over the convergence sweeps). ``newton = 0`` is plain relaxation
from rest over ``cycles`` periods (differentiated through), the slow reference: 150 periods of
it agree with the default to 2e-15 on the turning gait and to 2e-7 on the straight one, whose
surge is still relaxing.

What swim reports (over the final period, samples at the step starts). The swimming frame
turns at the mean heading rate ``Omega = (theta(T) - theta(0)) / T`` about the heading's
trend ``phi(t)``; U is the mean of the centre of mass's velocity along the head-first
direction ``-(cos phi, sin phi)`` (> 0 head first; for a turning body, the speed along its
mean circular path). Lateral coordinates are taken across that direction, about the centre
of mass's mean path (its own lateral excursion, the integral of its lateral velocity,
included). ``lateral_recoil`` and
``yaw_recoil`` are the nose's half peak-to-peak lateral excursion (m) and the head's heading
about phi (rad); A_tail the tail tip's. ``torque_peak`` and ``torque_rms`` per joint (N m,
eq. T); ``power`` the mean of ``sum_k tau_k dq_k/dt`` (W), net: negative work counts
negative, as if the actuators recovered it (their mean over a steady period is the power the
body gives the water). ``efficiency``: the Froude efficiency of a self-propelled body needs a
thrust where the mean net force is zero; it is taken as the drag of the same body held
straight and towed at U, ``D = sum (1/2) rho C_t P_i l_i U^2``, so ``eta = D U / P`` (the
classical rigid-body-drag convention; it is 0 where ``U <= 0`` or ``P <= 0``, and lower
than a propulsive efficiency since the undulating body's extra drag counts as loss).
``cost_of_transport = P / (m g |U|)`` (inf at U = 0), ``stride_length = U / (f L)`` (L the
sum of the lengths), ``strouhal = 2 f A_tail / |U|`` (inf at U = 0), ``slip = U / (lambda f)``
when a ``wavelength`` is given (NaN otherwise).

Differentiation. ``swim`` is differentiable in every gait and geometry leaf (harmonics,
frequency, lengths, widths, heights, mass, the fluid coefficients) and vmaps; ``cycles``,
``steps_per_cycle`` and ``newton`` are static. Forward mode carries each tangent through the
tables, one linearised period and the reported period; reverse mode costs a fixed multiple
of the forward pass whatever the number of inputs. Measured (``experiments/bench_multibody.py``,
a batch of 256 gaits on two CPU cores), the four-parameter Jacobian of the speed costs 1.8
forward evaluations in forward mode and 1.6 in reverse mode (1.2 and 1.4 on a batch of 64),
and the two agree to 1e-14. Forward mode grows with the number of tangents and reverse mode
does not: either for a handful of parameters (the gait's frequency, wavelength, envelope and
m through ``chain.chain_harmonics``, as the tests check with ``check_grads``), reverse mode
for a gradient over all the harmonics and the geometry at once.

Limits. Strip theory: no interaction between segments, no vortices shed at the joints or the
fins, no three-dimensional or free-surface effects; the tail's virtual mass is the last
segment's (a caudal fin taller than the body is not modelled); quadratic drag with constant
coefficients; rigid segments and ideal joints that play the prescribed angles exactly.

Sources: Lighthill 1971, Proc R Soc B 179:125 (large-amplitude elongated-body theory); Porez,
Boyer and Ijspeert 2014, Int J Robot Res 33:1322 (Newton-Euler fish robot with Lighthill's
reactive forces); Kelasidi et al. 2016, IEEE Robot Autom Mag 23(1):44 (added mass and
quadratic drag on a swimming snake robot's links); McMillen and Holmes 2006, J Math Biol
53:843 (resistive forces on a swimming lamprey model); Newman 1977; Hoerner 1965; Ehrenstein
and Eloy 2013.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from diffgait import chain, nonharmonic, waves

GRAVITY = 9.80665  # m/s^2, standard gravity, for the cost of transport (as diffgait.hydro's)

__all__ = [
    "SerialBody",
    "Fluid",
    "preset_fluid",
    "State",
    "SwimResult",
    "Trajectory",
    "Loads",
    "Towed",
    "CYCLES",
    "NEWTON",
    "STEPS_PER_CYCLE",
    "check_body",
    "rest_state",
    "fluid_loads",
    "towed",
    "swim",
    "periodic_state",
    "trajectory",
    "Transient",
    "transient",
    "preset_body",
    "gait_harmonics",
    "swim_gait",
    "gait_objective",
    "OBJECTIVES",
    "UNCONVERGED",
]

CYCLES = 1
"""Default periods integrated after the Newton steps, the last one reported (module doc)."""
NEWTON = 16
"""Default most Newton steps on the period map (module doc, "Finding the periodic state")."""
STEPS_PER_CYCLE = 24
"""Default RK4 steps per gait cycle (module doc, "Integration")."""
RTOL = 1e-6
"""Default relative tolerance behind ``SwimResult.ok`` (module doc, "Finding the periodic state")."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SerialBody:
    """The geometry of a serial robotic fish, SI units, head first.

    ``lengths`` (N,) m: the head, then each link (N - 1 joints, joint i between segment i - 1
    and segment i). ``widths`` (N,) m: lateral width of each segment (in the swimming plane,
    across the segment's axis). ``heights`` (N,) m: dorso-ventral depth (out of the plane).
    ``mass`` () kg: the whole robot, shared among the segments in proportion to their volume
    (each an elliptic cylinder ``pi w h l / 4``). All leaves, so a gradient reaches them;
    ``joint_names`` (static) label the N - 1 joints.
    """

    lengths: jax.Array
    widths: jax.Array
    heights: jax.Array
    mass: jax.Array
    joint_names: tuple[str, ...] | None = dataclasses.field(default=None, metadata=dict(static=True))

    @property
    def n_segments(self) -> int:
        """N, the head plus the links (static: from the shape)."""
        return int(np.shape(self.lengths)[-1])

    @property
    def n_joints(self) -> int:
        """N - 1."""
        return self.n_segments - 1

    @property
    def length(self):
        """Body length L = sum of the segment lengths, m."""
        return jnp.sum(jnp.asarray(self.lengths), axis=-1)

    def segment_masses(self):
        """(N,) kg: ``mass`` shared in proportion to the volumes ``pi w h l / 4``."""
        vol = jnp.asarray(self.widths) * jnp.asarray(self.heights) * jnp.asarray(self.lengths)
        return jnp.asarray(self.mass)[..., None] * vol / jnp.sum(vol, axis=-1, keepdims=True)

    def joint_name(self, i: int) -> str:
        """``"joint i+1 (name)"`` for messages."""
        label = f"joint {i + 1}"
        if self.joint_names is not None and i < len(self.joint_names):
            label += f" ({self.joint_names[i]})"
        return label

    @classmethod
    def from_spec(cls, spec, mass) -> "SerialBody":
        """The body of a ``robots.ChainSpec`` with a head (``head_length > 0``), widths and heights."""
        if not spec.head_length or spec.head_length <= 0:
            raise ValueError("a free-swimming body needs a head: the chain's head_length must be > 0 "
                             f"(got {spec.head_length!r})")
        if spec.widths is None or spec.heights is None:
            raise ValueError("the chain gives no widths or heights; the free-swimming body needs both")
        body = cls(np.asarray((spec.head_length,) + tuple(spec.link_lengths), dtype=float),
                   np.asarray(spec.widths, dtype=float), np.asarray(spec.heights, dtype=float),
                   np.asarray(mass, dtype=float), tuple(spec.joint_names))
        check_body(body)
        return body


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Fluid:
    """Fluid-force coefficients (module doc, "Coefficients"); every field is a leaf.

    ``density`` kg/m^3; ``added_mass`` C_a on the 2-D strip added mass ``rho pi h^2 / 4``;
    ``axial_added_mass`` C_x, the axial added mass as a fraction of the segment's displaced
    mass; ``normal_drag`` C_n on the side area ``h dl``; ``tangential_drag`` C_t on the wetted
    area ``P dl`` (P the ellipse's perimeter); ``edge_flux`` multiplies Lighthill's flux term
    where the flow leaves the body (1: the theory, 0: off); ``edge_gate`` m/s, the width of the
    smooth switch that decides at which end the flow leaves.
    """

    density: float = 1000.0
    added_mass: float = 1.0
    axial_added_mass: float = 0.0
    normal_drag: float = 1.2
    tangential_drag: float = 0.01
    edge_flux: float = 1.0
    edge_gate: float = 0.01


class State(NamedTuple):
    """The free coordinates: the nose's ``position`` (2,) m and ``velocity`` (2,) m/s in the
    world frame, the ``heading`` (rad, the head's nose-to-tail axis from the world's +x axis;
    the body swims toward ``heading + pi``) and ``heading_rate`` (rad/s, counter-clockwise)."""

    position: jax.Array
    heading: jax.Array
    velocity: jax.Array
    heading_rate: jax.Array


class SwimResult(NamedTuple):
    """Steady swimming over the final cycle (module doc, "What swim reports").

    speed m/s (> 0 head first); heading_rate rad/s (> 0 counter-clockwise); lateral_recoil m
    and yaw_recoil rad (the nose's amplitudes in the swimming frame); torque_peak, torque_rms
    (J,) N m; power W (mean of sum tau_i dq_i/dt, negative work counted as negative);
    efficiency (Froude, 0 where U <= 0 or power <= 0); cost_of_transport (P / (m g |U|), inf
    at U = 0); stride_length (U / (f L)); strouhal (2 f A_tail / |U|); slip (U / (lambda f),
    NaN without a wavelength); ok (finite and converged).
    """

    speed: jax.Array
    heading_rate: jax.Array
    lateral_recoil: jax.Array
    yaw_recoil: jax.Array
    torque_peak: jax.Array
    torque_rms: jax.Array
    power: jax.Array
    efficiency: jax.Array
    cost_of_transport: jax.Array
    stride_length: jax.Array
    strouhal: jax.Array
    slip: jax.Array
    ok: jax.Array


class Trajectory(NamedTuple):
    """``points`` (S, N + 1, 2) m: nose, joints, tail tip in the world frame; ``times`` (S,) s;
    ``states``: the ``State`` at those times (leaves with a leading S axis); ``torques``
    (S, J) N m and ``power`` (S,) W: the joint torques (eq. T) and their power."""

    points: jax.Array
    times: jax.Array
    states: State
    torques: jax.Array
    power: jax.Array


class Loads(NamedTuple):
    """Fluid loads on the segments: ``force`` (N, 2) N at each centre and ``moment`` (N,) N m
    about it (added mass and drag), ``nose_force`` and ``tail_force`` (2,) N, Lighthill's flux
    terms acting at the nose and the tail tip (world frame)."""

    force: jax.Array
    moment: jax.Array
    nose_force: jax.Array
    tail_force: jax.Array


class Towed(NamedTuple):
    """Means over one cycle of a body towed head first at a fixed speed with no recoil.

    thrust N (the fluid force along the heading, -x of the body; > 0 pushes forward), split in
    reactive_thrust (added mass and the flux terms) and resistive_thrust (drag); lateral_force
    N (+y); yaw_moment N m (about the nose, counter-clockwise); power W (the rate of work the
    body does on the water, towing included).
    """

    thrust: jax.Array
    reactive_thrust: jax.Array
    resistive_thrust: jax.Array
    lateral_force: jax.Array
    yaw_moment: jax.Array
    power: jax.Array


# ---- validation ------------------------------------------------------------------------------


def _check_positive_array(name: str, value, unit: str) -> np.ndarray | None:
    v = nonharmonic._concrete(value)
    if v is None:
        return None
    v = np.asarray(v, dtype=float)
    bad = ~np.isfinite(v) | (v <= 0)
    if np.any(bad):
        i = int(np.argmax(bad.ravel()))
        where = f"[{i}]" if v.ndim else ""
        raise ValueError(f"{name}{where} = {float(v.ravel()[i]):g} {unit}: must be a finite number > 0")
    return v


def check_body(body: SerialBody) -> None:
    """Eager validation: ``ValueError`` naming the value and what is allowed.

    Lengths, widths, heights (m) and mass (kg) must be finite and > 0; lengths, widths and
    heights one value per segment, at least 2 segments (a head and one link); ``joint_names``,
    if given, one per joint. Traced values pass unchecked.
    """
    shape = np.shape(body.lengths)
    if len(shape) != 1:
        raise ValueError(f"lengths must be a 1-D array, one length per segment (got shape {shape})")
    if shape[0] < 2:
        raise ValueError(f"a serial body needs at least 2 segments (a head and one link); got {shape[0]}")
    for name in ("widths", "heights"):
        s = np.shape(getattr(body, name))
        if s != shape:
            raise ValueError(f"{name} has shape {s} but lengths has {shape}: one {name[:-1]} per segment")
    if np.shape(body.mass) != ():
        raise ValueError(f"mass must be a scalar (the whole robot, kg); got shape {np.shape(body.mass)}")
    for name in ("lengths", "widths", "heights"):
        _check_positive_array(name, getattr(body, name), "m")
    _check_positive_array("mass", body.mass, "kg")
    if body.joint_names is not None and len(body.joint_names) != shape[0] - 1:
        raise ValueError(f"{len(body.joint_names)} joint names for {shape[0] - 1} joints")


def _check_fluid(fluid: Fluid) -> None:
    for f in dataclasses.fields(Fluid):
        v = nonharmonic._concrete(getattr(fluid, f.name))
        if v is None:
            continue
        if np.any(~np.isfinite(v)) or np.any(np.asarray(v) < 0):
            raise ValueError(f"Fluid.{f.name} = {v} must be a finite number >= 0")
    gate = nonharmonic._concrete(fluid.edge_gate)
    if gate is not None and np.any(np.asarray(gate) <= 0):
        raise ValueError(f"Fluid.edge_gate = {gate} m/s must be > 0 (the width of the edge switch)")


def _check_gait(body: SerialBody, harmonics, frequency) -> None:
    J = body.n_joints
    mean, amp, phase = np.shape(harmonics.mean), np.shape(harmonics.amplitude), np.shape(harmonics.phase)
    if mean != (J,) or len(amp) != 2 or amp[0] != J or phase != amp:
        raise ValueError(f"the gait's harmonics have mean {mean}, amplitude {amp}, phase {phase}; the body has "
                         f"{J} joints, so they must be ({J},), ({J}, H), ({J}, H)")
    waves.check_positive("frequency", frequency, "Hz")


def _check_counts(cycles, steps_per_cycle) -> tuple[int, int]:
    c, s = int(cycles), int(steps_per_cycle)
    if c != cycles or c < 1:
        raise ValueError(f"cycles = {cycles} must be a whole number >= 1")
    if s != steps_per_cycle or s < 4:
        raise ValueError(f"steps_per_cycle = {steps_per_cycle} must be a whole number >= 4")
    return c, s


# ---- geometry, kinematics, loads -------------------------------------------------------------


class _Geom(NamedTuple):
    length: jax.Array  # (N,) m
    mass: jax.Array  # (N,) kg
    inertia: jax.Array  # (N,) kg m^2, body, about each centre
    added_axial: jax.Array  # (N,) kg, m_u
    added_normal: jax.Array  # (N,) kg, m_v
    added_inertia: jax.Array  # (N,) kg m^2, about each centre
    k_normal: jax.Array  # (N,) kg/m^2, (1/2) rho C_n h, per unit length
    k_tangent: jax.Array  # (N,) kg/m, (1/2) rho C_t P l, whole segment
    m_nose: jax.Array  # () kg/m, virtual mass per length at the nose
    m_tail: jax.Array  # () kg/m, at the tail
    edge_flux: jax.Array
    edge_gate: jax.Array
    total_mass: jax.Array


def _dtype(body: SerialBody):
    dt = jnp.result_type(jnp.asarray(body.lengths))
    return dt if jnp.issubdtype(dt, jnp.floating) else jnp.result_type(float)


def _geometry(body: SerialBody, fluid: Fluid, dtype) -> _Geom:
    l = jnp.asarray(body.lengths, dtype)
    w = jnp.asarray(body.widths, dtype)
    h = jnp.asarray(body.heights, dtype)
    mass = jnp.asarray(body.mass, dtype)
    rho = jnp.asarray(fluid.density, dtype)
    vol = math.pi * w * h * l / 4
    m = mass * vol / jnp.sum(vol)
    inertia = m * (l**2 / 12 + w**2 / 16)
    per_len = jnp.asarray(fluid.added_mass, dtype) * rho * math.pi * h**2 / 4  # kg/m
    m_v = per_len * l
    m_u = jnp.asarray(fluid.axial_added_mass, dtype) * rho * vol
    a, b = w / 2, h / 2
    perimeter = math.pi * (3 * (a + b) - jnp.sqrt((3 * a + b) * (a + 3 * b)))  # Ramanujan
    return _Geom(l, m, inertia, m_u, m_v, m_v * l**2 / 12,
                 0.5 * rho * jnp.asarray(fluid.normal_drag, dtype) * h,
                 0.5 * rho * jnp.asarray(fluid.tangential_drag, dtype) * perimeter * l,
                 per_len[0], per_len[-1], jnp.asarray(fluid.edge_flux, dtype),
                 jnp.asarray(fluid.edge_gate, dtype), mass)


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _dot(a, b):
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def _perp(a):
    return jnp.stack([-a[..., 1], a[..., 0]], axis=-1)


class _Kin(NamedTuple):
    tau: jax.Array  # (N, 2) unit tangents, nose to tail
    nrm: jax.Array  # (N, 2) unit normals (tangent turned +90 deg)
    points: jax.Array  # (N + 1, 2) nose, joints, tail tip, relative to the nose
    r: jax.Array  # (N, 2) centres relative to the nose
    cdot: jax.Array  # (N, 2) centre velocities
    omega: jax.Array  # (N,) absolute angular velocities
    b: jax.Array  # (N, 2) centre accelerations with the nose and heading unaccelerated
    alpha: jax.Array  # (N,) angular accelerations with the heading unaccelerated
    b1: jax.Array  # (N, 2) d b / d w at the given w (the Coriolis part: -2 sum l (omega - w) tau)


def _kinematics(length, heading, v0, w0, q, qd, qdd) -> _Kin:
    """Segment kinematics from the free coordinates and the joint angles, rates, accelerations.

    Two prefix sums along the body (one for the angles, one for the link vectors) keep the
    compiled program small.
    """
    dtype = length.dtype
    ang = jnp.cumsum(jnp.stack([q, qd, qdd]), axis=-1)
    ang = jnp.concatenate([jnp.zeros((3, 1), dtype), ang], axis=-1)
    psi, om, alpha = heading + ang[0], w0 + ang[1], ang[2]
    c, s = jnp.cos(psi), jnp.sin(psi)
    lo, la, lo2, ls = length * om, length * alpha, length * om**2, -2 * length * ang[1]
    rows = jnp.stack([length * c, length * s, -lo * s, lo * c, -la * s - lo2 * c, la * c - lo2 * s, ls * c, ls * s])
    cs = jnp.cumsum(rows, axis=-1)
    mid = cs - 0.5 * rows  # prefix up to each segment's start plus half of the segment
    points = jnp.concatenate([jnp.zeros((2, 1), dtype), cs[0:2]], axis=-1).T
    tau = jnp.stack([c, s], axis=-1)
    return _Kin(tau, _perp(tau), points, mid[0:2].T, v0 + mid[2:4].T, om, mid[4:6].T, alpha, mid[6:8].T)


def _normal_drag(k, v, om, length):
    """``-k int |x| x (1, s) ds`` with ``x = v + om s`` over ``s in [-l/2, l/2]``, in closed form.

    On each side of the zero ``s0 = -v / om`` of the normal velocity the integrand is
    ``+-x^2 (1, s)``, a polynomial of degree 3 at most, which Simpson's rule integrates exactly;
    the split's own derivative drops out (the integrand vanishes there). Returns (force along
    n, moment about the centre), each like v.
    """
    half = 0.5 * length
    inside = jnp.abs(om) * half > jnp.abs(v)
    split = jnp.where(inside, -v / jnp.where(inside, om, 1.0), half)
    xa, xb = v - om * half, v + om * half
    xs = jnp.where(inside, 0.0, xb)
    l1, l2 = split + half, half - split
    s1, s2 = jnp.sign(xa + xs), jnp.sign(xs + xb)
    force = s1 * l1 / 3 * (xa * xa + xa * xs + xs * xs) + s2 * l2 / 3 * (xs * xs + xs * xb + xb * xb)
    m1, m2 = 0.5 * (split - half), 0.5 * (split + half)
    moment = (s1 * l1 / 6 * (-half * xa * xa + m1 * (xa + xs) ** 2 + split * xs * xs)
              + s2 * l2 / 6 * (split * xs * xs + m2 * (xs + xb) ** 2 + half * xb * xb))
    return -k * force, -k * moment


def _loads(g: _Geom, kin: _Kin):
    """Velocity-dependent fluid loads: segment forces (N, 2), moments (N,), edge forces (2,) x 2."""
    tau, nrm, om = kin.tau, kin.nrm, kin.omega
    u = _dot(kin.cdot, tau)
    v = _dot(kin.cdot, nrm)
    dm = g.added_axial - g.added_normal
    force = -(om * dm)[:, None] * (v[:, None] * tau + u[:, None] * nrm)  # Kirchhoff, strip added mass
    moment = dm * u * v  # Munk moment -(m_v - m_u) u v
    force = force - (g.k_tangent * jnp.abs(u) * u)[:, None] * tau
    fn, mn = _normal_drag(g.k_normal, v, om, g.length)
    force = force + fn[:, None] * nrm
    moment = moment + mn
    # Lighthill's flux where the flow leaves the body, m w [(V.e) n - (w/2) e], e the outward tangent
    u_t, w_t = u[-1], v[-1] + 0.5 * om[-1] * g.length[-1]
    gate_t = 0.5 * (1 + jnp.tanh(-u_t / g.edge_gate))
    tail = (g.edge_flux * gate_t * g.m_tail * w_t) * (u_t * nrm[-1] - 0.5 * w_t * tau[-1])
    u_n, w_n = u[0], v[0] - 0.5 * om[0] * g.length[0]
    gate_n = 0.5 * (1 + jnp.tanh(u_n / g.edge_gate))
    nose = (g.edge_flux * gate_n * g.m_nose * w_n) * (-u_n * nrm[0] + 0.5 * w_n * tau[0])
    return force, moment, nose, tail


# ---- shape tables: what the fast right-hand side needs that the free motion does not change ------


def _phase_tables(steps: int, H: int, dtype):
    """sin and cos of ``2 pi j (k + c) / steps`` for step k, stage c in (0, 1/2, 1), j = 1..H."""
    k = np.arange(steps)[:, None, None] + np.asarray([0.0, 0.5, 1.0])[None, :, None]
    arg = 2 * np.pi * np.arange(1, H + 1)[None, None, :] * k / steps
    return jnp.asarray(np.sin(arg), dtype), jnp.asarray(np.cos(arg), dtype)


class _Gait(NamedTuple):
    mean: jax.Array  # (J,)
    a: jax.Array  # (J, H) A cos(phi)
    b: jax.Array  # (J, H) A sin(phi)
    w: jax.Array  # (H,) 2 pi j f


def _gait(harmonics, frequency, dtype) -> _Gait:
    amp = jnp.asarray(harmonics.amplitude, dtype)
    phase = jnp.asarray(harmonics.phase, dtype)
    f = jnp.asarray(frequency, dtype)
    H = amp.shape[-1]
    w = 2 * math.pi * f * jnp.arange(1, H + 1, dtype=dtype)
    return _Gait(jnp.asarray(harmonics.mean, dtype), amp * jnp.cos(phase), amp * jnp.sin(phase), w)


def _joint_state(gait: _Gait, s, c):
    """Angles, rates, accelerations (J,) from the sines s and cosines c (H,) of the phases."""
    sa = gait.a * s + gait.b * c
    q, qd, qdd = jnp.sum(jnp.stack([sa, gait.w * (gait.a * c - gait.b * s), -gait.w**2 * sa]), axis=-1)
    return gait.mean + q, qd, qdd


def _apply(Mt, Mn, kin: _Kin, x):
    """``M_i x_i`` for the segment mass tensors ``Mt tau tau^T + Mn n n^T``: (N, 2)."""
    xt = _dot(x, kin.tau)
    xn = _dot(x, kin.nrm)
    return (Mt * xt)[:, None] * kin.tau + (Mn * xn)[:, None] * kin.nrm


def _masses(g: _Geom):
    return g.mass + g.added_axial, g.mass + g.added_normal, g.inertia + g.added_inertia


def _inv_sym3(M11, M12, M22):
    """Entries 00, 01, 02, 11, 12, 22 of the inverse of [[M11, M12], [M12^T, M22]]."""
    a, b, d = M11[0, 0], M11[0, 1], M11[1, 1]
    p, q, c = M12[0], M12[1], M22
    A00, A01, A02 = d * c - q * q, q * p - b * c, b * q - d * p
    A11, A12, A22 = a * c - p * p, b * p - a * q, a * d - b * b
    det = a * A00 + b * A01 + p * A02
    return jnp.stack([A00, A01, A02, A11, A12, A22]) / det


def _solve_sym3(minv, f0, f1, t):
    m00, m01, m02, m11, m12, m22 = (minv[..., i] for i in range(6))
    return (m00 * f0 + m01 * f1 + m02 * t, m01 * f0 + m11 * f1 + m12 * t, m02 * f0 + m12 * f1 + m22 * t)


def _layout(N: int):
    """Names and sizes of the packed shape table (one row per instant)."""
    main = [(k, N) for k in ("tx", "ty", "rxt", "rdt", "us", "vs", "sig")]
    main += [("inertial", 9), ("minv", 6), ("tail_x", 1), ("tail_d", 1)]
    aux = [(k, N) for k in ("bt0", "bt1", "bt2", "bn0", "bn1", "bn2", "alpha")]
    aux += [("px", N + 1), ("py", N + 1), ("rcom", 2), ("vcom", 2)]
    return main, aux


def _unpack(row, layout) -> dict:
    out, i = {}, 0
    for name, size in layout:
        out[name] = row[..., i:i + size] if size > 1 else row[..., i]
        i += size
    return out


def _table_row(g: _Geom, q, qd, qdd):
    """Head-frame shape data at one instant: the packed (main, aux) rows of ``_layout``.

    Written over stacked arrays (a few wide operations rather than many narrow ones) to keep
    the compiled program small."""
    dtype = g.length.dtype
    z = jnp.zeros((), dtype)
    kin = _kinematics(g.length, z, jnp.zeros(2, dtype), z, q, qd, qdd)
    Mt, Mn, It = _masses(g)
    c, s = kin.tau[:, 0], kin.tau[:, 1]
    V = jnp.stack([kin.b, kin.b1, kin.r, kin.cdot])  # (4, N, 2)
    Vt = V[..., 0] * c + V[..., 1] * s  # components along tau
    Vn = V[..., 1] * c - V[..., 0] * s  # along n
    rdt, rxt = Vt[2], -Vn[2]  # r . tau and r x tau
    sign = jnp.asarray([1.0, 1.0, -1.0], dtype)[:, None]  # the shape accelerations times 1, w, w^2: b, b1, -r
    Pt, Pn = sign * Vt[:3], sign * Vn[:3]
    Mbt, Mbn = Mt * Pt, Mn * Pn
    mom = rxt * Mbt + rdt * Mbn + jnp.stack([It * kin.alpha, z * It, z * It])
    # mass matrix about the nose: rp = perp(r) has rp . tau = r x tau, rp . n = r . tau
    mass = jnp.stack([Mt * c * c + Mn * s * s, (Mt - Mn) * c * s, Mt * s * s + Mn * c * c,
                      Mt * rxt * c - Mn * rdt * s, Mt * rxt * s + Mn * rdt * c, Mt * rxt**2 + Mn * rdt**2 + It])
    com = g.mass * jnp.moveaxis(V[2:4], -1, 1).reshape(4, -1)  # m r_x, m r_y, m cdot_x, m cdot_y
    sums = jnp.sum(jnp.concatenate([Mbt * c - Mbn * s, Mbt * s + Mbn * c, mom, mass, com]), axis=-1)
    M11 = jnp.stack([jnp.stack([sums[9], sums[10]]), jnp.stack([sums[10], sums[11]])])
    tip = kin.points[-1]
    mtot = jnp.sum(g.mass)
    main = [c, s, rxt, rdt, Vt[3], Vn[3], kin.omega, sums[0:9], _inv_sym3(M11, sums[12:14], sums[14]),
            _cross(tip, kin.tau[-1])[None], _dot(tip, kin.tau[-1])[None]]
    aux = [Pt.reshape(-1), Pn.reshape(-1), kin.alpha, kin.points[:, 0], kin.points[:, 1],
           sums[15:17] / mtot, sums[17:19] / mtot]
    return jnp.concatenate(main), jnp.concatenate(aux)


def _tables(g, gait, s_tab, c_tab):
    """Packed rows (4 steps, K) for the RK4 stages of each step, at k, k + 1/2, k + 1/2, k + 1,
    and the aux rows (steps, K') at each step's start."""
    steps = s_tab.shape[0]
    s2 = s_tab[:, :2].reshape(2 * steps, -1)
    c2 = c_tab[:, :2].reshape(2 * steps, -1)
    main, aux = jax.vmap(lambda s, c: _table_row(g, *_joint_state(gait, s, c)))(s2, c2)
    main = main.reshape(steps, 2, -1)
    main = jnp.concatenate([main, main[:, 1:], jnp.roll(main[:, :1], -1, axis=0)], axis=1)
    return main.reshape(4 * steps, -1), aux.reshape(steps, 2, -1)[:, 0]


def _stage_coefficients(steps: int, dtype):
    """Per RK4 stage: weight in the sum, step to the next stage, last stage, first stage."""
    one = np.asarray([[1, 0.5, 0, 1], [2, 0.5, 0, 0], [2, 1, 0, 0], [1, 0, 1, 0]], dtype=float)
    return jnp.asarray(np.tile(one, (steps, 1)), dtype)


def _segment_loads(g: _Geom, tb: dict, nu):
    """Per-segment head-frame loads for nose velocity nu = (u, v, w): tangential and normal
    force, moment (N,), the velocities along tau and n (N,), and the edge forces' (tau, n)
    components at the tail and the nose."""
    u0, v0, w = nu[0], nu[1], nu[2]
    ut = u0 * tb["tx"] + v0 * tb["ty"] + w * tb["rxt"] + tb["us"]
    vn = v0 * tb["tx"] - u0 * tb["ty"] + w * tb["rdt"] + tb["vs"]
    om = w + tb["sig"]
    dm = g.added_axial - g.added_normal
    ft = -om * dm * vn - g.k_tangent * jnp.abs(ut) * ut
    fn, mn = _normal_drag(g.k_normal, vn, om, g.length)
    fn = fn - om * dm * ut
    mo = dm * ut * vn + mn
    u_t, w_t = ut[-1], vn[-1] + 0.5 * om[-1] * g.length[-1]
    k_t = g.edge_flux * g.m_tail * 0.5 * (1 + jnp.tanh(-u_t / g.edge_gate))
    tail = (-0.5 * k_t * w_t**2, k_t * w_t * u_t)
    u_n, w_n = ut[0], vn[0] - 0.5 * om[0] * g.length[0]
    k_n = g.edge_flux * g.m_nose * 0.5 * (1 + jnp.tanh(u_n / g.edge_gate))
    nose = (0.5 * k_n * w_n**2, -k_n * w_n * u_n)
    return ft, fn, mo, tail, nose


def _forces_from(loads, tb: dict, w):
    ft, fn, mo, (ta, tn), (na, nn) = loads
    tx, ty = tb["tx"], tb["ty"]
    fx, fy, t = jnp.sum(jnp.stack([ft * tx - fn * ty, ft * ty + fn * tx, tb["rxt"] * ft + tb["rdt"] * fn + mo]),
                        axis=-1)
    fx = fx + ta * tx[-1] - tn * ty[-1] + na * tx[0] - nn * ty[0]
    fy = fy + ta * ty[-1] + tn * tx[-1] + na * ty[0] + nn * tx[0]
    t = t + ta * tb["tail_x"] + tn * tb["tail_d"]
    i = tb["inertial"]
    return (fx - (i[0] + w * (i[1] + w * i[2])), fy - (i[3] + w * (i[4] + w * i[5])),
            t - (i[6] + w * (i[7] + w * i[8])))


def _forces(g: _Geom, tb: dict, nu):
    """Head-frame force (f_x, f_y) and moment about the nose in the free coordinates' equations
    (fluid loads minus the shape's inertial terms) for head-frame nose velocity nu."""
    return _forces_from(_segment_loads(g, tb, nu), tb, nu[2])


def _rhs(g, tb, y):
    """d/dt of y = (nose x, y, heading, head-frame u, v, heading rate), and the loads and
    accelerations behind it."""
    loads = _segment_loads(g, tb, y[3:6])
    ax, ay, al = _solve_sym3(tb["minv"], *_forces_from(loads, tb, y[5]))
    c, s = jnp.cos(y[2]), jnp.sin(y[2])
    u, v, w = y[3], y[4], y[5]
    return jnp.stack([c * u - s * v, s * u + c * v, w, ax + w * v, ay - w * u, al]), (loads, ax, ay, al)


def _integrate(g, dt, main4, y, record: bool = False):
    """RK4 over the rows of ``main4`` (four stages per step, one scan iteration per stage, so
    the right-hand side is compiled once). Returns the end state and, with ``record``, the
    state at each step's start (steps, 6)."""
    layout = _layout(g.length.shape[0])[0]
    steps = main4.shape[0] // 4
    coef = _stage_coefficients(steps, y.dtype)

    def stage(carry, xs):
        y, Y, acc = carry
        row, c = xs
        k, _ = _rhs(g, _unpack(row, layout), Y)
        acc = acc + c[0] * k
        y1 = y + (c[2] * dt / 6) * acc
        Y1 = y1 + ((1 - c[2]) * c[1] * dt) * k
        return (y1, Y1, (1 - c[2]) * acc), (Y if record else None)

    (y_end, _, _), ys = jax.lax.scan(stage, (y, y, jnp.zeros_like(y)), (main4, coef))
    return y_end, (ys[0::4] if record else None)


def _period(g, dt, main4, y):
    """One period of RK4 steps from y (6,); returns the end state."""
    return _integrate(g, dt, main4, y)[0]


def _start(nu):
    z = jnp.zeros_like(nu[:1])
    return jnp.concatenate([z, z, z, nu])


def _head_velocity(state: State, dtype):
    th = jnp.asarray(state.heading, dtype)
    v = jnp.asarray(state.velocity, dtype)
    c, s = jnp.cos(th), jnp.sin(th)
    return jnp.stack([c * v[0] + s * v[1], c * v[1] - s * v[0], jnp.asarray(state.heading_rate, dtype)])


def _impulse_free_start(g, row, dtype) -> State:
    """Nose velocity and heading rate that give zero total impulse (body plus added mass) at
    t = 0, from the shape table's first row."""
    tb = _unpack(row, _layout(g.length.shape[0])[0])
    Mt, Mn, It = _masses(g)
    pt, pn = Mt * tb["us"], Mn * tb["vs"]
    c, s = tb["tx"], tb["ty"]
    lx, ly, ang = jnp.sum(jnp.stack([pt * c - pn * s, pt * s + pn * c, tb["rxt"] * pt + tb["rdt"] * pn
                                     + It * tb["sig"]]), axis=-1)
    v0, v1, w = _solve_sym3(tb["minv"], -lx, -ly, -ang)
    z = jnp.zeros((), dtype)
    return State(jnp.zeros(2, dtype), z, jnp.stack([v0, v1]), w)


@jax.jit
def _rest_core(body, harmonics, frequency, fluid):
    dtype = _dtype(body)
    g = _geometry(body, fluid, dtype)
    gait = _gait(harmonics, frequency, dtype)
    row = _table_row(g, *_joint_state(gait, jnp.zeros_like(gait.w), jnp.ones_like(gait.w)))[0]
    return _impulse_free_start(g, row, dtype)


def rest_state(body: SerialBody, harmonics: chain.JointHarmonics, frequency, *, fluid: Fluid = Fluid()) -> State:
    """The default start: nose at the origin, heading 0, and the nose velocity and heading rate
    that give the body plus its added mass zero linear and angular impulse while the joints
    start moving (so the body starts "from rest" in still water; module doc)."""
    check_body(body)
    _check_fluid(fluid)
    _check_gait(body, harmonics, frequency)
    return _rest_core(*_inputs(body, harmonics, frequency, fluid))


# ---- the periodic state and the reported period ---------------------------------------------


class _Setup(NamedTuple):
    g: _Geom
    gait: _Gait
    f: jax.Array
    dt: jax.Array
    L: jax.Array
    s_tab: jax.Array
    c_tab: jax.Array
    main: jax.Array
    aux: jax.Array


def _setup(body, harmonics, frequency, fluid, steps) -> _Setup:
    dtype = _dtype(body)
    g = _geometry(body, fluid, dtype)
    gait = _gait(harmonics, frequency, dtype)
    f = jnp.asarray(frequency, dtype)
    s_tab, c_tab = _phase_tables(steps, gait.w.shape[0], dtype)
    main, aux = _tables(g, gait, s_tab, c_tab)
    return _Setup(g, gait, f, 1 / (f * steps), jnp.sum(g.length), s_tab, c_tab, main, aux)


def _speed_guess(su: _Setup):
    """A start for the periodic solve: half the speed (m/s, head first) at which the straight
    body's skin friction would balance the mean surge force the gait makes at rest, at most one
    body length per cycle (module doc, "Finding the periodic state")."""
    g = su.g
    layout = _layout(g.length.shape[0])[0]
    z = jnp.zeros((3,), su.main.dtype)
    T0 = -jnp.mean(jax.vmap(lambda r: _forces(g, _unpack(r, layout), z)[0])(su.main[0::4]))
    k = jnp.sum(g.k_tangent)
    cap = su.f * su.L
    U = jnp.where(k > 0, jnp.sqrt(jnp.abs(T0) / jnp.where(k > 0, k, 1.0)), 2 * cap)
    return jnp.sign(T0) * jnp.minimum(0.5 * U, cap)


def _first_guess(su: _Setup, initial, newton):
    dtype = su.f.dtype
    if initial is not None:
        return _head_velocity(initial, dtype)
    nu = _head_velocity(_impulse_free_start(su.g, su.main[0], dtype), dtype)
    if newton > 0:
        U = jax.lax.stop_gradient(_speed_guess(su))
        nu = nu - jnp.stack([U, jnp.zeros_like(U), jnp.zeros_like(U)])
    return nu


def _size(delta, L):
    """A velocity scale of a correction to nu: the larger of |(du, dv)| and L |dw|."""
    return jnp.maximum(jnp.hypot(delta[0], delta[1]), L * jnp.abs(delta[2]))


def _inv3(J):
    a, b, c = J[0, 0], J[0, 1], J[0, 2]
    d, e, f = J[1, 0], J[1, 1], J[1, 2]
    g, h, i = J[2, 0], J[2, 1], J[2, 2]
    adj = jnp.stack([jnp.stack([e * i - f * h, c * h - b * i, b * f - c * e]),
                     jnp.stack([f * g - d * i, a * i - c * g, c * d - a * f]),
                     jnp.stack([d * h - e * g, b * g - a * h, a * e - b * d])])
    return adj / (a * adj[0, 0] + b * adj[1, 0] + c * adj[2, 0])


def _periodic(su: _Setup, nu0, newton: int, chords: int):
    """The head-frame nose velocity at the start of a period of steady swimming.

    ``newton`` Newton steps on the period map's residual ``R(nu) = nu(T) - nu`` with a
    forward-difference Jacobian (the period integrated from four states at once), then
    ``chords`` steps with the last Jacobian; derivatives by the implicit function theorem
    (``_steady``). With ``newton = 0``: ``chords`` plain periods from nu0 (the relaxation from
    rest), differentiated through. Returns (nu, inverse Jacobian (or -I), the last two
    correction sizes).
    """
    g, dt, main, L = su.g, su.dt, su.main, su.L
    dtype = nu0.dtype
    if newton == 0:
        inf = jnp.full((), jnp.inf, dtype)

        def relax(carry, _):
            nu, (_, d) = carry
            r = _period(g, dt, main, _start(nu))[3:6] - nu
            return (nu + r, (d, _size(r, L))), None

        (nu, sizes), _ = jax.lax.scan(relax, (nu0, (inf, inf)), None, length=chords)
        return nu, -jnp.eye(3, dtype=dtype), sizes
    scale = jnp.stack([su.f * L, su.f * L, su.f])
    return _steady(g, main, dt, jax.lax.stop_gradient(nu0), jax.lax.stop_gradient(scale), newton, chords)


def _fd_system(g, main, dt, x, step):
    """Residual R(x) = nu(T) - nu and its forward-difference Jacobian: the period integrated
    from x and three perturbed states at once."""
    dtype = x.dtype
    R = jax.vmap(lambda n: _period(g, dt, main, _start(n))[3:6] - n)(
        x + jnp.concatenate([jnp.zeros((1, 3), dtype), jnp.diag(step)]))
    return R[0], ((R[1:] - R[0]) / step[:, None]).T


def _fd_jacobian(g, main, dt, x, step):
    """Residual R(x) and the inverse of its forward-difference Jacobian (``_fd_system``)."""
    R, J = _fd_system(g, main, dt, x, step)
    return R, _inv3(J)


TOLERANCE = 1e-9
"""Where the Newton iteration stops: a correction below ``TOLERANCE f L`` (m/s, or rad/s times
L; module doc, "Finding the periodic state")."""
EXPANSION = 0.05
"""First step along the surge, in units of ``f L``, when Newton's surge step cannot be taken and
no bracket is known yet (module doc, "Finding the periodic state"); it doubles at each retry."""


def _safeguarded_step(x, R, J, lo, hi, e, fL, L):
    """Newton's step from x, its surge component safeguarded (module doc): the surge residual
    with the sway and yaw eliminated, ``r = R_u - J_uf J_ff^-1 R_f``, and its slope ``s``; a
    surge ``u`` with the sway and yaw settled (their correction below the surge's) and ``r > 0``
    is a lower bound of the steady surge, ``r < 0`` an upper one. Newton's surge step is taken
    when ``s < 0`` (the surge relaxes there) and it stays inside the bracket; otherwise the
    bracket's midpoint, or without a bracket a step of ``EXPANSION f L 2^e`` in the direction
    the surge relaxes. The sway and yaw follow by their Newton equations. Returns (next x, lo,
    hi, e, the Newton correction at x)."""
    ji = _inv3(J)
    delta = -ji @ R
    a, b, c, d = J[1, 1], J[1, 2], J[2, 1], J[2, 2]
    det = a * d - b * c
    ff = jnp.stack([jnp.stack([d, -b]), jnp.stack([-c, a])]) / det  # J_ff^-1
    g_u = J[0, 1:] @ ff
    r = R[0] - g_u @ R[1:]
    slope = J[0, 0] - g_u @ J[1:, 0]
    settled = _size(jnp.stack([jnp.zeros_like(r), delta[1], delta[2]]), L) <= jnp.abs(delta[0])
    lo = jnp.where(settled & (r > 0), jnp.maximum(lo, x[0]), lo)
    hi = jnp.where(settled & (r < 0), jnp.minimum(hi, x[0]), hi)
    u_newton = x[0] + delta[0]
    newton_ok = (slope < 0) & (u_newton > lo) & (u_newton < hi) & jnp.isfinite(u_newton)
    bracket = jnp.isfinite(lo) & jnp.isfinite(hi)
    u_next = jnp.where(newton_ok, u_newton,
                       jnp.where(bracket, 0.5 * (lo + hi), x[0] + jnp.sign(r) * EXPANSION * fL * 2.0**e))
    e = jnp.where(newton_ok | bracket, 0.0, e + 1)
    du = u_next - x[0]
    dvw = -ff @ (R[1:] + J[1:, 0] * du)
    return x + jnp.concatenate([du[None], dvw]), lo, hi, e, delta


def _newton(g, main, dt, nu0, scale, newton: int, chords: int):
    """Safeguarded Newton on ``R(nu) = nu(T) - nu`` (``_safeguarded_step``): at most ``newton``
    steps, each from the residual and the forward-difference Jacobian at the last iterate (four
    periods at once), stopping once the Newton correction is below ``TOLERANCE f L``; then
    ``chords`` chord steps with the last Jacobian. Returns (nu, inverse Jacobian at nu, the
    last two correction sizes)."""
    dtype = nu0.dtype
    L = jnp.sum(g.length)
    fL = scale[0]
    step = math.sqrt(float(jnp.finfo(dtype).eps)) * scale
    tol = TOLERANCE * fL
    inf = jnp.full((), jnp.inf, dtype)

    # one plain period first lets the fast sway and yaw modes settle (the guess knows no turning)
    x0 = _period(g, dt, main, _start(nu0))[3:6]
    R0, J0 = _fd_system(g, main, dt, x0, step)

    def going(carry):
        k, x, R, J = carry[:4]
        size = _size(_inv3(J) @ R, L)
        return (k < newton) & jnp.isfinite(size) & (size > tol)

    def iterate(carry):
        k, x, R, J, lo, hi, e, _ = carry
        x1, lo, hi, e, _ = _safeguarded_step(x, R, J, lo, hi, e, fL, L)
        R1, J1 = _fd_system(g, main, dt, x1, step)
        return (k + 1, x1, R1, J1, lo, hi, e, _size(x1 - x, L))

    carry = (jnp.zeros((), jnp.int32), x0, R0, J0, -inf, inf, jnp.zeros((), dtype), inf)
    _, x, R, J, _, _, _, d_prev = jax.lax.while_loop(going, iterate, carry)
    ji = _inv3(J)
    sizes = (_size(ji @ R, L), d_prev)  # (the next correction, the last one taken), as the chord steps keep them

    def chord(carry, _):
        x, (_, d) = carry
        delta = -ji @ (_period(g, dt, main, _start(x))[3:6] - x)
        return (x + delta, (d, _size(delta, L))), None

    if chords > 0:
        (x, sizes), _ = jax.lax.scan(chord, (x, sizes), None, length=chords)
    return x, ji, sizes


@functools.partial(jax.custom_jvp, nondiff_argnums=(5, 6))
def _steady(g, main, dt, nu0, scale, newton, chords):
    """The periodic state (``_newton``) with its derivative from the implicit function theorem:
    ``dnu = -(dR/dnu)^-1 (dR/dp dp)``, dR/dnu by forward differences at the solution and
    dR/dp dp one linearised period."""
    return _newton(g, main, dt, nu0, scale, newton, chords)


@_steady.defjvp
def _steady_jvp(newton, chords, primals, tangents):
    g, main, dt, nu0, scale = primals
    dg, dmain, ddt = tangents[:3]
    nu, ji, sizes = _steady(g, main, dt, nu0, scale, newton, chords)
    _, ji_here = _fd_jacobian(g, main, dt, nu, math.sqrt(float(jnp.finfo(nu.dtype).eps)) * scale)

    def residual(g_, main_, dt_):
        return _period(g_, dt_, main_, _start(nu))[3:6] - nu

    _, dR = jax.jvp(residual, (g, main, dt), (dg, dmain, ddt))
    zeros = jax.tree_util.tree_map(jnp.zeros_like, (ji, sizes))
    return (nu, ji, sizes), (-ji_here @ dR,) + zeros


def _records(su: _Setup, ys):
    """What each recorded step reports at its start (ys (steps, 6)): the state, heading, nose,
    tail tip, centre of mass and its velocity (world), joint torques (eq. T) and power."""
    g = su.g
    lay_main, lay_aux = _layout(g.length.shape[0])
    Mt, Mn, It = _masses(g)

    def emit(row, ex, y):
        tb = _unpack(row, lay_main)
        _, ((ft, fn, mo, (ta, tn), _), a0x, a0y, th) = _rhs(g, tb, y)
        ax_ = _unpack(ex, lay_aux)
        w = y[5]
        tx, ty = tb["tx"], tb["ty"]
        acc_t = a0x * tx + a0y * ty + th * tb["rxt"] + ax_["bt0"] + w * (ax_["bt1"] + w * ax_["bt2"])
        acc_n = a0y * tx - a0x * ty + th * tb["rdt"] + ax_["bn0"] + w * (ax_["bn1"] + w * ax_["bn2"])
        lt, ln = Mt * acc_t - ft, Mn * acc_n - fn
        lx, ly = lt * tx - ln * ty, lt * ty + ln * tx
        S = It * (th + ax_["alpha"]) - mo
        # distal sums: what segments k.. N-1 need about joint k (module doc, eq (T))
        A, Bx, By = jnp.cumsum(jnp.stack([tb["rxt"] * lt + tb["rdt"] * ln + S, lx, ly])[:, ::-1], axis=-1)[:, ::-1]
        px, py = ax_["px"], ax_["py"]
        ftx, fty = ta * tx[-1] - tn * ty[-1], ta * ty[-1] + tn * tx[-1]
        jx, jy = px[1:-1], py[1:-1]
        torque = A[1:] - (jx * By[1:] - jy * Bx[1:]) - ((px[-1] - jx) * fty - (py[-1] - jy) * ftx)
        c, s = jnp.cos(y[2]), jnp.sin(y[2])

        def world(vx, vy):
            return jnp.stack([c * vx - s * vy, s * vx + c * vy])

        rc, vc = ax_["rcom"], ax_["vcom"]
        return dict(state=y, heading=y[2], nose=y[0:2], tail=y[0:2] + world(px[-1], py[-1]),
                    com=y[0:2] + world(rc[0], rc[1]), vcom=world(y[3] - w * rc[1] + vc[0], y[4] + w * rc[0] + vc[1]),
                    torque=torque, power=jnp.sum(torque * jnp.diff(tb["sig"])),
                    speed=jnp.maximum(jnp.hypot(y[3], y[4]), su.L * jnp.abs(w)))

    return jax.vmap(emit)(su.main[0::4], su.aux, ys)


def _record(su: _Setup, nu):
    """The reported period from (0, 0, 0, nu): the end state and the step-start records."""
    y_end, ys = _integrate(su.g, su.dt, su.main, _start(nu), record=True)
    return y_end, _records(su, ys)


def _largest(x):
    """Largest value along axis 0 of periodic samples, each local maximum refined by the
    parabola through it and its two neighbours (so sampled peaks converge like the
    integration rather than like the sampling)."""
    prev, nxt = jnp.roll(x, 1, axis=0), jnp.roll(x, -1, axis=0)
    curv = prev - 2 * x + nxt
    peak = (x >= prev) & (x >= nxt) & (curv < 0)
    refined = x - (nxt - prev) ** 2 / (8 * jnp.where(peak, curv, -1.0))
    return jnp.max(jnp.where(peak, refined, x), axis=0)


def _swim_core(body, harmonics, frequency, fluid, wavelength, initial, rtol, cycles, steps, newton):
    su = _setup(body, harmonics, frequency, fluid, steps)
    g, f, dt, L = su.g, su.f, su.dt, su.L
    dtype = f.dtype
    T = 1 / f
    nu0 = _first_guess(su, initial, newton)
    nu, jinv, (_, d_prev) = _periodic(su, nu0, newton, cycles - 1)
    y_end, rec = _record(su, nu)
    d_last = _size(jinv @ (y_end[3:6] - nu), L)

    # heading trend over the final cycle and the swimming frame (module doc)
    th = rec["heading"]
    omega = (y_end[2] - th[0]) / T
    tk = dt * jnp.arange(steps, dtype=dtype)
    phi = jnp.mean(th - omega * tk) + omega * tk
    fwd = -jnp.stack([jnp.cos(phi), jnp.sin(phi)], axis=-1)
    lat = _perp(-fwd)
    speed = jnp.mean(_dot(rec["vcom"], fwd))
    vlat = _dot(rec["vcom"], lat)
    vlat = vlat - jnp.mean(vlat)
    ycom = jnp.cumsum(0.5 * (vlat + jnp.roll(vlat, -1))) * dt  # trapezoid: the centre of mass about its mean path
    ycom = jnp.roll(ycom, 1) - jnp.mean(ycom)

    def lateral(p):
        return _dot(p - rec["com"], lat) + ycom

    torque = rec["torque"]
    signals = jnp.stack([lateral(rec["nose"]), lateral(rec["tail"]), th - phi], axis=-1)
    peaks = _largest(jnp.concatenate([signals, -signals, jnp.abs(torque)], axis=-1))
    lateral_recoil, a_tail, yaw_recoil = (0.5 * (peaks[i] + peaks[3 + i]) for i in range(3))
    power = jnp.mean(rec["power"])
    u_abs = jnp.abs(speed)
    pos_u = u_abs > 0
    safe_u = jnp.where(pos_u, u_abs, 1.0)
    drag = jnp.sum(g.k_tangent) * speed**2  # the straight body's drag at U (module doc)
    useful = (speed > 0) & (power > 0)
    eff = jnp.where(useful, drag * speed / jnp.where(useful, power, 1.0), 0.0)
    cot = jnp.where(pos_u, power / (g.total_mass * GRAVITY * safe_u), jnp.inf)
    strouhal = jnp.where(pos_u, 2 * f * a_tail / safe_u, jnp.inf)
    slip = jnp.full((), jnp.nan, dtype) if wavelength is None else speed / (jnp.asarray(wavelength, dtype) * f)

    ratio = jnp.where(jnp.isfinite(d_prev) & (d_prev > 0), d_last / jnp.where(d_prev > 0, d_prev, 1.0), 0.95)
    ratio = jnp.where(d_last > 0, jnp.clip(ratio, 0.0, 0.95), 0.0)
    converged = d_last / (1 - ratio) <= rtol * (u_abs + 0.1 * f * L)
    bound = 1e3 * (f * L + jnp.hypot(nu0[0], nu0[1]) + L * jnp.abs(nu0[2]))
    finite = jnp.all(jnp.isfinite(y_end)) & jnp.all(jnp.isfinite(torque)) & jnp.isfinite(power)
    blown = ~finite | (jnp.max(rec["speed"]) > bound)
    res = SwimResult(speed, omega, lateral_recoil, yaw_recoil, peaks[6:],
                     jnp.sqrt(jnp.mean(torque**2, axis=0)), power, eff, cot, speed / (f * L), strouhal, slip,
                     converged & ~blown)
    return res, blown


_swim_jit = jax.jit(_swim_core, static_argnames=("cycles", "steps", "newton"))


def _inputs(body, harmonics, frequency, fluid, *rest):
    """Every traced input as an array of the body's float type, so equal shapes share one
    compiled program whether the caller passed Python floats, numpy or JAX arrays."""
    dtype = _dtype(body)

    def cast(x):
        return None if x is None else jnp.asarray(x, dtype)

    body = dataclasses.replace(body, lengths=cast(body.lengths), widths=cast(body.widths),
                               heights=cast(body.heights), mass=cast(body.mass))
    gait = chain.JointHarmonics(cast(harmonics.mean), cast(harmonics.amplitude), cast(harmonics.phase), None, None)
    fluid = Fluid(**{f.name: cast(getattr(fluid, f.name)) for f in dataclasses.fields(Fluid)})
    rest = tuple(jax.tree_util.tree_map(cast, r) for r in rest)
    return (body, gait, cast(frequency), fluid) + rest


def _check_run(body, harmonics, frequency, fluid, cycles, steps_per_cycle, newton):
    check_body(body)
    _check_fluid(fluid)
    _check_gait(body, harmonics, frequency)
    c, s = _check_counts(cycles, steps_per_cycle)
    n = int(newton)
    if n != newton or n < 0:
        raise ValueError(f"newton = {newton} must be a whole number >= 0")
    return c, s, n


def swim(body: SerialBody, harmonics: chain.JointHarmonics, frequency, *, fluid: Fluid = Fluid(),
         cycles: int = CYCLES, steps_per_cycle: int = STEPS_PER_CYCLE, wavelength=None,
         initial: State | None = None, newton: int = NEWTON, rtol: float = RTOL) -> SwimResult:
    """Steady free swimming under the prescribed joint motion (module doc).

    Args:
      body: the geometry (``check_body``).
      harmonics: ``chain.JointHarmonics`` (mean (J,), amplitude and phase (J, H), rad) with
        J = N - 1; the joint angles are ``chain.harmonic_drive`` of them.
      frequency: f, Hz.
      fluid: the coefficients.
      cycles: with ``newton > 0``, ``cycles - 1`` chord steps after the Newton steps, then the
        reported period; with ``newton = 0``, ``cycles - 1`` plain periods from the start
        (relaxation from rest) before the reported one (static).
      steps_per_cycle: RK4 steps per period (static).
      wavelength: the body wave's wavelength (m), for the slip; None gives NaN slip.
      initial: a ``State`` to start from instead of ``rest_state`` (its position and heading
        do not matter: the fluid is uniform).
      newton: the most safeguarded Newton steps on the period map; the solve stops once the
        correction is below ``TOLERANCE f L`` (static; 0: plain relaxation).
      rtol: relative tolerance of the convergence test behind ``ok``: the estimated error of
        the periodic state within ``rtol (|U| + 0.1 f L)`` (m/s).

    Returns:
      ``SwimResult``. Called eagerly, an integration that blew up (a time step too large for
      the body and fluid) raises ``ValueError``; under jit or vmap it returns ``ok = False``.
    """
    c, s, n = _check_run(body, harmonics, frequency, fluid, cycles, steps_per_cycle, newton)
    res, blown = _swim_jit(*_inputs(body, harmonics, frequency, fluid, wavelength, initial, rtol),
                           cycles=c, steps=s, newton=n)
    flag = nonharmonic._concrete(blown)
    if flag is not None and np.any(flag):
        raise ValueError(
            f"the integration blew up (a state not finite or above 1000 body lengths per cycle) with "
            f"steps_per_cycle = {s}: the time step is too large for this body and fluid; raise steps_per_cycle")
    return res


def _periodic_core(body, harmonics, frequency, fluid, initial, cycles, steps, newton):
    su = _setup(body, harmonics, frequency, fluid, steps)
    nu, _, _ = _periodic(su, _first_guess(su, initial, newton), newton, cycles)
    z = jnp.zeros((), nu.dtype)
    return State(jnp.zeros(2, nu.dtype), z, nu[:2], nu[2])


_periodic_jit = jax.jit(_periodic_core, static_argnames=("cycles", "steps", "newton"))


def periodic_state(body: SerialBody, harmonics: chain.JointHarmonics, frequency, *, fluid: Fluid = Fluid(),
                   cycles: int = CYCLES, steps_per_cycle: int = STEPS_PER_CYCLE, initial: State | None = None,
                   newton: int = NEWTON) -> State:
    """The state at the start of a period of steady swimming (nose at the origin, heading 0),
    found as ``swim`` finds it; pass it as ``trajectory(..., initial=...)`` to watch steady
    swimming instead of the start from rest."""
    c, s, n = _check_run(body, harmonics, frequency, fluid, cycles, steps_per_cycle, newton)
    return _periodic_jit(*_inputs(body, harmonics, frequency, fluid, initial), cycles=c - 1, steps=s, newton=n)


def _trajectory_core(body, harmonics, frequency, fluid, initial, cycles, steps):
    su = _setup(body, harmonics, frequency, fluid, steps)
    dtype = su.f.dtype
    start = _impulse_free_start(su.g, su.main[0], dtype) if initial is None else initial
    y0 = jnp.concatenate([jnp.asarray(start.position, dtype), jnp.asarray(start.heading, dtype)[None],
                          _head_velocity(start, dtype)])

    def cycle(y, _):
        return _integrate(su.g, su.dt, su.main, y, record=True)

    _, ys = jax.lax.scan(cycle, y0, None, length=cycles)
    rec = jax.vmap(lambda y: _records(su, y))(ys)
    return ys.reshape(-1, 6), rec["torque"].reshape(cycles * steps, -1), rec["power"].reshape(-1), su.dt


_trajectory_jit = jax.jit(_trajectory_core, static_argnames=("cycles", "steps"))


def trajectory(body: SerialBody, harmonics: chain.JointHarmonics, frequency, *, fluid: Fluid = Fluid(),
               cycles: int = CYCLES, steps_per_cycle: int = STEPS_PER_CYCLE, samples: int | None = None,
               initial: State | None = None) -> Trajectory:
    """The swimming body in the world frame, integrated from ``initial`` (default
    ``rest_state``) for ``cycles`` periods of ``steps_per_cycle`` RK4 steps, for animations
    and checks.

    Returns ``Trajectory``: points (S, N + 1, 2) m (nose, joints, tail tip), times (S,) s,
    states (``State`` with a leading S axis), joint torques (S, J) N m and power (S,) W, at
    every step's start (``samples=None``, S = cycles x steps_per_cycle) or at ``samples``
    instants spread evenly over the run (the nearest step starts; the times are theirs).
    """
    c, s, _ = _check_run(body, harmonics, frequency, fluid, cycles, steps_per_cycle, 0)
    body, gait, frequency, fluid, initial = _inputs(body, harmonics, frequency, fluid, initial)
    ys, torque, power, dt = _trajectory_jit(body, gait, frequency, fluid, initial, cycles=c, steps=s)
    total = c * s
    if samples is None:
        idx = np.arange(total)
    else:
        n = int(samples)
        if n != samples or n < 2:
            raise ValueError(f"samples = {samples} must be a whole number >= 2")
        idx = np.unique(np.round(np.linspace(0, total - 1, n)).astype(int))
    ys, torque, power = ys[idx], torque[idx], power[idx]
    times = dt * jnp.asarray(idx, ys.dtype)
    q = chain.harmonic_drive(times, gait, jnp.asarray(frequency, ys.dtype))
    lengths = jnp.asarray(body.lengths, ys.dtype)
    absolute = ys[:, 2:3] + jnp.concatenate([jnp.zeros_like(q[:, :1]), jnp.cumsum(q, axis=-1)], axis=-1)
    steps_xy = lengths[:, None] * jnp.stack([jnp.cos(absolute), jnp.sin(absolute)], axis=-1)
    pts = ys[:, None, 0:2] + jnp.concatenate([jnp.zeros_like(steps_xy[:, :1]), jnp.cumsum(steps_xy, axis=1)],
                                             axis=1)
    c_, s_ = jnp.cos(ys[:, 2]), jnp.sin(ys[:, 2])
    vel = jnp.stack([c_ * ys[:, 3] - s_ * ys[:, 4], s_ * ys[:, 3] + c_ * ys[:, 4]], axis=-1)
    return Trajectory(pts, times, State(ys[:, 0:2], ys[:, 2], vel, ys[:, 5]), torque, power)


class Transient(NamedTuple):
    """A run from rest driven by a joint table (``transient``): at every step's start, ``times``
    (S,) s, the ``states`` (``State``, leaves with a leading S axis) and the robot's centre of
    mass ``com`` (S, 2) m, world frame (the body's own: ``State``'s frame, swimming toward
    ``heading + pi``)."""

    times: jax.Array
    states: State
    com: jax.Array


def _transient_core(body, fluid, q, qd, qdd, dt, initial=None):
    dtype = _dtype(body)
    g = _geometry(body, fluid, dtype)
    main, aux = jax.vmap(lambda a, b, c: _table_row(g, a, b, c))(q, qd, qdd)  # (2S + 1, K): every half step
    even, odd = main[0:-1:2], main[1::2]
    main4 = jnp.stack([even, odd, odd, main[2::2]], axis=1).reshape(-1, main.shape[-1])
    start = _impulse_free_start(g, main[0], dtype) if initial is None else initial
    y0 = jnp.concatenate([start.position, start.heading[None], _head_velocity(start, dtype)])
    _, ys = _integrate(g, dt, main4, y0, record=True)  # (S, 6) at each step's start
    layout = _layout(g.length.shape[0])[1]
    off = jax.vmap(lambda row: _unpack(row, layout)["rcom"])(aux[0:-1:2])  # the centre of mass from the nose, head frame
    c, s_ = jnp.cos(ys[:, 2]), jnp.sin(ys[:, 2])
    com = ys[:, 0:2] + jnp.stack([c * off[:, 0] - s_ * off[:, 1], s_ * off[:, 0] + c * off[:, 1]], axis=-1)
    vel = jnp.stack([c * ys[:, 3] - s_ * ys[:, 4], s_ * ys[:, 3] + c * ys[:, 4]], axis=-1)
    return State(ys[:, 0:2], ys[:, 2], vel, ys[:, 5]), com


_transient_jit = jax.jit(_transient_core)


def transient(body: SerialBody, q, qd, qdd, dt, *, fluid: Fluid = Fluid(), initial: State | None = None) -> Transient:
    """The body swimming from rest while its joints follow a given table, for S = (len(q) - 1)
    / 2 RK4 steps of ``dt`` s: a schedule's transient (``diffgait.transient``), not a periodic
    state.

    ``q``, ``qd``, ``qdd``: (2S + 1, J) joint angles (rad), rates and accelerations at every half
    step ``k dt / 2`` (the RK4 stages). The run starts at the impulse-free state of the first
    row (at rest in still water when the joints start at rest), or at ``initial`` (a ``State``,
    world frame: a run continued from an earlier one's state, ``diffgait.follow``).
    Differentiable in the table, the body and the fluid (one ``lax.scan``).
    """
    check_body(body)
    _check_fluid(fluid)
    dtype = _dtype(body)
    q, qd, qdd = (jnp.asarray(x, dtype) for x in (q, qd, qdd))
    J = body.lengths.shape[0] - 1
    if q.ndim != 2 or q.shape[1] != J or q.shape != qd.shape or q.shape != qdd.shape or q.shape[0] < 3 \
            or q.shape[0] % 2 != 1:
        raise ValueError(f"the joint table must be (2S + 1, {J}) angles, rates and accelerations (S >= 1 steps), "
                         f"got {tuple(q.shape)}, {tuple(qd.shape)}, {tuple(qdd.shape)}")
    if not (math.isfinite(float(dt)) and float(dt) > 0):
        raise ValueError(f"dt = {float(dt):g} s must be a finite number > 0")
    fl = Fluid(**{f.name: jnp.asarray(getattr(fluid, f.name), dtype) for f in dataclasses.fields(Fluid)})
    body = dataclasses.replace(body, **{k: jnp.asarray(getattr(body, k), dtype)
                                        for k in ("lengths", "widths", "heights", "mass")})
    if initial is not None:
        initial = State(*(jnp.asarray(x, dtype) for x in initial))
        if initial.position.shape != (2,) or initial.velocity.shape != (2,) or initial.heading.shape != () \
                or initial.heading_rate.shape != ():
            raise ValueError("initial must be a State of a (2,) position, a heading, a (2,) velocity and a heading rate")
    states, com = _transient_jit(body, fl, q, qd, qdd, jnp.asarray(dt, dtype), initial)
    times = jnp.asarray(dt, dtype) * jnp.arange(states.heading.shape[0], dtype=dtype)
    return Transient(times, states, com)


# ---- loads for a given motion ----------------------------------------------------------------


@jax.jit
def _fluid_loads_core(body, fluid, psi, velocities, rates, accelerations, angular_accelerations):
    dtype = _dtype(body)
    g = _geometry(body, fluid, dtype)
    tau = jnp.stack([jnp.cos(psi), jnp.sin(psi)], axis=-1)
    seg = g.length[:, None] * tau
    points = jnp.concatenate([jnp.zeros((1, 2), dtype), jnp.cumsum(seg, axis=0)])
    kin = _Kin(tau, _perp(tau), points, points[:-1] + 0.5 * seg, velocities, rates, jnp.zeros_like(seg),
               jnp.zeros_like(psi), jnp.zeros_like(seg))
    force, moment, nose, tail = _loads(g, kin)
    force = force - _apply(g.added_axial, g.added_normal, kin, accelerations)
    moment = moment - g.added_inertia * angular_accelerations
    return Loads(force, moment, nose, tail)


def fluid_loads(body: SerialBody, headings, velocities, rates, accelerations, angular_accelerations, *,
                fluid: Fluid = Fluid()) -> Loads:
    """The fluid loads on the segments for a given motion (all in the world frame).

    headings (N,) rad: each segment's nose-to-tail axis from +x; velocities, accelerations
    (N, 2): of the segment centres (m/s, m/s^2); rates, angular_accelerations (N,) rad/s,
    rad/s^2. Returns ``Loads``: added mass (strip theory, Kirchhoff's equations per segment),
    quadratic drag and the flux terms at the edges (module doc, F1 to F3).
    """
    check_body(body)
    _check_fluid(fluid)
    body, _, _, fluid, *motion = _inputs(body, _ZERO_GAIT, 1.0, fluid, headings, velocities, rates, accelerations,
                                         angular_accelerations)
    return _fluid_loads_core(body, fluid, *motion)


_ZERO_GAIT = chain.JointHarmonics(np.zeros(1), np.zeros((1, 1)), np.zeros((1, 1)), None, None)


def _towed_core(body, harmonics, frequency, speed, fluid, samples):
    dtype = _dtype(body)
    g = _geometry(body, fluid, dtype)
    gait = _gait(harmonics, frequency, dtype)
    U = jnp.asarray(speed, dtype)
    k = np.arange(samples)
    arg = 2 * np.pi * np.arange(1, gait.w.shape[0] + 1)[None, :] * k[:, None] / samples
    s_tab, c_tab = jnp.asarray(np.sin(arg), dtype), jnp.asarray(np.cos(arg), dtype)
    z = jnp.zeros((), dtype)
    v0 = jnp.stack([-U, z])

    def one(s, c):
        kin = _kinematics(g.length, z, v0, z, *_joint_state(gait, s, c))
        force, moment, nose, tail = _loads(g, kin)
        f_am = -_apply(g.added_axial, g.added_normal, kin, kin.b)
        m_am = -g.added_inertia * kin.alpha
        # split the velocity-dependent loads again: drag alone
        g0 = g._replace(added_axial=jnp.zeros_like(g.added_axial), added_normal=jnp.zeros_like(g.added_normal),
                        m_nose=z, m_tail=z)
        f_drag, m_drag, _, _ = _loads(g0, kin)
        total = force + f_am
        mom = moment + m_am
        fx = jnp.sum(total[:, 0]) + nose[0] + tail[0]
        fy = jnp.sum(total[:, 1]) + nose[1] + tail[1]
        yaw = jnp.sum(_cross(kin.r, total) + mom) + _cross(kin.points[-1], tail)
        tip_v = kin.cdot[-1] + 0.5 * g.length[-1] * kin.omega[-1] * kin.nrm[-1]
        work = -(jnp.sum(total * kin.cdot) + jnp.sum(mom * kin.omega) + jnp.sum(nose * v0) + jnp.sum(tail * tip_v))
        return jnp.stack([-fx, -(fx - jnp.sum(f_drag[:, 0])), -jnp.sum(f_drag[:, 0]), fy, yaw, work])

    out = jnp.mean(jax.vmap(one)(s_tab, c_tab), axis=0)
    return Towed(*out)


_towed_jit = jax.jit(_towed_core, static_argnames=("samples",))


def towed(body: SerialBody, harmonics: chain.JointHarmonics, frequency, speed, *, fluid: Fluid = Fluid(),
          samples: int = 128) -> Towed:
    """Mean loads on the body towed head first at ``speed`` (m/s) with its head held on a
    straight path (no recoil): the tethered variant behind the Lighthill check (module doc).
    ``samples`` instants per period (periodic rectangle rule)."""
    check_body(body)
    _check_fluid(fluid)
    _check_gait(body, harmonics, frequency)
    n = int(samples)
    if n != samples or n < 4:
        raise ValueError(f"samples = {samples} must be a whole number >= 4")
    body, gait, frequency, fluid, speed = _inputs(body, harmonics, frequency, fluid, speed)
    return _towed_jit(body, gait, frequency, speed, fluid, samples=n)


# ---- robots and gaits ---------------------------------------------------------------------------

OBJECTIVES = ("speed", "thrust", "efficiency", "cost_of_transport")
UNCONVERGED = ("the periodic steady state was not reached to the solver's tolerance for this gait; its numbers "
               "are approximate")
"""The one line the command line prints for a gait whose ``SwimResult.ok`` is False."""
EXACT_HARMONICS = 8  # joint harmonics kept for the exact chain (the paper form plays the gait's own count)


def preset_body(preset) -> SerialBody:
    """The free-swimming body of a serial robot (``robots.Preset`` of ``kind = "chain"``): its head,
    links, widths, heights and mass; ``ValueError`` naming what the robot file lacks."""
    if preset.kind != "serial":
        raise ValueError(f"robot {preset.name!r} is not a serial body (kind {preset.file_kind!r}); the multibody "
                         "model swims a head and links")
    spec = preset.chain
    if not spec.head_length > 0 or spec.widths is None or spec.heights is None:
        missing = [k for k, bad in (("head_length_mm > 0", not spec.head_length > 0), ("widths_mm", spec.widths is None),
                                    ("heights_mm", spec.heights is None)) if bad]
        raise ValueError(f"robot {preset.name!r}: the multibody model needs [chain] {', '.join(missing)} "
                         "(the free body's head and each segment's size)")
    return SerialBody.from_spec(spec, preset.mass)


def gait_harmonics(preset, params, angle: str = "paper") -> chain.JointHarmonics:
    """The joint motion a serial robot's servos play for a gait, as the sine series ``swim`` takes.

    ``angle="paper"``: the gait's own count of harmonics of each joint (the first alone for the
    harmonic gait, Sec. IV), as ``chain.preset_angles`` plays them; ``"exact"``: the exact chain
    on the wave, to ``EXACT_HARMONICS`` harmonics. Differentiable in the gait (implicit chain)."""
    ch = chain.preset_chain(preset)
    n = EXACT_HARMONICS if angle == "exact" else (1 if params.m is None else int(params.harmonics or 3))
    h = chain.chain_harmonics(ch, params, n_harmonics=n, samples=max(64, 4 * n + 8))
    return h


def preset_fluid(preset) -> Fluid:
    """The water of a robot file: its ``[hydro]`` density and ``multibody_*`` coefficients (the
    model's own defaults unless the file, e.g. a calibrated one, sets them)."""
    return Fluid(density=preset.water_density, normal_drag=preset.multibody_normal_drag,
                 tangential_drag=preset.multibody_tangential_drag, added_mass=preset.multibody_added_mass,
                 edge_flux=preset.multibody_edge_flux)


def swim_gait(preset, params, angle: str = "paper", **options) -> SwimResult:
    """``swim`` of a serial robot playing a gait (``gait_harmonics``) in the robot file's water
    (``preset_fluid``, unless ``fluid=`` is given); options go to ``swim``."""
    options.setdefault("wavelength", params.wavelength)
    if options.get("fluid") is None:
        options["fluid"] = preset_fluid(preset)
    return swim(preset_body(preset), gait_harmonics(preset, params, angle), params.frequency, **options)


def gait_objective(name: str, preset, params, *, speed=None, angle: str = "paper", unconverged=None,
                   fluid: Fluid | None = None):
    """A figure of merit of a serial robot's gait in the free-swimming model (larger is better):
    ``speed`` (m/s, steady free swimming), ``efficiency`` (Froude), ``cost_of_transport``
    (minus P / (m g U), U floored at 1 mm/s) or ``thrust`` (N, towed at ``speed``, default the
    robot's nominal speed, no recoil). Traceable in the gait's leaves. ``unconverged``: what a
    swimming figure is where the periodic steady state was not reached (``SwimResult.ok``
    False; a sweep passes NaN so that the point gives no number); None keeps the figure.
    ``fluid``: the coefficients (default the robot file's, ``preset_fluid``; its leaves may be traced)."""
    fluid = preset_fluid(preset) if fluid is None else fluid
    if name not in OBJECTIVES:
        raise ValueError(f"unknown objective {name!r} for the multibody model; known: {', '.join(OBJECTIVES)}")
    if name == "thrust":
        u = preset.nominal_speed if speed is None else speed
        return towed(preset_body(preset), gait_harmonics(preset, params, angle), params.frequency, u,
                     fluid=fluid).thrust
    res = swim_gait(preset, params, angle, fluid=fluid)
    if name == "speed":
        value = res.speed
    elif name == "efficiency":
        value = res.efficiency
    else:
        value = -res.power / (jnp.asarray(preset.mass) * GRAVITY * jnp.maximum(res.speed, 1e-3))
    return value if unconverged is None else jnp.where(res.ok, value, jnp.asarray(unconverged, value.dtype))
