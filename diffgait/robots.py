"""Robots: robot files (TOML), the built-in presets, servo limits. SI units (m, rad, s) inside.

A robot is a ``Preset``: parallel fin rays on one base line (``kind = "rays"``), a serial body
of a head and links (``kind = "chain"``), or rays with a chain on one of them (the manta). It is
written in a TOML file, in user units (mm, degrees, Hz, kg), and read by ``load``; the three
built-in presets are such files in ``diffgait/presets/``, read by the same loader::

    name = "myfin"
    kind = "rays"                      # or "chain"
    description = "six-ray bench fin"  # optional
    mass_kg = 1.5                      # whole robot (optional; default 1.5)

    [rays]                             # kind = "rays": parallel fin rays on one base line
    positions_mm = [0, 50, 100, 150, 200, 250]   # along the base, head first, increasing
    lengths_mm   = [70, 80, 90, 90, 80, 70]
    names = ["ray1", ...]              # optional (default ray1 .. rayN)
    limits_deg = [60, ...]             # optional per-ray angle limits (default servo.angle_limit_deg)

    [chain]                            # kind = "chain": a serial body, head first
    head_length_mm = 120               # the rigid head ahead of joint 1 (0: links start at x = 0)
    link_lengths_mm = [60, 55, 50, 45]
    widths_mm  = [40, 36, 30, 22, 12]  # head, then each link: lateral width (optional)
    heights_mm = [40, 36, 30, 22, 12]  # head, then each link: dorso-ventral depth (optional)
    active_length_mm = 330             # the length the wave spans (default head + links)
    names = ["joint1", ...]            # optional
    limits_deg = [60, ...]             # optional per-joint angle limits
    # mass_kg may stand here too (the whole robot), as in the issue's template

    [wave]                             # the default gait
    envelope_mm = [20, 25, 30, 30, 25, 20]   # at each ray; for a chain at each joint and the tail tip
    # or envelope_poly_mm = [c0, c1, c2, ...]: f_e(x) = sum c_k x^k, x and f_e in mm
    wavelength_mm = 250
    frequency_hz = 1.0
    bias_deg = 0                       # optional: a constant offset of every joint (or one per joint),
                                       # the turning control (docs/turning.md); within the servo limit

    [servo]
    angle_limit_deg = 60               # every joint, unless limits_deg says otherwise
    speed_deg_s = 300                  # no-load speed
    torque_n_m = 0.25                  # stall torque (optional; the free-swimming model checks it)

    [ranges]                           # optional bounds for the optimiser and sweeps
    frequency_hz = [0.25, 2.0]
    wavelength_mm = [200, 1000]

    [hydro]                            # optional surrogate coefficients (``diffgait.hydro``)
    water_density_kg_m3 = 1000.0
    drag_coefficient = 0.5             # body drag C_D on drag_area
    drag_area_mm2 = 4000.0             # frontal area of the hull (a chain: default pi/4 max width x max height)
    tail_span_mm = 80.0                # span at the trailing edge (Lighthill's virtual mass; a chain:
                                       # default its last height)
    fin_normal_coefficient = 1.5
    fin_tangential_coefficient = 0.0
    nominal_speed_m_s = 0.1            # where "thrust" is evaluated by default
    reference_point_mm = [125, 0, -40] # where moments are taken: x, y, z (default: mid-base, rays)
    multibody_normal_drag = 1.2        # a chain only: its free-swimming model's coefficients
    multibody_tangential_drag = 0.01   # (``multibody.Fluid``: C_n, C_t, C_a, the edge flux; the
    multibody_added_mass = 1.0         # model's defaults unless calibrated)
    multibody_edge_flux = 1.0
    hull_added_mass_surge_kg = 0.063   # a rays robot only: its hull swimming free (``diffgait.finbody``;
    hull_added_mass_sway_kg = 0.64     # defaults from an ellipsoid the fin's length long whose
    hull_inertia_yaw_kg_m2 = 0.0063    # cross-section is the drag area's circle, Tuckerman 1925;
    hull_added_inertia_yaw_kg_m2 = 0.0019  # the robot's own yaw inertia that of a solid ellipsoid
    hull_sway_drag_area_mm2 = 15700    # of its mass; the side area under C_D, and the yaw drag's
    hull_yaw_drag_arm_mm = 77.5        # lever: -(1/2) rho C_D S_v arm^3 r |r|)
    hull_keel_span_mm = 71.4           # the depth of the hull's keel at its trailing edge: its
                                       # slender-body lift (pi/4) rho span^2 |u| w (default: the
                                       # hull's diameter; 0: no keel)
    hull_trailing_edge_mm = 280        # x of the keel's trailing edge, as positions_mm (default:
                                       # the hull's aft end)
    hull_lateral_centre_mm = 157.1     # x of the hull's centre of lateral area, where its sway
                                       # drag acts (default: the hull's side area with the keel's)

    [calibration]                      # written by ``diffgait calibrate`` (``diffgait.trials``): the
                                       # fit behind [hydro], refused where they no longer match

A chain on a ray (``kind = "rays"``): ``[chain]`` with ``on_ray = k`` (1-based) and its own wave
in ``[chain.wave]`` (``envelope_poly_mm`` or ``envelope_mm``, ``wavelength_mm``); frequency,
waveform and direction are the fin's (``diffgait.chain``, module doc).

Positions x run from the nose (a chain) or the first ray toward the tail. Every error in a
file is one ``ValueError`` line naming the file, the key, the value and what is allowed.
What a file may hold (refused otherwise, before any work): a regular UTF-8 file of at most
``MAX_FILE_BYTES`` (a byte-order mark is dropped); numbers finite and below 2^53; ray and link
lengths, ray spacings, widths and heights from ``MIN_PART_MM`` to ``MAX_LENGTH_MM``; at most
``MAX_POLY_TERMS`` polynomial coefficients; names and the description without control
characters (refused at load, so no table, CSV header or terminal ever prints one); a wavelength
the robot can represent (``check_wavelength``: the same check ``Preset.gait_params``, sweeps and
schedules apply); drag coefficient, drag area and fin normal coefficient > 0 (``HYDRO_BOUNDS``,
the rule ``hydro.check_hydro`` applies too).
``dump`` writes a robot back as a complete TOML file (every key, defaults filled in) that
``load`` reads to the identical robot: the template a user edits (``diffgait robot show``).

The built-in presets (``diffgait/presets/*.toml``, where each chosen number is explained):

``knifefish8``
    The eight-ray undulating fin of the paper's MPF prototype (Sec. IV, Fig. 12): 8 rays 40 mm
    apart, 80 mm long, constant envelope 35 mm, one wave per fin (280 mm) at 1 Hz.
``manta``
    The robotic manta ray of Sec. IV (Fig. 9-11): three rays 100 mm apart, 300 mm long, quadric
    undulation envelope ``30 mm + x^2 / (1000 mm)``, 500 mm (0.4 waves per fin length), 0.5 Hz;
    the middle ray a 2-link chain (170, 120 mm, R = 300 mm) on ``f_e = 0.001 x^2``, 1200 mm (eq 12).
``paper-serial``
    The serial example of Sec. IV alone: links 170 and 120 mm, R = 300 mm, ``f_e = 0.001 x^2``
    (mm), lambda = 1200 mm, f = 1/3.6 Hz (Fig. 11's 0, 0.9, 1.8 s are 0, T/4, T/2).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import unicodedata
from importlib import resources
from pathlib import Path

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from diffgait import _bounds, gaits, waves

__all__ = ["Preset", "ChainSpec", "PRESETS", "get_preset", "preset_names", "load", "loads", "dump", "resolve",
           "preset_path", "KINDS", "load_robot", "dump_robot", "resolve_robot", "check_wavelength",
           "shortest_wavelength", "MAX_FILE_BYTES", "MIN_PART_MM", "MAX_LENGTH_MM", "MAX_POLY_TERMS", "HYDRO_BOUNDS"]

KINDS = ("rays", "chain")
_DEFAULT_MASS = 1.5
MAX_FILE_BYTES = 1 << 20
"""Largest robot file read (1 MiB; the presets are about 2 KB): a bigger file is not a robot file."""
MIN_PART_MM = 1.0
"""Smallest ray or link length, ray spacing, body width or height, mm. Below about 1 mm a part
swimming at 0.1 m/s has a Reynolds number under 100 (nu = 1e-6 m^2/s): the flow there is viscous,
and every model here is inertial (quadratic drag, added mass). Measured on the fish4 chain: at
1 mm widths and heights the free-swimming speeds at m = 0.5 and m = 2 agree to 3e-4 (they must
be equal, ``hydro`` module doc); at 0.1 mm the periodic solve no longer converges and they differ
in sign."""
MAX_LENGTH_MM = 1e5
"""Largest length (or |position|) in a robot file, mm: 100 m, beyond any swimming robot."""
MAX_POLY_TERMS = 8
"""Most coefficients of ``envelope_poly_mm`` (degree 7): the presets use 3; a wilder envelope is
better written as ``envelope_mm`` at the joints, and the mm-to-SI factor 1000^(k-1) stays finite."""


@dataclasses.dataclass(frozen=True)
class ChainSpec:
    """A planar serial open chain of links (relative joint angles) on its own body wave.

    ``link_lengths`` m; ``active_length`` the body length R the wave spans, m; ``envelope`` and
    ``wavelength`` (m) define the wave the chain follows; ``joint_limits`` rad per joint.
    ``head_length`` m: the rigid head ahead of the first joint (0: the paper's chain, whose
    first link starts at the wave's origin); x is measured from the nose.
    ``widths``, ``heights`` m: lateral width and dorso-ventral depth of the head (when
    ``head_length > 0``) and of each link, for the free-swimming model (``None``: not given).
    """

    link_lengths: tuple[float, ...]
    active_length: float
    envelope: waves.Envelope
    wavelength: float
    joint_names: tuple[str, ...]
    joint_limits: tuple[float, ...]
    head_length: float = 0.0
    widths: tuple[float, ...] | None = None
    heights: tuple[float, ...] | None = None

    @property
    def joint_positions(self) -> tuple[float, ...]:
        """x of each joint and of the tail tip at rest, m (the chain's envelope knots)."""
        x = [self.head_length]
        for r in self.link_lengths:
            x.append(x[-1] + r)
        return tuple(x)


@dataclasses.dataclass(frozen=True, eq=False)
class Preset:
    """A robot: its parallel rays (possibly none), an optional serial chain, defaults, limits.

    Equal (and hashed) by content: two robots are the same when their ``dump`` is.
    """

    name: str
    description: str
    ray_positions: tuple[float, ...]
    ray_lengths: tuple[float, ...]
    ray_names: tuple[str, ...]
    ray_limits: tuple[float, ...]
    frequency: float
    wavelength: float
    envelope: waves.Envelope | None
    chain: ChainSpec | None = None
    chain_on_ray: int | None = None
    speed_limit: float = math.radians(300.0)
    frequency_range: tuple[float, float] = (0.25, 2.0)
    wavelength_range: tuple[float, float] | None = None
    torque_limit: float | None = None  # N m, servo stall torque (None: not given)
    angle_limit: float = math.radians(60.0)  # rad, [servo] angle_limit_deg (the default per joint)
    # Hydrodynamics (``diffgait.hydro``), SI; every preset value chosen (the paper prints none):
    water_density: float = 1000.0  # kg/m^3, fresh water (a lab tank)
    drag_coefficient: float = 0.5  # body drag C_D on drag_area, a blunt robot hull with appendages
    drag_area: float = 0.004  # m^2, frontal area S of the hull (80 x 60 mm ellipse for knifefish8)
    tail_span: float = 0.080  # m, span at the trailing edge for the virtual mass (the ray length)
    fin_normal_coefficient: float = 1.5  # C_N of the fin's quadratic normal force (flat plate 1.2-2)
    fin_tangential_coefficient: float = 0.0  # C_T of an optional skin-friction term (off)
    mass: float = _DEFAULT_MASS  # kg, for the cost of transport
    nominal_speed: float = 0.0  # m/s, where "thrust" is evaluated by default (0: bollard thrust)
    reference_point: tuple[float, float, float] | None = None  # m, where moments are taken (None: ``reference``)
    # The free-swimming serial body's coefficients (``multibody.Fluid``'s defaults unless calibrated):
    multibody_normal_drag: float = 1.2  # C_n on the side area
    multibody_tangential_drag: float = 0.01  # C_t on the wetted area
    multibody_added_mass: float = 1.0  # C_a on the strip added mass
    multibody_edge_flux: float = 1.0  # Lighthill's flux term where the flow leaves (1: the theory)
    # A fin robot's hull swimming free (``diffgait.finbody``); None: the default of the hull's
    # ellipsoid (``finbody.hull_defaults``: the fin's length by the drag area's circle)
    hull_added_mass_surge: float | None = None  # kg, along the heading
    hull_added_mass_sway: float | None = None  # kg, sideways
    hull_inertia_yaw: float | None = None  # kg m^2, the robot's own about the reference point and z
    hull_added_inertia_yaw: float | None = None  # kg m^2, the water's about z
    hull_sway_drag_area: float | None = None  # m^2, side area under C_D (sway drag)
    hull_yaw_drag_arm: float | None = None  # m, the yaw drag's lever: -(1/2) rho C_D S_v arm^3 r |r|
    hull_keel_span: float | None = None  # m, the keel's depth at the trailing edge (its slender-body lift)
    hull_trailing_edge: float | None = None  # m, x of the keel's trailing edge (as ray positions)
    hull_lateral_centre: float | None = None  # m, x of the centre of lateral area (the sway drag's)
    bias: float | tuple[float, ...] | None = None  # rad, [wave] bias_deg: one offset, or one per table column
    calibration: object | None = None  # ``trials.Calibration``: the fit behind [hydro] (``diffgait calibrate``)
    source: str = "built-in"  # where it was read from (a path or "built-in"; not part of its identity)

    def __eq__(self, other):
        return isinstance(other, Preset) and self.fingerprint == other.fingerprint

    def __hash__(self):
        return hash(self.fingerprint)

    @functools.cached_property
    def fingerprint(self) -> str:
        """SHA-256 of the robot's complete TOML (``dump``): its identity for caches and resumes."""
        return hashlib.sha256(dump(self).encode()).hexdigest()

    @property
    def wavelength_bounds(self) -> tuple[float, float]:
        """(low, high) wavelength an optimiser may use, m.

        ``wavelength_range`` if set, else derived from the rays: at least 4 ray spacings (the
        shortest wave the rays resolve, as argued for knifefish8) and at most 4 fin lengths
        (a quarter wave on the fin, near pure oscillation); with fewer than two rays, half to
        twice the default wavelength. ``frequency_range`` (default 0.25-2 Hz, chosen:
        servo-friendly rates around the presets' 0.28-1 Hz) bounds the frequency likewise.
        """
        if self.wavelength_range is not None:
            return self.wavelength_range
        if len(self.ray_positions) < 2:  # never below what the chain can follow (``shortest_wavelength``)
            return (max(self.wavelength / 2, shortest_wavelength(self)[0]), self.wavelength * 2)
        fin = max(self.ray_positions) - min(self.ray_positions)
        return (4 * fin / (len(self.ray_positions) - 1), 4 * fin)

    @property
    def reference(self) -> tuple[float, float, float]:
        """The point (x, y, z, m) the mean moments are taken about: ``reference_point``, else the
        middle of the fin's base line (rays) or the nose (a chain). x along the base or body from
        the first ray or the nose, y lateral, z = x cross y (the rays' rest direction)."""
        if self.reference_point is not None:
            return self.reference_point
        if self.ray_positions:
            return ((min(self.ray_positions) + max(self.ray_positions)) / 2, 0.0, 0.0)
        return (0.0, 0.0, 0.0)

    @property
    def kind(self) -> str:
        """``"parallel"``, ``"serial"`` or ``"hybrid"`` (rays with a chain on one of them)."""
        if self.chain is None:
            return "parallel"
        return "serial" if not self.ray_positions else "hybrid"

    @property
    def file_kind(self) -> str:
        """The robot file's ``kind``: ``"rays"`` (with or without a chain on a ray) or ``"chain"``."""
        return "chain" if self.kind == "serial" else "rays"

    @property
    def body_length(self) -> float:
        """Fin length (first to last ray) of a ray robot, or the chain's head plus links, m."""
        if self.kind == "serial":
            return self.chain.joint_positions[-1]
        return max(self.ray_positions) - min(self.ray_positions) if len(self.ray_positions) > 1 else 0.0

    def rays(self) -> gaits.Rays:
        """The parallel rays as a pytree (m)."""
        import jax.numpy as jnp

        return gaits.Rays(jnp.asarray(self.ray_positions), jnp.asarray(self.ray_lengths))

    @property
    def joint_count(self) -> int:
        """Columns of the robot's joint table: rays, a chain's joints, or both (the manta's ray
        carrying the chain plays its first joint too; ``chain.preset_joint_names``)."""
        if self.chain is None:
            return len(self.ray_positions)
        n = len(self.chain.link_lengths)
        return n if not self.ray_positions else len(self.ray_positions) + n - 1

    def check_bias(self, bias, text: str = "bias", factor: float = 180 / math.pi, unit: str = " deg") -> None:
        """``ValueError`` naming the value unless a concrete bias (rad) holds one value or one per
        joint-table column, each finite and inside its servo's angle limit (the wave comes on top:
        ``chain.check_angle_limits``). ``text``, ``factor``, ``unit`` name it as the edge does."""
        gaits.check_bias(bias, self.joint_count, "rays" if self.kind == "parallel" else "joints",
                         (text, factor, unit))
        b = None if bias is None else gaits.concrete(bias)
        if b is None:
            return
        from diffgait import chain

        limits = chain.preset_joint_limits(self)
        b = np.broadcast_to(np.asarray(b, dtype=float), limits.shape)
        over = np.abs(b) >= limits
        if np.any(over):
            i = int(np.argmax(over))
            name = chain.preset_joint_names(self)[i]
            raise ValueError(f"{text} {b[i] * factor:g}{unit} is beyond the servo limit of {name}, "
                             f"+-{math.degrees(limits[i]):g} deg, before any wave")

    def gait_params(self, *, frequency=None, wavelength=None, m=None, harmonics=None,
                    backward=False, envelope=None, nodal_point=None, bias=None, labels=None) -> gaits.GaitParams:
        """The preset's ray gait with any value overridden (SI units; ``nodal_point`` in m).

        The edge where a gait's numbers are checked, once (``ValueError`` naming the value; traced
        values pass): frequency finite and > 0, a wavelength the robot can play
        (``check_wavelength``), m in ``nonharmonic.M_RANGE``, harmonics from 1 to
        ``gaits.MAX_HARMONICS``, a nodal point on the fin or body, a bias (rad; default the robot
        file's ``bias_deg``) of one value or one per joint within the servo limits
        (``check_bias``). ``labels`` names the values in
        messages, ``{"frequency": (text, factor)}`` (the value shown times factor), as a command's
        options (``--wavelength``, mm) or a file's keys say them.
        """
        import jax.numpy as jnp

        lab = {"frequency": ("frequency =", 1.0, " Hz"), "wavelength": ("wavelength =", 1e3, " mm"),
               "nodal_point": ("nodal point", 1e3, " mm"), "harmonics": ("harmonics =", 1, ""), "m": ("m =", 1, ""),
               "bias": ("bias", 180 / math.pi, " deg")}
        for key, value in (labels or {}).items():
            lab[key] = (value[0], value[1], "") if len(value) == 2 else tuple(value)
        gaits.check_values(frequency=frequency, m=m, harmonics=harmonics, labels=lab)
        if wavelength is not None:
            check_wavelength(self, wavelength, lab["wavelength"][0], factor=lab["wavelength"][1],
                             unit=lab["wavelength"][2])
        if nodal_point is not None:
            xn = gaits.concrete(nodal_point)
            lo, hi = ((min(self.ray_positions), max(self.ray_positions)) if self.ray_positions
                      else (0.0, self.body_length))
            if xn is not None and not (np.all(np.isfinite(xn)) and np.all((lo <= xn) & (xn <= hi))):
                text, k, unit = lab["nodal_point"]
                shown = f"{text} {float(np.ravel(xn)[0]) * k:g}{unit}"
                if self.ray_positions:
                    raise ValueError(f"{shown} is off the fin: it must lie from the first ray ({lo * 1e3:g} mm) to "
                                     f"the last ({hi * 1e3:g} mm)")
                raise ValueError(f"{shown} is off the body (0 to {hi * 1e3:g} mm)")
        bias = self.bias if bias is None else bias
        if bias is not None:
            self.check_bias(bias, *lab["bias"])
        return gaits.GaitParams(
            envelope=self.envelope if envelope is None else envelope,
            wavelength=jnp.asarray(self.wavelength if wavelength is None else wavelength),
            frequency=jnp.asarray(self.frequency if frequency is None else frequency),
            m=None if m is None else jnp.asarray(m),
            harmonics=harmonics,
            backward=backward,
            nodal_point=None if nodal_point is None else jnp.asarray(nodal_point),
            bias=None if bias is None else jnp.asarray(bias),
        )


# ----------------------------------------------------------------------------- the shortest wave


def shortest_wavelength(preset) -> tuple[float, str]:
    """``(wavelength m, why)``: the shortest body wave the robot's joints can represent.

    Parallel rays sample the wave at their base positions, so a wave shorter than two ray spacings
    (the smallest spacing) is sampled below its Nyquist limit: the rays play an aliased, longer
    wave travelling the other way. A serial chain follows the wave with rigid links whose joints
    sit on it (``diffgait.chain``): a link longer than half the wave spans a crest and the
    neighbouring trough, so its two joints sample the wave below the Nyquist limit too and the
    body between them stays straight where the wave has a whole hump; every link must fit in
    half a wave, so the bound is twice the LONGEST link (the shortest would let one long link
    skip a crest unseen). A chain on a ray (the manta) keeps its own wavelength (checked when the
    file is read); the gait's wavelength there is the rays'. One ray and no chain: no bound (0).
    """
    if len(preset.ray_positions) >= 2:
        return 2 * float(np.min(np.diff(preset.ray_positions))), "two ray spacings"
    if preset.chain is not None and not preset.ray_positions:
        return 2 * max(preset.chain.link_lengths), "twice the longest link"
    return 0.0, ""


def _check_wave(wavelength, floor: float, why: str, name: str, what: str, factor: float, unit: str, joints: str):
    """The body of ``check_wavelength``: ``joints`` is "rays" or "links" (what the wave's samples are)."""
    w = gaits.concrete(wavelength)
    if w is None:
        return
    w = np.ravel(np.asarray(w, dtype=float))
    bad = ~np.isfinite(w) | (w <= 0)
    if np.any(bad):
        raise ValueError(f"{what} {float(w[np.argmax(bad)]) * factor:g}{unit} must be a finite number > 0")
    if w.size and float(np.min(w)) < floor:
        low = float(np.min(w))
        effect = ("would play an aliased, longer wave" if joints == "rays" else
                  "cannot follow it (a link longer than half a wave cuts across its crests)")
        raise ValueError(f"{what} {low * factor:g}{unit} is shorter than {why} ({floor * 1e3:g} mm): the {joints} of "
                         f"{name} {effect}; give at least {floor * factor:g}{unit or (' mm' if factor == 1e3 else '')}")


def check_wavelength(preset, wavelength, what: str = "wavelength =", *, factor: float = 1e3, unit: str = " mm") -> None:
    """``ValueError`` unless every concrete ``wavelength`` (m, a number or an array) is finite, > 0
    and at least ``shortest_wavelength(preset)``: the one check of a gait's wavelength, for the
    robot loader, ``Preset.gait_params``, sweeps and schedules. ``what`` names the value in the
    message, shown times ``factor`` with ``unit`` (default: mm). Traced values pass."""
    floor, why = shortest_wavelength(preset)
    joints = "rays" if preset.ray_positions else "links"
    _check_wave(wavelength, floor, why, preset.name, what, factor, unit, joints)


# ----------------------------------------------------------------------------- units at the edge


def _mm(v):
    return v / 1000.0


def _deg(v):
    return math.radians(v)


def _same(v):
    return v


def _mm2(v):
    return v / 1e6


def _poly_from_mm(c):
    """Coefficients of f_e(x) in mm (x in mm), constant first -> SI (x, f_e in m)."""
    return [ck * 1000.0 ** (k - 1) for k, ck in enumerate(c)]


def _number(si: float, to_user, from_user) -> str:
    """The shortest decimal of ``si`` in user units that reads back (``from_user``) to ``si`` exactly."""
    v = to_user(si)
    for text in (f"{v:.12g}", repr(v)):
        if from_user(float(text)) == si:
            return _toml_float(text)
    for _ in range(8):  # a unit conversion can round; step to the neighbour that reads back exactly
        v = np.nextafter(v, np.inf if from_user(v) < si else -np.inf)
        if from_user(float(repr(float(v)))) == si:
            return _toml_float(repr(float(v)))
    return _toml_float(repr(to_user(si)))


def _toml_float(text: str) -> str:
    if text in ("inf", "-inf", "nan"):
        return text
    return text if any(c in text for c in ".eE") else text + ".0"


# ----------------------------------------------------------------------------- the schema

_TOP = {"name": "str", "kind": "str", "description": "str", "mass_kg": "num",
        "rays": "table", "chain": "table", "wave": "table", "servo": "table", "ranges": "table", "hydro": "table",
        "calibration": "table"}
_RAYS = {"positions_mm": "nums", "lengths_mm": "nums", "names": "strs", "limits_deg": "nums"}
_CHAIN = {"head_length_mm": "num", "link_lengths_mm": "nums", "widths_mm": "nums", "heights_mm": "nums",
          "active_length_mm": "num", "names": "strs", "limits_deg": "nums", "mass_kg": "num", "on_ray": "int",
          "wave": "table"}
_WAVE = {"envelope_mm": "nums", "envelope_poly_mm": "nums", "wavelength_mm": "num", "frequency_hz": "num",
         "bias_deg": "numish"}
_CHAIN_WAVE = {"envelope_mm": "nums", "envelope_poly_mm": "nums", "wavelength_mm": "num"}
_SERVO = {"angle_limit_deg": "num", "speed_deg_s": "num", "torque_n_m": "num"}
_RANGES = {"frequency_hz": "pair", "wavelength_mm": "pair"}
MAX_SPEED = 20.0
"""m/s: no swimming robot or fish comes near it (the fastest fish reach about 10 m/s): the bound on
a nominal speed here and on every speed in ``diffgait.hydro``."""
# hydro key -> (Preset field, conversion to SI, bound: "pos" > 0, "nonneg" >= 0, "speed" |v| <= MAX_SPEED or
# "position" |x| <= MAX_LENGTH_MM)
_HYDRO = {
    "water_density_kg_m3": ("water_density", _same, "pos"),
    "drag_coefficient": ("drag_coefficient", _same, "pos"),
    "drag_area_mm2": ("drag_area", _mm2, "pos"),
    "tail_span_mm": ("tail_span", _mm, "pos"),
    "fin_normal_coefficient": ("fin_normal_coefficient", _same, "pos"),
    "fin_tangential_coefficient": ("fin_tangential_coefficient", _same, "nonneg"),
    "nominal_speed_m_s": ("nominal_speed", _same, "speed"),
    # the free-swimming serial body's coefficients (``diffgait.multibody.Fluid``; a chain robot only)
    "multibody_normal_drag": ("multibody_normal_drag", _same, "pos"),
    "multibody_tangential_drag": ("multibody_tangential_drag", _same, "nonneg"),
    "multibody_added_mass": ("multibody_added_mass", _same, "pos"),
    "multibody_edge_flux": ("multibody_edge_flux", _same, "nonneg"),
    # a fin robot's hull swimming free (``diffgait.finbody``; a rays robot only; defaults: ``finbody.hull_defaults``)
    "hull_added_mass_surge_kg": ("hull_added_mass_surge", _same, "nonneg"),
    "hull_added_mass_sway_kg": ("hull_added_mass_sway", _same, "nonneg"),
    "hull_inertia_yaw_kg_m2": ("hull_inertia_yaw", _same, "pos"),
    "hull_added_inertia_yaw_kg_m2": ("hull_added_inertia_yaw", _same, "nonneg"),
    "hull_sway_drag_area_mm2": ("hull_sway_drag_area", _mm2, "nonneg"),
    "hull_yaw_drag_arm_mm": ("hull_yaw_drag_arm", _mm, "nonneg"),
    "hull_keel_span_mm": ("hull_keel_span", _mm, "nonneg"),
    "hull_trailing_edge_mm": ("hull_trailing_edge", _mm, "position"),
    "hull_lateral_centre_mm": ("hull_lateral_centre", _mm, "position"),
}
HYDRO_BOUNDS = {field: bound for field, _, bound in _HYDRO.values()} | {"mass": "pos"}
"""The one rule for each hydrodynamic field of a ``Preset`` (and its mass): the loader and
``hydro.check_hydro`` both apply it. "pos": > 0 (a zero drag, area or normal coefficient leaves the
self-propelled speed undefined or infinite), "nonneg": >= 0, "speed": a speed within ``MAX_SPEED``, "position":
a position along the robot (m) within ``MAX_LENGTH_MM`` either way."""


KEEL_CHORD = 0.5
"""The default keel's chord over its span (a keel half as long as it is deep, at the hull's tail):
its share of the hull's side area and where that area sits (``hull_defaults``), and the plate
``diffgait.mujoco_fin`` builds. The slender-body lift does not depend on it."""


def hull_defaults(preset, drag_area=None) -> dict:
    """A fin robot's default hull coefficients (``diffgait.finbody``, module doc "Hull"), by ``Preset``
    field, SI. The hull: a prolate spheroid as long as the fin (at least as long as wide), centred
    at the reference point, whose circular section has the drag area, diameter ``d = sqrt(4 S /
    pi)``, with a keel at its aft end. Lamb's added masses (``diffgait.spheroid``), a solid
    spheroid's yaw inertia of the robot's mass, the yaw drag's lever ``(L^3 / (15 pi))^(1/3)``
    (strip theory on the ellipse's depth); the keel ``d`` deep (``hull_keel_span``), its trailing
    edge at the hull's aft end (``hull_trailing_edge``), ``KEEL_CHORD d`` long; the side area
    ``pi L d / 4`` of the spheroid plus the keel's, and the centre of that area
    (``hull_lateral_centre``). Positions are along the base as the rays' (from the first ray
    toward the tail). A keel span or trailing edge the file gives is used in the others' defaults.
    Plain floats at the robot's drag area; ``drag_area`` (m^2, possibly traced: a calibration's
    fitted area) in its place gives the same formulas at that area, traced where it is."""
    from diffgait import spheroid

    area = float(preset.drag_area) if drag_area is None else drag_area
    fin = float(preset.body_length)
    if isinstance(area, (int, float)):
        d = math.sqrt(4 * float(area) / math.pi)
        length = max(fin, d)
    else:  # an array or a tracer
        import jax.numpy as jnp

        d = jnp.sqrt(4 * area / math.pi)
        length = jnp.maximum(fin, d)
    surge, sway, added_inertia = spheroid.added_mass(length / 2, d / 2, float(preset.water_density))
    centre = float(preset.reference[0])
    span = d if preset.hull_keel_span is None else preset.hull_keel_span
    trailing = centre + length / 2 if preset.hull_trailing_edge is None else preset.hull_trailing_edge
    chord = KEEL_CHORD * span
    side, keel = math.pi * length * d / 4, span * chord
    out = {"hull_added_mass_surge": surge, "hull_added_mass_sway": sway,
           "hull_inertia_yaw": float(preset.mass) * (length**2 + d**2) / 20,
           "hull_added_inertia_yaw": added_inertia, "hull_sway_drag_area": side + keel,
           "hull_yaw_drag_arm": length / (15 * math.pi) ** (1 / 3),
           "hull_keel_span": span, "hull_trailing_edge": trailing,
           "hull_lateral_centre": (side * centre + keel * (trailing - chord / 2)) / (side + keel)}
    return {k: float(v) for k, v in out.items()} if isinstance(area, (int, float)) else out


_TYPES = {"str": "a string", "num": "a number", "numish": "a number or a list of numbers", "int": "a whole number", "nums": "a list of numbers",
          "strs": "a list of strings", "pair": "a list of two numbers [low, high]", "table": "a table"}
_UNIT_SUFFIXES = ("_mm", "_m", "_cm", "_deg", "_rad", "_hz", "_rad_s", "_deg_s", "_n_m", "_kg", "_g", "_mm2", "_m2",
                  "_kg_m3", "_m_s")


class _Reader:
    """Type-checked access to one table of a robot file; errors name the file and the key."""

    def __init__(self, where: str, table: dict, schema: dict, section: str = ""):
        self.where, self.table, self.schema, self.section = where, table, schema, section
        for key in table:
            if key not in schema:
                raise ValueError(f"{where}: {self._name(key)} is not a known key; {self._hint(key)}")
            self._check_type(key, table[key])

    def _name(self, key):
        return f"[{self.section}] {key}" if self.section else key

    def _hint(self, key):
        known = ", ".join(self.schema)
        for suffix in sorted(_UNIT_SUFFIXES, key=len, reverse=True):
            if key.endswith(suffix):
                stem = key[: -len(suffix)]
                same = [k for k in self.schema if k.startswith(stem + "_")]
                if same:
                    return f"write it as {same[0]} (lengths in mm, angles in degrees, as everywhere in a robot file)"
        return f"known keys{' in [' + self.section + ']' if self.section else ''}: {known}"

    def _check_type(self, key, value):
        kind = self.schema[key]
        isnum = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)  # noqa: E731
        ok = {
            "str": isinstance(value, str),
            "num": isnum(value),
            "int": isinstance(value, int) and not isinstance(value, bool),
            "nums": isinstance(value, list) and all(isnum(v) for v in value),
            "numish": isnum(value) or (isinstance(value, list) and all(isnum(v) for v in value)),
            "strs": isinstance(value, list) and all(isinstance(v, str) for v in value),
            "pair": isinstance(value, list) and len(value) == 2 and all(isnum(v) for v in value),
            "table": isinstance(value, dict),
        }[kind]
        if not ok:
            raise ValueError(f"{self.where}: {self._name(key)} must be {_TYPES[kind]}, got {_show(value)}")
        many = isinstance(value, list)
        if kind in ("num", "nums", "numish", "pair", "int"):
            for i, v in enumerate(value if many else [value]):
                at = f"{self._name(key)}[{i}]" if many else self._name(key)
                if isinstance(v, int) and abs(v) >= 2**53:  # also keeps a 400-digit integer out of float()
                    raise ValueError(f"{self.where}: {at} is a {len(str(abs(v)))}-digit whole number; numbers in a "
                                     f"robot file must be below 2^53 (about {2.0**53:.4g})")
                if not math.isfinite(v):
                    raise ValueError(f"{self.where}: {self._name(key)} = {_show(value)} must hold finite numbers")
        if kind in ("str", "strs"):
            for i, v in enumerate(value if many else [value]):
                bad = [c for c in v if unicodedata.category(c) == "Cc"]
                if bad:
                    at = f"{self._name(key)}[{i}]" if many else self._name(key)
                    raise ValueError(f"{self.where}: {at} = {_show(v)} holds the control character {bad[0]!r}; "
                                     "names and descriptions are one line of printable text")

    def get(self, key, default=None):
        return self.table.get(key, default)

    def need(self, key):
        if key not in self.table:
            raise ValueError(f"{self.where}: {self._name(key)} is missing ({_TYPES[self.schema[key]]} is required)")
        return self.table[key]

    def positive(self, key, value, *, allow_zero=False):
        """Check one number or a list of numbers > 0 (or >= 0)."""
        values = value if isinstance(value, list) else [value]
        for i, v in enumerate(values):
            if v < 0 or (v == 0 and not allow_zero):
                at = f"[{i}]" if isinstance(value, list) else ""
                need = ">= 0" if allow_zero else "> 0"
                raise ValueError(f"{self.where}: {self._name(key)}{at} = {v:g} must be {need}")
        return value

    def size(self, key, value, *, zero_ok=False, low=MIN_PART_MM):
        """Check lengths in mm (one or a list): > 0 (or 0 where ``zero_ok``), then each from ``low``
        (``MIN_PART_MM``: what the models hold) to ``MAX_LENGTH_MM``."""
        self.positive(key, value, allow_zero=zero_ok)
        values = value if isinstance(value, list) else [value]
        for i, v in enumerate(values):
            if zero_ok and v == 0:
                continue
            at = f"[{i}]" if isinstance(value, list) else ""
            if v < low:
                raise ValueError(f"{self.where}: {self._name(key)}{at} = {v:g} mm is below {low:g} mm"
                                 + (" (or 0)" if zero_ok else "") + ", smaller than the models hold (in water a part "
                                 "under 1 mm swims in viscous flow; every model here is inertial)")
            if v > MAX_LENGTH_MM:
                raise ValueError(f"{self.where}: {self._name(key)}{at} = {v:g} mm is beyond any swimming robot; "
                                 f"give at most {MAX_LENGTH_MM:g} mm")
        return value


def _show(value) -> str:
    """A value for a message: its type and a short repr (control characters escaped, at most 60)."""
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) < 60 else text[:57] + '...'}"


def _envelope(r: _Reader, knots: tuple[float, ...], what: str):
    """The envelope of a [wave] table: ``envelope_mm`` at ``knots`` (m) or ``envelope_poly_mm``."""
    has_points, has_poly = "envelope_mm" in r.table, "envelope_poly_mm" in r.table
    if has_points == has_poly:
        raise ValueError(f"{r.where}: [{r.section}] needs exactly one of envelope_mm ({what}) or envelope_poly_mm "
                         "(polynomial coefficients in mm, constant first)")
    if has_poly:
        c = r.table["envelope_poly_mm"]
        if not c:
            raise ValueError(f"{r.where}: [{r.section}] envelope_poly_mm is empty; give at least the constant term")
        if len(c) > MAX_POLY_TERMS:
            raise ValueError(f"{r.where}: [{r.section}] envelope_poly_mm has {len(c)} coefficients; at most "
                             f"{MAX_POLY_TERMS} (degree {MAX_POLY_TERMS - 1}) are allowed: for a wilder envelope give "
                             "envelope_mm at each ray or joint")
        si = np.asarray(_poly_from_mm(c), dtype=np.float64)
        if not np.all(np.isfinite(si)):
            k = int(np.argmax(~np.isfinite(si)))
            raise ValueError(f"{r.where}: [{r.section}] envelope_poly_mm[{k}] = {c[k]:g} is too large: in SI it is "
                             "not a finite number")
        return waves.PolynomialEnvelope(si)
    values = r.table["envelope_mm"]
    if len(values) != len(knots):
        raise ValueError(f"{r.where}: [{r.section}] envelope_mm has {len(values)} value(s); {what} needs {len(knots)}")
    si = np.asarray([_mm(v) for v in values], dtype=np.float64)
    if len(knots) == 1:
        return waves.PolynomialEnvelope(si)
    return waves.ControlPointEnvelope(si, tuple(knots))


def _limits(r: _Reader, n: int, default: float, what: str) -> tuple[float, ...]:
    lim = r.get("limits_deg")
    if lim is None:
        return (default,) * n
    if len(lim) != n:
        raise ValueError(f"{r.where}: [{r.section}] limits_deg has {len(lim)} value(s); the {what} need {n}")
    for i, v in enumerate(lim):
        if not 0 < v <= 180:
            raise ValueError(f"{r.where}: [{r.section}] limits_deg[{i}] = {v:g} must lie in (0, 180] degrees")
    return tuple(_deg(v) for v in lim)


def _names(r: _Reader, n: int, prefix: str, what: str) -> tuple[str, ...]:
    names = r.get("names")
    if names is None:
        return tuple(f"{prefix}{i + 1}" for i in range(n))
    if len(names) != n:
        raise ValueError(f"{r.where}: [{r.section}] names has {len(names)} name(s); the {what} need {n}")
    if len(set(names)) != n or not all(names):
        raise ValueError(f"{r.where}: [{r.section}] names {names} must be {n} distinct, non-empty names")
    return tuple(names)


def _check_reach(where, positions, lengths, envelope, names):
    fe = np.abs(waves.envelope_numpy(envelope, positions))
    for i, (a, r) in enumerate(zip(fe, lengths)):
        if not a < r:
            raise ValueError(f"{where}: the envelope reaches {a * 1e3:.6g} mm at {names[i]} (x = {positions[i] * 1e3:g} mm), "
                             f"which is {r * 1e3:g} mm long: a ray cannot reach past its own length (eq 2 needs "
                             "|f_e| < ray length)")


def _check_range(where, key, pair, conv):
    lo, hi = (conv(v) for v in pair)
    if not 0 < lo < hi:
        raise ValueError(f"{where}: [ranges] {key} = {pair} must be [low, high] with 0 < low < high")
    return (lo, hi)


def loads(text: str, where: str = "robot file", *, source: str | None = None) -> Preset:
    """The robot described by TOML ``text`` (module doc); ``ValueError`` naming any bad key."""
    text = text.removeprefix("\ufeff")  # a byte-order mark (Windows editors) is not TOML
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{where}: not valid TOML: {e}") from None
    top = _Reader(where, doc, _TOP)
    name = top.need("name")
    if not name.strip():
        raise ValueError(f"{where}: name must not be empty")
    kind = top.need("kind")
    if kind not in KINDS:
        raise ValueError(f"{where}: kind = {kind!r} is not one of {', '.join(repr(k) for k in KINDS)}")
    wave = _Reader(where, top.need("wave"), _WAVE, "wave")
    servo = _Reader(where, top.get("servo", {}), _SERVO, "servo")
    angle_limit = _deg(servo.get("angle_limit_deg", 60.0))
    if not 0 < angle_limit <= math.pi:
        raise ValueError(f"{where}: [servo] angle_limit_deg = {servo.get('angle_limit_deg'):g} must lie in (0, 180]")
    speed = _deg(servo.positive("speed_deg_s", servo.get("speed_deg_s", 300.0)))
    torque = servo.get("torque_n_m")
    if torque is not None:
        torque = float(servo.positive("torque_n_m", torque))
    frequency = float(wave.positive("frequency_hz", wave.need("frequency_hz")))
    wavelength = _mm(wave.positive("wavelength_mm", wave.need("wavelength_mm")))
    mass = top.get("mass_kg")
    fields = {}

    chain_doc = top.get("chain")
    if kind == "rays":
        if "rays" not in doc:
            raise ValueError(f"{where}: kind = \"rays\" needs a [rays] table (positions_mm, lengths_mm)")
        rays = _Reader(where, doc["rays"], _RAYS, "rays")
        pos_mm, len_mm = rays.need("positions_mm"), rays.need("lengths_mm")
        n = len(pos_mm)
        if n < 1:
            raise ValueError(f"{where}: [rays] positions_mm is empty; a fin needs at least one ray")
        if len(len_mm) != n:
            raise ValueError(f"{where}: [rays] lengths_mm has {len(len_mm)} value(s) for {n} ray position(s); "
                             "give one length per ray")
        for i in range(1, n):
            if not pos_mm[i] > pos_mm[i - 1]:
                raise ValueError(f"{where}: [rays] positions_mm[{i}] = {pos_mm[i]:g} mm is not beyond positions_mm[{i - 1}] "
                                 f"= {pos_mm[i - 1]:g} mm; rays must be in order along the base, none overlapping")
            if pos_mm[i] - pos_mm[i - 1] < MIN_PART_MM:
                raise ValueError(f"{where}: [rays] positions_mm[{i}] = {pos_mm[i]:g} mm is {pos_mm[i] - pos_mm[i - 1]:.4g} mm "
                                 f"from positions_mm[{i - 1}]; rays must be at least {MIN_PART_MM:g} mm apart")
        for i, v in enumerate(pos_mm):
            if abs(v) > MAX_LENGTH_MM:
                raise ValueError(f"{where}: [rays] positions_mm[{i}] = {v:g} mm is beyond any swimming robot; "
                                 f"give positions within +-{MAX_LENGTH_MM:g} mm")
        rays.size("lengths_mm", len_mm)
        positions = tuple(_mm(v) for v in pos_mm)
        lengths = tuple(_mm(v) for v in len_mm)
        names = _names(rays, n, "ray", "rays")
        envelope = _envelope(wave, positions, f"one value at each of the {n} rays")
        _check_reach(where, positions, lengths, envelope, names)
        fields.update(ray_positions=positions, ray_lengths=lengths, ray_names=names,
                      ray_limits=_limits(rays, n, angle_limit, "rays"))
        if chain_doc is not None:
            chain, on_ray, mass = _chain(where, chain_doc, angle_limit, mass, hybrid=True, rays=names)
            fields.update(chain=chain, chain_on_ray=on_ray)
    else:
        if "rays" in doc:
            raise ValueError(f"{where}: kind = \"chain\" takes no [rays] table (a chain on a ray is kind = \"rays\" "
                             "with [chain] on_ray)")
        if chain_doc is None:
            raise ValueError(f"{where}: kind = \"chain\" needs a [chain] table (head_length_mm, link_lengths_mm)")
        chain, _, mass = _chain(where, chain_doc, angle_limit, mass, hybrid=False, wave=wave,
                                wavelength=wavelength)
        envelope = chain.envelope
        fields.update(ray_positions=(), ray_lengths=(), ray_names=(), ray_limits=(), chain=chain)
    if mass is not None:
        top.positive("mass_kg", mass)
    ranges = _Reader(where, top.get("ranges", {}), _RANGES, "ranges")
    if "frequency_hz" in ranges.table:
        fields["frequency_range"] = _check_range(where, "frequency_hz", ranges.table["frequency_hz"], float)
    if "wavelength_mm" in ranges.table:
        fields["wavelength_range"] = _check_range(where, "wavelength_mm", ranges.table["wavelength_mm"], _mm)
    if kind == "chain" and chain.widths is not None and chain.heights is not None:
        # a serial body's own numbers, unless [hydro] says otherwise: Lighthill's span is the
        # tail's depth, the drag area the largest elliptic cross-section
        fields["tail_span"] = chain.heights[-1]
        fields["drag_area"] = math.pi / 4 * max(chain.widths) * max(chain.heights)
    hydro = _Reader(where, top.get("hydro", {}), {**dict.fromkeys(_HYDRO, "num"), "reference_point_mm": "nums"},
                    "hydro")
    ref = hydro.table.get("reference_point_mm")
    if ref is not None:
        if len(ref) != 3 or any(abs(v) > MAX_LENGTH_MM for v in ref):
            raise ValueError(f"{where}: [hydro] reference_point_mm = {_show(ref)} must be three numbers [x, y, z] in mm, "
                             f"each within +-{MAX_LENGTH_MM:g} mm")
        fields["reference_point"] = tuple(_mm(v) for v in ref)
    for key, value in hydro.table.items():
        if key == "reference_point_mm":
            continue
        field, conv, bound = _HYDRO[key]
        if key.startswith("multibody_") and kind != "chain":
            raise ValueError(f"{where}: [hydro] {key} is a coefficient of a serial body's free-swimming model; "
                             "this robot is kind = \"rays\"")
        if key.startswith("hull_") and kind == "chain":
            raise ValueError(f"{where}: [hydro] {key} is a coefficient of a fin robot's hull (diffgait.finbody); "
                             "this robot is kind = \"chain\"")
        if bound == "speed":
            if abs(value) > MAX_SPEED:
                raise ValueError(f"{where}: [hydro] {key} = {value:g} is beyond any swimming robot; give at most "
                                 f"{MAX_SPEED:g} m/s either way")
        elif bound == "position":
            if abs(value) > MAX_LENGTH_MM:
                raise ValueError(f"{where}: [hydro] {key} = {value:g} is beyond any robot; give a position within "
                                 f"{MAX_LENGTH_MM:g} mm either way")
        elif key == "tail_span_mm":
            hydro.size(key, value)
        else:
            hydro.positive(key, value, allow_zero=bound == "nonneg")
        _bounds.check_hydro(key, value, f"{where}: [hydro] {key}")  # each coefficient's largest (docs/limits.md)
        fields[field] = float(conv(value))
    preset = Preset(name=name, description=top.get("description", ""), frequency=frequency, wavelength=wavelength,
                    envelope=envelope, speed_limit=speed, torque_limit=torque, angle_limit=angle_limit,
                    mass=float(mass) if mass is not None else _DEFAULT_MASS,
                    source=source if source is not None else where, **fields)
    check_wavelength(preset, wavelength, f"{where}: [wave] wavelength_mm =", unit="")
    if "bias_deg" in wave.table:
        given = wave.table["bias_deg"]
        bias = tuple(_deg(v) for v in (given if isinstance(given, list) else [given]))
        preset.check_bias(bias if isinstance(given, list) else bias[0], f"{where}: [wave] bias_deg =", 180 / math.pi, "")
        preset = dataclasses.replace(preset, bias=bias if isinstance(given, list) else bias[0])
    if "calibration" in doc:
        from diffgait import trials

        def hydro_value(key):
            field, conv, _ = _HYDRO[key]
            return {_same: _same, _mm: lambda v: v * 1e3, _mm2: lambda v: v * 1e6}[conv](getattr(preset, field))

        preset = dataclasses.replace(preset, calibration=trials.read_calibration(where, doc["calibration"], hydro_value))
    if preset.wavelength_range is not None:
        check_wavelength(preset, preset.wavelength_range[0], f"{where}: [ranges] wavelength_mm low end", unit="")
    return preset


def _chain(where, table, angle_limit, mass, *, hybrid, rays=(), wave=None, wavelength=None):
    """(ChainSpec, on_ray index or None, mass) of a [chain] table."""
    c = _Reader(where, table, _CHAIN, "chain")
    if c.get("mass_kg") is not None:
        if mass is not None:
            raise ValueError(f"{where}: mass_kg is given twice (top level and [chain]); give it once")
        mass = c.get("mass_kg")
    links_mm = c.need("link_lengths_mm")
    if not links_mm:
        raise ValueError(f"{where}: [chain] link_lengths_mm is empty; a chain needs at least one link")
    c.size("link_lengths_mm", links_mm)
    head_mm = c.size("head_length_mm", c.get("head_length_mm", 0.0), zero_ok=True)
    n = len(links_mm)
    segments = n + (1 if head_mm > 0 else 0)
    dims = {}
    for key in ("widths_mm", "heights_mm"):
        v = c.get(key)
        if v is not None:
            if len(v) != segments:
                what = f"the head and each of the {n} links" if head_mm > 0 else f"each of the {n} links (no head)"
                raise ValueError(f"{where}: [chain] {key} has {len(v)} value(s); {what} need {segments}")
            c.size(key, v)
            dims[key.replace("_mm", "")] = tuple(_mm(x) for x in v)
    total_mm = head_mm + sum(links_mm)
    active_mm = c.get("active_length_mm", total_mm)
    c.size("active_length_mm", active_mm)
    head, links = _mm(head_mm), tuple(_mm(v) for v in links_mm)
    knots = [head]
    for r in links:
        knots.append(knots[-1] + r)
    names = _names(c, n, "joint", "joints")
    limits = _limits(c, n, angle_limit, "joints")
    on_ray = None
    if hybrid:
        k = c.need("on_ray")
        if not 1 <= k <= len(rays):
            raise ValueError(f"{where}: [chain] on_ray = {k} must name a ray, 1 to {len(rays)}")
        on_ray = k - 1
        if "wave" not in table:
            raise ValueError(f"{where}: [chain] on a ray needs its own [chain.wave] (envelope_poly_mm or envelope_mm, "
                             "wavelength_mm)")
        w = _Reader(where, table["wave"], _CHAIN_WAVE, "chain.wave")
        envelope = _envelope(w, tuple(knots), f"one value at each of the {n} joints and at the tip")
        wavelength = _mm(w.positive("wavelength_mm", w.need("wavelength_mm")))
        _check_wave(wavelength, 2 * max(links), "twice the longest link", "the chain", f"{where}: [chain.wave] "
                    "wavelength_mm =", 1e3, "", "links")
    else:
        if "on_ray" in table:
            raise ValueError(f"{where}: [chain] on_ray is for a chain on a ray (kind = \"rays\"); this robot is "
                             "kind = \"chain\"")
        if "wave" in table:
            raise ValueError(f"{where}: [chain.wave] is for a chain on a ray; a chain robot's wave is [wave]")
        envelope = _envelope(wave, tuple(knots), f"one value at each of the {n} joints and at the tail tip")
    fe = np.abs(waves.envelope_numpy(envelope, knots))
    for i, (x, a) in enumerate(zip(knots, fe)):
        if not a < active_mm / 1000.0:
            raise ValueError(f"{where}: the envelope reaches {a * 1e3:.6g} mm at x = {x * 1e3:g} mm, more than the "
                             f"body's {active_mm:g} mm: no chain can follow that wave")
    spec = ChainSpec(link_lengths=links, active_length=_mm(active_mm), envelope=envelope, wavelength=wavelength,
                     joint_names=names, joint_limits=limits, head_length=head,
                     widths=dims.get("widths"), heights=dims.get("heights"))
    return spec, on_ray, mass


def _read_capped(p: Path, what: str) -> str:
    """The UTF-8 text of the regular file ``p``, at most ``MAX_FILE_BYTES``; ``ValueError`` otherwise
    (``_io.read_input``: a named pipe, ``/dev/zero`` or a folder is one line, not a hang)."""
    from diffgait import _io

    return _io.read_input_text(p, what, limit=MAX_FILE_BYTES, kind="robot file (.toml)")


def load(path) -> Preset:
    """Read a robot file (module doc): a regular UTF-8 file of at most ``MAX_FILE_BYTES`` (a leading
    byte-order mark, as some editors write, is dropped)."""
    p = Path(path)
    if not str(path).strip():
        raise ValueError("robot file: the file name is empty; give a robot file (.toml)")
    text = _read_capped(p, "robot file")
    return loads(text, f"robot file {p}", source=str(p))


# ----------------------------------------------------------------------------- writing


def _list(values, to_user, from_user) -> str:
    return "[" + ", ".join(_number(float(v), to_user, from_user) for v in values) + "]"


_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def _str(s: str) -> str:
    """``s`` as a TOML basic string: quote, backslash and every control character escaped (TOML 1.0)."""
    return '"' + "".join(_ESCAPES.get(c) or (f"\\u{ord(c):04X}" if ord(c) < 0x20 or ord(c) == 0x7F else c)
                         for c in s) + '"'


def _strs(values) -> str:
    return "[" + ", ".join(_str(v) for v in values) + "]"


def _envelope_lines(envelope, knots) -> list[str]:
    if isinstance(envelope, waves.PolynomialEnvelope):
        c = np.ravel(np.asarray(envelope.coeffs, dtype=float))
        parts = [_number(float(ck), lambda v, k=k: v / 1000.0 ** (k - 1), lambda v, k=k: v * 1000.0 ** (k - 1))
                 for k, ck in enumerate(c)]
        if len(c) == 1 and len(knots) == 1:
            return [f"envelope_mm = [{parts[0]}]                # at the ray, mm"]
        return [f"envelope_poly_mm = [{', '.join(parts)}]   # f_e(x) = sum c_k x^k, x and f_e in mm, constant first"]
    if isinstance(envelope, waves.ControlPointEnvelope):
        if tuple(envelope.knots) != tuple(float(k) for k in knots):
            raise ValueError(f"a control-point envelope on knots {envelope.knots} m cannot be written as envelope_mm "
                             f"at this robot's {len(knots)} joints or rays")
        return [f"envelope_mm = {_list(np.ravel(envelope.values), lambda v: v * 1000.0, _mm)}"
                "   # at each ray (a chain: each joint and the tail tip), mm"]
    raise ValueError(f"an envelope of type {type(envelope).__name__} cannot be written to a robot file "
                     "(polynomial or control points only)")


def dump(preset: Preset) -> str:
    """The robot as a complete TOML robot file: every key, defaults filled in, units in the names."""
    mm = (lambda v: v * 1000.0, _mm)
    deg = (math.degrees, _deg)
    same = (_same, _same)
    out = [f"# diffgait robot file: {_str(preset.name)[1:-1]}", "# lengths in mm, angles in degrees, frequencies in Hz",
           f"name = {_str(preset.name)}", f"kind = {_str(preset.file_kind)}"]
    if preset.description:
        out.append(f"description = {_str(preset.description)}")
    out.append(f"mass_kg = {_number(preset.mass, *same)}                 # whole robot")
    if preset.ray_positions:
        out += ["", "[rays]                            # parallel fin rays on one base line",
                f"positions_mm = {_list(preset.ray_positions, *mm)}",
                f"lengths_mm = {_list(preset.ray_lengths, *mm)}",
                f"names = {_strs(preset.ray_names)}",
                f"limits_deg = {_list(preset.ray_limits, *deg)}"]
    ch = preset.chain
    if ch is not None:
        out += ["", "[chain]                           # a serial chain, head first" if preset.kind == "serial"
                else "[chain]                           # a serial chain on one ray"]
        if preset.kind == "hybrid":
            out.append(f"on_ray = {preset.chain_on_ray + 1}                        # 1-based")
        out += [f"head_length_mm = {_number(ch.head_length, *mm)}",
                f"link_lengths_mm = {_list(ch.link_lengths, *mm)}",
                f"active_length_mm = {_number(ch.active_length, *mm)}     # the length the wave spans"]
        if ch.widths is not None:
            out.append(f"widths_mm = {_list(ch.widths, *mm)}    # lateral width" +
                       (": head, then each link" if ch.head_length > 0 else ": each link"))
        if ch.heights is not None:
            out.append(f"heights_mm = {_list(ch.heights, *mm)}   # dorso-ventral depth")
        out += [f"names = {_strs(ch.joint_names)}", f"limits_deg = {_list(ch.joint_limits, *deg)}"]
        if preset.kind == "hybrid":
            out += ["", "[chain.wave]                      # the chain's own wave (frequency and waveform: the fin's)"]
            out += _envelope_lines(ch.envelope, ch.joint_positions)
            out.append(f"wavelength_mm = {_number(ch.wavelength, *mm)}")
    knots = preset.ray_positions if preset.kind != "serial" else ch.joint_positions
    out += ["", "[wave]                            # the default gait"]
    out += _envelope_lines(preset.envelope, knots)
    out += [f"wavelength_mm = {_number(preset.wavelength, *mm)}",
            f"frequency_hz = {_number(preset.frequency, *same)}"]
    if preset.bias is not None:
        out.append("bias_deg = " + (_list(preset.bias, *deg) if isinstance(preset.bias, tuple)
                                    else _number(preset.bias, *deg)) + "   # the joints' constant offset")
    out += ["", "[servo]", f"angle_limit_deg = {_number(preset.angle_limit, *deg)}",
            f"speed_deg_s = {_number(preset.speed_limit, *deg)}"]
    if preset.torque_limit is not None:
        out.append(f"torque_n_m = {_number(preset.torque_limit, *same)}          # stall torque")
    out += ["", "[ranges]                          # bounds for the optimiser and sweeps",
            f"frequency_hz = {_list(preset.frequency_range, *same)}"]
    if preset.wavelength_range is not None:
        out.append(f"wavelength_mm = {_list(preset.wavelength_range, *mm)}")
    out += ["", "[hydro]                           # surrogate coefficients (diffgait.hydro)"]
    for key, (field, conv, _) in _HYDRO.items():
        if key.startswith("multibody_") and preset.kind != "serial":
            continue
        if key.startswith("hull_") and preset.kind == "serial":
            continue
        value = getattr(preset, field)
        if value is None:  # a fin robot's hull: its ellipsoid's default, written out
            value = hull_defaults(preset)[field]
        inverse = {_same: _same, _mm: mm[0], _mm2: lambda v: v * 1e6}[conv]
        out.append(f"{key} = {_number(value, inverse, conv)}")
    if preset.reference_point is not None:
        out.append(f"reference_point_mm = {_list(preset.reference_point, *mm)}   # moments about this point: x, y, z")
    if preset.calibration is not None:
        from diffgait import trials

        out += trials.calibration_lines(preset.calibration, lambda v: _number(float(v), *same), _strs)
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------------------- the built-in presets


def _preset_folder() -> Path:
    return Path(str(resources.files("diffgait").joinpath("presets")))


def preset_path(name: str) -> Path:
    """The TOML file of a built-in preset."""
    get_preset(name)
    return _preset_folder() / f"{name}.toml"


def _build() -> dict[str, Preset]:
    """Read every ``presets/*.toml``. Building them makes no JAX array, so importing diffgait neither
    fixes the precision before the CLI turns float64 on nor initialises the backend before
    ``jax.distributed.initialize``."""
    out = {}
    for p in sorted(_preset_folder().glob("*.toml")):
        preset = loads(p.read_text(encoding="utf-8"), f"built-in preset {p.name}", source="built-in")
        if preset.name != p.stem:
            raise ValueError(f"built-in preset {p.name} is named {preset.name!r}; the file must be {preset.name}.toml")
        out[preset.name] = preset
    order = ("knifefish8", "manta", "paper-serial")
    return {k: out[k] for k in sorted(out, key=lambda k: (order.index(k) if k in order else len(order), k))}


PRESETS: dict[str, Preset] = _build()


def preset_names() -> tuple[str, ...]:
    """Names of the built-in presets."""
    return tuple(PRESETS)


def get_preset(name: str) -> Preset:
    """The preset called ``name``; ``ValueError`` listing the known names otherwise."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; known presets: {', '.join(PRESETS)} "
                         "(or a robot file: --robot FILE.toml)") from None


def resolve(preset: str | Preset | None = None, robot=None, *, default: str | None = "knifefish8") -> Preset:
    """The robot of a ``--preset NAME`` or a ``--robot FILE`` (at most one), else the ``default`` preset.

    ``preset`` may also be a ``Preset`` (returned as is) or the path of a robot file
    (anything ending in ``.toml``).
    """
    if isinstance(preset, Preset):
        return preset
    if preset is not None and robot is not None:
        raise ValueError(f"give a preset ({preset!r}) or a robot file ({robot}), not both")
    if robot is not None:
        if not str(robot).strip():
            raise ValueError("--robot needs a file name (a robot file, .toml)")
        return load(robot)
    if preset is not None:
        if str(preset).lower().endswith(".toml"):
            return load(preset)
        return get_preset(preset)
    if default is None:
        raise ValueError(f"no robot given: --preset NAME ({', '.join(PRESETS)}) or --robot FILE.toml")
    return get_preset(default)


load_robot, dump_robot, resolve_robot = load, dump, resolve  # the names diffgait re-exports
