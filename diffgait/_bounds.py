"""The bounds every input is checked against where it enters, stated once: file sizes, positions,
counts and the robot file's coefficients (``docs/limits.md`` is their table; a test reads that
table back against these numbers).

A bound here is far beyond any robot the package models (a metre-long fish, a few kilograms),
yet far inside what the arithmetic holds: an input past one is refused in one line before any
work, instead of an overflow, a NaN or a 300-digit number several layers down. Nothing here
imports JAX or numpy.
"""

from __future__ import annotations

import math

__all__ = ["MAX_TOML_BYTES", "MAX_DATA_BYTES", "MAX_RECORDING_BYTES", "MAX_COORDINATE_MM", "MAX_WAYPOINTS",
           "HYDRO_MAX", "CALIBRATION_MAX", "TABLE", "check_coordinate", "check_hydro"]

MAX_TOML_BYTES = 1 << 20
"""Largest TOML file read (1 MiB): a robot, task, route, plan (schedule) or job (``--config``) file
is a few KB."""
MAX_DATA_BYTES = 64 << 20
"""Largest JSON or CSV data file read (64 MiB): a command map (``--map``), a gait table to fit
(``fit:FILE``, ``fit_target``)."""
MAX_RECORDING_BYTES = 4 << 30
"""Largest recording ``diffgait fit`` reads (4 GiB: a long DeepLabCut or SLEAP export)."""
MAX_COORDINATE_MM = 1e6
"""mm: every position of a task or route (``[start]`` and each waypoint's x, y; a route's radius
and lookahead) within 1 km of the origin."""
MAX_WAYPOINTS = 32
"""Waypoints of a task (``diffgait plan``) and of a route (``simulate --follow``) alike."""

HYDRO_MAX = {
    "water_density_kg_m3": 2000.0,  # fresh water 1000, sea water 1025, the densest brines about 1200
    "drag_coefficient": 10.0,  # a streamlined body 0.05-0.5, the bluffest about 2
    "drag_area_mm2": 1e7,  # 10 m^2 of frontal area
    "fin_normal_coefficient": 10.0,  # a flat plate's normal force coefficient is 1-3
    "fin_tangential_coefficient": 10.0,  # skin friction, about 0.01-0.1
    # a serial body's multipliers of its strip model (diffgait.multibody.Fluid; 1 is the model as derived)
    "multibody_normal_drag": 100.0,
    "multibody_tangential_drag": 100.0,
    "multibody_added_mass": 100.0,
    "multibody_edge_flux": 100.0,
    # a fin robot's hull (diffgait.finbody): a hull of 100 kg, 10 kg m^2, its side 1 m^2, levers of 1 m
    "hull_added_mass_surge_kg": 100.0,
    "hull_added_mass_sway_kg": 100.0,
    "hull_inertia_yaw_kg_m2": 10.0,
    "hull_added_inertia_yaw_kg_m2": 10.0,
    "hull_sway_drag_area_mm2": 1e6,
    "hull_yaw_drag_arm_mm": 1000.0,
    "hull_keel_span_mm": 1000.0,
}
"""The largest value of each ``[hydro]`` coefficient a robot file may give, in the file's own units
(as the key's name says: kg, kg m^2, mm^2, mm; the rest have none), each with the range real
water, bodies and fins span beside it. The lower bounds (> 0 or >= 0) are ``robots.HYDRO_BOUNDS``'
rules; ``tail_span_mm`` and the hull's positions (``hull_trailing_edge_mm``,
``hull_lateral_centre_mm``) are lengths along the robot, bounded as its other lengths
(``robots.MAX_LENGTH_MM``), ``nominal_speed_m_s`` as every speed (``robots.MAX_SPEED``). A new
coefficient adds its row here (a test checks every ``[hydro]`` key has one)."""

CALIBRATION_MAX = {
    "log_covariance": 25.0,
    "residual_sd_log": 5.0,
    "residual_sd_heading_rate_rad_s": 10.0,
}
"""A ``[calibration]`` table's largest variance of a coefficient's natural log (its
``log_covariance`` diagonal: 25, a standard deviation of 5, a factor of 150 either way), largest
residual standard deviation of a log measurement (``residual_sd_log_speed``, ``_thrust``,
``_power``: 5) and of a heading rate (10 rad/s). Past these a calibration says nothing, and the
draws ``evaluate``, ``suggest`` and ``optimize --robust`` take from it overflow."""


def _unit(key: str) -> str:
    for suffix, unit in (("_kg_m3", "kg/m^3"), ("_kg_m2", "kg m^2"), ("_mm2", "mm^2"), ("_kg", "kg"), ("_mm", "mm"),
                         ("_rad_s", "rad/s")):
        if key.endswith(suffix):
            return unit
    return "-"


TABLE = (
    ("a TOML input file (robot, task, route, plan, `--config`)", MAX_TOML_BYTES, "bytes"),
    ("a JSON or CSV data file (`--map`, a gait table to fit)", MAX_DATA_BYTES, "bytes"),
    ("a recording (`diffgait fit`)", MAX_RECORDING_BYTES, "bytes"),
    ("a position in a task or route (`[start]`, waypoint `x_mm`, `y_mm`, `radius_mm`, `lookahead_mm`), "
     "either way", MAX_COORDINATE_MM, "mm"),
    ("waypoints of a task or a route", MAX_WAYPOINTS, "count"),
    *((f"`[hydro] {k}`", v, _unit(k)) for k, v in HYDRO_MAX.items()),
    ("`[calibration] log_covariance`, each diagonal entry (variance of a natural log)",
     CALIBRATION_MAX["log_covariance"], "-"),
    ("`[calibration] residual_sd_log_speed`, `_thrust`, `_power`", CALIBRATION_MAX["residual_sd_log"], "-"),
    ("`[calibration] residual_sd_heading_rate_rad_s`", CALIBRATION_MAX["residual_sd_heading_rate_rad_s"], "rad/s"),
)
"""(what, largest value, unit) of each bound here: the first rows of ``docs/limits.md``'s table."""


def check_hydro(key: str, value: float, label: str) -> float:
    """``value`` (a ``[hydro]`` key's, in the file's units) if within ``HYDRO_MAX[key]`` (a key without
    a row: no bound here); ``ValueError`` naming ``label`` and the bound."""
    top = HYDRO_MAX.get(key)
    if top is not None and not value <= top:
        unit = _unit(key)
        raise ValueError(f"{label} = {value:.6g} is beyond any swimming robot; give at most {top:g}"
                         f"{'' if unit == '-' else ' ' + unit} (docs/limits.md)")
    return value


def check_coordinate(value_mm: float, label: str) -> float:
    """``value_mm`` if it is finite and within ``MAX_COORDINATE_MM``; ``ValueError`` naming ``label``."""
    if not (math.isfinite(value_mm) and abs(value_mm) <= MAX_COORDINATE_MM):
        raise ValueError(f"{label} = {value_mm:.6g} mm is beyond the {MAX_COORDINATE_MM:g} mm any position may be "
                         "from the origin")
    return value_mm
