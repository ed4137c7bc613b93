"""diffgait: differentiable gait planning for multi-joint robotic fish (re-exports only).

The public names below are re-exported from their modules on first use (PEP 562), so that
``import diffgait`` and the command line load only the modules a task needs: ``diffgait.GaitParams``
imports ``diffgait.gaits``, ``diffgait.swim`` imports ``diffgait.multibody``, and so on. Every
module is also reachable as ``diffgait.<module>``.
"""

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "diffgait.bodyframe": ("Midlines", "dominant_frequency", "fill_gaps", "preprocess"),
    "diffgait.chain": ("Chain", "JointHarmonics", "chain_angles", "chain_harmonics", "chain_joints", "check_chain",
                       "cycle_times", "forward_kinematics", "harmonic_drive", "joint_harmonics", "link_angles",
                       "preset_angles", "relative_angles"),
    "diffgait.commandmap": ("CommandMap", "command_map"),
    "diffgait.data": ("DATA_ATTRIBUTION", "Recording", ("load_recording", "load")),
    "diffgait.export": ("ServoTable", "preset_export", "read_c_header", "servo_table"),
    "diffgait.fit": ("FitResult", "PresetGait", "WaveParams", "fit_midlines", "fit_report", "initial_guess",
                     "m_from_u", "to_preset"),
    "diffgait.follow": ("Route", "Followed", "follow_route", "load_route"),
    "diffgait.gaits": ("ANGLE_FORMS", "GaitParams", "Rays", "check_gait", "phase_lags", "ray_amplitudes",
                       "ray_angles", "ray_tips", "safe_arcsin", "sample_times"),
    "diffgait.hydro": ("OBJECTIVES", "Performance", "body_drag", "cost_of_transport", "fin_loads", "lighthill",
                       "objective", "self_propelled_speed", "virtual_mass"),
    "diffgait.losses": ("ServoLimits", "constraint_margins", "constraint_penalty", "harmonic_cost",
                        "waveform_fit_loss"),
    "diffgait.manoeuvre": ("MANOEUVRES", "Manoeuvre"),
    "diffgait.multibody": ("Fluid", "SerialBody", "SwimResult", "swim", "swim_gait"),
    "diffgait.nonharmonic": ("M_RANGE", "check_m", "fourier_wave", "half_wave", "harmonic_coefficients", "peak_time",
                             "printed_spline_coefficients", "shape_parameter", "spline_coefficients", "unit_wave",
                             "wave_peak"),
    "diffgait.optimize": ("FitTerm", "GaitSpace", "GatedGaitParams", "OptState", "Problem", "RawParams", "finalise",
                          "make_optimizer", "optimise", "project_to_limits", "rounded_gait"),
    "diffgait.robots": ("PRESETS", "ChainSpec", "Preset", "dump_robot", "get_preset", "load_robot", "preset_names",
                        "resolve_robot"),
    "diffgait.schedule": ("Plan", "load_plan", "play"),
    "diffgait.sweep": ("make_objective", "make_space", "scale_envelope"),
    "diffgait.sweep_run": ("SweepResult", "load_result", "run_sweep"),
    "diffgait.tables": ("gait_table", "gait_tables", "phase_basis", "ray_coefficients"),
    "diffgait.waves": ("ControlPointEnvelope", "ExponentialEnvelope", "PolynomialEnvelope", "body_wave",
                       "describe_envelope", "quadric_envelope", "unit_waveform", "wave_phase"),
}
_WHERE = {(n if isinstance(n, str) else n[0]): (module, n if isinstance(n, str) else n[1])
          for module, names in _EXPORTS.items() for n in names}

__all__ = sorted(_WHERE) + ["datasets", "__version__"]


def __getattr__(name):
    if name in _WHERE:
        module, attr = _WHERE[name]
        value = getattr(importlib.import_module(module), attr)
    else:
        try:
            value = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as e:
            if e.name != f"{__name__}.{name}":
                raise
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
