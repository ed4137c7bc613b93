"""Transient runs of a gait schedule: the robot starts at rest, plays the plan, and goes somewhere.

A schedule (``diffgait.schedule``) is a servo table; this module swims it from rest and reports
the path, in the one user-facing frame of every path, plan and route: the robot starts with its
centre of mass at the origin swimming toward +x, +y is to its left, and ``heading`` is the
direction it swims, counter-clockwise positive seen from above (a left turn raises it).

Engines:

* ``multibody`` (``diffgait.multibody.transient``): the free-swimming model integrated from
  rest by RK4 in one ``lax.scan`` (differentiable in the joint table, the body and the water;
  not the periodic solve). The joints follow the schedule's closed form (its phase integral and
  quintic ramps, ``schedule.play``) at every RK4 half step: angles and rates exact, the
  accelerations by central differences of the exact rates (second order in the step).
  ``STEPS_PER_BEAT`` steps per beat at the plan's highest frequency, as the periodic solve's
  default, so a long enough segment reaches the periodic solve's speed (the tests check it
  within 2 %).
  A fin robot (knifefish8, the manta) swims its hull (``diffgait.finbody.transient``): the
  rays' columns of the same table (``finbody.ray_columns``; the manta's middle ray plays its
  root servo, the chain's first joint), RK4 on the same half steps, the hull's reference point
  (its centre of mass) and heading already in the user frame; its outline is the fin's base
  line, two points, the first ray's (the nose) and the last's.
* ``mujoco`` (``diffgait.mujoco_sim.play_table``): MuJoCo's position servos following the
  plan's servo table itself (at its ``rate_hz``, linearly interpolated), the table the robot
  would receive. A fin robot: ``diffgait.mujoco_fin.play_table``, its hull and the fin's plates
  on their hinges, the servos following the table's ray columns, the pose in the user frame.

Reported (``Path``): the centre of mass's position, and the heading averaged over the beat
before each instant (the head's yaw oscillates within a beat; its beat mean is where the robot
points), at every step; at each segment's end (``segment_poses``) and at the plan's end.
Distances: ``distance`` is the path length of the centre of mass sampled once per beat (the
beat's own sideways wiggle left out), ``displacement`` the straight line from the start.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from diffgait import schedule

__all__ = ["ENGINES", "STEPS_PER_BEAT", "Path", "Pose", "joint_table", "run", "segment_poses"]

ENGINES = ("multibody", "mujoco")
STEPS_PER_BEAT = 24
"""RK4 steps per beat at the plan's highest frequency (``multibody.STEPS_PER_CYCLE``)."""


@dataclasses.dataclass(frozen=True)
class Pose:
    """Where the robot is: ``x``, ``y`` m and ``heading`` rad, user frame (module doc), at ``time`` s."""

    time: float
    x: float
    y: float
    heading: float

    def as_json(self) -> dict:
        return {"time_s": self.time, "x_mm": 1e3 * self.x, "y_mm": 1e3 * self.y,
                "heading_deg": math.degrees(self.heading)}


@dataclasses.dataclass(frozen=True)
class Path:
    """A transient run: ``times`` (S,) s, ``x``, ``y`` (S,) m and ``heading`` (S,) rad in the user
    frame (module doc), the body's outline ``points`` (S, N + 1, 2) m (nose, joints, tail tip, user
    frame; a fin robot's (S, 2, 2): its first ray's base and its last's), the ``engine``, each segment's end ``segments`` (``Pose``), the ``final``
    pose, ``distance`` and ``displacement`` m."""

    engine: str
    times: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    points: np.ndarray
    segments: tuple[Pose, ...]
    final: Pose
    distance: float
    displacement: float


def joint_table(plan: schedule.Plan, angle: str = "paper", steps_per_beat: int = STEPS_PER_BEAT):
    """``(q, qd, qdd, dt)``: the plan's joint angles (rad), rates and accelerations at every half
    step of ``dt`` s, (2S + 1, J) each, the plan's closed form (module doc). The limits are
    not checked here (``run`` checks them on the servo table first)."""
    table = schedule.play(plan, angle=angle, check=False)
    f_max = float(np.max(table.frequency))
    dt = 1.0 / (steps_per_beat * f_max)
    fine = schedule.play(dataclasses.replace(plan, rate=2.0 / dt), angle=angle, check=False)
    n = fine.time_s.size
    n -= 1 - n % 2  # an odd count: 2S + 1 half steps
    q, qd = fine.angles[:n], fine.speeds[:n]
    qdd = np.gradient(qd, dt / 2, axis=0, edge_order=2)
    return q, qd, qdd, dt


def _beat_mean(times, heading, frequency_at, t_end):
    """The heading averaged over the beat before ``t_end`` (the head's yaw oscillates in a beat)."""
    period = 1.0 / frequency_at(t_end)
    sel = (times <= t_end + 1e-12) & (times >= t_end - period - 1e-12)
    return float(np.mean(heading[sel])) if sel.any() else float(np.interp(t_end, times, heading))


def _beats(table):
    """``(frequency at t, the instants each beat ends)`` from a played table's phase."""
    def frequency_at(t):
        return float(np.interp(t, table.time_s, table.frequency))

    psi = np.maximum.accumulate(table.phase)  # the phase integral never falls (f > 0)
    k = np.arange(1, int(psi[-1] // (2 * math.pi)) + 1)
    return frequency_at, np.interp(2 * math.pi * k, psi, table.time_s)


def segment_poses(plan: schedule.Plan, times, x, y, heading, frequency_at) -> tuple[tuple[Pose, ...], Pose]:
    """The pose at each segment's end and at the plan's end (module doc)."""
    ends = np.cumsum([s.duration for s in plan.segments])
    poses = []
    for t_e in ends:
        t_e = min(float(t_e), float(times[-1]))
        poses.append(Pose(t_e, float(np.interp(t_e, times, x)), float(np.interp(t_e, times, y)),
                          _beat_mean(times, heading, frequency_at, t_e)))
    return tuple(poses), poses[-1]


def _outline(com, heading, q, body):
    """Nose, joints and tail tip (S, N + 1, 2) m from the centre of mass, the head's heading
    (its nose-to-tail axis) and the joint angles, in the engine's frame: the segments laid from
    the nose along their absolute angles, shifted so that their mass-weighted midpoints (each
    segment's share of the mass, ``multibody``'s) sit on the centre of mass."""
    lengths = np.asarray(body.lengths, dtype=float)
    vol = lengths * np.asarray(body.widths, dtype=float) * np.asarray(body.heights, dtype=float)
    share = vol / vol.sum()
    absolute = heading[:, None] + np.concatenate([np.zeros((q.shape[0], 1)), np.cumsum(q, axis=1)], axis=1)
    steps = lengths * np.stack([np.cos(absolute), np.sin(absolute)], axis=-1).transpose(2, 0, 1)  # (2, S, N)
    pts = np.concatenate([np.zeros((2, q.shape[0], 1)), np.cumsum(steps, axis=-1)], axis=-1)  # from the nose
    mid = 0.5 * (pts[..., 1:] + pts[..., :-1])
    shift = np.asarray(com, dtype=float).T - np.sum(share * mid, axis=-1)
    return (pts + shift[..., None]).transpose(1, 2, 0)


def _user_frame(times, com, heading, points):
    """The body's own frame (nose-to-tail axis at heading 0 along +x, swimming toward -x) turned
    half a turn about the start: the robot swims toward +x with its centre of mass at the origin."""
    com = np.asarray(com, dtype=float)
    heading = np.unwrap(np.asarray(heading, dtype=float))
    x = -(com[:, 0] - com[0, 0])
    y = -(com[:, 1] - com[0, 1])
    pts = -(np.asarray(points, dtype=float) - com[0])
    return np.asarray(times, dtype=float), x, y, heading - heading[0], pts


def _fin_outline(preset, x, y, heading):
    """A fin robot's hull drawn as the line from its first ray's base to its last's (S, 2, 2) m,
    user frame: the base line lies at ``(X - x_ray, Y)`` forward and left of the reference point
    ``(X, Y, Z)`` (``finbody`` module doc: forward = the fin's -x, left = its -y)."""
    X, Y, _ = preset.reference
    ends = np.asarray([preset.ray_positions[0], preset.ray_positions[-1]], dtype=float)
    fwd, left = X - ends, np.full(2, float(Y))  # (2,) each, in the hull's own axes
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    px = x[:, None] + c * fwd - s * left
    py = y[:, None] + s * fwd + c * left
    return np.stack([px, py], axis=-1)


def _fin_run(plan, preset, engine, angle, steps_per_beat):
    """``(times, x, y, heading, points)`` of a fin robot's hull swum from rest (``finbody.transient``)."""
    from diffgait import finbody

    q, qd, _, dt = joint_table(plan, angle, steps_per_beat)
    cols = finbody.ray_columns(preset)
    tr = finbody.transient(preset, q[:, cols], qd[:, cols], dt)
    times, x, y = (np.asarray(a, dtype=float) for a in (tr.times, tr.x, tr.y))
    heading = np.asarray(tr.heading, dtype=float)
    return times, x, y, heading, _fin_outline(preset, x, y, heading)


def run(plan: schedule.Plan, engine: str = "multibody", *, angle: str = "paper", steps_per_beat: int = STEPS_PER_BEAT,
        **mujoco_options) -> Path:
    """Swim the plan from rest in ``engine`` (module doc); ``ValueError`` for an unknown engine, a
    robot with nothing to swim, or a plan that breaks a servo limit (naming the segment, as
    ``schedule.play`` does). ``**mujoco_options``: the MuJoCo model's (``mujoco_sim.play_table``
    on a chain, ``mujoco_fin.mjcf`` on a fin)."""
    from diffgait import multibody

    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r} is not one of {', '.join(ENGINES)}")
    preset = plan.preset
    fin = preset.kind != "serial"
    if fin:
        from diffgait import finbody

        finbody.check_fin_robot(preset)
    elif preset.chain is None:
        raise ValueError(f"robot {preset.name!r} has no serial body to swim (kind {preset.file_kind!r}): a transient "
                         "run needs a head and links")
    table = schedule.play(plan, angle=angle)  # the servo table: every limit checked, a segment named
    frequency_at, beat_ends = _beats(table)
    if fin and engine == "multibody":
        times, x, y, heading, points = _fin_run(plan, preset, engine, angle, steps_per_beat)
    elif fin:
        from diffgait import mujoco_fin

        played = mujoco_fin.play_table(preset, table.time_s, table.angles, **mujoco_options)
        times, x, y, heading = (np.asarray(a, dtype=float) for a in played[:4])
        heading = np.unwrap(heading)
        points = _fin_outline(preset, x, y, heading)
    elif engine == "multibody":
        body = multibody.preset_body(preset)
        q, qd, qdd, dt = joint_table(plan, angle, steps_per_beat)
        tr = multibody.transient(body, q, qd, qdd, dt, fluid=multibody.preset_fluid(preset))
        com, psi = np.asarray(tr.com), np.asarray(tr.states.heading)
        joints = q[0::2][:psi.size]
        times, x, y, heading, points = _user_frame(np.asarray(tr.times), com, psi, _outline(com, psi, joints, body))
    else:
        from diffgait import mujoco_sim

        body = multibody.preset_body(preset)
        played = mujoco_sim.play_table(body, table.time_s, table.angles, torque_limit=preset.torque_limit,
                                       **mujoco_options)
        times, x, y, heading, points = _user_frame(played.times, played.com, played.heading,
                                                   _outline(played.com, played.heading, played.joints, body))
    segments, final = segment_poses(plan, times, x, y, heading, frequency_at)
    beat = np.unique(np.concatenate([[0.0], beat_ends[beat_ends < times[-1]], [times[-1]]]))
    bx, by = np.interp(beat, times, x), np.interp(beat, times, y)
    distance = float(np.sum(np.hypot(np.diff(bx), np.diff(by))))
    return Path(engine, times, x, y, heading, points, segments, final, distance, float(math.hypot(x[-1], y[-1])))
