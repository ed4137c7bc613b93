"""Batch sweeps over gait parameters: grids or seeded random samples, chunked, sharded, resumable.

A sweep scores every point of a parameter space with a scalar objective ``f(GaitParams) ->
scalar`` (larger is better), under one ``jit`` of a ``vmap`` per chunk of points:

* **Space.** Axes by name, in user units: ``m`` (eq 5), ``wavelength_mm``, ``frequency_hz``,
  ``amplitude_mm`` (the preset's envelope scaled so that its largest magnitude over the rays is
  this value; the envelope's shape is kept) and ``harmonics`` (terms of eq 11). ``harmonics``
  changes shapes, so it is static: the sweep is split into one *group* per harmonic count, each
  its own compiled function, and a chunk never spans two groups. Axes not swept keep the
  preset's value; sweeping ``m`` or ``harmonics`` selects the non-harmonic gait (m = 1,
  3 harmonics unless swept), otherwise the gait is the pure sine of eq (4).
* **Points.** A grid is the Cartesian product of the axis values, in C order (first axis
  slowest). ``random=N`` draws N points per group, uniform in each axis's ``[min, max]``; point
  ``i`` uses the key ``fold_in(key(seed), i)``, so the points do not depend on the chunk size,
  the device count, or which process computes them, and every group sees the same N points.
  Points are generated on the device from their global index; nothing of size N is built on
  the host before the results come back.

The chunked, sharded, resumable run over such a space is ``diffgait.sweep_run``; the batched
gait tables it scores fast are ``diffgait.tables``; its maps are drawn by ``diffgait.plot``.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import hashlib
import importlib
import io
import json
import math
import re
from pathlib import Path
from typing import Callable

import jax.numpy as jnp
import numpy as np

from diffgait import _budget, gaits, manoeuvre, nonharmonic, robots, tables, waves

__all__ = [
    "AXES",
    "Axis",
    "Space",
    "Objective",
    "parse_axis",
    "make_space",
    "BYTES_PER_VALUE",
    "bytes_per_point",
    "max_frequency",
    "MIN_STROKE_DEG",
    "scale_envelope",
    "point_params",
    "TABLE_OBJECTIVES",
    "table_objective",
    "read_target",
    "fit_objective",
    "objective_names",
    "make_objective",
]

AXES: dict[str, str] = {
    "m": "non-harmonic shape parameter (eq 5), in [0.5, 2]",
    "wavelength_mm": "body wavelength, mm",
    "frequency_hz": "oscillation frequency, Hz",
    "amplitude_mm": "largest envelope magnitude over the rays, mm (the preset's envelope, scaled)",
    "harmonics": "terms of the non-harmonic series (eq 11), whole numbers >= 1 (static: one group each)",
    "nodal_point_mm": "where two counter-propagating waves meet, mm from the first ray (on the fin)",
    "bias_deg": "a constant offset of every ray or joint angle, deg (the turning control, docs/turning.md)",
}
"""Sweepable parameters, by name (units in the names)."""



# --------------------------------------------------------------------------------------------
# The space of points


@dataclasses.dataclass(frozen=True)
class Axis:
    """One swept parameter: its name (``AXES``) and its grid values, in the name's units."""

    name: str
    values: tuple[float, ...]

    @property
    def low(self) -> float:
        return min(self.values)

    @property
    def high(self) -> float:
        return max(self.values)


@dataclasses.dataclass(frozen=True)
class Space:
    """Where a sweep looks: a preset, continuous axes, harmonic groups, grid or random sample.

    ``harmonics`` is ``None`` for the pure-sine gait, else the harmonic count of each group.
    ``random`` is ``None`` for the grid, else the number of random points per group.
    """

    preset: robots.Preset
    axes: tuple[Axis, ...]
    harmonics: tuple[int, ...] | None = None
    random: int | None = None
    seed: int = 0
    backward: bool = False

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.axes)

    @property
    def groups(self) -> tuple[int | None, ...]:
        return (None,) if self.harmonics is None else self.harmonics

    @property
    def group_size(self) -> int:
        if self.random is not None:
            return self.random
        return math.prod(len(a.values) for a in self.axes)

    @property
    def n_points(self) -> int:
        return self.group_size * len(self.groups)

    def describe(self) -> dict:
        """A JSON-ready description (the manifest of a sweep on disk)."""
        return {
            "preset": self.preset.name,
            "robot": self.preset.fingerprint,
            "axes": {a.name: list(a.values) for a in self.axes},
            "harmonics": None if self.harmonics is None else list(self.harmonics),
            "random": self.random,
            "seed": self.seed,
            "direction": "backward" if self.backward else "forward",
            "n_points": self.n_points,
        }


_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def parse_axis(text: str) -> tuple[str, tuple[float, ...]]:
    """``NAME=LO:HI:N`` (N values, ends included), ``NAME=V1,V2,...`` or ``NAME=V``.

    ``ValueError`` naming the text and what is allowed otherwise.
    """
    name, sep, spec = str(text).partition("=")
    name = name.strip()
    if not sep:
        raise ValueError(f"grid {text!r} must look like NAME=LO:HI:N or NAME=V1,V2,...")
    if name not in AXES:
        raise ValueError(f"grid {text!r}: unknown parameter {name!r}; sweepable: {', '.join(AXES)}")
    spec = spec.strip()
    parts = spec.split(":")
    try:
        if len(parts) == 3:
            lo, hi = float(parts[0]), float(parts[1])
            if not re.fullmatch(r"\s*\d+\s*", parts[2]) or int(parts[2]) < 1:
                raise ValueError
            count = int(parts[2])
        elif len(parts) == 1:
            values = tuple(float(v) for v in spec.split(","))
        else:
            raise ValueError
    except ValueError:
        raise ValueError(
            f"grid {text!r}: {spec!r} must be LO:HI:N (N a whole number >= 1) or a comma-separated list of numbers"
        ) from None
    if len(parts) == 3:
        _budget.check_memory(f"grid {text!r}", count, BYTES_PER_VALUE, "values")
        values = tuple(float(v) for v in np.linspace(lo, hi, count))
    if not values or not all(math.isfinite(v) for v in values):
        raise ValueError(f"grid {text!r}: values must be finite numbers")
    if name == "harmonics":
        if not all(v == int(v) and v >= 1 for v in values):
            raise ValueError(f"grid {text!r}: harmonics must be whole numbers >= 1")
        values = tuple(sorted(set(int(v) for v in values)))
    return name, values


def make_space(preset: str | robots.Preset, grid=(), *, random: int | None = None, seed: int = 0,
               backward: bool = False) -> Space:
    """A validated ``Space`` from axis specs (strings for ``parse_axis`` or ``(name, values)``).

    Checks every concrete value (``ValueError`` naming it): m inside ``M_RANGE``, positive
    wavelength, frequency and amplitude, rays long enough for the largest amplitude (eq 2),
    a parallel-ray preset, a positive random count.
    """
    preset = robots.resolve(preset)
    if not preset.ray_positions and preset.kind != "serial":
        raise ValueError(f"robot {preset.name!r} has neither fin rays nor a serial body to sweep")
    axes: dict[str, tuple] = {}
    for item in grid:
        name, values = parse_axis(item) if isinstance(item, str) else (item[0], tuple(item[1]))
        if name not in AXES:
            raise ValueError(f"unknown parameter {name!r}; sweepable: {', '.join(AXES)}")
        if name in axes:
            raise ValueError(f"parameter {name!r} is given twice")
        axes[name] = values
    harmonics = axes.pop("harmonics", None)
    if harmonics is not None:
        harmonics = tuple(sorted(set(int(h) for h in harmonics)))
        if any(h < 1 for h in harmonics):
            raise ValueError(f"harmonics {harmonics} must be whole numbers >= 1")
    elif "m" in axes:
        harmonics = (3,)
    if "m" in axes:
        nonharmonic.check_m(np.asarray(axes["m"]))
    for name in ("wavelength_mm", "frequency_hz", "amplitude_mm"):
        if name in axes:
            waves.check_positive(name, np.asarray(axes[name]))
    if "wavelength_mm" in axes:  # the one wavelength check (rays: two spacings; a chain: twice its longest link)
        robots.check_wavelength(preset, np.asarray(axes["wavelength_mm"]) / 1000.0, "wavelength_mm =", unit="")
    if "frequency_hz" in axes and max(axes["frequency_hz"]) > max_frequency(preset):
        raise ValueError(
            f"frequency_hz {max(axes['frequency_hz']):g} Hz is beyond what robot {preset.name!r} can play: above "
            f"{max_frequency(preset):.3g} Hz its servos ({math.degrees(preset.speed_limit):g} deg/s) swing a joint "
            f"less than {MIN_STROKE_DEG:g} degree either way (its frequency range is "
            f"{preset.frequency_range[0]:g}-{preset.frequency_range[1]:g} Hz)")
    for v in axes.get("nodal_point_mm", ()):
        gaits.check_nodal_point(preset.rays(), np.asarray(v / 1000.0))
    for v in axes.get("bias_deg", ()):
        preset.check_bias(math.radians(v), "bias_deg", 180 / math.pi, "")
    if random is not None:
        if int(random) != random or random < 1:
            raise ValueError(f"random = {random} must be a whole number >= 1 of points")
        random = int(random)
    if int(seed) != seed or not -2**63 <= int(seed) < 2**63:
        raise ValueError(f"seed = {seed} must be a whole number in [-2^63, 2^63)")
    order = [n for n in AXES if n in axes]
    space = Space(preset, tuple(Axis(n, tuple(float(v) for v in axes[n])) for n in order),
                  harmonics, random, int(seed), bool(backward))
    if space.n_points < 1:
        raise ValueError("the sweep has no points")
    # the results (index, axes, harmonics, value) are held in memory and written at the end
    _budget.check_memory("the sweep", space.n_points, bytes_per_point(len(space.axes)), "points")
    _check_reach(space, preset)
    return space


BYTES_PER_VALUE = 320
"""Host memory one grid value of an axis costs over a run, bytes: the Python float and its
tuples, the manifest's JSON text, and the value table compiled into every chunk's program
(measured: 2e6 values of one axis peak at about 300 bytes each beyond their points')."""


def bytes_per_point(n_axes: int) -> int:
    """Host memory one point of a sweep costs over a run, bytes: its ``n_axes + 3`` float64
    columns (index, axes, harmonics, objective) about six times over (the chunks, their join,
    the npz being written, the ranking, the map's grid; measured: 2e6 points of two axes peak at
    about 240 bytes each)."""
    return 8 * (int(n_axes) + 3) * 6


MIN_STROKE_DEG = 1.0
"""The smallest joint stroke (degrees either way) a sweep's frequency must leave the servos."""


def max_frequency(preset: robots.Preset) -> float:
    """The highest frequency a sweep may ask of the robot, Hz: where its servos, at their speed
    limit, swing a joint no more than ``MIN_STROKE_DEG`` either way (a sine of amplitude A at f
    peaks at 2 pi f A rad/s)."""
    return float(preset.speed_limit) / (2 * math.pi * math.radians(MIN_STROKE_DEG))


def _knots(preset: robots.Preset):
    """Where the envelope is measured: the rays, or a serial chain's joints and tail tip."""
    return preset.ray_positions if preset.ray_positions else preset.chain.joint_positions


def _reference_amplitude(preset: robots.Preset) -> float:
    """Largest ``|f_e(x_i)|`` of the preset's own envelope over its rays (or a chain's joints and
    tail tip), m (a Python float)."""
    amp = np.abs(waves.envelope_numpy(preset.envelope, _knots(preset)))
    ref = float(np.max(amp))
    if not ref > 0:
        raise ValueError(f"preset {preset.name!r} has a zero envelope at its rays; amplitude_mm cannot scale it")
    return ref


def _check_reach(space: Space, preset: robots.Preset) -> None:
    """Eq (2) needs ``|f_e(x_i)| < r_i``: check the largest amplitude of the space eagerly."""
    axes = {a.name: a for a in space.axes}
    env = preset.envelope
    if "amplitude_mm" in axes:
        env = scale_envelope(env, axes["amplitude_mm"].high / 1000.0 / _reference_amplitude(preset))
    try:
        if preset.ray_positions:
            gaits.check_gait(preset.rays(), preset.gait_params(envelope=env), "paper")
        else:
            from diffgait import chain

            chain.check_chain(chain.preset_chain(preset), preset.gait_params(envelope=env))
    except ValueError as e:
        raise ValueError(f"amplitude too large for preset {preset.name!r}: {e}") from None


def scale_envelope(envelope: waves.Envelope, scale):
    """The envelope times ``scale`` (a number or a traced scalar), keeping its form and shape."""
    if isinstance(envelope, waves.PolynomialEnvelope):
        return waves.PolynomialEnvelope(jnp.asarray(envelope.coeffs) * scale)
    if isinstance(envelope, waves.ExponentialEnvelope):
        return waves.ExponentialEnvelope(jnp.asarray(envelope.amplitude) * scale, envelope.rate)
    if isinstance(envelope, waves.ControlPointEnvelope):
        return waves.ControlPointEnvelope(jnp.asarray(envelope.values) * scale, envelope.knots)
    raise TypeError(f"cannot scale an envelope of type {type(envelope).__name__}")


def point_params(space: Space, row, harmonics: int | None) -> gaits.GaitParams:
    """The ``GaitParams`` of one point: ``row`` holds the axis values (user units) in ``space.names`` order.

    Axes not swept keep the preset's values; works on traced rows (under vmap).
    """
    preset = space.preset
    row = jnp.asarray(row)
    dtype = row.dtype if jnp.issubdtype(row.dtype, jnp.floating) else jnp.result_type(float)
    v = {name: row[k].astype(dtype) for k, name in enumerate(space.names)}
    env = preset.envelope
    if "amplitude_mm" in v:
        env = scale_envelope(env, v["amplitude_mm"] / (1000.0 * _reference_amplitude(preset)))
    m = None
    if harmonics is not None:
        m = v.get("m", jnp.asarray(1.0, dtype))
    return gaits.GaitParams(
        envelope=env,
        wavelength=v["wavelength_mm"] / 1000.0 if "wavelength_mm" in v else jnp.asarray(preset.wavelength, dtype),
        frequency=v.get("frequency_hz", jnp.asarray(preset.frequency, dtype)),
        m=m,
        harmonics=harmonics,
        backward=space.backward,
        nodal_point=v["nodal_point_mm"] / 1000.0 if "nodal_point_mm" in v else None,
        bias=(jnp.deg2rad(v["bias_deg"]) if "bias_deg" in v
              else None if preset.bias is None else jnp.asarray(preset.bias, dtype)),
    )


TABLE_OBJECTIVES = {
    "rms_angle": ("rad", "RMS ray angle over one period and all rays (more stroke is better)"),
    "servo_margin": ("rad/s", "servo speed limit minus the peak ray angular speed (positive: the servos keep up)"),
}


def table_objective(name: str, preset: robots.Preset, n_samples: int = 256) -> Callable:
    """A gait-table statistic as ``f(params) -> scalar`` (``TABLE_OBJECTIVES``), on fin rays."""
    if not preset.ray_positions:
        raise ValueError(f"objective {name!r} is a statistic of fin rays' tables; robot {preset.name!r} has none "
                         "(sweep speed, efficiency, cost_of_transport or thrust)")
    rays = preset.rays()
    if name == "rms_angle":
        return lambda p: jnp.sqrt(jnp.mean(tables.gait_table(rays, p, n_samples) ** 2))
    if name == "servo_margin":
        return lambda p: preset.speed_limit - jnp.max(jnp.abs(tables.rate_table(rays, p, n_samples)))
    raise ValueError(f"unknown table objective {name!r}; known: {', '.join(TABLE_OBJECTIVES)}")


# --------------------------------------------------------------------------------------------
# Fitting a target gait read from a file


def read_target(path) -> dict:
    """A target gait table from the JSON or CSV that ``diffgait gait`` writes.

    JSON: ``{"time_s": [K], "joints": [n names], "angles_deg": [[n] * K], "params": {...}}``
    (``params.angle_form`` is used if present). CSV: a header ``time_s,<joint>_deg,...`` and
    one row per sample. Returns ``{"time_s": (K,), "joints": names, "angles": (K, n) rad,
    "angle_form": str}``; ``ValueError`` for a file that is not of this form.
    """
    from diffgait import _bounds, _io

    path = Path(path)
    text = _io.read_input_text(path, "target", limit=_bounds.MAX_DATA_BYTES,
                               kind="gait table (a gait JSON or CSV from 'diffgait gait')")
    angle_form = "paper"
    if path.suffix.lower() == ".json":
        try:
            doc = json.loads(text)
            t = np.asarray(doc["time_s"], dtype=float)
            joints = [str(j) for j in doc["joints"]]
            deg = np.asarray(doc["angles_deg"], dtype=float)
            angle_form = str((doc.get("params") or {}).get("angle_form", "paper"))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
            raise ValueError(f"target {str(path)!r} is not a gait JSON (time_s, joints, angles_deg): {e}") from None
    else:
        rows = [r for r in csv.reader(io.StringIO(text)) if r]
        if len(rows) < 2 or rows[0][0].strip() != "time_s" or len(rows[0]) < 2:
            raise ValueError(f"target {str(path)!r} is not a gait CSV: the header must be time_s,<joint>_deg,...")
        heads = [h.strip() for h in rows[0][1:]]
        if not all(h.endswith("_deg") for h in heads):
            raise ValueError(f"target {str(path)!r}: every column after time_s must be <joint>_deg, got {heads}")
        joints = [h[: -len("_deg")] for h in heads]
        try:
            data = np.asarray([[float(v) for v in r] for r in rows[1:]], dtype=float)
        except ValueError as e:
            raise ValueError(f"target {str(path)!r}: {e}") from None
        if data.shape[1] != len(heads) + 1:
            raise ValueError(f"target {str(path)!r}: rows must have {len(heads) + 1} values")
        t, deg = data[:, 0], data[:, 1:]
    if deg.ndim != 2 or deg.shape != (t.shape[0], len(joints)) or t.shape[0] < 1:
        raise ValueError(f"target {str(path)!r}: angles of shape {deg.shape} do not match {t.shape[0]} times x {len(joints)} joints")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(deg))):
        raise ValueError(f"target {str(path)!r} holds values that are not finite")
    if angle_form not in gaits.ANGLE_FORMS:
        raise ValueError(f"target {str(path)!r}: angle_form {angle_form!r} is not one of {', '.join(gaits.ANGLE_FORMS)}")
    return {"time_s": t, "joints": joints, "angles": np.radians(deg), "angle_form": angle_form}


def fit_objective(target: dict, preset: robots.Preset) -> Callable:
    """``f(params) = -RMS(theta_params(t_k) - theta_target(t_k))`` over samples and joints, rad.

    The candidate is evaluated directly (``chain.preset_angles``: the rays, a chain's relative
    angles, the manta's four columns) at the target's times, in the target's angle form; the
    joints must be the robot's, in order (as ``diffgait gait`` writes them).
    """
    from diffgait import chain

    names = chain.preset_joint_names(preset)
    if list(target["joints"]) != list(names):
        raise ValueError(
            f"target joints {', '.join(target['joints'])} are not the joints of robot {preset.name!r} "
            f"({', '.join(names)})"
        )
    t = jnp.asarray(target["time_s"])
    goal = jnp.asarray(target["angles"])
    angle = target["angle_form"]
    return lambda p: -jnp.sqrt(jnp.mean((chain.preset_angles(t, preset, p, angle) - goal) ** 2))


# --------------------------------------------------------------------------------------------
# Objectives by name


@dataclasses.dataclass(frozen=True, eq=False)
class Objective:
    """A named scalar objective ``fn(params) -> scalar`` (larger is better) with its unit.

    ``key`` identifies it in a sweep's manifest (a fit's key includes the target's hash).
    ``scale``: the size of a meaningful value, in ``unit`` (a turn's thrust x body length, a
    force miss's 1), against which a spread is round-off; ``None``: the values' own size.
    """

    name: str
    fn: Callable
    unit: str
    description: str
    key: str
    scale: float | None = None

    def __call__(self, params):
        return self.fn(params)


_HYDRO_UNITS = {"speed": "m/s", "thrust": "N", "efficiency": ""}


def _hydro():
    try:
        return importlib.import_module("diffgait.hydro")
    except ImportError:
        return None


def _hydro_names() -> tuple[str, ...]:
    hydro = _hydro()
    if hydro is None or not hasattr(hydro, "objective"):
        return ()
    return tuple(getattr(hydro, "OBJECTIVES", ()))


def objective_names() -> tuple[str, ...]:
    """Objective names ``make_objective`` knows (``fit:FILE`` as well)."""
    return _hydro_names() + tuple(TABLE_OBJECTIVES) + manoeuvre.MANOEUVRES + ("fit:FILE",)


@functools.lru_cache(maxsize=64)
def _cached_objective(name, preset, key, man=None):
    if man is not None:
        if manoeuvre.free_body(preset):  # a serial body swimming free turns by its heading rate (as optimize)
            from diffgait import multibody

            base = multibody.swim_gait(preset, preset.gait_params())
            scales = dict(power_scale=max(abs(float(base.power)), 1e-12),
                          moment_scale=max(abs(float(base.speed)) / max(preset.body_length, 1e-3), 1e-6))
            unit = "rad/s"
        else:
            base = manoeuvre.loads(preset, preset.gait_params(), man.operating_speed(preset))
            scales = dict(power_scale=max(abs(float(base.power)), 1e-12),
                          moment_scale=max(abs(float(base.thrust)) * max(preset.body_length, 1e-3), 1e-12))
            unit = "N m" if man.name == "turn" else ""
        return Objective(name, functools.partial(manoeuvre.objective, man, preset, **scales), unit,
                         f"manoeuvre {name} (diffgait.manoeuvre): {json.dumps(manoeuvre.describe(man))}", key,
                         scales["moment_scale"] if man.name == "turn" else 1.0)
    if name.startswith("fit:"):
        target = read_target(name[4:])
        return Objective(name, fit_objective(target, preset), "rad",
                         f"minus the RMS ray-angle error against {name[4:]} ({target['angle_form']} angles)", key)
    if name in TABLE_OBJECTIVES:
        unit, desc = TABLE_OBJECTIVES[name]
        return Objective(name, table_objective(name, preset), unit, desc, key)
    hydro = _hydro()
    units = dict(_HYDRO_UNITS, **getattr(hydro, "OBJECTIVE_UNITS", {}))
    fn = functools.partial(hydro.objective, name, preset)
    if hydro.default_model(preset) == "multibody" and name != "thrust":  # no steady state reached: no number
        from diffgait import multibody

        fn = functools.partial(multibody.gait_objective, name, preset, unconverged=math.nan)
    return Objective(name, fn, str(units.get(name, "")), f"surrogate hydrodynamics: {name}", key)


def make_objective(name: str, preset: str | robots.Preset, man: "manoeuvre.Manoeuvre | None" = None) -> Objective:
    """The objective called ``name`` for ``preset``: a surrogate-hydrodynamics name
    (``diffgait.hydro.OBJECTIVES``: speed, thrust, efficiency), a table statistic
    (``TABLE_OBJECTIVES``), a manoeuvre (``turn``, ``force``, ``hover``; ``man`` sets its
    targets, default ``Manoeuvre(name)``) or ``fit:FILE`` (``read_target``). Same inputs, same object.
    """
    preset = robots.resolve(preset)
    name = str(name)
    if name in manoeuvre.MANOEUVRES:
        man = manoeuvre.Manoeuvre(name) if man is None else man
        if man.name != name:
            raise ValueError(f"objective {name!r} with a {man.name!r} manoeuvre")
        if manoeuvre.free_body(preset) and man.name != "turn":
            raise ValueError(f"the {name} manoeuvre aims the mean force of a fin; robot {preset.name!r} swims free "
                             "(its steady mean force is zero): sweep turn instead")
        manoeuvre.check_target(man, preset)
        return _cached_objective(name, preset, f"{name}:{json.dumps(manoeuvre.describe(man), sort_keys=True)}", man)
    if name.startswith("fit:"):
        from diffgait import _bounds, _io

        path = Path(name[4:])
        data = _io.read_input(path, "target", limit=_bounds.MAX_DATA_BYTES,
                              kind="gait table (a gait JSON or CSV from 'diffgait gait')")
        key = f"fit:{hashlib.sha256(data).hexdigest()[:16]}"
        return _cached_objective(name, preset, key)
    if name in TABLE_OBJECTIVES or name in _hydro_names():
        return _cached_objective(name, preset, name)
    if name in ("speed", "thrust", "efficiency"):
        raise ValueError(f"objective {name!r} needs the surrogate hydrodynamics (diffgait.hydro), which is not available")
    raise ValueError(f"unknown objective {name!r}; known: {', '.join(objective_names())}")
