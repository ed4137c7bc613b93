"""Manoeuvres: turning, reaching a force vector, hovering; objectives on the surrogate's loads.

Axes and signs (stated once, used everywhere). x runs from the head (the first ray, or a
chain's nose) toward the tail, y to the side the rays' tips sweep at rest, z = x cross y
(the rays' rest direction, base to tip). The robot heads toward -x, so ``thrust`` is the mean
force along -x; ``lateral`` the mean force along +y, ``vertical`` along +z (N). The moments
(N m) are about +x (roll), +y (pitch) and +z (yaw) through the robot's reference point
(``robots.Preset.reference``), right-handed: a positive yaw moment turns the heading
counter-clockwise seen from +z (a left turn when z points up).

Why m steers. Under a quadratic drag law a stroke that is faster one way than back pushes
more water that way: m != 1 makes the two half-strokes of each ray last different times
(eq 5-6), so the fin model's mean side force is odd in log m (zero at m = 1, flipped by
m -> 1/m) while its thrust is even (``tests/test_manoeuvre.py``). About a reference point
ahead of or behind the fin's centre that side force is a yaw moment, so m is a
thrust-vectoring control; the envelope's shape moves the side force's centre too.

Objectives (larger is better, traceable in the gait's leaves, for ``diffgait.optimize``
and ``diffgait.sweep``):

* ``turn``: the yaw moment in the asked direction (``left`` = +z, ``right`` = -z) at the
  speed U, while the thrust at U still covers the body's drag there (a quadratic hinge below
  ``required_thrust``, default the drag at U: the turn holds the speed). For a free-swimming
  serial body (``diffgait.multibody``) the heading rate instead (rad/s, + counter-clockwise),
  with the speed held at ``speed`` (default the robot's nominal speed).
* ``force``: reach a target mean force ``(thrust, lateral, vertical)`` N (any component may be
  left free) at the least power: ``-|F - F*|^2 / |F*|^2 - power_weight P / P_ref``.
* ``hover``: a ``force`` target of zero thrust and zero side force with a required vertical
  force, at rest (U = 0).

``reached`` says whether a manoeuvre's asks were met, checked on the gait itself: a force
target within ``tolerance`` of |F*| (if not, what the closest gait gives, for the one-line
refusal of an unreachable target); a turn's thrust (or a free body's speed) within
``tolerance`` of the required one and a yaw moment (heading rate) in the asked direction.
``check_target`` refuses, before any work, a force target beyond ``force_ceiling``: far more
than the whole fin could push broadside at the servos' top speed. ``unused_options`` names
the settings an objective would silently ignore.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp

__all__ = ["MANOEUVRES", "Manoeuvre", "loads", "objective", "reached", "requirements", "describe", "force_ceiling",
           "check_target", "OPTION_USERS", "unused_options"]

MANOEUVRES = ("turn", "force", "hover")
_HINGE = 100.0  # weight of the thrust requirement in a turn, in units of the moment scale
_CEILING_FACTOR = 100.0  # headroom of force_ceiling over the broadside estimate
_TURN_FLOOR = 1e-9  # a yaw moment (rate) below this share of its scale is round-off, not a turn

OPTION_USERS = {
    "speed": ("thrust", "turn", "force"),
    "turn": ("turn",),
    "required_thrust": ("turn",),
    "target_thrust": ("force",),
    "target_lateral": ("force",),
    "target_vertical": ("force", "hover"),
}
"""The objectives that read each manoeuvre setting (``speed`` m/s, ``turn``, the forces in N);
any other objective would ignore it."""


def unused_options(objective: str, **given) -> list[str]:
    """The names in ``given`` (``OPTION_USERS`` keys) with a value (not None) that ``objective``
    does not read, in ``OPTION_USERS`` order: settings a run would silently ignore."""
    unknown = set(given) - set(OPTION_USERS)
    if unknown:
        raise TypeError(f"unknown manoeuvre settings {sorted(unknown)}")
    return [k for k in OPTION_USERS if given.get(k) is not None and objective not in OPTION_USERS[k]]


@dataclasses.dataclass(frozen=True)
class Manoeuvre:
    """What a manoeuvre asks for (SI). ``None`` components of a force target are free."""

    name: str
    speed: float | None = None  # m/s where the loads are taken (turn, force); hover: 0
    turn: str = "left"
    required_thrust: float | None = None  # N; turn: default the body drag at the speed
    thrust: float | None = None  # N, force targets
    lateral: float | None = None
    vertical: float | None = None
    power_weight: float = 0.01
    tolerance: float = 0.05  # of |F*|: a force target counts as reached within it

    def __post_init__(self):
        if self.name not in MANOEUVRES:
            raise ValueError(f"unknown manoeuvre {self.name!r}; known: {', '.join(MANOEUVRES)}")
        if self.turn not in ("left", "right"):
            raise ValueError(f"turn = {self.turn!r} must be 'left' (counter-clockwise, +z) or 'right'")
        for key in ("speed", "required_thrust", "thrust", "lateral", "vertical"):
            v = getattr(self, key)
            if v is not None and not math.isfinite(v):
                raise ValueError(f"{key} = {v} must be a finite number")
        if self.name == "force" and all(getattr(self, k) is None for k in ("thrust", "lateral", "vertical")):
            raise ValueError("a force manoeuvre needs a target: --target-thrust, --target-lateral or --target-vertical (N)")
        if self.name == "hover" and self.vertical is None:
            raise ValueError("hover needs the vertical force to hold, --target-vertical N")
        if not (math.isfinite(self.power_weight) and self.power_weight >= 0):
            raise ValueError(f"power_weight = {self.power_weight:g} must be a finite number >= 0")

    def target(self) -> tuple:
        """The force target ``(thrust, lateral, vertical)``, ``None`` for a free component."""
        if self.name == "hover":
            return (0.0, 0.0, self.vertical)
        return (self.thrust, self.lateral, self.vertical)

    def operating_speed(self, preset) -> float:
        if self.name == "hover":
            return 0.0
        return preset.nominal_speed if self.speed is None else float(self.speed)


def loads(preset, params, speed, *, model: str | None = None):
    """The fin model's mean loads (``hydro.Performance`` with moments) at the speed U (m/s)."""
    from diffgait import hydro

    return hydro.performance_fn(preset, params, model=model)(speed)


def force_ceiling(preset, speed: float = 0.0) -> float:
    """An upper bound (N) on any mean force the robot's fin can make at the speed U (m/s).

    ``100 x 0.5 rho max(C_N, 1) A V^2``: the whole fin area A (the rays' lengths integrated
    along the base) pushed broadside at ``V = r_max omega_max + |U|``, the fastest a ray's tip
    moves at the servos' speed limit plus the flow, with two orders of magnitude of headroom
    (no gait of the robot comes near it). ``inf`` for a robot without two rays.
    """
    x = [float(v) for v in preset.ray_positions]
    r = [float(v) for v in preset.ray_lengths]
    if len(x) < 2:
        return math.inf
    area = sum((x[i + 1] - x[i]) * (r[i] + r[i + 1]) / 2 for i in range(len(x) - 1))
    v = max(r) * float(preset.speed_limit) + abs(float(speed))
    cn = max(float(preset.fin_normal_coefficient), 1.0)
    return _CEILING_FACTOR * 0.5 * float(preset.water_density) * cn * area * v * v


def check_target(man: Manoeuvre, preset) -> None:
    """``ValueError`` (one line) for a force target no gait of the robot could come near:
    a component beyond ``force_ceiling`` at the manoeuvre's speed."""
    if man.name == "turn":
        limit = force_ceiling(preset, man.operating_speed(preset))
        if man.required_thrust is not None and abs(man.required_thrust) > limit:
            raise ValueError(f"required thrust {man.required_thrust:g} N is beyond anything robot {preset.name!r} "
                             f"can push (at most about {limit:.3g} N, far above any gait's)")
        return
    limit = force_ceiling(preset, man.operating_speed(preset))
    for key, value in zip(("thrust", "lateral", "vertical"), man.target()):
        if value is not None and abs(value) > limit:
            raise ValueError(f"target {key} force {value:g} N is beyond anything robot {preset.name!r} can push "
                             f"(at most about {limit:.3g} N, far above any gait's)")


def _target_scale(man: Manoeuvre) -> float:
    vals = [abs(v) for v in man.target() if v is not None]
    return max(math.sqrt(sum(v * v for v in vals)), 1e-9)


def objective(man: Manoeuvre, preset, params, *, model: str | None = None, power_scale: float = 1.0,
              moment_scale: float = 1.0):
    """The manoeuvre's figure of merit (module doc), a traceable scalar; larger is better.

    ``power_scale`` (W) and ``moment_scale`` (N m) make the terms dimensionless: the
    optimiser passes its baseline's power and thrust x body length.
    """
    if free_body(preset, model):
        return _free_turn(man, preset, params, moment_scale)
    u = man.operating_speed(preset)
    perf = loads(preset, params, u, model=model)
    if perf.yaw_moment is None:
        raise ValueError(f"the {man.name} manoeuvre needs the fin model's moments; robot {preset.name!r} has "
                         f"{len(preset.ray_positions)} parallel ray(s)")
    if man.name == "turn":
        sign = 1.0 if man.turn == "left" else -1.0
        need = man.required_thrust
        if need is None:  # the body drag at U (hydro.body_drag), in plain floats: a constant of the problem
            need = 0.5 * preset.water_density * preset.drag_coefficient * preset.drag_area * u * abs(u)
        short = jnp.maximum(0.0, 1.0 - perf.thrust / need) if need > 0 else jnp.maximum(0.0, -perf.thrust)
        return sign * perf.yaw_moment - _HINGE * moment_scale * short**2
    miss = 0.0
    for value, want in zip((perf.thrust, perf.lateral, perf.vertical), man.target()):
        if want is not None:
            miss = miss + (value - want) ** 2
    return -miss / _target_scale(man) ** 2 - man.power_weight * perf.power / power_scale


def free_body(preset, model=None) -> bool:
    """Whether the robot is a serial body swimming free (``diffgait.multibody``): it turns by its
    heading rate, and a steady free swimmer has no mean force to aim."""
    from diffgait import hydro

    return (model or hydro.default_model(preset)) == "multibody"


def _free_turn(man: Manoeuvre, preset, params, rate_scale):
    """``turn`` for a free body: the heading rate (rad/s) in the asked direction, with the speed
    held at ``speed`` (default the robot's nominal speed) by a quadratic hinge."""
    from diffgait import multibody

    if man.name != "turn":
        raise ValueError(f"the {man.name} manoeuvre aims the mean force of a fin; robot {preset.name!r} swims free "
                         "(its steady mean force is zero): turn it instead")
    res = multibody.swim_gait(preset, params)
    sign = 1.0 if man.turn == "left" else -1.0
    need = preset.nominal_speed if man.speed is None else float(man.speed)
    short = jnp.maximum(0.0, 1.0 - res.speed / need) if need > 0 else 0.0
    return sign * res.heading_rate - _HINGE * rate_scale * short**2


def requirements(man: Manoeuvre, preset, got: dict) -> list[dict]:
    """What a turn asks of a gait, checked on its loads ``got`` (``reached``'s dict): each a dict
    with ``what``, ``value``, ``required``, ``unit`` and ``met``. Empty for force and hover
    (their target is the miss, ``reached``)."""
    if man.name != "turn":
        return []
    sign = 1.0 if man.turn == "left" else -1.0
    if "heading_rate_rad_s" in got:  # a free body: its speed held, its heading turning
        need = preset.nominal_speed if man.speed is None else float(man.speed)
        value, rate = got["speed_m_s"], got["heading_rate_rad_s"]
        floor = _TURN_FLOOR * max(abs(value), need) / max(preset.body_length, 1e-3)
        return [{"what": "speed", "value": value, "required": need, "unit": "m/s",
                 "met": value >= need * (1 - man.tolerance)},
                {"what": f"heading rate to the {man.turn}", "value": sign * rate, "required": 0.0, "unit": "rad/s",
                 "met": sign * rate > floor}]
    u = man.operating_speed(preset)
    need = man.required_thrust
    if need is None:
        need = 0.5 * preset.water_density * preset.drag_coefficient * preset.drag_area * u * abs(u)
    thrust, yaw = got["thrust_N"], got["yaw_moment_N_m"]
    floor = _TURN_FLOOR * max(abs(thrust), abs(need)) * max(preset.body_length, 1e-3)
    return [{"what": "thrust", "value": thrust, "required": need, "unit": "N",
             "met": thrust >= need - man.tolerance * abs(need)},
            {"what": f"yaw moment to the {man.turn}", "value": sign * yaw, "required": 0.0, "unit": "N m",
             "met": sign * yaw > floor}]


def reached(man: Manoeuvre, preset, params, *, model: str | None = None) -> tuple[bool, dict]:
    """Whether the manoeuvre's asks are met by the gait, and the loads it gives (N, W; a free
    body's speed m/s and heading rate rad/s). Force and hover: the miss within ``tolerance`` of
    |F*| (``miss_N``). Turn: every ``requirements`` entry (under ``"requirements"``)."""
    if free_body(preset, model):
        from diffgait import multibody

        res = multibody.swim_gait(preset, params)
        got = {"speed_m_s": float(res.speed), "heading_rate_rad_s": float(res.heading_rate),
               "power_W": float(res.power)}
    else:
        perf = loads(preset, params, man.operating_speed(preset), model=model)
        got = {"thrust_N": float(perf.thrust), "lateral_N": float(perf.lateral), "vertical_N": float(perf.vertical),
               "yaw_moment_N_m": float(perf.yaw_moment), "power_W": float(perf.power)}
    if man.name == "turn":
        got["requirements"] = requirements(man, preset, got)
        return all(r["met"] for r in got["requirements"]), got
    miss = math.sqrt(sum((g - w) ** 2 for g, w in zip((got["thrust_N"], got["lateral_N"], got["vertical_N"]),
                                                       man.target()) if w is not None))
    got["miss_N"] = miss
    return miss <= man.tolerance * _target_scale(man), got


def describe(man: Manoeuvre) -> dict:
    """The manoeuvre in user units, for JSON."""
    return {"name": man.name, "speed_m_s": man.speed, "turn": man.turn if man.name == "turn" else None,
            "required_thrust_N": man.required_thrust,
            "target_N": None if man.name == "turn" else dict(zip(("thrust", "lateral", "vertical"), man.target())),
            "power_weight": man.power_weight, "tolerance": man.tolerance}
