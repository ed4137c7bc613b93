"""An optimisation job, as ``diffgait optimize`` runs it: config, baseline, run, outputs.

A job optimises one preset's gait for one surrogate objective (``diffgait.hydro.objective``:
``speed``, the self-propelled speed in m/s; ``thrust``, N at ``speed_m_s``; ``efficiency``,
Froude efficiency at the self-propelled speed) under the servo limits, and compares it with
the paper's analytic gait for the same preset (the harmonic gait of eq 4 at the preset's
envelope, wavelength and frequency; m = 1 is the pure sine's non-harmonic counterpart).

Config file (TOML, every key optional, flat; command-line flags override it). Keys, types and
defaults are ``JobConfig``'s fields; lengths in mm, frequencies in Hz, power in W at this edge::

    preset = "knifefish8"        # or robot = "myfin.toml" (a robot file, relative to this file)
    objective = "speed"          model = "fin"   # or "reactive"
    steps = 200   starts = 4   seed = 0   optimizer = "adam"   learning_rate = 0.05
    init_scale = 0.5             checkpoint_every = 50
    waveform = "gated"           harmonics = 5              harmonic_cost = 0.005   # see below
    reach_margin = 0.1           angle = "paper"            backward = false
    frequency_range_hz = [0.25, 2.0]     wavelength_range_mm = [160.0, 1120.0]
    speed_m_s = 0.0              power_budget_w = 0.5
    penalty_weight = 100.0       constraint_tolerance = 0.01   samples = 64
    fit_target = "fish.json"     fit_weight = 1.0
    robust = false               robust_samples = 16   # see below

``fit_target`` is a joint-angle table written by ``diffgait gait`` (JSON with ``time_s`` and
``angles_deg``, or its CSV); the fit term ``fit_weight * sum (theta - target)^2 / sum target^2``
keeps the gait near it. Unknown keys and wrong types are one-line errors. ``waveform`` defaults
to ``"gated"`` (a soft count of up to ``harmonics`` terms) on parallel rays and to
``"nonharmonic"`` (exactly ``harmonics`` terms) on a preset with a serial chain; ``harmonics``
to 5 for the gated count and 3 (the paper's three components) for a fixed one.

A ``turn`` (``diffgait.manoeuvre``) tunes one bias of every joint with m (``bias``, default true
for a turn; ``bias_fixed_deg = 0`` holds it, as ``m_fixed = 1`` holds m) and, with
``compare_m1``, runs the job again with m held at 1 and with the bias held at 0, side by side
(``contributions``: each one's objective, m, bias and, for a free-swimming robot, its heading
rate and turning radius in body lengths). A free-swimming robot's baseline and optimised gaits
carry ``heading_rate_rad_s`` (+ left, counter-clockwise seen from above; docs/turning.md): a
serial body's in the multibody model, a fin robot's from its hull swimming free under the fin
(``diffgait.finbody``, with the hull's ``speed_m_s`` and ``floquet_multiplier``).

``robust = true`` (``--robust``) optimises the mean of the objective over ``robust_samples``
(``--samples``, 2 to 256) sets of water coefficients drawn with the job's seed: from the
calibration's posterior (Gaussian in the log coefficients, ``[calibration]``) where the robot is
calibrated on the model in use, else log-uniform within ``ROBUST_FACTOR`` (2) either way of each
coefficient the calibration would fit (robot files carry no coefficient ranges; a coefficient at 0
stays 0). The samples are vmapped inside the loss. The ordinary job runs first; its optimum's raw
point takes the place of the robust run's last start (with one start, the only one), and the job
returns the robust run's finished gait unless the ordinary optimum's mean over the same draws is
higher, when it returns that one and says so (``robust_choice``): on the draws it optimised, the
robust optimum is never below the nominal one. The report's ``robust`` section gives, for both,
the mean, the 10th percentile and the standard deviation over the same draws, and their paired
difference with its standard error (``robust_report``). Fin and free-swimming models
only (the reactive model has no coefficient a calibration fits); not for a manoeuvre.

The objective enters the loss divided by the baseline's magnitude, so one learning rate suits
every objective and preset; the harmonic cost is in the same units (a fraction of the
baseline's objective per harmonic beyond the first).
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import io
import json
import math
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from diffgait import _io, _progress, gaits, losses, manoeuvre, nonharmonic, optimize, robots, waves

__all__ = ["JobConfig", "load_config", "build_problem", "run_job", "RobustDraws", "robust_draws", "robust_objective",
           "ROBUST_FACTOR", "write_outputs", "summary_table", "objective_label",
           "checkpoint_exists", "OBJECTIVE_UNITS", "MINIMISED"]

OBJECTIVE_UNITS = {"speed": "m/s", "thrust": "N", "efficiency": "", "cost_of_transport": "",
                   "turn": "N m", "force": "", "hover": ""}
"""The unit of each objective's value ("" dimensionless; a free body's turn is in rad/s)."""
ROUND_OFF = 1e-9
"""A change in the objective below this share of its scale is round-off, not an improvement."""
MINIMISED = ("cost_of_transport", "force", "hover")
"""Objectives reported as the loss they minimise (the optimiser maximises minus it)."""
LIMITS = {"steps": (0, 10_000_000), "starts": (1, 256), "checkpoint_every": (1, 100_000), "harmonics": (1, 64),
          "samples": (8, 4096), "robust_samples": (2, 256)}
"""Bounds on the job's counts: beyond them a run exhausts memory or takes days on a workstation."""
LIMIT_WHY = {"steps": " (longer runs: resume a --checkpoint in pieces)",
             "starts": " (each start holds its own copy of the problem in memory)",
             "samples": " (instants per period of the constraint check)",
             "robust_samples": " (coefficient sets of a robust job: each is one more objective per step)"}
ROBUST_SAMPLES = 16
"""The coefficient sets a robust job draws unless ``robust_samples`` (``--samples``) says."""
ROBUST_FACTOR = 2.0
"""An uncalibrated robot's robust draws: log-uniform within this factor either way of each coefficient."""
ROBUST_PERCENTILE = 10.0
"""The robust report's low tail: this percentile of the objective over the draws."""


_MANOEUVRE_KEYS = {"speed": "speed_m_s", "turn": "turn", "required_thrust": "required_thrust_n",
                   "target_thrust": "target_thrust_n", "target_lateral": "target_lateral_n",
                   "target_vertical": "target_vertical_n"}
"""``manoeuvre.OPTION_USERS`` names -> JobConfig fields (``turn`` is checked when it is not the default)."""


@dataclasses.dataclass(frozen=True)
class JobConfig:
    """Settings of a job (module doc). User units: mm, Hz, W."""

    preset: str | None = None
    robot: str | None = None
    objective: str = "speed"
    model: str | None = None
    speed_m_s: float | None = None
    steps: int = 200
    starts: int = 4
    seed: int = 0
    optimizer: str = "adam"
    learning_rate: float = 0.05
    init_scale: float = 0.5
    checkpoint_every: int = 50
    waveform: str | None = None
    harmonics: int | None = None
    harmonic_cost: float = 0.005
    reach_margin: float = 0.1
    angle: str = "paper"
    backward: bool = False
    frequency_range_hz: tuple[float, float] | None = None
    wavelength_range_mm: tuple[float, float] | None = None
    power_budget_w: float | None = None
    penalty_weight: float = 100.0
    constraint_tolerance: float = 0.01
    samples: int = 64
    fit_target: str | None = None
    fit_weight: float = 1.0
    # manoeuvres (diffgait.manoeuvre): objective = "turn", "force" or "hover"
    turn: str = "left"
    required_thrust_n: float | None = None
    target_thrust_n: float | None = None
    target_lateral_n: float | None = None
    target_vertical_n: float | None = None
    power_weight: float = 0.01
    m_fixed: float | None = None
    bias: bool | None = None  # tune one offset of every joint (default: for a turn)
    bias_fixed_deg: float | None = None  # else hold it there (default the robot file's bias_deg)
    nodal_point: bool | None = None
    nodal_point_mm: float | None = None
    compare_m1: bool = True
    robust: bool = False
    robust_samples: int | None = None  # with robust: ROBUST_SAMPLES unless given

    def __post_init__(self):
        from diffgait import hydro

        if self.preset is not None and self.robot is not None:
            raise ValueError(f"give preset = {self.preset!r} or robot = {self.robot!r}, not both")
        if self.preset is not None:
            robots.get_preset(self.preset)
        known = hydro.OBJECTIVES + manoeuvre.MANOEUVRES
        if self.objective not in known:
            raise ValueError(f"unknown objective {self.objective!r}; known objectives: {', '.join(known)}")
        if self.robust_samples is not None and not self.robust:
            raise ValueError(f"robust_samples = {self.robust_samples} needs robust = true (the coefficient sets a "
                             "robust job draws)")
        if self.objective in manoeuvre.MANOEUVRES:
            self.manoeuvre()  # validates the targets
            if self.robust:
                raise ValueError(f"robust = true averages {', '.join(hydro.OBJECTIVES)} over the water coefficients; "
                                 f"a manoeuvre ({self.objective}) is not one of them: drop robust or the manoeuvre")
        if self.nodal_point_mm is not None and not math.isfinite(self.nodal_point_mm):
            raise ValueError(f"nodal_point_mm = {self.nodal_point_mm} must be a finite number (mm from the first ray)")
        if self.m_fixed is not None:
            nonharmonic.check_m(self.m_fixed)
        if self.bias_fixed_deg is not None and not math.isfinite(self.bias_fixed_deg):
            raise ValueError(f"bias_fixed_deg = {self.bias_fixed_deg} must be a finite number (deg)")
        if self.bias and self.bias_fixed_deg is not None:
            raise ValueError(f"bias = true tunes the bias; bias_fixed_deg = {self.bias_fixed_deg:g} holds it: drop one")
        if self.model is not None and self.model not in hydro.MODELS:
            raise ValueError(f"unknown hydrodynamic model {self.model!r}; known: {', '.join(hydro.MODELS)}")
        if self.optimizer not in optimize.OPTIMIZERS:
            raise ValueError(f"unknown optimiser {self.optimizer!r}; known: {', '.join(optimize.OPTIMIZERS)}")
        if self.waveform is not None and self.waveform not in optimize.WAVEFORMS:
            raise ValueError(f"waveform {self.waveform!r} is not one of {', '.join(optimize.WAVEFORMS)}")
        if self.angle not in gaits.ANGLE_FORMS:
            raise ValueError(f"angle form {self.angle!r} is not one of {', '.join(gaits.ANGLE_FORMS)}")
        for name, (low, high) in LIMITS.items():
            v = getattr(self, name)
            if v is not None and not low <= v <= high:
                raise ValueError(f"{name} = {v} must be a whole number from {low} to {high:,}" + LIMIT_WHY.get(name, ""))
        for name in ("learning_rate", "fit_weight", "penalty_weight"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} = {v:g} must be a finite number > 0")
        for name in ("init_scale", "harmonic_cost", "constraint_tolerance"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} = {v:g} must be a finite number >= 0")
        if self.power_budget_w is not None and not (math.isfinite(self.power_budget_w) and self.power_budget_w > 0):
            raise ValueError(f"power_budget_w = {self.power_budget_w:g} must be a finite number > 0")
        if self.speed_m_s is not None:
            try:
                hydro.check_speed(self.speed_m_s)
            except ValueError as e:
                raise ValueError(f"speed_m_s: {e}") from None
        for name in ("frequency_range_hz", "wavelength_range_mm"):
            v = getattr(self, name)
            if v is not None and not (len(v) == 2 and all(math.isfinite(x) for x in v) and 0 < v[0] < v[1]):
                raise ValueError(f"{name} = {list(v)} must be [low, high] with 0 < low < high")
        given = {k: getattr(self, f) for k, f in _MANOEUVRE_KEYS.items()}
        given["turn"] = None if self.turn == "left" else self.turn  # the default is not a choice
        unused = manoeuvre.unused_options(self.objective, **given)
        if unused:
            raise ValueError(f"objective = {self.objective!r} does not use {_MANOEUVRE_KEYS[unused[0]]} "
                             f"(only {', '.join(manoeuvre.OPTION_USERS[unused[0]])} do): drop one of them")

    @property
    def draws(self) -> int:
        """The coefficient sets a robust job draws (``robust_samples``, default ``ROBUST_SAMPLES``)."""
        return ROBUST_SAMPLES if self.robust_samples is None else self.robust_samples

    def replace(self, **changes) -> "JobConfig":
        """A copy with the changes whose value is not None (command-line overrides)."""
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})

    def manoeuvre(self) -> "manoeuvre.Manoeuvre | None":
        """The manoeuvre a ``turn``/``force``/``hover`` job asks for (SI), else None."""
        if self.objective not in manoeuvre.MANOEUVRES:
            return None
        return manoeuvre.Manoeuvre(self.objective, speed=self.speed_m_s, turn=self.turn,
                                   required_thrust=self.required_thrust_n, thrust=self.target_thrust_n,
                                   lateral=self.target_lateral_n, vertical=self.target_vertical_n,
                                   power_weight=self.power_weight)

    def robot_preset(self) -> robots.Preset:
        """The robot of the job: ``robot`` (a file), else ``preset`` (default knifefish8)."""
        return robots.resolve(self.preset, self.robot)


def _type_of(field: dataclasses.Field):
    """(python types accepted, description) for a JobConfig field, from its annotation."""
    ann = str(field.type)
    base = ann.replace(" | None", "")
    table = {"str": ((str,), "a string"), "int": ((int,), "an integer"), "float": ((int, float), "a number"),
             "bool": ((bool,), "true or false"), "tuple[float, float]": ((list,), "a list of two numbers")}
    return table[base], "None" in ann


def load_config(path) -> JobConfig:
    """Read a TOML job file (module doc); ``ValueError`` naming any unknown key or wrong type."""
    path = Path(path)
    doc, _ = _io.read_toml(path, "config")
    fields = {f.name: f for f in dataclasses.fields(JobConfig)}
    values = {}
    for key, value in doc.items():
        if key not in fields:
            raise ValueError(f"config {path}: unknown key {key!r}; known keys: {', '.join(fields)}")
        (types, what), _ = _type_of(fields[key])
        ok = isinstance(value, types) and not (isinstance(value, bool) and bool not in types)
        if ok and types == (list,):
            ok = len(value) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
            value = tuple(float(v) for v in value) if ok else value
        if not ok:
            raise ValueError(f"config {path}: {key} must be {what}, got {type(value).__name__} {value!r}")
        values[key] = float(value) if float in types and not isinstance(value, tuple) else value
    for key in ("robot", "fit_target"):  # files named in the config are relative to it
        if key in values and not Path(values[key]).is_absolute():
            values[key] = str(path.parent / values[key])
    return JobConfig(**values)


# ----------------------------------------------------------------------------- problem


def tunes_bias(config: JobConfig) -> bool:
    """Whether the job tunes a bias (``bias``; by default a turn does, unless ``bias_fixed_deg``)."""
    if config.bias is not None:
        return bool(config.bias)
    return config.objective == "turn" and config.bias_fixed_deg is None


def resolved_waveform(config: JobConfig) -> str:
    """``config.waveform``, or by default ``"gated"`` for parallel rays and ``"nonharmonic"`` for a
    preset with a chain (whose wave takes the full series, not the gates; ``diffgait.optimize``)."""
    if config.waveform is not None:
        return config.waveform
    return "gated" if config.robot_preset().kind == "parallel" else "nonharmonic"


def resolved_harmonics(config: JobConfig) -> int:
    """``config.harmonics``, or by default 5 for a gated count and 3 (the paper's) for a fixed one."""
    if config.harmonics is not None:
        return config.harmonics
    return 5 if resolved_waveform(config) == "gated" else 3


def _load_target(path: str, n_columns: int):
    """(times s, angles rad) of a gait table file (JSON or CSV as ``diffgait gait`` writes)."""
    from diffgait import _bounds

    p = Path(path)
    text = _io.read_input_text(p, "fit target", limit=_bounds.MAX_DATA_BYTES,
                               kind="gait table (a gait JSON or CSV from 'diffgait gait')")
    try:
        if p.suffix.lower() == ".json":
            doc = json.loads(text)
            t = np.asarray(doc["time_s"], dtype=float)
            a = np.asarray(doc["angles_deg"], dtype=float)
        else:
            rows = [r for r in csv.reader(io.StringIO(text)) if r]
            data = np.asarray(rows[1:], dtype=float)
            t, a = data[:, 0], data[:, 1:]
    except (KeyError, ValueError, IndexError, TypeError):
        raise ValueError(f"fit target {path} is not a gait table (time_s and angles in degrees)") from None
    if a.ndim != 2 or a.shape[1] != n_columns or a.shape[0] != t.shape[0] or t.size < 2:
        raise ValueError(f"fit target {path} has angles of shape {list(a.shape)}; this preset needs "
                         f"{n_columns} joint columns, one row per time")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(a))):
        raise ValueError(f"fit target {path} holds values that are not finite numbers")
    if not np.any(a):
        raise ValueError(f"fit target {path} has every angle zero; the fit term is relative to the target's size")
    return t, np.radians(a)


def _joint_angles(preset, angle):
    if preset.kind == "parallel":
        return None
    from diffgait import chain

    return lambda t, p: chain.preset_angles(t, preset, p, angle)


def build_problem(config: JobConfig):
    """``(preset, problem, baseline GaitParams, baseline objective)`` of a job.

    Jobs that differ only in ``steps`` share one ``Problem`` object, hence one compiled loop
    (``optimize.run_chunk`` is keyed on the problem's identity); a job with a fit target reads
    its file afresh every time.
    """
    if config.fit_target is not None:
        return _build_problem(config)
    return _build_problem_shared(dataclasses.replace(config, steps=0))


@functools.lru_cache(maxsize=8)
def _build_problem_shared(config: JobConfig):
    return _build_problem(config)


def _build_problem(config: JobConfig):
    from diffgait import hydro

    preset = config.robot_preset()
    man = config.manoeuvre()
    if man is not None:
        manoeuvre.check_target(man, preset)
    nodal = config.nodal_point if config.nodal_point is not None else config.objective == "hover"
    xn = None if config.nodal_point_mm is None else config.nodal_point_mm / 1000.0
    if xn is not None:
        if preset.ray_positions:
            gaits.check_nodal_point(preset.rays(), xn)
        elif not 0 <= xn <= preset.body_length:
            raise ValueError(f"nodal point {config.nodal_point_mm:g} mm is off the body (0 to "
                             f"{preset.body_length * 1e3:g} mm)")
    space = optimize.GaitSpace.from_preset(
        preset, waveform=resolved_waveform(config), harmonics=resolved_harmonics(config), reach_margin=config.reach_margin,
        backward=config.backward, frequency_range=config.frequency_range_hz,
        wavelength_range=None if config.wavelength_range_mm is None else tuple(v / 1000 for v in config.wavelength_range_mm),
        m_fixed=config.m_fixed, nodal_point=nodal, nodal_fixed=xn, bias=tunes_bias(config),
        bias_fixed=None if config.bias_fixed_deg is None else math.radians(config.bias_fixed_deg))
    name, model, speed = config.objective, config.model, config.speed_m_s
    baseline = preset.gait_params(backward=config.backward, nodal_point=xn,
                                  bias=None if config.bias_fixed_deg is None else math.radians(config.bias_fixed_deg))
    free = (model or hydro.default_model(preset)) == "multibody"  # a serial body swimming free
    if free:
        from diffgait import multibody

        if preset.torque_limit is None:
            torque_fn = None
        else:
            @jax.jit
            def torque_fn(p):  # N m, the peak torque of each joint in steady swimming
                return multibody.swim_gait(preset, p, config.angle).torque_peak
    else:
        torque_fn = None

    if man is not None and free and man.name != "turn":
        raise ValueError(f"the {man.name} manoeuvre aims the mean force of a fin; robot {preset.name!r} swims free "
                         "(its steady mean force is zero): turn it instead")
    if man is None and config.robust:
        draws = robust_draws(preset, model or hydro.default_model(preset), config.draws, config.seed)
        _check_robust_size(preset, draws, config.starts)
        per_draw = robust_objective(config, preset, draws)

        def objective(p):  # the mean over the draws (vmapped in per_draw)
            return jnp.mean(per_draw(p))

        objective.robust = (draws, per_draw)
    elif man is None:
        @jax.jit  # traced inside the loop anyway; jitted, the eager evaluations are fast too
        def objective(p):
            return hydro.objective(name, preset, p, model=model, speed=speed)

        @jax.jit
        def power(p):  # W at the objective's operating point
            if free:
                return multibody.swim_gait(preset, p, config.angle).power
            if name == "thrust":
                return hydro.evaluate(preset, p, speed=speed, model=model).power
            return hydro.evaluate(preset, p, self_propelled=True, model=model).power
    elif free:  # a free body turns by its heading rate; its scale: speed over length (multibody: imported above)
        base = multibody.swim_gait(preset, baseline, config.angle)
        scales = dict(power_scale=max(abs(float(base.power)), 1e-12),
                      moment_scale=max(abs(float(base.speed)) / max(preset.body_length, 1e-3), 1e-6))

        @jax.jit
        def objective(p):
            return manoeuvre.objective(man, preset, p, model=model, **scales)

        @jax.jit
        def power(p):
            return multibody.swim_gait(preset, p, config.angle).power
    else:
        if man.name == "turn" and _free(preset, model or hydro.default_model(preset)):
            from diffgait import finbody  # a turn is planned on a hull that holds its course (check_stable)

            finbody.check_stable(preset, finbody.swim_gait(preset, baseline, angle=config.angle), "its baseline gait")
        at = man.operating_speed(preset)
        base = manoeuvre.loads(preset, baseline, at, model=model)
        scales = dict(power_scale=max(abs(float(base.power)), 1e-12),
                      moment_scale=max(abs(float(base.thrust)) * max(preset.body_length, 1e-3), 1e-12))

        @jax.jit
        def objective(p):
            return manoeuvre.objective(man, preset, p, model=model, **scales)

        @jax.jit
        def power(p):
            return manoeuvre.loads(preset, p, at, model=model).power

    power_fn = None if config.power_budget_w is None else power

    base_value = float(objective(baseline))
    if man is not None and man.name == "turn":
        scale = scales["moment_scale"]  # the baseline's yaw moment is about zero: thrust x length sets the scale
    else:
        scale = abs(base_value) if abs(base_value) > 1e-12 else 1.0
    fit = None
    if config.fit_target is not None:
        from diffgait import chain

        columns = len(chain.preset_joint_names(preset)) if preset.kind == "serial" else len(preset.ray_positions)
        t, target = _load_target(config.fit_target, columns)
        fit = optimize.FitTerm(jnp.asarray(t), jnp.asarray(target), config.fit_weight)
    problem = optimize.Problem(
        space, objective=objective, objective_scale=scale,
        limits=losses.ServoLimits.from_preset(preset, config.power_budget_w, torque=torque_fn is not None),
        penalty_weight=config.penalty_weight, tolerance=config.constraint_tolerance, fit=fit,
        harmonic_cost=config.harmonic_cost, angle=config.angle, samples=config.samples, power_fn=power_fn,
        joint_angles=_joint_angles(preset, config.angle), torque_fn=torque_fn)
    return preset, problem, baseline, base_value


# ----------------------------------------------------------------------------- robust


@dataclasses.dataclass(frozen=True, eq=False)
class RobustDraws:
    """The water coefficients a robust job averages over.

    ``keys``: the ``[hydro]`` keys drawn; ``fields``: their ``Preset`` fields; ``center``: the
    robot file's values (SI); ``values``: (K, p) the draws (SI); ``source``: ``"calibration"``
    (the posterior) or ``"default"`` (log-uniform within ``ROBUST_FACTOR``); ``note``: where the
    spread came from, in words.
    """

    model: str
    keys: tuple[str, ...]
    fields: tuple[str, ...]
    center: tuple[float, ...]
    values: np.ndarray
    source: str
    note: str


def robust_draws(preset, model: str, samples: int, seed: int) -> RobustDraws:
    """``samples`` sets of the model's water coefficients for a robust job (module doc), drawn
    with ``seed``: the calibration's posterior ``exp(log c + L z)`` (``L L^T`` the log covariance,
    z standard normal) where the robot is calibrated on ``model``, else ``c 2^u`` with u uniform on
    [-1, 1] (``ROBUST_FACTOR``). ``ValueError`` for the reactive model (nothing to draw)."""
    from diffgait import calibrate

    if model not in calibrate.MODELS:
        raise ValueError(f"--robust draws the water coefficients of the {' or '.join(calibrate.MODELS)} model; robot "
                         f"{preset.name!r} runs the {model} model, which has none a calibration fits: give --model fin"
                         if preset.kind == "parallel" else
                         f"--robust draws the water coefficients of the {' or '.join(calibrate.MODELS)} model; robot "
                         f"{preset.name!r} runs the {model} model, which has none a calibration fits")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFFFFFFFFFF, 0x0B0057]))
    cal = preset.calibration
    if cal is not None and cal.model == model:
        keys = tuple(cal.parameters)
        fields = tuple(calibrate.FIELDS[k][0] for k in keys)
        center = np.array([float(getattr(preset, f)) for f in fields])
        w, v = np.linalg.eigh(0.5 * (cal.covariance() + cal.covariance().T))
        root = v * np.sqrt(np.clip(w, 0.0, None))  # root @ root.T = the covariance
        z = rng.standard_normal((samples, len(keys)))
        values = center * np.exp(z @ root.T)
        held = [k for k in calibrate.DEFAULTS[model] if k not in keys]
        note = (f"the calibration's posterior (Gaussian in the log coefficients; {cal.trials} trials in "
                f"{cal.source})" + (f"; {', '.join(held)} held at the robot file's values (not fitted)" if held else ""))
        source = "calibration"
    else:
        keys = tuple(calibrate.DEFAULTS[model])
        fields = tuple(calibrate.FIELDS[k][0] for k in keys)
        center = np.array([float(getattr(preset, f)) for f in fields])
        u = rng.uniform(-1.0, 1.0, (samples, len(keys)))
        values = center * ROBUST_FACTOR ** u
        why = ("not calibrated" if cal is None else f"calibrated on the {cal.model} model, not the {model} model "
               "this job runs")
        zero = [k for k, c in zip(keys, center) if c == 0]
        note = (f"the default spread (the robot is {why}; robot files give no coefficient ranges): log-uniform "
                f"within a factor {ROBUST_FACTOR:g} either way of each [hydro] value of {', '.join(keys)}"
                + (f"; {', '.join(zero)} is 0 in the robot file and stays 0" if zero else ""))
        source = "default"
    return RobustDraws(model, keys, fields, tuple(float(c) for c in center), values, source, note)


def _check_robust_size(preset, draws: RobustDraws, starts: int) -> None:
    """Refuse draws x starts whose evaluations (and their gradients) would not fit in memory."""
    from diffgait import _budget, hydro

    if draws.model == "fin":
        cells = max(len(preset.ray_positions) - 1, 1) * hydro.SUBDIVISIONS
        each = 8.0 * hydro.TIME_SAMPLES * cells * 32  # the loads' arrays, forward and backward
    else:
        from diffgait import chain

        each = 8.0 * 256 * (len(chain.preset_joint_names(preset)) + 2) * 256  # the periodic solve's steps
    _budget.check_memory(f"--samples {len(draws.values)} x --starts {starts}", len(draws.values) * starts, each,
                         "coefficient sets x starts")


def robust_objective(config: JobConfig, preset, draws: RobustDraws):
    """``p -> (K,)``: the job's objective at gait ``p`` with each drawn set of coefficients
    (vmapped over the draws; jitted). At a row equal to ``draws.center`` it is the robot's own."""
    from diffgait import calibrate, hydro, multibody

    rows = jnp.asarray(draws.values)
    name, speed = config.objective, config.speed_m_s

    def one(p, row):
        values = {f: row[i] for i, f in enumerate(draws.fields)}
        if draws.model == "fin":
            return hydro.objective(name, preset, p, model="fin", speed=speed,
                                   coefficients=calibrate.fin_coefficients(preset, values))
        return multibody.gait_objective(name, preset, p, speed=speed, fluid=calibrate.preset_fluid(preset, values))

    @jax.jit
    def per_draw(p):
        return jax.vmap(lambda row: one(p, row))(rows)

    return per_draw


def robust_summary(values) -> dict:
    """Mean, ``ROBUST_PERCENTILE``th percentile (the low tail of a maximised objective) and
    standard deviation of the objective over the draws; ``values`` (K,)."""
    v = np.asarray(values, dtype=float)
    return {"mean": float(np.mean(v)), "p10": float(np.percentile(v, ROBUST_PERCENTILE)),
            "sd": float(np.std(v)), "min": float(np.min(v)), "max": float(np.max(v)),
            "finite": bool(np.all(np.isfinite(v)))}


def robust_report(config: JobConfig, problem, final, nominal_final) -> dict:
    """The JSON ``robust`` section: the draws' source and the robust and nominal optima's
    statistics over the same draws (common random numbers), and ``difference``: the paired
    difference robust - nominal per draw, its ``mean`` and standard error ``se``
    (``sd / sqrt(K)``, sd with K - 1 degrees of freedom; None where a draw gave no number)."""
    draws, per_draw = problem.objective.robust
    rob, nom = np.asarray(per_draw(final), dtype=float), np.asarray(per_draw(nominal_final), dtype=float)
    d = rob - nom
    ok = bool(np.all(np.isfinite(d)))
    return {
        "samples": int(len(draws.values)),
        "seed": config.seed,
        "model": draws.model,
        "spread_source": draws.source,
        "spread": draws.note,
        "coefficients": {k: {"robot_file": c * _key_unit(k), "draws": (draws.values[:, i] * _key_unit(k)).tolist()}
                         for i, (k, c) in enumerate(zip(draws.keys, draws.center))},
        "robust_optimum": robust_summary(rob),
        "nominal_optimum": robust_summary(nom),
        "difference": {"mean": float(np.mean(d)) if ok else None,
                       "se": float(np.std(d, ddof=1) / math.sqrt(d.size)) if ok else None},
        "percentile": ROBUST_PERCENTILE,
    }


def robust_choice(problem, final, nominal_final, result, warm: bool) -> dict:
    """Which gait a robust job returns: the robust run's finished optimum ``final``, unless the
    nominal optimum ``nominal_final`` scores a higher mean over the same draws (or the robust
    one gives no finite number there), when it is the nominal one. So the robust optimum is never
    worse than the nominal on its own objective on these draws, exactly: both means are
    ``robust_summary``'s of the same ``per_draw`` evaluations. ``result``: the robust run
    (``optimize.Result``); ``warm``: its last start was the nominal optimum's raw point.

    Returns the JSON ``robust.choice``: ``kept`` (``"robust"`` or ``"nominal"``), the two means,
    ``start`` (the robust run's best start), ``from_nominal_start`` and ``note`` in words."""
    _, per_draw = problem.objective.robust
    m_rob = robust_summary(per_draw(final))["mean"]
    m_nom = robust_summary(per_draw(nominal_final))["mean"]
    starts = int(np.shape(result.final_loss)[0])
    from_nominal = bool(warm and result.steps and result.start == starts - 1)
    robust_ok = math.isfinite(m_rob) and (not math.isfinite(m_nom) or m_rob >= m_nom)
    if robust_ok or not math.isfinite(m_nom):
        where = ("its last start, the nominal optimum" if from_nominal
                 else f"start {result.start}, the baseline" if result.start == 0
                 else f"start {result.start}, the baseline perturbed")
        note = (f"the robust run's optimum, reached from {where}; its mean over these draws is at least the "
                "nominal optimum's")
        kept = "robust"
    else:
        note = (f"the robust run's finished gait scored below the nominal optimum on these draws (mean "
                f"{m_rob:.6g} < {m_nom:.6g}): the nominal optimum is returned as the robust optimum")
        kept = "nominal"
    return {"kept": kept, "robust_run_mean": m_rob, "nominal_mean": m_nom, "start": int(result.start),
            "from_nominal_start": from_nominal, "note": note}


def _key_unit(key: str) -> float:
    from diffgait import calibrate

    return calibrate.FIELDS[key][1]


# ----------------------------------------------------------------------------- report


def params_json(preset, params: gaits.GaitParams, angle: str) -> dict:
    """A gait's parameters in user units (mm, Hz, deg) for the JSON report."""
    from diffgait import chain

    knots = np.asarray(optimize.envelope_knots(preset)[0])
    fe = np.asarray(params.envelope(jnp.asarray(knots)), dtype=float)
    t = chain.cycle_times(float(params.frequency), 256)
    peak = np.max(np.abs(np.asarray(chain.preset_angles(t, preset, params, angle))), axis=0)
    doc = {
        "waveform": "harmonic" if params.m is None else "nonharmonic",
        "m": None if params.m is None else float(params.m),
        "harmonics": params.harmonics,
        "frequency_hz": float(params.frequency),
        "wavelength_mm": float(params.wavelength) * 1000.0,
        "direction": "backward" if params.backward else "forward",
        "angle_form": angle,
        "peak_joint_angles_deg": np.degrees(peak).round(6).tolist(),
        "joints": chain.preset_joint_names(preset),
        "envelope": waves.describe_envelope(params.envelope),
        "nodal_point_mm": None if params.nodal_point is None else float(params.nodal_point) * 1e3,
        "bias_deg": None if params.bias is None else np.degrees(np.asarray(params.bias, dtype=float)).tolist(),
    }
    if preset.kind == "serial":
        doc["waves_on_body"] = knots[-1] / float(params.wavelength)  # x from the nose
        doc["envelope_at_joints_mm"] = (fe * 1000.0).round(6).tolist()
    else:
        amp = np.degrees(np.arcsin(np.clip(np.abs(fe) / np.asarray(preset.ray_lengths), 0, 1)))
        doc["waves_on_fin"] = (knots.max() - knots.min()) / float(params.wavelength)
        doc["envelope_at_rays_mm"] = (fe * 1000.0).round(6).tolist()
        doc["ray_amplitudes_deg"] = amp.round(6).tolist()
    return doc


def constraints_json(problem: optimize.Problem, params, samples: int = 1024) -> dict:
    """Each servo limit, the gait's peak and the margin (limit - peak), in deg, deg/s, mm, W."""
    rays = problem.space.rays()
    lim = problem.limits
    t = losses.cycle_times(params.frequency, samples)
    theta, rate = losses.ray_angle_rates(t, rays, params, problem.angle, problem.joint_angles)
    peak = np.max(np.abs(np.asarray(theta)), axis=0)
    peak_rate = np.max(np.abs(np.asarray(rate)), axis=0)
    fe = np.abs(np.asarray(params.envelope(rays.positions), dtype=float))
    r = np.asarray(rays.lengths, dtype=float)
    out = {
        "angle_deg": {"limit": np.degrees(lim.angle).tolist(), "peak": np.degrees(peak).tolist(),
                      "margin": np.degrees(np.asarray(lim.angle) - peak).tolist()},
        "angular_velocity_deg_s": {"limit": math.degrees(lim.speed), "peak": np.degrees(peak_rate).tolist(),
                                   "margin": np.degrees(lim.speed - peak_rate).tolist()},
    }
    out["reach_mm" if problem.space.knots_are_rays else "envelope_cap_mm"] = {
        "limit": (r * 1000).tolist(), "peak": (fe * 1000).tolist(), "margin": ((r - fe) * 1000).tolist()}
    if lim.power is not None and problem.power_fn is not None:
        p = float(problem.power_fn(params))
        out["power_w"] = {"limit": lim.power, "peak": p, "margin": lim.power - p}
    if lim.torque is not None and problem.torque_fn is not None:
        tq = np.asarray(problem.torque_fn(params), dtype=float)
        out["torque_n_m"] = {"limit": lim.torque, "peak": tq.tolist(), "margin": (lim.torque - tq).tolist()}
    out["satisfied"] = bool(all(np.min(v["margin"]) >= 0 for v in out.values() if isinstance(v, dict)))
    return out


def _at_bound(params, space, rel: float = 0.005) -> list[str]:
    """Names of the parameters within ``rel`` (relative) of a bound of their range: the range,
    not the objective, stopped them."""
    out = []
    checks = [("frequency_hz", float(params.frequency), space.frequency_range),
              ("wavelength_mm", float(params.wavelength), space.wavelength_range)]
    if params.m is not None:
        checks.append(("m", float(params.m), nonharmonic.M_RANGE))
    for name, v, (lo, hi) in checks:
        if v <= lo * (1 + rel) or v >= hi * (1 - rel):
            out.append(name)
    return out


def joint_table(preset, params, angle, rate: float = 50.0):
    """(times s, joint names, angles rad (S, J)) over one period of a gait."""
    from diffgait import chain

    t = gaits.sample_times(float(params.frequency), rate, 1.0)
    return t, chain.preset_joint_names(preset), np.asarray(chain.preset_angles(t, preset, params, angle))


def _share_of_m(j: float, j1: float, scale: float, minimised: bool) -> tuple[float | None, str | None]:
    """``(share, note)``: the part of the manoeuvre's objective ``j`` that m adds over ``j1`` (m = 1),
    ``(j - j1) / j``, where that is a fraction from 0 to 1; else None and why it is not."""
    if minimised:
        return None, "the objective is a miss to minimise, not an amount: no share"
    if not j > 1e-6 * scale:
        return None, "with m free the manoeuvre is about zero or none: no share"
    if j1 > j:
        return None, "m held at 1 does better: no share"
    if j1 < 0:
        return None, "with m held at 1 there is no manoeuvre (its objective is below zero): no share"
    return (j - j1) / j, None


def run_job(config: JobConfig, *, checkpoint=None, resume: bool = False, progress=None,
            stop_after: int | None = None) -> dict:
    """Run a job; returns the report (``"json"``: the JSON document) and the objects behind it
    (a robust job's ``"nominal"``: the ordinary job it ran first, whose optimum is one of its
    starts and the floor of its result, ``robust_choice``).

    ``progress``: told of every run's steps (``optimize.optimise``), each further run (the nominal
    one a robust job is compared with, m or the bias held) as its own part (``_progress.phase``)."""
    import diffgait
    from diffgait import hydro

    preset, problem, baseline, base_value = build_problem(config)
    start = problem.space.from_gait(baseline)
    # a robust job's settings are in it (its loop is another program); an ordinary job's as before
    fingerprint = {"diffgait_version": diffgait.__version__, "preset": preset.name, "robot": preset.fingerprint,
                   "config": {k: v for k, v in dataclasses.asdict(config).items()
                              if k != "steps" and (config.robust or not k.startswith("robust"))}}
    also = None  # a robust run's warm start: the nominal optimum
    if config.robust:  # the draws themselves (the loop's program holds them as constants)
        import hashlib

        fingerprint["robust_draws"] = hashlib.sha256(np.ascontiguousarray(
            problem.objective.robust[0].values, dtype=np.float64).tobytes()).hexdigest()
        # the ordinary run first: its optimum is one of the robust run's starts, and its rival in the report
        nominal = run_job(dataclasses.replace(config, robust=False, robust_samples=None),
                          progress=_progress.phase(progress, "the nominal optimum"))
        also = (None if nominal["result"].steps == 0
                else jax.tree_util.tree_map(lambda a: jnp.asarray(a)[None], nominal["result"].raw))
    result = optimize.optimise(problem, start, steps=config.steps, starts=config.starts, seed=config.seed,
                               optimizer=config.optimizer, learning_rate=config.learning_rate,
                               init_scale=config.init_scale, chunk=config.checkpoint_every, checkpoint=checkpoint,
                               resume=resume, fingerprint=fingerprint,
                               progress=_progress.phase(progress, "the robust optimum") if config.robust else progress,
                               stop_after=stop_after,
                               # the settings and the robot fix the problem (a fit target's file may change)
                               cache_key=None if config.fit_target is not None
                               else json.dumps(fingerprint, sort_keys=True, default=str),
                               also=also)
    if progress:  # what follows the loop (its programs compiled on a first run): the gait rounded and checked
        progress(0, None, "the optimum rounded to the servos and checked")
    if result.steps == 0:  # nothing was optimised: the result is the baseline itself, unchanged
        final, value, soft_value = baseline, base_value, base_value
    else:
        final, _ = optimize.finalise(problem, result.raw)
    choice = None
    if config.robust:  # never worse than the nominal optimum on the draws it optimised (exact)
        choice = robust_choice(problem, final, nominal["final"], result, also is not None)
        if choice["kept"] == "nominal":
            final, result = nominal["final"], dataclasses.replace(result, raw=nominal["result"].raw,
                                                                   params=nominal["result"].params)
    if result.steps:
        soft_value = float(problem.objective(result.params))
        value = float(problem.objective(final))
    optimised = params_json(preset, final, config.angle)
    if result.steps:
        optimised["soft_harmonic_count"] = float(problem.space.soft_count(result.raw))
    if result.steps and isinstance(result.params, optimize.GatedGaitParams):
        optimised["gates"] = np.asarray(result.params.gates, dtype=float).round(6).tolist()
    space = problem.space
    optimised["bounds"] = {"frequency_hz": list(space.frequency_range),
                           "wavelength_mm": [1000 * v for v in space.wavelength_range], "m": list(nonharmonic.M_RANGE)}
    optimised["at_bound"] = _at_bound(final, space)
    doc = {
        "preset": preset.name,
        "objective_name": config.objective,
        "objective_unit": ("rad/s" if config.objective == "turn" and problem.space.knots_are_rays is False
                           and (config.model or hydro.default_model(preset)) == "multibody"
                           else OBJECTIVE_UNITS[config.objective]),
        "objective_label": objective_label(config, preset, (config.model or hydro.default_model(preset)) == "multibody"),
        "objective_minimised": config.objective in MINIMISED,
        "objective_scale": problem.objective_scale,
        "model": config.model or hydro.default_model(preset),
        "baseline": {"objective": base_value, "params": params_json(preset, baseline, config.angle),
                     "constraints": constraints_json(problem, baseline)},
        "optimised": {"objective": value, "objective_before_rounding": soft_value, "params": optimised},
        "improvement": {"absolute": value - base_value,
                        # (none against a baseline of about zero, as a turn's straight gait is)
                        "relative": ((value - base_value) / abs(base_value)
                                     if abs(base_value) > 1e-6 * problem.objective_scale else None),
                        # a change below ROUND_OFF of the objective's scale orders noise, not gaits
                        "round_off": abs(value - base_value) <= ROUND_OFF * max(problem.objective_scale, abs(base_value),
                                                                               abs(value))},
        "constraints": constraints_json(problem, final),
        "steps": result.steps,
        "seed": config.seed,
        "starts": config.starts,
        "best_start": result.start,
        "feasible_iterate_found": result.feasible_found,
        "final_loss_per_start": np.asarray(result.final_loss, dtype=float).tolist(),
        "config": {**{k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(config).items()},
                   "waveform": resolved_waveform(config), "harmonics": resolved_harmonics(config)},
    }
    if config.robust:  # both optima over the same draws (common random numbers)
        doc["robust"] = {**robust_report(config, problem, final, nominal["final"]), "choice": choice}
        doc["robust"]["nominal_run"] = {"objective": nominal["json"]["optimised"]["objective"],
                                        "params": nominal["json"]["optimised"]["params"]}
    if _free(preset, doc["model"]):  # a free body: its turning, in the user's frame (docs/turning.md)
        for key, gait in (("baseline", baseline), ("optimised", final)):
            doc[key].update(_turning(preset, gait, config.angle))
    man = config.manoeuvre()
    if man is not None and man.name == "turn" and "floquet_multiplier" in doc["optimised"]:
        _check_fin_turn(preset, man.turn, doc["optimised"])
    if man is not None:
        model = config.model
        ok, got = manoeuvre.reached(man, preset, final, model=model)
        doc["manoeuvre"] = {**manoeuvre.describe(man), "reached": ok, "optimised_loads": got,
                            "baseline_loads": manoeuvre.reached(man, preset, baseline, model=model)[1]}
        if config.compare_m1 and config.m_fixed is None and resolved_waveform(config) != "harmonic":
            # the same job with m held at 1: what the non-harmonic shape adds to the manoeuvre
            fixed = run_job(dataclasses.replace(config, m_fixed=1.0, compare_m1=False),
                            progress=_progress.phase(progress, "the same job with m held at 1"))
            f_doc = fixed["json"]
            doc["m_fixed_1"] = {"objective": f_doc["optimised"]["objective"], "params": f_doc["optimised"]["params"],
                                "loads": f_doc["manoeuvre"]["optimised_loads"]}
            j1, j = f_doc["optimised"]["objective"], value
            share, note = _share_of_m(j, j1, problem.objective_scale, config.objective in MINIMISED)
            doc["from_m"] = {"objective_m_free": j, "objective_m_1": j1, "gain": j - j1, "share": share,
                             "share_note": note, "m": doc["optimised"]["params"]["m"]}
        if config.compare_m1 and man.name == "turn" and tunes_bias(config):
            # the same job with the bias held at 0: what the bias adds (m held at 1 above: what m adds)
            held = run_job(dataclasses.replace(config, bias=None, bias_fixed_deg=0.0, compare_m1=False),
                           progress=_progress.phase(progress, "the same job with the bias held at 0"))
            h_doc = held["json"]
            doc["bias_fixed_0"] = {"objective": h_doc["optimised"]["objective"], "params": h_doc["optimised"]["params"],
                                   "loads": h_doc["manoeuvre"]["optimised_loads"]}
            parts = {"both": (value, final)}
            if "m_fixed_1" in doc:
                parts["bias_alone"] = (doc["m_fixed_1"]["objective"], fixed["final"])
            parts["m_alone"] = (h_doc["optimised"]["objective"], held["final"])
            doc["contributions"] = {"unit": doc["objective_unit"]}
            for key, (j, gait) in parts.items():
                row = {"objective": j, "m": None if gait.m is None else float(gait.m),
                       "bias_deg": None if gait.bias is None else np.degrees(np.asarray(gait.bias, dtype=float)).tolist()}
                if _free(preset, doc["model"]):
                    row.update(_turning(preset, gait, config.angle))
                doc["contributions"][key] = row
    return {"json": doc, "preset": preset, "problem": problem, "baseline": baseline, "final": final,
            "result": result, **({"nominal": nominal} if config.robust else {})}


def _free(preset, model: str) -> bool:
    """Whether the job's robot swims free in its model: a serial body in ``multibody``, or a fin
    robot whose hull ``diffgait.finbody`` swims (the fixed-fin ``fin`` model's loads drive it)."""
    if model == "multibody":
        return True
    if model != "fin" or preset.kind == "serial":
        return False
    from diffgait import finbody

    try:
        finbody.check_fin_robot(preset)
    except ValueError:
        return False
    return True


def _check_fin_turn(preset, turn: str, optimised: dict) -> None:
    """``ValueError`` unless a fin robot's optimised turn, on its hull swimming free, goes the way it
    was asked (its yaw moment's way, which is what the fin model optimises): never a turn the other
    way, nor one whose steady state is unstable or was not solved."""
    rate, mult = optimised["heading_rate_rad_s"], optimised["floquet_multiplier"]
    asked = 1.0 if turn == "left" else -1.0
    if rate is None or not mult < 1 or asked * rate <= 0:
        got = ("its periodic state was not solved" if rate is None else
               f"it turns {'left' if rate > 0 else 'right'} at {rate:+.4g} rad/s, Floquet multiplier {mult:.3g}")
        raise ValueError(f"the optimised {turn} turn of robot {preset.name!r} does not hold on its hull swimming free "
                         f"({got}): not returned; give the hull a keel ([hydro] hull_keel_span_mm) or move its centre of "
                         "lateral area aft (hull_lateral_centre_mm)")


def _turning(preset, params, angle: str) -> dict:
    """A free body's steady turning: ``heading_rate_rad_s`` (+ counter-clockwise seen from above, a
    left turn), ``speed_m_s`` and the turning radius in body lengths, ``U / |heading rate| / L``
    (None for a straight course, a radius beyond 1e6 L). A serial body in the multibody model; a
    fin robot's hull swimming free under the fin (``finbody.swim_gait``: its own speed, which is
    not the fixed fin's, and ``floquet_multiplier``, above 1 where that steady swimming is
    unstable); None values where its solve did not converge."""
    L = max(preset.body_length, 1e-9)
    if preset.kind == "serial":
        from diffgait import multibody

        res = multibody.swim_gait(preset, params, angle)
        extra = {}
    else:
        from diffgait import finbody

        res = finbody.swim_gait(preset, params, angle=angle)
        extra = {"floquet_multiplier": float(res.multiplier), "turning_model": "finbody (the hull swimming free)"}
        if not bool(res.ok):
            return {"heading_rate_rad_s": None, "speed_m_s": None, "turning_radius_body_lengths": None, **extra}
    rate, u = float(res.heading_rate), float(res.speed)
    radius = abs(u) / abs(rate) / L if abs(rate) * 1e6 * L > abs(u) else None
    return {"heading_rate_rad_s": rate, "speed_m_s": u, "turning_radius_body_lengths": radius, **extra}


def objective_label(config: JobConfig, preset, free: bool) -> str:
    """What the job optimises, in words with its unit: "minimise the cost of transport P/(M g U)
    (dimensionless)". A minimised objective's reported score is minus the maximised value."""
    name = config.objective
    man = config.manoeuvre()
    if name == "speed":
        text = "maximise the self-propelled speed (m/s)"
    elif name == "thrust":
        u = preset.nominal_speed if config.speed_m_s is None else config.speed_m_s
        text = f"maximise the thrust at {u:g} m/s (N)"
    elif name == "efficiency":
        text = "maximise the Froude efficiency at the self-propelled speed (dimensionless)"
    elif name == "cost_of_transport":
        text = "minimise the cost of transport P/(M g U) at the self-propelled speed (dimensionless)"
    elif name == "turn" and free:
        need = preset.nominal_speed if man.speed is None else man.speed
        text = (f"maximise the heading rate to the {man.turn} (rad/s), less a penalty (rad/s) while the speed is "
                f"below {need:g} m/s")
    elif name == "turn":
        need = man.required_thrust
        what = "the body's drag" if need is None else f"{need:g} N"
        text = (f"maximise the yaw moment to the {man.turn} (N m), less a penalty (N m) while the thrust is short of "
                f"{what}")
    else:
        text = (f"minimise the force miss |F - F*|^2 / |F*|^2 plus {man.power_weight:g} x the power over the "
                "baseline's (dimensionless)")
    if config.robust:
        text += f", averaged over {config.draws} drawn sets of water coefficients"
    return text


STRAIGHT_RAD_S = 1e-9
"""A free body's heading rate below this (rad/s) is a straight course: round-off, not a turn."""


def _heading_lines(b: dict, o: dict) -> list[str]:
    """The summary's heading-rate line for a free body: the two gaits' rates (+ left) where either
    turns; "swims straight" where both are round-off; a gait whose periodic state was not solved
    is named as such, with no number."""
    where = "the hull swimming free" if "floquet_multiplier" in b else "the free body"
    gaits = (("baseline", b), ("optimised", o))
    unsolved = [name for name, d in gaits if d["heading_rate_rad_s"] is None]
    solved = [(name, d["heading_rate_rad_s"]) for name, d in gaits if d["heading_rate_rad_s"] is not None]
    out = []
    if any(abs(r) >= STRAIGHT_RAD_S for _, r in solved):
        out.append(f"heading rate ({where}; + left): " + ", ".join(f"{n} {r:+.4g} rad/s" for n, r in solved))
    elif solved:
        out.append(f"{' and '.join(n for n, _ in solved)} swim{'s' if len(solved) == 1 else ''} straight ({where})")
    if unsolved:
        out.append(f"{' and '.join(unsolved)}: no heading rate ({where}: its periodic steady state was not reached "
                   "to the solver's tolerance, so no number is given)")
    return out


def summary_table(doc: dict) -> str:
    """A short text table of a report: what is optimised in words and units, the baseline and the
    optimised gait, the improvement, the servo limits and a manoeuvre's asks, each met or NOT met."""
    unit = doc["objective_unit"]
    sign = -1.0 if doc.get("objective_minimised") else 1.0  # a minimised loss is shown as itself
    b, o = doc["baseline"], doc["optimised"]
    rel = doc["improvement"]["relative"]
    label = doc.get("objective_label") or f"maximise {doc['objective_name']}{f' ({unit})' if unit else ''}"
    lines = [f"{doc['preset']}: {label}; {doc['steps']} steps x {doc['starts']} starts, seed {doc['seed']}",
             f"{'':10s} {'score':>11s} {'m':>6s} {'n':>3s} {'f Hz':>6s} {'lambda mm':>10s} {'peak deg':>10s}"]
    for name, d in (("baseline", b), ("optimised", o)):
        p = d["params"]
        m = "-" if p["m"] is None else f"{p['m']:.3f}"
        n = "-" if p["harmonics"] is None else str(p["harmonics"])
        lines.append(f"{name:10s} {sign * d['objective']:11.5g} {m:>6s} {n:>3s} {p['frequency_hz']:6.3f} "
                     f"{p['wavelength_mm']:10.1f} {max(p['peak_joint_angles_deg']):10.2f}")
    scale = doc.get("objective_scale") or 0.0
    if doc["steps"] == 0:
        change = "no steps: the result is the baseline, unchanged"
    elif abs(doc["improvement"]["absolute"]) <= ROUND_OFF * max(scale, abs(b["objective"]), abs(o["objective"])):
        change = f"no change beyond round-off ({doc['improvement']['absolute']:+.3g}{f' {unit}' if unit else ''})"
    else:
        change = f"improvement {doc['improvement']['absolute']:+.5g}{f' {unit}' if unit else ''}" + (
            " (no percentage: the baseline's score is about zero)" if rel is None else f" ({100 * rel:+.1f} %)")
    lines.append(f"{change}; servo limits {'all met' if doc['constraints']['satisfied'] else 'NOT met'}")
    if "heading_rate_rad_s" in b and "manoeuvre" not in doc:
        lines += _heading_lines(b, o)
    if "manoeuvre" in doc:
        got = doc["manoeuvre"]["optimised_loads"]
        if "heading_rate_rad_s" in got:
            lines.append(f"free swimming: {got['speed_m_s']:.4g} m/s, heading rate {got['heading_rate_rad_s']:.4g} rad/s, "
                         f"power {got['power_W']:.4g} W")
        else:
            lines.append(f"loads: thrust {got['thrust_N']:.4g} N, lateral {got['lateral_N']:.4g} N, vertical "
                         f"{got['vertical_N']:.4g} N, yaw {got['yaw_moment_N_m']:.4g} N m, power {got['power_W']:.4g} W")
        for r in got.get("requirements", ()):
            cmp = "at least" if r["required"] else "above"
            lines.append(f"  {r['what']} {r['value']:.4g} {r['unit']} ({cmp} {r['required']:.4g} {r['unit']} asked): "
                         f"{'met' if r['met'] else 'NOT met'}")
    if "robust" in doc:
        r = doc["robust"]
        import textwrap

        lines.append(f"robust: the mean over {r['samples']} drawn sets of water coefficients (seed {r['seed']}), from")
        lines += textwrap.wrap(r["spread"], 100, initial_indent="  ", subsequent_indent="  ", break_on_hyphens=False)
        lo = "worst 10 %"
        lines.append(f"{'':16s} {'mean':>11s} {lo:>11s} {'spread sd':>11s}")
        for name, key in (("robust optimum", "robust_optimum"), ("nominal optimum", "nominal_optimum")):
            st = r[key]
            # a minimised objective is shown as its loss: its worst tail is the high one
            lines.append(f"{name:16s} {sign * st['mean']:11.5g} {sign * st['p10']:11.5g} {st['sd']:11.5g}"
                         + ("" if st["finite"] else "  (NOT finite for some draws: no number)"))
        diff = r.get("difference") or {}
        if diff.get("mean") is not None:
            lines.append(f"{'robust - nominal':16s} {sign * diff['mean']:+11.4g}  (the same draws, paired; standard "
                         f"error {diff['se']:.3g})")
        if r.get("choice"):
            lines += textwrap.wrap(f"returned: {r['choice']['note']}", 100, subsequent_indent="  ",
                                   break_on_hyphens=False)
    if "from_m" in doc:
        fm = doc["from_m"]
        share = (f" ({fm['share_note']})" if fm["share"] is None
                 else f" ({100 * fm['share']:.0f} % of the manoeuvre)")
        lines.append(f"with m held at 1: {sign * fm['objective_m_1']:.5g}; m = {fm['m']:.3f} adds "
                     f"{fm['gain']:+.5g}{share}")
    if "contributions" in doc:
        c = doc["contributions"]
        lines.append(f"turn, side by side ({c['unit']}):")
        for key, label in (("both", "bias and m"), ("bias_alone", "bias, m held at 1"), ("m_alone", "m, bias held at 0")):
            if key not in c:
                continue
            row = c[key]
            bias = "none" if row["bias_deg"] is None else f"{np.mean(row['bias_deg']):+.3g} deg"
            m = "none" if row["m"] is None else f"{row['m']:.3f}"
            radius = row.get("turning_radius_body_lengths")
            extra = "" if "heading_rate_rad_s" not in row else (
                "; the free hull's solve did not converge" if row["heading_rate_rad_s"] is None else
                "; straight" if radius is None else f"; turning radius {radius:.3g} body lengths")
            lines.append(f"  {label:18s} {row['objective']:11.5g}  (bias {bias}, m {m}{extra})")
    return "\n".join(lines) + "\n"


def write_outputs(job: dict, out) -> list[Path]:
    """Write ``result.json``, ``gait.csv`` (degrees) and ``loss.png``, ``gait.png`` into ``out``.

    All four are written into a fresh hidden folder beside ``out`` first, then moved in: a new
    ``out`` appears whole (one rename) or not at all, and a failure (a full disk) removes what
    this call created, the folders above ``out`` it made included; files already in an existing
    ``out`` are replaced whole or kept.
    """
    import shutil
    import tempfile

    out = Path(out)
    doc, preset = job["json"], job["preset"]
    angle = doc["config"]["angle"]
    made = []  # the folders above out this call creates, outermost first
    parent = out.parent
    while not parent.exists():
        made.insert(0, parent)
        parent = parent.parent
    stage = None
    try:
        for d in made:
            d.mkdir()
        stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
        _io.atomic_write_text(stage / "result.json", json.dumps(_io.finite_json(doc), indent=2, allow_nan=False) + "\n")
        t, joints, angles = joint_table(preset, job["final"], angle)
        _io.atomic_write_text(stage / "gait.csv", _io.angle_table_csv(t, joints, angles))
        from diffgait import plot

        plot.optimisation_figures(job, stage)
        names = sorted(f.name for f in stage.iterdir())
        if out.exists():
            for name in names:
                os.replace(stage / name, out / name)
        else:
            os.chmod(stage, 0o777 & ~_umask())  # mkdtemp's folder is private; out gets a plain folder's mode
            os.rename(stage, out)
            stage = None
    except BaseException:
        if stage is not None:
            shutil.rmtree(stage, ignore_errors=True)
        for d in reversed(made):
            try:
                d.rmdir()
            except OSError:
                break
        raise
    if stage is not None:
        shutil.rmtree(stage, ignore_errors=True)
    return [out / name for name in names]




def checkpoint_exists(directory) -> bool:
    """Whether ``directory`` holds an optimisation checkpoint (``--resume`` has something to continue)."""
    return directory is not None and (Path(directory) / optimize.CHECKPOINT_NAME).is_file()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
