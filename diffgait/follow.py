"""Closed loop in simulation: a robot following a route of waypoints, its commands picked from
its command map every beat by line-of-sight guidance and a PI heading controller.

A route (TOML, ``load_route``)::

    robot = "carangiform4"      # a preset name or a robot file (relative to the route)
    lookahead_mm = 300          # optional: the line-of-sight lookahead (default 1.5 body lengths)
    [[waypoint]]
    x_mm = 600                  # user frame: the start is the origin, swimming toward +x
    y_mm = 0
    radius_mm = 90              # optional: the acceptance radius (default half a body length)
    speed_m_s = 0.3             # optional: the cruise command on the leg to it (default the map's middle speed)
    [[waypoint]]
    x_mm = 600
    y_mm = 400                  # +y is the robot's left

The start (the origin) is the route's first point, so a route is the origin and at least one
``[[waypoint]]``; a route with one point (no waypoint) is refused, as is a waypoint on top of
the point before it (a leg shorter than 1 mm).

The loop, once per beat (a beat: one period of the generator's frequency when it starts):

1. **Measure** the pose in the user frame (``diffgait.transient``'s: the centre of mass, and
   the heading averaged over the beat just swum; a chain engine's body swims toward its -x, so
   its path is turned half a turn about the start; a fin robot's hull, ``diffgait.finbody``, is
   in the user frame already, its reference point the position).
2. **Guidance** (line of sight, Fossen 2011 ch. 10): on the leg from the previous point to the
   active waypoint, with ``e`` the cross-track distance (positive to the leg's left) and
   ``Delta`` the lookahead, the desired heading is ``chi_d = leg + atan(-e / Delta)`` (the
   line of sight to the point ``Delta`` ahead on the leg; within ``Delta`` of the leg's end,
   and past it, to the waypoint itself; before the leg's start, to the point ``Delta`` into the
   leg: a robot that turns on a circle wider than the legs falls behind a leg's start, and
   steering for the leg's line there took a unicycle on knifefish8's MuJoCo circle, 17.7 body
   lengths, off along the line the wrong way for some 2000 s). The waypoint is reached when the centre of mass comes
   within its radius (``reached_s``), and the next leg begins: every waypoint is chased until
   it is reached or the time is up (the hold rule below keeps a waypoint inside the turning
   circle from being orbited). With ``Gains.give_up`` a waypoint before the last is given up
   (missed) once the robot has passed the end of its leg by more than the radius within a
   lookahead of the leg's line (an overshoot along it): a patrol that keeps going rather than
   turning back (measured on a unicycle turning on a circle of 3.7 body lengths, a square of 4:
   giving up misses the third corner; chasing passes all four).
3. **Control**: ``r = Kp err + Ki integral(err)``, ``err`` the heading error wrapped to (-pi, pi],
   taken ``LEAD`` blend times ahead (a lead against the blend's lag): the heading predicted at
   the heading rate measured over the last beat, and the line of sight at its own rate over the
   last beat (a robot circling a point turns its line of sight with its heading; predicting the
   heading alone makes such an orbit an equilibrium: measured, carangiform4 circling 1200 mm
   ahead and 800 mm to the right at a lead of 2.1 s), the integral held while the command saturates
   (anti-windup); the speed command is the leg's cruise speed times ``max(cos(err), 0)`` (slower in
   a sharp turn, a tighter circle), raised or lowered to what the map reaches at that heading rate
   (its ``speed_range``). The map's heading rates are a few columns: the turn a cell leaves undone
   (the command less the cell's predicted rate, times the beat) is carried to the next beat's
   command (sigma-delta, at most one column's worth), so over a few beats the cells swim the asked
   rate on average. ``commandmap.lookup`` picks the cell; a command outside the map (a turn sharper
   than the map's, a cell it cannot reach) is clamped, counted (``clamped`` beats) and
   said once per run (``message``).

   A slow yaw. Before the run the loop measures how the heading rate answers a turn in the
   map's own model (``yaw_lag``: from straight swimming, the sharpest turn to either side at
   the cruise speed; the lag the time to 63 % of the final rate, a first-order response's time
   constant). Where it exceeds ``SLOW_BEATS`` beats the default gains are the slow robot's: the
   lead is the lag ``T`` itself and ``Kp = min(KP, 2 / T)``: a heading whose rate lags the
   command (``T r' + r = r_cmd``) under ``r_cmd = Kp (err - T r)`` obeys ``T psi'' + (1 + Kp T)
   psi' + Kp psi = 0``, whose roots at ``Kp T = 2`` are ``-1 / T`` and ``-2 / T`` (no overshoot,
   and no pole faster than the robot's own yaw). A lead of half a blend (0.25 s) with Kp 0.8
   leaves knifefish8's heading a damping ratio of 0.2, and it circles past its waypoints
   (measured: knifefish8's stable map, lag 10.4 s, Kp 0.19; carangiform4's 5 x 7 map, lag
   2.1 s, Kp stays 0.8 and the lead grows from half its 2 s blend, 1 s, to 2.1 s).

   Feedback on the map itself (``adapt``, default on): each reachable cell's heading rate and
   speed as swum start at the map's (a cell not yet swum is taken at its word) and, after every
   beat that held that cell for two beats running (for a slow yaw: for the lag), move ``ADAPT``
   of the way to the ones measured. Each heading-rate column offers the cell the cruise speed
   picks there, and the column whose cell's rate as swum is nearest the ask wins
   (``choose_swum``), so a map whose model is off by a factor, or whose turn has the wrong sign
   on this engine, is corrected by the beats swum. A sharpest turn (the rate command at the
   map's bound, or an ask beyond every rate as swum) plays, in the column holding the fastest
   turn that way as swum, its tightest circle (the least speed over heading rate). Learned cell
   by cell, a cell that does not turn on this engine gives the sharpest turn up to one that
   does: knifefish8's stable map turns in MuJoCo with its ray offset (+-10 deg, 0.0087 rad/s
   as swum) and hardly with m (0.0013), where its hull turns with both alike; learned by
   column, the loop settled on m and passed no corner after the first (measured: a 3600 s
   square).

   A waypoint inside the circle the robot turns on (its radius the swum speed over the sharpest
   learned rate to that side; ``Gains.turning_radius``) cannot be reached by turning toward it:
   chased, it is circled for ever. While it lies more than 1.5 acceptance radii inside that
   circle the heading at that moment is held (the same PI on the held heading) until it lies
   less than half a radius inside, then the chase resumes (a Dubins-like escape, with
   hysteresis; the tests check it on the unicycle).
4. **Drive**: the gait generator of ``commandmap.to_c_header`` blends toward the cell's drive:
   the phase accumulator and the first-order blend of the frequency and the frequency-weighted
   harmonic parts, taken in continuous time (``generator``: the limit of the header's
   recurrences as the tick shrinks; the tests compare the two). The engine swims one beat of
   those joint angles.

Engines: ``multibody`` (a serial robot: ``multibody.transient`` continued from the last beat's
state: one RK4 ``lax.scan`` of ``STEPS_PER_BEAT`` steps per beat, the joint rates and
accelerations of the generator exact, compiled once since every beat has the same shape; a fin
robot: its hull swimming free, ``finbody.transient`` continued likewise, the rays' columns of
the generator's table, ``finbody.ray_columns``) and ``mujoco`` (a serial robot: MuJoCo's
position servos, the generator's angles their targets at every step, one ``MjData`` kept
between beats; ``diffgait.mujoco_sim``'s model; a fin robot: ``mujoco_fin.FinModel``, the hull
and the fin's plates, its servos following the rays' columns likewise). A fin robot's map comes from the same hull
(``commandmap``); knifefish8's straight swimming is unstable there (``diffgait.finbody``,
"Stability"): with every gait of the family it falls into a spin of about 0.3 rad/s that
no cell of the map undoes within a beat or many (the cells' heading rates, as swum from rest,
are the first beats of that drift), so the default map (``default_map``) of a fin robot whose
stable gaits turn both ways holds those alone (``commandmap``, "Stable maps"): on knifefish8
half the envelope, turning at most 0.11 rad/s, a circle of some 3.7 body lengths. In
MuJoCo the same cells turn on a circle of 17.7 body lengths (the ray offset's; m's hardly at
all): the cells learned one by one and the segment's line of sight take it round the square of
4 body lengths a loop per corner (measured: every corner within its radius, the last at 2740 s).
An engine of one's own (a rig's driver, a fake for a test) is a callable ``follow_route`` takes
in place of a name, returning a fresh object that swims a beat as the module's engines do.

Reported (``Followed``): per waypoint ``reached_s`` (None when never within its radius) and
``miss`` (closest approach, m), both counted from the time its leg began (a route may end at its
start, or pass a later waypoint early; a waypoint whose leg the time ran out before: its closest
approach over the whole run, so a miss is always a number), ``cross_track_rms`` (m; the RMS
distance of the beat-end positions from the route's polyline), the path at every step and the
beats' commands.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from diffgait import _bounds

__all__ = ["ENGINES", "STEPS_PER_BEAT", "MAP_GRID", "MAP_FREQUENCIES", "LOOKAHEAD_L", "RADIUS_L", "KP", "KI", "LEAD",
           "ADAPT", "MAX_SECONDS", "NEWS_S", "mirror_map", "Waypoint", "Route", "Gains",
           "Followed", "route_from_dict", "load_route", "los", "guidance", "unicycle", "GenState", "cell_drive",
           "generator", "choose", "choose_swum", "follow_route", "cross_track", "map_from_json", "body_length",
           "Controller", "default_map", "yaw_lag", "LAG_BEATS", "SLOW_BEATS"]

ENGINES = ("multibody", "mujoco")
STEPS_PER_BEAT = 24
"""RK4 steps of the multibody engine per beat (``transient.STEPS_PER_BEAT``)."""
LOOKAHEAD_L = 1.5
"""Default line-of-sight lookahead, body lengths."""
RADIUS_L = 0.5
"""Default acceptance radius, body lengths."""
KP = 0.8
"""Proportional gain, 1/s: a heading error of 1 rad asks 0.8 rad/s."""
KI = 0.04
"""Integral gain, 1/s^2 (a heading rate the map's model gets wrong, trimmed over some 20 s)."""
LEAD = 0.5
"""The heading error is taken on the heading predicted ``LEAD`` blend times ahead at the
measured heading rate (a lead against the blend's lag; chosen on carangiform4's 3 x 5 and 5 x 7
maps, a 90 degree turn and its mirror, gains 0.4 to 0.8 and leads 0, 0.5 and 1 blend time)."""
ADAPT = 0.3
"""The learning rate of each column's heading rate as swum (module doc, 3): after two beats of a
column, its rate moves this share of the way to the one measured."""
MAP_GRID = (5, 7)
"""The command map ``diffgait simulate --follow`` builds when given none: speeds x heading rates."""
MAP_FREQUENCIES = 3
"""... over this many frequency levels of the gait family (``commandmap.candidate_table``)."""
LAG_BEATS = (10, 40)
"""The yaw step response (``yaw_lag``): beats of straight swimming from rest, then of the
sharpest left turn."""
SLOW_BEATS = 2.0
"""A yaw lag beyond this many of the turning cell's beats makes the loop's default gains the
slow robot's (module doc, 3)."""
MIN_LEG = 1e-3
"""m: a waypoint this close to the point before it is refused."""
MAX_SECONDS = 3600.0
"""s: the longest run (and the default time's bound)."""
NEWS_S = 20.0
"""s simulated between a run's progress calls (``follow_route``): a bar's or heartbeat's news."""

_ROUTE_KEYS = {"robot": "str", "lookahead_mm": "num", "waypoint": "list"}
_WAYPOINT_KEYS = {"x_mm": "num", "y_mm": "num", "radius_mm": "num", "speed_m_s": "num"}
_WORDS = {"num": "a finite number", "str": "a string", "list": "a list of [[waypoint]] tables"}


def _ok(kind, v):
    if kind == "num":
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    return {"str": str, "list": list}[kind] is type(v)


@dataclasses.dataclass(frozen=True)
class Waypoint:
    """A waypoint: ``x``, ``y`` m (user frame), acceptance ``radius`` m (None: ``RADIUS_L`` body
    lengths), cruise ``speed`` m/s on the leg to it (None: the map's middle speed)."""

    x: float
    y: float
    radius: float | None = None
    speed: float | None = None


@dataclasses.dataclass(frozen=True)
class Route:
    """A validated route: the robot, its waypoints (the start, the origin, is not among them) and
    the lookahead (m; None: ``LOOKAHEAD_L`` body lengths)."""

    preset: object
    waypoints: tuple[Waypoint, ...]
    lookahead: float | None = None
    where: str = "route"


def route_from_dict(doc: dict, where: str = "route", base: Path | None = None, *, preset=None) -> Route:
    """A validated ``Route`` from a parsed TOML document (module doc); ``ValueError`` in one line
    naming the key. ``preset``: the robot already resolved (skips ``robot``'s lookup)."""
    from diffgait import robots

    for key, value in doc.items():
        if key not in _ROUTE_KEYS:
            raise ValueError(f"{where}: unknown key {key!r}; known keys: {', '.join(_ROUTE_KEYS)}")
        if not _ok(_ROUTE_KEYS[key], value):
            raise ValueError(f"{where}: {key} = {value!r} must be {_WORDS[_ROUTE_KEYS[key]]}")
    if "robot" not in doc and preset is None:
        raise ValueError(f"{where}: robot is missing (a preset name or a robot file)")
    raw = doc.get("waypoint", [])
    if len(raw) < 1:
        raise ValueError(f"{where}: a route with one point (the start, the origin, alone): give at least one "
                         "[[waypoint]] with x_mm and y_mm")
    if len(raw) > _bounds.MAX_WAYPOINTS:
        raise ValueError(f"{where}: {len(raw)} waypoints; at most {_bounds.MAX_WAYPOINTS} (as a task's)")
    lookahead = None
    if "lookahead_mm" in doc:
        lookahead = float(_bounds.check_coordinate(doc["lookahead_mm"], f"{where}: lookahead_mm")) * 1e-3
        if not lookahead > 0:
            raise ValueError(f"{where}: lookahead_mm = {doc['lookahead_mm']!r} must be > 0")
    points, prev = [], (0.0, 0.0)
    for i, w in enumerate(raw, 1):
        if not isinstance(w, dict):
            raise ValueError(f"{where}: waypoint {i} is not a table")
        for key, value in w.items():
            if key not in _WAYPOINT_KEYS:
                raise ValueError(f"{where}: waypoint {i}: unknown key {key!r}; known: {', '.join(_WAYPOINT_KEYS)}")
            if not _ok(_WAYPOINT_KEYS[key], value):
                raise ValueError(f"{where}: waypoint {i}: {key} = {value!r} must be a finite number")
        for key in ("x_mm", "y_mm"):
            if key not in w:
                raise ValueError(f"{where}: waypoint {i}: {key} is missing")
        for key in ("x_mm", "y_mm", "radius_mm"):
            if key in w:
                _bounds.check_coordinate(w[key], f"{where}: waypoint {i}: {key}")
        x, y = 1e-3 * float(w["x_mm"]), 1e-3 * float(w["y_mm"])
        if math.hypot(x - prev[0], y - prev[1]) < MIN_LEG:
            raise ValueError(f"{where}: waypoint {i} ({w['x_mm']:g}, {w['y_mm']:g}) mm is within {1e3 * MIN_LEG:g} mm "
                             "of the point before it (the start is the origin): a leg needs a length")
        radius = speed = None
        if "radius_mm" in w:
            radius = 1e-3 * float(w["radius_mm"])
            if not radius > 0:
                raise ValueError(f"{where}: waypoint {i}: radius_mm = {w['radius_mm']!r} must be > 0")
        if "speed_m_s" in w:
            speed = float(w["speed_m_s"])
            if not 0 < speed <= robots.MAX_SPEED:
                raise ValueError(f"{where}: waypoint {i}: speed_m_s = {w['speed_m_s']!r} must be > 0 (forward) and "
                                 f"at most {robots.MAX_SPEED:g}")
        points.append(Waypoint(x, y, radius, speed))
        prev = (x, y)
    if preset is None:
        name = doc["robot"]
        if name.lower().endswith(".toml") and base is not None and not Path(name).is_absolute():
            name = str(base / name)
        preset = robots.resolve(name)
    if preset.kind == "serial":
        if preset.chain is None or preset.chain.widths is None or preset.chain.heights is None:
            raise ValueError(f"{where}: robot {preset.name!r} has no free-swimming serial body (kind "
                             f"{preset.file_kind!r}): a route is followed by a head and links with their widths "
                             "and heights, or by a fin's hull")
    else:
        from diffgait import finbody

        try:
            finbody.check_fin_robot(preset)
        except ValueError as e:
            raise ValueError(f"{where}: {e}") from None
    return Route(preset, tuple(points), lookahead, where)


def load_route(path) -> Route:
    """Read a route file (module doc); ``ValueError`` naming the bad key or waypoint."""
    from diffgait._io import read_toml

    doc, where = read_toml(path, "route")
    return route_from_dict(doc, where, Path(path).parent)


# ----------------------------------------------------------------------------- guidance and control


@dataclasses.dataclass(frozen=True)
class Gains:
    """The guidance's settings: ``lookahead`` m, ``kp`` 1/s, ``ki`` 1/s^2, the command's
    bound ``rate_limit`` rad/s (the map's sharpest turn) and ``lead`` s: the heading error is
    taken on the heading predicted ``lead`` ahead from the measured heading rate (the lag of the
    blend and of the beat-mean measurement; 0: the measured heading); ``turning_radius`` m, the
    tightest circle the robot turns on (0: the rule off; ``follow_route``'s default: the map's,
    or the one measured where that is wider): a waypoint inside the circle the robot would turn
    on is out of reach that way, so it swims straight until the waypoint is outside it (module
    doc, 3); ``give_up``: a waypoint overshot along its leg is given up (module doc, 2; default:
    chased until reached)."""

    lookahead: float
    kp: float = KP
    ki: float = KI
    rate_limit: float = math.inf
    lead: float = 0.0
    turning_radius: float | None = None
    give_up: bool = False


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def los(start, end, position, lookahead):
    """Line of sight on the leg ``start -> end`` (m, (2,) each) at ``position``: ``(chi_d, e,
    along, length)``, the desired heading (rad), the cross-track distance (m, positive to the
    leg's left), the distance along the leg from its start and its length (m). Within a
    lookahead of the leg's end (and past it) the line of sight is to the end itself; before the
    leg's start, to the point a lookahead into the leg (the segment's, not its line's: a robot
    behind the leg's start steering for the line's point a lookahead ahead of it heads off
    along the line the wrong way)."""
    d = np.asarray(end, float) - np.asarray(start, float)
    length = float(np.hypot(*d))
    t = d / length
    r = np.asarray(position, float) - np.asarray(start, float)
    along = float(t @ r)
    e = float(t[0] * r[1] - t[1] * r[0])
    if along + lookahead > length:
        return math.atan2(d[1] - r[1], d[0] - r[0]), e, along, length
    if along < 0:  # before the leg's start: to the point a lookahead into the leg, not onto its line behind
        return math.atan2(lookahead * t[1] - r[1], lookahead * t[0] - r[0]), e, along, length
    return math.atan2(t[1], t[0]) + math.atan(-e / lookahead), e, along, length


class Controller(NamedTuple):
    """The guidance's state: the active waypoint's index, the heading error's integral (rad s),
    and the heading held while the waypoint is inside the turning circle (rad; None: not held),
    and the last beat's line of sight (its leg, its angle rad; None before the first beat)."""

    leg: int = 0
    integral: float = 0.0
    hold: float | None = None
    bearing: tuple[int, float] | None = None


def guidance(points, radii, state: Controller, position, heading, dt, gains: Gains, heading_rate=0.0):
    """One beat of the guidance (module doc, 2 and 3): ``(rate, state, reached, err)``, the
    heading rate command (rad/s; beyond ``gains.rate_limit`` the integral holds, and the map
    clamps the command, ``choose``), the next state, the index of a waypoint reached or given
    up this beat (None) and the heading error (rad), on the heading predicted ``gains.lead``
    ahead at the measured ``heading_rate`` (rad/s). ``points`` (W + 1, 2) m: the start, then
    the waypoints; ``radii`` (W,) m; ``heading`` rad; ``dt`` the beat's duration, s. The last
    waypoint is never given up."""
    leg, integral, hold, bearing = state
    W = len(points) - 1
    passed = None
    if leg < W:
        pos = np.asarray(position, float)
        _, e, along, length = los(points[leg], points[leg + 1], pos, gains.lookahead)
        past = gains.give_up and along >= length + radii[leg] and abs(e) <= gains.lookahead  # overshot the leg
        if np.hypot(*(pos - points[leg + 1])) <= radii[leg] or (past and leg < W - 1):
            passed = leg
            leg += 1
    k = min(leg, W - 1)
    chi, _, _, _ = los(points[k], points[k + 1], position, gains.lookahead)
    # the line of sight turns too (circling a point it turns with the heading): both predicted ahead
    chi_rate = _wrap(chi - bearing[1]) / dt if bearing is not None and bearing[0] == k and dt > 0 else 0.0
    err = _wrap(chi + gains.lead * chi_rate - (heading + gains.lead * heading_rate))
    R = gains.turning_radius or 0.0
    if isinstance(R, tuple):  # (left, right)
        R = R[0] if err > 0 else R[1]
    inside = False
    if R > 0 and err != 0:  # the waypoint inside the circle it would turn on: hold the course, out of it
        side = math.copysign(1.0, err)
        centre = np.asarray(position, float) + side * R * np.array([-math.sin(heading), math.cos(heading)])
        # inside by more than the acceptance radius (a circle passing that near reaches it), with
        # hysteresis: held on to half a radius inside, taken up again only 1.5 radii inside
        margin = (0.5 if hold is not None else 1.5) * radii[k]
        inside = bool(np.hypot(*(np.asarray(points[k + 1], float) - centre)) < R - margin)
    hold = (heading if hold is None else hold) if inside else None
    held = err if hold is None else _wrap(hold - (heading + gains.lead * heading_rate))
    rate = gains.kp * held + gains.ki * (integral + held * dt)
    if abs(rate) < gains.rate_limit:  # anti-windup: integrate only while the command is not saturated
        integral += held * dt
    return rate, Controller(leg, integral, hold, (k, chi)), passed, (err if hold is None else held)


def unicycle(points, radii, gains: Gains, speed, seconds, dt=0.05, lag=0.0):
    """A kinematic unicycle (numpy) steered by ``guidance`` every ``dt`` s: the commanded heading
    rate reached through a first-order lag ``lag`` s (0: at once), at a constant ``speed`` m/s,
    from the origin heading +x. ``(times, xy (S, 2), heading (S,), reached (W,) s or nan)``:
    the guidance law's own behaviour, with no fish in it (the tests' oracle)."""
    n = int(round(seconds / dt))
    pos, th, r_now = np.zeros(2), 0.0, 0.0
    st = Controller()
    reached = np.full(len(points) - 1, np.nan)
    xy, hd = [pos.copy()], [th]
    for k in range(n):
        for w in range(len(points) - 1):
            if np.isnan(reached[w]) and np.hypot(*(pos - points[w + 1])) <= radii[w]:
                reached[w] = k * dt
        r_cmd, st, _, _ = guidance(points, radii, st, pos, th, dt, gains)
        r_cmd = max(-gains.rate_limit, min(gains.rate_limit, r_cmd))
        a = 1.0 if lag == 0 else 1 - math.exp(-dt / lag)
        r_now += a * (r_cmd - r_now)
        th += r_now * dt
        pos = pos + speed * dt * np.array([math.cos(th), math.sin(th)])
        xy.append(pos.copy())
        hd.append(th)
    return dt * np.arange(n + 1), np.array(xy), np.array(hd), reached


def cross_track(points, xy):
    """The distance (m) of each point of ``xy`` (S, 2) from the polyline ``points`` (W + 1, 2)."""
    p = np.asarray(xy, float)[:, None, :]
    a, b = np.asarray(points[:-1], float)[None], np.asarray(points[1:], float)[None]
    d = b - a
    s = np.clip(np.sum((p - a) * d, -1) / np.sum(d * d, -1), 0, 1)
    return np.min(np.linalg.norm(p - (a + s[..., None] * d), axis=-1), axis=1)


# ----------------------------------------------------------------------------- the gait generator


class GenState(NamedTuple):
    """The generator (``commandmap.to_c_header``): phase ``psi`` rad and the blended drive: the
    frequency ``f`` Hz, ``wm`` (J,) ``f mean``, ``wa``, ``wb`` (J, H) ``f A cos(phi)``, ``f A
    sin(phi)`` (rad Hz)."""

    psi: float
    f: float
    wm: np.ndarray
    wa: np.ndarray
    wb: np.ndarray


def cell_drive(cmap, i, j) -> GenState:
    """The generator's drive of cell (i, j) of the map, at phase 0."""
    f, a, p = float(cmap.gait[i, j, 0]), np.asarray(cmap.amplitude[i, j]), np.asarray(cmap.phase[i, j])
    return GenState(0.0, f, f * np.asarray(cmap.mean[i, j]), f * a * np.cos(p), f * a * np.sin(p))


def generator(t, now: GenState, target: GenState, tau: float):
    """The generator's joint angles, rates and accelerations (rad, rad/s, rad/s^2; (T, J) each)
    at ``t`` (T,) s after a command that blends ``now`` toward ``target``'s drive with time
    constant ``tau`` s (> 0), and its state at each ``t`` (``GenState`` with a leading T axis on
    its arrays): the continuous-time form of the header's recurrences,
    ``f = f_B + (f_A - f_B) a``, ``w = w_B + (w_A - w_B) a``, ``a = exp(-t / tau)``,
    ``psi = psi_A + 2 pi (f_B t + (f_A - f_B) tau (1 - a))``, ``theta = (wm + sum_k wa_k sin(k
    psi) + wb_k cos(k psi)) / f``, differentiated exactly."""
    t = np.asarray(t, float)
    a = np.exp(-t / tau)
    da, dda = -a / tau, a / tau ** 2
    df0 = now.f - target.f
    f, f1, f2 = target.f + df0 * a, df0 * da, df0 * dda
    psi = now.psi + 2 * np.pi * (target.f * t + df0 * tau * (1 - a))
    p1, p2 = 2 * np.pi * f, 2 * np.pi * f1
    H = now.wa.shape[-1]
    k = np.arange(1, H + 1)
    sin, cos = np.sin(k * psi[:, None]), np.cos(k * psi[:, None])  # (T, H)

    def blend(x0, x1):
        d = np.asarray(x0) - np.asarray(x1)
        return (np.asarray(x1)[None] + d[None] * a.reshape((-1,) + (1,) * d.ndim),
                d[None] * da.reshape((-1,) + (1,) * d.ndim), d[None] * dda.reshape((-1,) + (1,) * d.ndim))

    wm, wm1, wm2 = blend(now.wm, target.wm)
    wa, wa1, wa2 = blend(now.wa, target.wa)  # (T, J, H)
    wb, wb1, wb2 = blend(now.wb, target.wb)
    S, C = sin[:, None, :], cos[:, None, :]
    kp1, kp2, kk = (k * p1[:, None])[:, None, :], (k * p2[:, None])[:, None, :], (k * p1[:, None])[:, None, :] ** 2
    n0 = wm + np.sum(wa * S + wb * C, -1)
    n1 = wm1 + np.sum(wa1 * S + wb1 * C, -1) + np.sum(kp1 * (wa * C - wb * S), -1)
    n2 = (wm2 + np.sum(wa2 * S + wb2 * C, -1) + 2 * np.sum(kp1 * (wa1 * C - wb1 * S), -1)
          + np.sum(kp2 * (wa * C - wb * S), -1) - np.sum(kk * (wa * S + wb * C), -1))
    fc, f1c, f2c = f[:, None], f1[:, None], f2[:, None]
    th = n0 / fc
    th1 = (n1 - th * f1c) / fc
    th2 = (n2 - 2 * th1 * f1c - th * f2c) / fc
    return th, th1, th2, GenState(np.mod(psi, 2 * np.pi), f, wm, wa, wb)


def _at(state: GenState, k: int) -> GenState:
    return GenState(float(state.psi[k]), float(state.f[k]), state.wm[k], state.wa[k], state.wb[k])


# ----------------------------------------------------------------------------- commands


def choose(cmap, speed, rate):
    """The cell for a beat's command (module doc, 3): the cruise ``speed`` m/s lowered or raised
    to what the map reaches at the heading rate ``rate`` rad/s (its column's ``speed_range``), then
    ``commandmap.lookup``. ``(i, j), clamped, message``: clamped when the heading rate lies outside
    the map, the speed outside every column's reach, or the cell is not reachable."""
    from diffgait import commandmap

    j, _ = commandmap._nearest(cmap.heading_rates, cmap.tolerance[1], float(rate))
    lo, hi = cmap.speed_range[j]
    u = float(speed)
    if np.isfinite(lo) and np.isfinite(hi):
        u = min(max(u, float(lo)), float(hi))
    look = commandmap.lookup(cmap, u, rate)
    return look.index, look.clamped, look.message


def choose_swum(cmap, rate, speed_of, speed, ask, sharpest=False):
    """The cell for a beat's command by the cells' heading rates and speeds as swum (module doc,
    3): ``rate``, ``speed_of`` (N, M) rad/s and m/s, nan where the map does not reach. Each
    heading-rate column offers the cell ``choose`` picks there at the cruise ``speed`` m/s; the
    column whose cell's rate is nearest the asked ``ask`` rad/s wins. A ``sharpest`` turn (the
    guidance's command at the map's bound), or an ask beyond every rate as swum (by more than
    the map's half column), plays the sharpest turn to that side instead (``_sharpest``: in the
    column holding the fastest turn, the tightest circle). ``((i, j), clamped, message)``:
    clamped where ``choose`` clamps the ask or it lies beyond the rates as swum."""
    M = cmap.shape[1]
    cells = [tuple(int(v) for v in cmap.plays[choose(cmap, speed, float(cmap.heading_rates[k]))[0]])
             if cmap.reachable[:, k].any() else None for k in range(M)]
    swum = np.array([np.nan if c is None else rate[c] for c in cells])
    i, j = cells[int(np.nanargmin(np.abs(swum - ask)))]
    reach = np.isfinite(rate)
    lo, hi = float(np.min(rate[reach])), float(np.max(rate[reach]))
    beyond = ask > hi + cmap.tolerance[1] or ask < lo - cmap.tolerance[1]
    if sharpest or beyond:
        best = _sharpest(rate, speed_of, math.copysign(1.0, ask))
        if best is not None:
            i, j = best
    _, clamped, message = choose(cmap, speed, ask)
    if beyond and not clamped:
        clamped, message = True, (f"heading rate {ask:.4g} rad/s is beyond what the map's gaits turn as swum "
                                  f"({lo:.4g} to {hi:.4g} rad/s): clamped")
    return (i, j), clamped, message


def _sharpest(rate, speed, side):
    """The cell (i, j) of the sharpest turn to ``side`` (+1 left, -1 right) at the learned
    ``rate`` and ``speed`` (N, M; nan: not reachable): in the column holding the fastest turn
    that way, the tightest circle (speed over heading rate); None where no cell turns that way."""
    turns = np.isfinite(rate) & (side * rate > 0) & (speed > 0)
    if not turns.any():
        return None
    toward = np.where(turns, side * rate, -np.inf)
    j = int(np.argmax(np.max(toward, axis=0)))
    rows = np.flatnonzero(turns[:, j])
    return int(rows[np.argmin(speed[rows, j] / toward[rows, j])]), j


# ----------------------------------------------------------------------------- engines


# Every engine's ``beat(period, now, target, tau)`` swims one beat of the generator blending
# ``now`` toward ``target`` and returns ``(t (S + 1,) s from the beat's start, xy (S + 1, 2) m and
# heading (S + 1,) rad in the user frame, the joint angles at t, the generator's state at the
# end)``: the start at the origin heading +x (module doc, 1).


class _ChainFrame:
    """A chain engine's body swims toward its -x: its centre of mass turned half a turn about the
    start's, its heading counted from the start's (the user frame)."""

    origin = None

    def _user(self, com, heading):
        if self.origin is None:
            self.origin = (np.array(com[0], float), float(heading[0]))
        c0, h0 = self.origin
        return -(np.asarray(com, float) - c0), np.asarray(heading, float) - h0


class _Multibody(_ChainFrame):
    """The free-swimming multibody model, one beat at a time (``multibody.transient`` from the
    last beat's state; every beat the same shape, so compiled once)."""

    def __init__(self, preset):
        from diffgait import multibody

        self.mb = multibody
        self.body = multibody.preset_body(preset)
        self.fluid = multibody.preset_fluid(preset)
        self.state = None

    def beat(self, period, now, target, tau):
        dt = period / STEPS_PER_BEAT
        t = 0.5 * dt * np.arange(2 * STEPS_PER_BEAT + 3)  # one step past the beat: its state starts the next
        q, qd, qdd, gen = generator(t, now, target, tau)
        tr = self.mb.transient(self.body, q, qd, qdd, dt, fluid=self.fluid, initial=self.state)
        S = STEPS_PER_BEAT
        self.state = self.mb.State(*(np.asarray(x)[S] for x in tr.states))
        xy, heading = self._user(np.asarray(tr.com)[:S + 1], np.asarray(tr.states.heading)[:S + 1])
        return dt * np.arange(S + 1), xy, heading, q[0:2 * S + 1:2], _at(gen, 2 * S)


class _FinHull:
    """A fin robot's hull swimming free under its rays, one beat at a time (``finbody.transient``
    from the last beat's state, the rays' columns of the generator's joint table at every RK4
    half step; every beat the same shape, so compiled once). Its pose (the reference point) is in
    the user frame already, from rest at the origin."""

    def __init__(self, preset):
        from diffgait import finbody

        self.fb = finbody
        self.preset = preset
        self.columns = np.asarray(finbody.ray_columns(preset))
        self.state = None

    def beat(self, period, now, target, tau):
        S = STEPS_PER_BEAT
        dt = period / S
        t = 0.5 * dt * np.arange(2 * S + 1)
        q, qd, _, gen = generator(t, now, target, tau)
        tr = self.fb.transient(self.preset, q[:, self.columns], qd[:, self.columns], dt, initial=self.state)
        tr = self.fb.FinTransient(*(np.asarray(v, float) for v in tr))
        self.state = self.fb.FinState(*(float(v[-1]) for v in (tr.x, tr.y, tr.heading, tr.u, tr.v, tr.r)))
        return dt * np.arange(S + 1), np.stack([tr.x, tr.y], axis=-1), tr.heading, q[0:2 * S + 1:2], _at(gen, 2 * S)


class _Mujoco(_ChainFrame):
    """MuJoCo's position servos following the generator, one model kept between beats
    (``mujoco_sim.ChainModel``: the module's model and completed added-mass forces, as
    ``mujoco_sim.play_table`` plays a table)."""

    def __init__(self, preset, **model):
        from diffgait import multibody, mujoco_sim as ms

        model.setdefault("torque_limit", preset.torque_limit)
        dt = min(ms.MAX_TIMESTEP, 1 / (50 * float(model.get("servo_hz", ms.SERVO_HZ))))
        self.chain = ms.ChainModel(multibody.preset_body(preset), dt, **model)
        self.dt = dt

    def beat(self, period, now, target, tau):
        chain = self.chain
        n = max(1, int(round(period / self.dt)))
        t = self.dt * np.arange(n + 1)
        q, _, _, gen = generator(t, now, target, tau)
        com, heading = np.empty((n + 1, 2)), np.empty(n + 1)
        for k in range(n + 1):
            com[k] = chain.com()
            heading[k] = chain.heading()
            if k == n:
                break
            chain.step(q[k])
        if not (np.all(np.isfinite(com)) and np.all(np.isfinite(chain.data.qpos))):
            raise ValueError("the MuJoCo state became non-finite; lower the timestep or the servo gains")
        xy, heading = self._user(com, heading)
        return t, xy, heading, q, _at(gen, n)


class _FinMujoco:
    """A fin robot in MuJoCo (``mujoco_fin.FinModel``: the hull and the fin's plates on their
    hinges), the servos following the rays' columns of the generator's joint table at every step,
    one model kept between beats; its pose is in the user frame already."""

    def __init__(self, preset, **model):
        from diffgait import finbody, mujoco_fin

        self.fm = mujoco_fin.FinModel(preset, **model)
        self.columns = np.asarray(finbody.ray_columns(preset))

    def beat(self, period, now, target, tau):
        fm = self.fm
        n = max(1, int(round(period / fm.dt)))
        t = fm.dt * np.arange(n + 1)
        q, _, _, gen = generator(t, now, target, tau)
        pose = np.empty((n + 1, 3))
        for k in range(n + 1):
            pose[k] = fm.pose()
            if k < n:
                fm.step(q[k, self.columns])
        fm.check()
        return t, pose[:, :2], pose[:, 2], q, _at(gen, n)


# ----------------------------------------------------------------------------- the loop


@dataclasses.dataclass(frozen=True)
class Followed:
    """A closed-loop run (module doc) in ``engine`` (a name of ``ENGINES``, or ``"own"``).
    ``points`` (W + 1, 2) m: the start and the waypoints;
    ``radii`` (W,) m; ``reached`` (W,) s (nan: never within the radius); ``miss`` (W,) m, the
    closest approach (both from the time the waypoint's leg began: a route may pass a later
    waypoint, or end at its start; a leg the run ended before: over the whole run, always a number);
    ``cross_track_rms`` m; the
    path at every step: ``times`` (S,) s, ``x``, ``y`` m, ``heading`` rad (user frame); per beat:
    ``beat_times`` (B + 1,) s, ``beat_xy`` (B + 1, 2) m, ``beat_heading`` (B + 1,) rad (the
    beat-mean heading), ``commands`` (B, 2) (m/s, rad/s, as asked), ``cells`` (B, 2); ``clamped``
    beats whose command was clamped and the first ``message`` saying so; ``lookahead`` m,
    ``body_length`` m, ``tau`` the blend time s; ``yaw_lag`` s (``yaw_lag``), and the gains
    played: ``kp`` 1/s, ``lead`` s."""

    engine: str
    points: np.ndarray
    radii: np.ndarray
    reached: np.ndarray
    miss: np.ndarray
    cross_track_rms: float
    times: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    beat_times: np.ndarray
    beat_xy: np.ndarray
    beat_heading: np.ndarray
    commands: np.ndarray
    cells: np.ndarray
    clamped: int
    message: str
    lookahead: float
    body_length: float
    tau: float
    yaw_lag: float = 0.0
    kp: float = KP
    lead: float = 0.0


def _side_radius(rate, speed, side):
    """The tightest circle to one side (``side`` +1 left, -1 right) among the cells' learned
    heading rates ``rate`` (rad/s) and speeds ``speed`` (m/s; nan: not reachable), m; 0 (the rule
    off) where no cell turns that way."""
    rate, speed = np.asarray(rate, float), np.asarray(speed, float)
    turns = np.isfinite(rate) & (side * rate > 0) & (speed > 0)
    return float(np.min(speed[turns] / (side * rate[turns]))) if turns.any() else 0.0


def default_map(preset, progress=None):
    """The command map a route is followed with when none is given: ``MAP_GRID`` over
    ``MAP_FREQUENCIES`` frequency levels of the gait family (``commandmap``); on a fin robot
    whose stable gaits turn both ways (``commandmap.stable_turns``), those alone (a stable map,
    ``commandmap`` module doc: a cell with an unstable periodic state does not hold its command,
    and knifefish8's drift into a spin that no cell undoes; module doc, "Engines"). ``progress``:
    told as it begins, ``progress(0, None, what)`` (``diffgait._progress``)."""
    from diffgait import commandmap

    table = commandmap.candidate_table(preset, frequencies=MAP_FREQUENCIES)
    if progress:
        progress(0, None, f"the command map: {len(table)} candidate gaits swum in the model")
    ev = commandmap.evaluate(preset, table)
    stable = commandmap._model(preset) == "fin" and commandmap.stable_turns(ev)
    return commandmap.command_map(preset, *MAP_GRID, evaluated=ev, stable=stable)


def yaw_lag(preset, cmap, speed: float, tau: float, engine=None) -> tuple[float, float]:
    """The step response of the heading rate in the map's own model (module doc, 3): ``(lag s,
    period s)``. From rest, ``LAG_BEATS[0]`` beats of the straight cell nearest ``speed`` m/s,
    then ``LAG_BEATS[1]`` beats of the sharpest turn at that speed (the cells ``choose`` picks,
    the generator blending with ``tau`` s); a side's lag is the time from the switch until the
    beat's heading rate first reaches 63 % of its mean over the last five beats (a first-order
    response's time constant), the lag the mean of the left turn's and the right's (so a map and
    its mirror get one lag), ``period`` the turning cells' mean beat; a side whose turn does not
    take (its final rate below ``commandmap.MIN_TURN`` that way) counts 0. ``engine``: a
    callable returning a fresh engine (default the map's model: the multibody body, a fin's hull)."""
    from diffgait import commandmap

    (i0, j0), _, _ = choose(cmap, speed, 0.0)
    straight = cell_drive(cmap, *(int(v) for v in cmap.plays[i0, j0]))
    lags, periods = [], []
    for side in (1.0, -1.0):
        sim = engine() if engine is not None else _FinHull(preset) if cmap.model == "fin" else _Multibody(preset)
        (i1, j1), _, _ = choose(cmap, speed, float(np.max(side * cmap.heading_rates)) * side)
        turn = cell_drive(cmap, *(int(v) for v in cmap.plays[i1, j1]))
        now = straight._replace(wm=0 * straight.wm, wa=0 * straight.wa, wb=0 * straight.wb)
        for _ in range(LAG_BEATS[0]):
            _, _, _, _, now = sim.beat(1.0 / now.f, now, straight, tau)
        times, rates = [], []
        for _ in range(LAG_BEATS[1]):
            t, _, heading, _, now = sim.beat(1.0 / now.f, now, turn, tau)
            times.append(float(t[-1]))
            rates.append(side * float(heading[-1] - heading[0]) / float(t[-1]))
        rates, ends = np.array(rates), np.cumsum(times)
        final = float(np.mean(rates[-5:]))
        lags.append(float(ends[np.argmax(rates >= 0.63 * final)]) if final > commandmap.MIN_TURN else 0.0)
        periods.append(1.0 / float(turn.f))
    return 0.5 * (lags[0] + lags[1]), 0.5 * (periods[0] + periods[1])


def body_length(preset) -> float:
    """The robot's length, m: a chain's multibody body (its segments), a fin robot's hull (the
    fin's length, ``Preset.body_length``, the length ``diffgait.finbody`` scales by)."""
    from diffgait import multibody

    if preset.kind != "serial":
        return float(preset.body_length)
    return float(np.sum(np.asarray(multibody.preset_body(preset).lengths)))


def _length(points) -> float:
    return float(np.sum(np.hypot(*np.diff(points, axis=0).T)))


def _default_seconds(points, circle: float, speed: float) -> float:
    """A route's default time, s (``follow_route``): the route ten times over and two turning
    ``circle``s (radius m) per waypoint, at ``speed`` m/s, plus 10 s; at most ``MAX_SECONDS``
    (a waypoint inside the circle is reached by a loop round, after a straight out of it about
    as long as the radius, and a loop that misses it takes another)."""
    turns = (len(points) - 1) * 2 * 2 * math.pi * circle
    return min(MAX_SECONDS, (10 * _length(points) + turns) / max(speed, 1e-3) + 10)


def follow_route(route: Route, cmap, engine="multibody", *, seconds: float | None = None,
                 gains: Gains | None = None, tau: float | None = None, adapt: bool = True, progress=None,
                 **mujoco_options) -> Followed:
    """Follow ``route`` in ``engine`` with the command map ``cmap`` (the route's robot's), for at
    most ``seconds`` s (default: ten times the route's length, and for each waypoint two circles
    of the widest of the map's turning cells (their speed over their heading rate; a loop round
    to a waypoint inside it), at the slowest cruise speed, plus 10 s; raised as the run goes to
    the same sum on the turning circles and the speed as swum (the cells learned, module doc, 3:
    an engine may swim slower, and turn wider, than the map's model says), at most
    ``MAX_SECONDS``); the run stops once the last waypoint is reached.
    ``progress(k, t, seconds, passed)``, if given, is called as the leg to waypoint ``k``
    (0-based) ends at ``t`` s (``passed``: reached, or given up under ``Gains.give_up``) and
    every ``NEWS_S`` s simulated between (``passed`` False, ``k`` the waypoint sought),
    ``seconds`` the run's time as it then stands (a long run's news). ``tau``: the blend time (default ``commandmap.blend_time``);
    ``gains``: default ``Gains(lookahead)`` (``KP``, ``KI``, the lead ``LEAD`` blend times).
    ``engine``: one of ``ENGINES``, or a callable returning a fresh engine of one's own: an object
    whose ``beat(period, now, target, tau)`` swims one beat (``period`` s) of the generator
    blending ``now`` toward ``target`` (``GenState``s; ``generator`` gives the joint angles) and
    returns ``(t (S + 1,) s from the beat's start, xy (S + 1, 2) m, heading (S + 1,) rad in the
    user frame from the origin heading +x, the joint angles at t (or None), the generator's state
    at the beat's end)``, as the module's engines do; the yaw lag is then measured on it, there
    being no model of it to ask.
    ``ValueError`` for an unknown engine, a map of another robot or of speed alone, or a bad
    ``seconds``."""
    from diffgait import chain, commandmap

    own = callable(engine)
    if not own and engine not in ENGINES:
        raise ValueError(f"engine {engine!r} is not one of {', '.join(ENGINES)}")
    preset = route.preset
    model = commandmap._model(preset)
    joints = len(chain.preset_joint_names(preset))
    if cmap.robot != preset.name or len(cmap.joints) != joints:
        raise ValueError(f"the command map is of robot {cmap.robot!r} ({len(cmap.joints)} joints), the route's is "
                         f"{preset.name!r} ({joints})")
    if cmap.model != model or len(cmap.heading_rates) < 2 or not np.max(np.abs(cmap.heading_rates)) > 0:
        raise ValueError(f"the command map of {cmap.robot!r} (model {cmap.model!r}, {len(cmap.heading_rates)} "
                         "heading-rate column(s)) is over speed only: a route needs turning commands; build it "
                         "again with 'diffgait command-map --turn-rates 5' or more")
    L = body_length(preset)
    points = np.concatenate([np.zeros((1, 2)), np.array([[w.x, w.y] for w in route.waypoints])])
    radii = np.array([RADIUS_L * L if w.radius is None else w.radius for w in route.waypoints])
    middle = float(cmap.speeds[len(cmap.speeds) // 2])
    cruise = [middle if w.speed is None else w.speed for w in route.waypoints]
    budget = seconds is None  # the default time: the map's to start with, raised as the engine swims
    if budget:
        turning = cmap.reachable & (np.abs(cmap.heading_rate) > 0)
        circle = float(np.max(cmap.speed[turning] / np.abs(cmap.heading_rate[turning]))) if turning.any() else 0.0
        circle = min(circle, 2 * _length(points))  # (a turn of round-off would ask for no end of time)
        seconds = _default_seconds(points, circle, min(cruise))
    if not (math.isfinite(float(seconds)) and 0 < float(seconds) <= MAX_SECONDS):
        raise ValueError(f"seconds = {seconds:g} must lie in (0, {MAX_SECONDS:g}] s")
    tau = commandmap.blend_time(cmap) if tau is None else float(tau)
    lookahead = LOOKAHEAD_L * L if route.lookahead is None else route.lookahead
    lag, lag_period = yaw_lag(preset, cmap, cruise[0], tau, engine=engine if own else None)
    slow = lag > SLOW_BEATS * lag_period
    if gains is None:  # a slow yaw: lead by its lag, the gain for a critically damped heading (module doc, 3)
        gains = Gains(lookahead, kp=min(KP, 2.0 / lag), lead=lag) if slow else Gains(lookahead)
    hold_beats = max(2, math.ceil(lag / lag_period)) if slow else 2
    gains = dataclasses.replace(gains, rate_limit=float(np.max(np.abs(cmap.heading_rates))))
    fixed_radius = gains.turning_radius
    # each reachable cell's heading rate and speed as swum (module doc, 3): the map's to start
    # with (a cell not yet swum is taken at its word), then learned from the beats that held it
    rate_of = np.where(cmap.reachable, cmap.heading_rate, np.nan)
    speed_of = np.where(cmap.reachable, cmap.speed, np.nan)
    held = np.zeros(cmap.shape, bool)  # the cells learned
    fixed_lead = gains.lead

    def lead(period):  # default: half the blend's lag
        return fixed_lead if fixed_lead > 0 else LEAD * tau
    if own:
        sim = engine()
    elif model == "fin":
        sim = _FinHull(preset) if engine == "multibody" else _FinMujoco(preset, **mujoco_options)
    else:
        sim = _Multibody(preset) if engine == "multibody" else _Mujoco(preset, **mujoco_options)

    (i0, j0), _, _ = choose(cmap, cruise[0], 0.0)
    now = cell_drive(cmap, i0, j0)
    now = now._replace(wm=0 * now.wm, wa=0 * now.wa, wb=0 * now.wb)  # from rest: the drive blends in from zero
    ctrl = Controller()
    t0 = 0.0
    times, coms, heads = [], [], []
    beat_t, beat_xy, beat_h, commands, cells = [0.0], [np.zeros(2)], [0.0], [], []
    clamped, message, carry = 0, "", 0.0
    active = np.full(len(route.waypoints), np.inf)  # when each waypoint's leg began
    active[0] = 0.0
    W = len(route.waypoints)
    news = NEWS_S
    while t0 < seconds - 1e-9 and ctrl.leg < W:
        period = min(1.0 / now.f, seconds - t0)
        if beat_t[-1] > 0:  # after the first beat (the robot still at rest before it)
            measured = (beat_h[-1] - beat_h[-2]) / (beat_t[-1] - beat_t[-2]) if len(beat_t) > 2 else 0.0
            swum = float(np.hypot(*(beat_xy[-1] - beat_xy[-2])) / (beat_t[-1] - beat_t[-2]))
            if adapt and len(cells) >= hold_beats and len(set(cells[-hold_beats:])) == 1:  # a cell held
                c = cells[-1]
                rate_of[c] += ADAPT * (measured - rate_of[c])
                speed_of[c] += ADAPT * (swum - speed_of[c])
                held[c] = True
            if fixed_radius is None:
                radius = (_side_radius(rate_of, speed_of, 1.0), _side_radius(rate_of, speed_of, -1.0))
            else:
                radius = fixed_radius
            if budget and held.any():  # the default time on the circles and speeds as swum (module doc, 2)
                circle = max(radius) if isinstance(radius, tuple) else float(radius)
                seconds = max(seconds, _default_seconds(points, circle,
                                                        min(min(cruise), float(np.median(speed_of[held])))))
            rate, ctrl, passed, err = guidance(points, radii, ctrl, beat_xy[-1], beat_h[-1], period,
                                               dataclasses.replace(gains, lead=lead(period), turning_radius=radius),
                                               measured)
            if passed is not None and passed + 1 < W:
                active[passed + 1] = beat_t[-1]
            if progress is not None and passed is not None:
                progress(passed, beat_t[-1], seconds, True)
            elif progress is not None and beat_t[-1] >= news:
                progress(min(ctrl.leg, W - 1), beat_t[-1], seconds, False)
            news = NEWS_S * (1 + beat_t[-1] // NEWS_S)
            if ctrl.leg >= W:
                break
            speed = cruise[ctrl.leg] * max(math.cos(err), 0.0)  # slower in a sharp turn: a tighter circle
        else:
            rate, speed = 0.0, cruise[0]
        ask = rate + carry / period  # the turn the last beats' cells left undone (sigma-delta)
        if adapt:  # the cell by the rates as swum (module doc, 3)
            (i, j), was_clamped, msg = choose_swum(cmap, rate_of, speed_of, speed, ask,
                                                   sharpest=abs(rate) >= gains.rate_limit)
            predicted = rate_of[i, j]
        else:
            (i, j), was_clamped, msg = choose(cmap, speed, ask)
            predicted = cmap.heading_rate[i, j]
        step = cmap.tolerance[1] * 2
        carry = float(np.clip((ask - predicted) * period, -step * period, step * period)) \
            if not was_clamped else 0.0
        if was_clamped:
            clamped += 1
            message = message or msg
        commands.append((speed, rate))
        cells.append((i, j))
        target = cell_drive(cmap, i, j)
        t, xy, heading, _, now = sim.beat(period, now, target, tau)  # the user frame
        h = np.unwrap(np.concatenate([[0.0], heading]))[1:]
        if heads:
            h += 2 * np.pi * np.round((heads[-1][-1] - h[0]) / (2 * np.pi))
        keep = slice(0, -1)
        times.append(t0 + t[keep])
        coms.append(xy[keep])
        heads.append(h[keep])
        t0 += float(t[-1])
        beat_t.append(t0)
        beat_xy.append(xy[-1])
        beat_h.append(float(np.mean(h)))
    times.append(np.array([t0]))
    coms.append(beat_xy[-1][None])
    heads.append(np.array([heads[-1][-1] if heads else 0.0]))
    T, XY, H = np.concatenate(times), np.concatenate(coms), np.concatenate(heads)
    dist = np.hypot(XY[:, None, 0] - points[None, 1:, 0], XY[:, None, 1] - points[None, 1:, 1])  # (S, W)
    dist = np.where(T[:, None] >= active[None, :], dist, np.inf)  # from the time its leg began
    whole = np.hypot(XY[:, None, 0] - points[None, 1:, 0], XY[:, None, 1] - points[None, 1:, 1]).min(axis=0)
    miss = np.where(np.isfinite(active), dist.min(axis=0), whole)  # a leg never begun: over the whole run
    reached = np.array([T[np.argmax(dist[:, w] <= radii[w])] if np.any(dist[:, w] <= radii[w]) else np.nan
                        for w in range(W)])
    bxy = np.array(beat_xy)
    rms = float(np.sqrt(np.mean(cross_track(points, bxy) ** 2)))
    return Followed("own" if own else engine, points, radii, reached, miss, rms, T, XY[:, 0], XY[:, 1], H, np.array(beat_t), bxy,
                    np.array(beat_h), np.array(commands).reshape(-1, 2), np.array(cells).reshape(-1, 2), clamped,
                    message, lookahead, L, tau, lag, gains.kp, lead(0.0))


# ----------------------------------------------------------------------------- a map from its JSON


def map_from_json(doc: dict, speed_limit: float, where: str = "map"):
    """A ``commandmap.CommandMap`` from the document ``commandmap.to_json`` writes (enough of it to
    follow a route: the grid, the cells' gaits and drives, the reachable boundary), with the
    robot's ``speed_limit`` (rad/s; the document has it only with a blend); ``ValueError`` in
    one line for a document that is not one."""
    from diffgait import commandmap

    try:
        speeds = np.asarray(doc["speeds_m_s"], float)
        rates = np.asarray(doc["heading_rates_rad_s"], float)
        N, M = len(speeds), len(rates)
        cells = sorted(doc["cells"], key=lambda c: (c["speed_index"], c["turn_index"]))
        if len(cells) != N * M:
            raise ValueError(f"{where}: {len(cells)} cells for a {N} x {M} grid")
        J = len(doc["joints"])

        def grid(fn):
            return np.array([fn(c) for c in cells], float).reshape(N, M, *np.shape(fn(cells[0])))

        gait = grid(lambda c: [c["frequency_hz"], c["envelope_scale"], c["m"], math.radians(c["bias_deg"])])
        mean = grid(lambda c: [math.radians(q["mean_deg"]) for q in c["joints"]])
        amp = grid(lambda c: [np.radians(q["amplitude_deg"]) for q in c["joints"]])
        ph = grid(lambda c: [np.radians(q["phase_deg"]) for q in c["joints"]])
        rng = np.array([[np.nan if b["speed_min_m_s"] is None else b["speed_min_m_s"],
                         np.nan if b["speed_max_m_s"] is None else b["speed_max_m_s"]] for b in doc["boundary"]], float)
        cmap = commandmap.CommandMap(
            robot=doc["robot"], source=doc.get("robot_file") or "built-in", model=doc["model"],
            joints=tuple(doc["joints"]), limits=np.radians(np.asarray(doc["limit_deg"], float)),
            speed_limit=float(speed_limit), wavelength=float(cells[0]["wavelength_mm"]) * 1e-3, backward=False,
            speeds=speeds, heading_rates=rates,
            tolerance=(float(doc["tolerance"]["speed_m_s"]), float(doc["tolerance"]["heading_rate_rad_s"])),
            reachable=np.asarray(doc["reachable"], bool).reshape(N, M),
            plays=grid(lambda c: c["plays_cell"]).astype(int),
            choice=np.unique(np.concatenate([gait.reshape(N * M, -1), amp.reshape(N * M, -1), mean.reshape(N * M, -1)],
                                            axis=1), axis=0, return_inverse=True)[1].reshape(N, M), gait=gait,
            power=grid(lambda c: c["power_w"]), speed=grid(lambda c: c["speed_m_s"]),
            heading_rate=grid(lambda c: c["heading_rate_rad_s"]), margin=grid(lambda c: c["servo_margin"]),
            mean=mean, amplitude=amp, phase=ph, speed_range=rng, candidates=int(doc["candidates"]),
            kept=int(doc["kept"]), note=doc.get("note", ""),
            multiplier=grid(lambda c: c["floquet_multiplier"]) if all("floquet_multiplier" in c for c in cells)
            else None)
    except (KeyError, TypeError, IndexError) as e:
        raise ValueError(f"{where}: not a command map written by 'diffgait command-map' (missing or bad {e})") from None
    if mean.shape != (N, M, J) or amp.shape[:3] != (N, M, J):
        raise ValueError(f"{where}: the cells' joint drives do not match its {J} joints")
    return cmap


def mirror_map(cmap):
    """The map of the mirrored robot: each cell's drive negated (``mean -> -mean``, ``phase ->
    phase + pi``), the heading-rate axis and everything along it reversed and negated. A route
    and its mirror (y negated) followed with a map and its mirror swim mirrored paths (the
    tests' symmetry oracle; a map built by ``command_map`` is mirror-symmetric only to the
    cell boundaries' round-off)."""
    M = len(cmap.heading_rates)
    rev = slice(None, None, -1)
    plays = cmap.plays[:, rev].copy()
    plays[..., 1] = M - 1 - plays[..., 1]
    gait = cmap.gait[:, rev].copy()
    gait[..., 3] = -gait[..., 3]
    gait[..., 2] = 1 / gait[..., 2]
    return dataclasses.replace(
        cmap, heading_rates=-cmap.heading_rates[::-1], reachable=cmap.reachable[:, rev], plays=plays,
        choice=cmap.choice[:, rev], gait=gait, power=cmap.power[:, rev], speed=cmap.speed[:, rev],
        heading_rate=-cmap.heading_rate[:, rev], margin=cmap.margin[:, rev], mean=-cmap.mean[:, rev],
        amplitude=cmap.amplitude[:, rev], phase=np.mod(cmap.phase[:, rev] + np.pi, 2 * np.pi),
        speed_range=cmap.speed_range[::-1], multiplier=None if cmap.multiplier is None else cmap.multiplier[:, rev])
