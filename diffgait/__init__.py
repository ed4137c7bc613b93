"""diffgait: differentiable gait planning for multi-joint robotic fish (re-exports only)."""

from diffgait.gaits import (
    ANGLE_FORMS,
    GaitParams,
    Rays,
    check_gait,
    phase_lags,
    ray_amplitudes,
    ray_angles,
    ray_tips,
    safe_arcsin,
    sample_times,
)
from diffgait.nonharmonic import (
    M_RANGE,
    check_m,
    fourier_wave,
    half_wave,
    harmonic_coefficients,
    peak_time,
    printed_spline_coefficients,
    shape_parameter,
    spline_coefficients,
    unit_wave,
    wave_peak,
)
from diffgait.robots import PRESETS, ChainSpec, Preset, get_preset, preset_names
from diffgait.waves import (
    ControlPointEnvelope,
    ExponentialEnvelope,
    PolynomialEnvelope,
    body_wave,
    describe_envelope,
    quadric_envelope,
    unit_waveform,
    wave_phase,
)

__version__ = "0.1.0"
