"""What the commands share: the robot and gait options, their validation, JSON and file output.

Degrees, mm and Hz at this edge; SI inside. Nothing here imports JAX at module level, so
building the parser is fast and the CLI can turn on float64 before any array exists.
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import sys
from pathlib import Path

from diffgait._io import finite_json  # re-exported for the commands (no JAX)

__all__ = ["UsageError", "Parser", "add_robot_options", "add_gait_options", "robot_of", "gait_setup", "gait_table",
           "params_json", "emit", "check_writable", "finite_json"]


class UsageError(ValueError):
    """A user error to be shown in one line with exit status 2."""


class Parser(argparse.ArgumentParser):
    """The CLI's argument parser (its subcommands' too): an error is one line, ``diffgait: error:
    CMD: ...; see 'diffgait CMD --help'``, exit 2, instead of argparse's usage block; and an
    option's value may start with a minus sign (``--bias-deg -5,0,0,0``, ``--seconds -1e3``: read
    as the value, refused or taken by the option's own check), not only a plain negative number."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        import re

        self._negative_number_matcher = re.compile(r"^-\.?\d[\d.eE+\-,]*$")  # argparse's own test, widened

    def parse_known_args(self, args=None, namespace=None):
        self.argv_seen = list(sys.argv[1:] if args is None else args)  # an error names the command given
        return super().parse_known_args(args, namespace)

    def error(self, message):
        cmd = self.prog.removeprefix("diffgait").strip()
        seen = getattr(self, "argv_seen", [])
        if not cmd and seen and not seen[0].startswith("-") and "invalid choice" not in message:
            cmd = seen[0]  # the root parser's "unrecognized arguments" of a command
        self.exit(2, f"diffgait: error: {cmd + ': ' if cmd else ''}{printable(message)}; see "
                     f"'diffgait{' ' + cmd if cmd else ''} --help'\n")


def add_robot_options(p: argparse.ArgumentParser, *, required: bool = True, default: str | None = None,
                      what: str = "robot") -> None:
    """``--preset NAME`` or ``--robot FILE.toml`` (one of them; ``default`` preset if neither)."""
    from diffgait.robots import PRESETS  # the preset names only: no JAX

    g = p.add_argument_group(what)
    x = g.add_mutually_exclusive_group(required=required and default is None)
    x.add_argument("--preset", default=None, metavar="NAME",
                   help=f"built-in robot: {', '.join(PRESETS)}" + (f" (default {default})" if default else ""))
    x.add_argument("--robot", default=None, metavar="FILE.toml",
                   help="your robot's file (README: Your robot; 'diffgait robot show NAME' prints a template)")
    p.set_defaults(default_preset=default)


def add_gait_options(p: argparse.ArgumentParser, *, robot: bool = True) -> None:
    """The gait options shared by ``gait``, ``export``, ``evaluate`` (and the robot options)."""
    if robot:
        add_robot_options(p)
    g = p.add_argument_group("gait")
    g.add_argument("--m", type=float, default=None,
                   help="non-harmonic shape parameter m in [0.5, 2] (eq 5); omit for the harmonic gait of eq 4")
    g.add_argument("--harmonics", type=int, default=None,
                   help="terms of the non-harmonic series (eq 11); default 3 when --m is given (implies m = 1 if alone)")
    g.add_argument("--frequency", type=float, default=None, metavar="HZ", help="oscillation frequency, Hz")
    g.add_argument("--wavelength", type=float, default=None, metavar="MM", help="body wavelength, mm")
    g.add_argument("--backward", action="store_true", help="swim backward (the wave travels toward the head)")
    g.add_argument("--nodal-point-mm", type=float, default=None, metavar="X",
                   help="counter-propagating waves from both ends meeting at X mm from the first ray (hover, "
                        "reversal; Sefati et al. 2013); with --backward they run outward from X")
    g.add_argument("--envelope-scale", type=float, default=None, metavar="S",
                   help="multiply the robot file's envelope by S (0 < S <= 10; a trials file's envelope_scale)")
    g.add_argument("--bias-deg", default=None, metavar="DEG",
                   help="a constant offset of every joint angle (a chain) or ray angle (a fin), deg: one value or a "
                        "comma list, one per joint; the turning control of a rudder (docs/turning.md). With the "
                        "wave it must stay within the servo limits; default the robot file's [wave] bias_deg")
    g.add_argument("--angle", choices=("paper", "exact"), default="paper",
                   help="ray angle: paper = A_i W(phase) (eq 2, 4, 11), exact = arcsin(f(x_i, t) / r_i)")


def robot_of(args):
    """The ``Preset`` named by ``--preset`` / ``--robot`` (or the command's default)."""
    from diffgait import robots

    return robots.resolve(getattr(args, "preset", None), getattr(args, "robot", None),
                          default=getattr(args, "default_preset", None))


MAX_HARMONICS = 64  # gaits.MAX_HARMONICS (not imported here: building the parser imports no JAX)
_LABELS = {"frequency": ("--frequency", 1.0, ""), "wavelength": ("--wavelength", 1e3, ""),
           "harmonics": ("--harmonics", 1, ""), "bias": ("--bias-deg", 180 / math.pi, "")}  # options' names, units


def parse_bias_deg(text, flag: str = "--bias-deg"):
    """``--bias-deg`` text (one number, or a comma list) as radians: a float, a tuple, or None."""
    if text is None:
        return None
    parts = [p.strip() for p in str(text).split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise UsageError(f"{flag} {text!r} must be a number of degrees, or a comma list of them (one per joint)") from None
    bad = [v for v in values if not math.isfinite(v)]
    if bad:
        raise UsageError(f"{flag} {bad[0]:g} must be a finite number of degrees")
    rad = tuple(math.radians(v) for v in values)
    return rad[0] if len(rad) == 1 else rad


def gait_setup(args):
    """Preset and GaitParams from the shared gait options, validated once by ``Preset.gait_params``
    (messages name the options)."""
    preset = robot_of(args)
    harmonics = args.harmonics
    m = args.m
    if harmonics is not None and m is None:
        m = 1.0
    if m is not None and harmonics is None:
        harmonics = 3
    nodal = getattr(args, "nodal_point_mm", None)
    envelope = _scaled_envelope(preset, getattr(args, "envelope_scale", None))
    params = preset.gait_params(envelope=envelope,
        frequency=args.frequency,
        wavelength=None if args.wavelength is None else args.wavelength / 1000.0,
        m=m, harmonics=harmonics, backward=args.backward,
        nodal_point=None if nodal is None else nodal / 1000.0,
        bias=parse_bias_deg(getattr(args, "bias_deg", None)), labels=_LABELS)
    if params.bias is not None:  # the offset plus the wave within every servo's limit
        from diffgait import chain

        given = getattr(args, "bias_deg", None) is not None
        chain.check_angle_limits(preset, params, getattr(args, "angle", "paper"),
                                 text="--bias-deg" if given else "the robot file's [wave] bias_deg =",
                                 unit="" if given else " deg")
    return preset, params


def _scaled_envelope(preset, scale):
    """The robot's envelope times ``--envelope-scale`` (None: the robot's own)."""
    if scale is None:
        return None
    if not (math.isfinite(scale) and 0 < scale <= 10):
        raise UsageError(f"--envelope-scale {scale:g} must be > 0 and at most 10 (a multiplier of the robot file's "
                         "envelope)")
    from diffgait.sweep import scale_envelope

    return scale_envelope(preset.envelope, scale)


def servo_speed_warning(preset, params, angle: str):
    """A warning (str) when the gait's joints would outrun the servos, else None."""
    import jax.numpy as jnp
    import numpy as np

    t = jnp.asarray(np.arange(128) / (128 * float(params.frequency)))  # one period (a gait checked at the edge)
    peak = float(peak_rate_fn(preset, angle)(t, params))
    if peak > preset.speed_limit:
        return (f"the gait's peak joint speed, {np.degrees(peak):.4g} deg/s, is {peak / preset.speed_limit:.3g} times "
                f"the servos' {np.degrees(preset.speed_limit):.4g} deg/s: no servo plays it as planned")
    return None


def gait_table(args):
    """Times (s), joint names and angles (rad) for the gait options in ``args``."""
    import numpy as np

    from diffgait import chain, gaits

    preset, params = gait_setup(args)
    check_gait(preset, params, args.angle)
    t = gaits.sample_times(float(params.frequency), args.rate, args.cycles)
    angles = np.asarray(table_fn(preset, args.angle)(t, params))
    return preset, params, t, chain.preset_joint_names(preset), angles


def check_gait(preset, params, angle: str) -> None:
    """The eager checks of a validated gait on a validated robot that need both: rays within reach,
    a chain the wave can hold (``gaits.check_reach``, ``chain.check_fits``)."""
    from diffgait import chain, gaits

    if preset.ray_positions:
        gaits.check_reach(preset.rays(), params, angle)
    if preset.chain is not None:
        chain.check_fits(chain.preset_chain(preset), chain.chain_params(preset, params))


@functools.lru_cache(maxsize=16)
def peak_rate_fn(preset, angle: str):
    """``(t, params) -> max |d theta / dt|`` over the samples and joints (rad/s), compiled once."""
    import jax
    import jax.numpy as jnp

    from diffgait import chain

    def peak(t, p):
        rate = jax.jvp(lambda u: chain.preset_angles(u, preset, p, angle), (t,), (jnp.ones_like(t),))[1]
        return jnp.max(jnp.abs(rate))

    return jax.jit(peak)


@functools.lru_cache(maxsize=16)
def table_fn(preset, angle: str):
    """``(t, params) -> angles`` of a robot's joint table, compiled once (``chain.preset_angles``)."""
    import jax

    from diffgait import chain

    return jax.jit(lambda t, p: chain.preset_angles(t, preset, p, angle))


def params_json(preset, params, args) -> dict:
    """The gait's parameters in user units, for JSON output."""
    import numpy as np

    from diffgait import waves

    doc = {
        "preset": preset.name,
        "robot_file": None if preset.source == "built-in" else preset.source,
        "waveform": "harmonic" if params.m is None else "nonharmonic",
        "m": None if params.m is None else float(params.m),
        "harmonics": params.harmonics,
        "frequency_hz": float(params.frequency),
        "period_s": 1.0 / float(params.frequency),
        "wavelength_mm": float(params.wavelength) * 1000.0,
        "direction": "backward" if params.backward else "forward",
        "nodal_point_mm": None if params.nodal_point is None else float(params.nodal_point) * 1e3,
        "bias_deg": None if params.bias is None else np.degrees(np.asarray(params.bias, dtype=float)).tolist(),
        "angle_form": args.angle,
        "envelope": waves.describe_envelope(params.envelope),
    }
    if getattr(args, "rate", None) is not None:
        doc.update(rate_hz=args.rate, cycles=args.cycles)
    return doc


def check_writable(path, what: str = "--out") -> None:
    """Refuse, before any work, an output that cannot be written.

    ``what`` ending in ``DIR``: a folder, created if missing (its nearest existing parent must
    be writable). Otherwise a file, whose folder must exist and be writable (nothing is
    created for a mistyped path). Writable is tried, not read from the permissions: a temporary
    file is created in that folder and removed.
    """
    if path is None:
        return
    flag = what.split()[0]
    odd = next((c for c in str(path) if not c.isprintable()), None)
    if odd is not None:
        raise UsageError(f"{flag} {printable(str(path))}: the path holds the control character {odd!r}; "
                         "give a name of printable characters")
    p = Path(path)
    if what.endswith("DIR"):
        if p.exists() and not p.is_dir():
            raise UsageError(f"{flag} {path} is a file, not a folder")
        probe = p
        while not probe.exists() and probe.parent != probe:
            probe = probe.parent
    else:
        if p.is_dir():
            raise UsageError(f"{flag} {path} is a folder; give a file name")
        probe = p.parent if str(p.parent) else Path(".")
        if not probe.exists():
            raise UsageError(f"{flag} {path}: the folder {probe} does not exist")
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise UsageError(f"{flag} {path}: {probe} is not a writable folder")
    import tempfile

    try:  # by trying: permissions say yes in /proc, /sys or a read-only mount where creating fails
        fd, tmp = tempfile.mkstemp(prefix=".diffgait-probe-", suffix=".tmp", dir=probe)
    except OSError as e:
        raise UsageError(f"{flag} {path}: no file can be created in {probe} ({e.strerror or e})") from None
    os.close(fd)
    os.unlink(tmp)


def printable(text: str) -> str:
    """``text`` with every character that is not printable (terminal escapes, control characters,
    line breaks) written as its Python escape, for one line on a terminal."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


def emit(text: str, out) -> None:
    """``text`` to stdout, or atomically to the file ``out``."""
    if out is None:
        sys.stdout.write(text)
    else:
        from diffgait._io import atomic_write_text

        atomic_write_text(out, text)


