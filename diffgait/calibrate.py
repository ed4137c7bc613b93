"""Calibration: fit a model's water coefficients to the user's tank trials (``diffgait.trials``).

Two sound models disagree several times over on speed; which is right for a given robot is
known after a dozen trials, not from first principles. ``fit`` takes them.

Parameters, by model (the robot file's ``[hydro]`` keys; ``DEFAULTS``): the fin model
(``diffgait.hydro``) ``fin_normal_coefficient`` C_N, ``fin_tangential_coefficient`` C_T and
``drag_area_mm2`` S; the free-swimming serial body (``diffgait.multibody``)
``multibody_normal_drag``, ``multibody_tangential_drag``, ``multibody_added_mass`` and
``multibody_edge_flux``. Each is fitted as its natural log, which keeps it > 0 (a coefficient
at 0 in the robot file starts from ``START_IF_ZERO``).

What each model predicts (``PREDICTS``): the self-propelled speed, the tethered thrust, the
mechanical power and the heading rate. The fin model's speed, thrust and power are the fixed
fin's force balance (``diffgait.hydro``); its heading rate is the robot's hull swimming free
with the fin (``diffgait.finbody``), the fitted C_N, C_T and S in the fin's loads and the hull
(its surge drag, and the ``hull_*`` defaults the robot file leaves out, taken at the fitted
area: ``finbody.preset_hull(preset, coefficients)``), as the calibrated robot file has them.
Which heading rate is decided once per trial at the robot file's coefficients
(``heading_models``): the periodic state's (``finbody.swim_gait``) where it is stable (Floquet
multiplier below 1) and converged, else the mean over beats 6 to 10 swum from rest
(``finbody.as_swum``), what a tank trial of a few beats sees of an unstable state (knifefish8's
straight swimming, ``finbody`` module doc, "Stability"); ``Fit.heading`` says which. The hull
is computed only for a trials file with a heading-rate column. It costs (knifefish8, two busy
cores, measured) 15 MB and 0.16 s per trial and evaluation swum from rest, 18 MB and 0.43 s on
the periodic state, and a compile of 14 s and 48 s, where speed, thrust and power cost 6 MB and
0.01 s and a 4 s compile.

Residuals, one per measured value: ``(log |predicted| - log |measured|) / sd`` for speed
(self-propelled), tethered thrust (at rest) and mechanical power (at the self-propelled speed),
``(predicted - measured) / sd`` for the heading rate (rad/s). ``sd``: the trial's ``*_sd``
column (as a relative error for the logs), else one scatter per quantity estimated from the
residuals (``sigma_k^2 = RSS_k / (n_k - p_eff n_k / n)``, three passes, ``p_eff`` below).
Electrical power is reported, not fitted (the models predict the power on the water; the
drive's losses are unknown).

The prior: each log coefficient normal about the log of its uncalibrated default
(``prior_centre``: the model's default, never a calibrated file's value, which would count the
trials behind it twice) with sd ``ln prior_width`` (``PRIOR_WIDTH``, a factor 3 at one sd),
independent; its rows ``(log c - log c0) / ln prior_width`` join the residuals. The fit is the
posterior's mode (MAP): Levenberg-Marquardt on the JAX Jacobian of the residuals (one compiled
function, vmapped over the trials that share a gait's static form), ``ITERATIONS`` steps at
most. The covariance of the log coefficients is the inverse Gauss-Newton Hessian of all the
rows, ``(J^T J + I / ln^2 prior_width)^-1`` (the trials' rows scaled by the estimated scatter).
What the trials determine is read off it: coefficient i is *held by the prior* where the
trials shrink its prior variance by less than ``HELD_SHRINK`` (75 %); ``p_eff``, the trace of
the hat matrix ``(J^T J + I / s0^2)^-1 J^T J``, counts the coefficients they determine (p
where they determine all), ``dof = n - p_eff``. A coefficient held by the prior keeps about
its default and the prior's interval, and is reported so. The trials may determine a
combination of coefficients that each alone they do not (speed trials the overall drag, not
how it splits): the fit then follows them along it, the coefficients each held. Where they
determine no direction at all (each eigen-direction of their information keeps more than a
quarter of the prior's variance), or with ``strict`` where any coefficient is held, the fit is
refused (``ValueError`` naming them).

Intervals, 95 %: the profile posterior's (``diffgait._lsq``: the values of the coefficient at
which the cost minimised over the others rises by ``q^2 / 2``, Bates and Watts' profile-t
interval), ``q`` Student's t quantile where a scatter was estimated (the normal's 1.96 where
every value had its sd), on the fewest degrees of freedom of the scatters estimated (quantity
k's ``n_k (1 - p_eff / n)``, rounded down; ``dof`` where one scatter is pooled): each weight
knows its quantity's scatter only as well as its own values tell it. The Laplace interval
``exp(log c +- q sd)`` reads the curvature at the estimate alone: on a free-swimming chain the
added mass and the edge flux trade off along a curved valley (correlation about -0.995), over
which the quadratic model of the cost is wrong several times over (at the truth it predicts a
rise of 13.6 where the cost rises 0.3), and its intervals held the truth in 68-80 % of seeds
(``tests/test_calibrate_prior.py``); the profile follows the valley. ``profile=False`` keeps
the Laplace intervals (no evaluation more). Leave-one-out: each trial left out in turn,
refitted by one Gauss-Newton step from the fit (the linearised refit, exact for a model linear
in the log coefficients), and predicted.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from diffgait import _lsq, hydro, trials as trials_mod

__all__ = ["MODELS", "DEFAULTS", "FIELDS", "START_IF_ZERO", "ITERATIONS", "PRIOR_WIDTH", "MAX_PRIOR_WIDTH",
           "HELD_SHRINK", "Fit", "model_of", "check_prior_width", "prior_centre",
           "parameters", "gait_of", "check_trials", "fit", "calibrated", "preset_fluid", "fin_coefficients",
           "t_quantile", "figure_intervals", "PREDICTS", "evaluate_intervals", "swim_intervals"]

MODELS = ("fin", "multibody")
DEFAULTS = trials_mod.FITTABLE
"""The parameters each model fits unless ``--params`` says otherwise: all it has."""
FIELDS = {"fin_normal_coefficient": ("fin_normal_coefficient", 1.0), "fin_tangential_coefficient":
          ("fin_tangential_coefficient", 1.0), "drag_area_mm2": ("drag_area", 1e6),
          "multibody_normal_drag": ("multibody_normal_drag", 1.0), "multibody_tangential_drag":
          ("multibody_tangential_drag", 1.0), "multibody_added_mass": ("multibody_added_mass", 1.0),
          "multibody_edge_flux": ("multibody_edge_flux", 1.0)}
"""``[hydro]`` key -> (``Preset`` field, the key's unit per SI unit)."""
START_IF_ZERO = {"fin_tangential_coefficient": 0.01, "multibody_tangential_drag": 0.01, "multibody_edge_flux": 0.5}
"""Where a fit starts a coefficient that the robot file sets to 0 (its log must be finite)."""
ITERATIONS = 40
BYTES_PER_TRIAL = {"fin": 8e6, "fin_heading_rate": 2.4e7, "multibody": 2e6}
"""Memory the compiled model and its Jacobian take per trial (measured: 6.4 MB for knifefish8's
fin, 0.5 MB for carangiform4's free body on speed alone, a towed thrust about doubling it; a
fin's heading rate from its hull, ``fin_heading_rate``: knifefish8's 14.8 MB per trial swum from
rest, 18.4 MB on the periodic state, the XLA buffers of the compiled Jacobian)."""
PRIOR_WIDTH = 3.0
"""The prior's width: each log coefficient normal about its uncalibrated default (``prior_centre``)
with sd ``ln PRIOR_WIDTH`` (a factor 3 either way at one standard deviation, about 2 in 3 times;
a factor 8.6 at 95 %): weak beside what a dozen trials say, firm enough that a direction they do
not determine stays where the model's default puts it."""
MAX_PRIOR_WIDTH = 1000.0
"""The widest prior ``--prior-width`` takes (sd of the log about 6.9)."""
HELD_SHRINK = 0.75
"""A coefficient is "held by the prior" where the trials shrink its prior variance by less than this
fraction (its posterior sd above half the prior's): the prior, not the trials, sets its value and
its interval."""
Z95 = 1.959963984540054
_T975 = (12.7062047, 4.30265273, 3.18244631, 2.77644511, 2.57058184, 2.44691185, 2.36462425, 2.30600414,
         2.26215716, 2.22813885)


def t_quantile(dof: int) -> float:
    """Student's t 97.5 % quantile on ``dof`` degrees of freedom (a table to 10, then the
    Cornish-Fisher series in 1/dof, within 1e-5)."""
    if dof < 1:
        raise ValueError(f"dof = {dof} must be >= 1")
    if dof <= len(_T975):
        return _T975[dof - 1]
    z, v = Z95, float(dof)
    return (z + (z**3 + z) / (4 * v) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * v**2)
            + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * v**3)
            + (79 * z**9 + 776 * z**7 + 1482 * z**5 - 1920 * z**3 - 945 * z) / (92160 * v**4))


def model_of(preset) -> str:
    """The model a robot is calibrated on: ``fin`` for rays, ``multibody`` for a free serial body;
    ``ValueError`` for a robot on the reactive model only."""
    model = hydro.default_model(preset)
    if model not in MODELS:
        raise ValueError(f"robot {preset.name!r} is on the reactive model, which calibrate does not fit: give its "
                         "[chain] head_length_mm, widths_mm and heights_mm for the free-swimming model")
    return model


def parameters(model: str, names=None) -> tuple[str, ...]:
    """The ``[hydro]`` keys to fit: ``names`` (a list or ``a,b`` text) checked, else ``DEFAULTS``."""
    if names is None:
        return DEFAULTS[model]
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",")]
    names = tuple(names)
    if not names or any(not n for n in names):
        raise ValueError(f"--params {','.join(names)}: give the coefficients as a,b,c; the {model} model has "
                         f"{', '.join(DEFAULTS[model])}")
    for n in names:
        if n not in DEFAULTS[model]:
            other = [m for m in MODELS if n in DEFAULTS[m]]
            why = f" (a {other[0]} model coefficient; this robot is on the {model} model)" if other else ""
            raise ValueError(f"--params: {n!r} is not a coefficient of the {model} model{why}; known: "
                             f"{', '.join(DEFAULTS[model])}")
    if len(set(names)) != len(names):
        raise ValueError(f"--params {','.join(names)} names a coefficient twice")
    return names


def _values(preset, model) -> dict:
    """Every fittable field of the model, SI, from the robot."""
    return {FIELDS[k][0]: float(getattr(preset, FIELDS[k][0])) for k in DEFAULTS[model]}


def fin_coefficients(preset, values: dict | None = None) -> hydro.Coefficients:
    """The fin model's coefficients: the robot's, with ``values`` (field -> possibly traced) over them."""
    v = {**_values(preset, "fin"), **(values or {})}
    return hydro.Coefficients(v["fin_normal_coefficient"], v["fin_tangential_coefficient"], v["drag_area"],
                              preset.drag_coefficient)


def preset_fluid(preset, values: dict | None = None):
    """The free-swimming body's ``multibody.Fluid``: the robot file's water (``multibody.preset_fluid``:
    its density and ``multibody_*`` coefficients), with ``values`` (field -> possibly traced) over them."""
    from diffgait import multibody

    v = values or {}
    return dataclasses.replace(multibody.preset_fluid(preset), **{k: v[f] for k, f in (
        ("normal_drag", "multibody_normal_drag"), ("tangential_drag", "multibody_tangential_drag"),
        ("added_mass", "multibody_added_mass"), ("edge_flux", "multibody_edge_flux")) if f in v})


def gait_of(preset, trial):
    """The ``GaitParams`` of one trial (its envelope scaled), checked as a command's gait is."""
    from diffgait import chain, gaits
    from diffgait.sweep import scale_envelope

    lab = {"frequency": ("frequency_hz =", 1.0, ""), "wavelength": ("wavelength_mm =", 1e3, ""),
           "nodal_point": ("nodal_point_mm", 1e3, ""), "harmonics": ("harmonics =", 1, ""), "m": ("m =", 1, ""),
           "bias": ("bias_deg", 180 / math.pi, "")}
    env = preset.envelope if trial.envelope_scale == 1.0 else scale_envelope(preset.envelope, trial.envelope_scale)
    params = preset.gait_params(frequency=trial.frequency, wavelength=trial.wavelength, m=trial.m,
                                harmonics=trial.harmonics, backward=trial.backward, envelope=env,
                                nodal_point=trial.nodal_point, bias=trial.bias, labels=lab)
    if preset.ray_positions:
        gaits.check_reach(preset.rays(), params, "paper")
    if preset.chain is not None:
        chain.check_fits(chain.preset_chain(preset), chain.chain_params(preset, params))
    if params.bias is not None:  # the offset plus the wave within the servo limits
        chain.check_angle_limits(preset, params, "paper", text="bias_deg", unit="")
    return params


@functools.lru_cache(maxsize=8)
def _peak_rate(preset, angle):
    from diffgait import chain

    def peak(p):
        t = jnp.arange(128, dtype=p.frequency.dtype) / (128 * p.frequency)
        rate = jax.jvp(lambda u: chain.preset_angles(u, preset, p, angle), (t,), (jnp.ones_like(t),))[1]
        return jnp.max(jnp.abs(rate))

    return jax.jit(peak)


def check_trials(preset, data: trials_mod.Trials, model: str, angle: str = "paper") -> list:
    """Each trial's ``GaitParams``; ``ValueError`` naming the row for a gait the robot cannot
    play (out of reach, beyond the servos' speed)."""
    out = []
    for t in data.trials:
        at = f"{data.source} line {t.row} ({t.label})"
        try:
            params = gait_of(preset, t)
        except ValueError as e:
            raise ValueError(f"{at}: {e}") from None
        peak = float(_peak_rate(preset, angle)(params))
        if peak > preset.speed_limit:
            raise ValueError(f"{at}: the gait's peak joint speed, {math.degrees(peak):.4g} deg/s, is beyond the servos' "
                             f"{math.degrees(preset.speed_limit):.4g} deg/s: no servo plays it, so the trial did not "
                             "swim the gait the model would be fitted to")
        out.append(params)
    return out


PREDICTS = {"fin": ("speed", "heading_rate", "thrust", "power"), "multibody": ("speed", "heading_rate", "thrust", "power")}
"""What each model predicts of a trial (a fin robot's heading rate: its hull swimming free, ``heading_models``)."""
HEADING_MODELS = ("periodic", "as_swum")
"""How a fin trial's heading rate is predicted (``heading_models``): the hull's periodic state
(``finbody.swim_gait``) or the gait swum from rest (``finbody.as_swum``)."""


def heading_models(preset, gait_list, angle: str = "paper") -> tuple[tuple[str, ...], np.ndarray]:
    """Which heading rate of the hull predicts each fin trial, decided once at the robot file's
    coefficients (module doc): ``"periodic"`` (``finbody.swim_gait``'s) where the periodic state
    is stable (Floquet multiplier < 1) and its solve converged, else ``"as_swum"`` (``finbody.as_swum``:
    beats 6 to 10 from rest, what a tank trial of a few beats sees of an unstable state). Returns
    the kinds and the multipliers (n,)."""
    from diffgait import finbody

    kinds, mult = [], []
    for p in gait_list:
        res = finbody.swim_gait(preset, p, angle=angle)
        mult.append(float(res.multiplier))
        kinds.append("periodic" if bool(res.ok) and mult[-1] < 1.0 else "as_swum")
    return tuple(kinds), np.asarray(mult)


@functools.lru_cache(maxsize=8)
def _predictor(preset, model: str, quantities: tuple, angle: str, heading: str | None = None):
    """``(theta (P,), fixed (P,), fitted (P,), gait) -> (predictions (Q,), Jacobian (Q, P))``, vmapped
    over gaits and compiled once per gait form, whatever is fitted: coefficient i is
    ``exp(theta_i)`` where ``fitted_i``, else ``fixed_i`` (SI, the order of ``DEFAULTS[model]``).
    Predictions: log |speed|, heading rate, log |thrust|, log power, as ``quantities``. A fin's
    heading rate by ``heading`` (``HEADING_MODELS``), the hull built with the traced coefficients."""
    fields = [FIELDS[n][0] for n in DEFAULTS[model]]

    def values(theta, fixed, fitted):
        c = jnp.where(fitted, jnp.exp(jnp.where(fitted, theta, 0.0)), fixed)
        return {f: c[i] for i, f in enumerate(fields)}

    if model == "fin":
        from diffgait import finbody

        def predict(theta, fixed, fitted, p):
            coef = fin_coefficients(preset, values(theta, fixed, fitted))
            at = hydro.performance_fn(preset, p, model="fin", angle=angle, coefficients=coef)
            u = hydro.self_propelled_speed_of(at, preset, coef)
            out = {"speed": jnp.log(jnp.abs(u)), "power": jnp.log(at(u).power),
                   "thrust": jnp.log(jnp.abs(at(jnp.zeros((), u.dtype)).thrust))}
            if "heading_rate" in quantities:
                swim = finbody.swim_gait if heading == "periodic" else finbody.as_swum
                out["heading_rate"] = swim(preset, p, angle=angle, coefficients=coef).heading_rate
            return jnp.stack([out[q] for q in quantities])
    else:
        from diffgait import multibody

        body = multibody.preset_body(preset)

        def predict(theta, fixed, fitted, p):
            fluid = preset_fluid(preset, values(theta, fixed, fitted))
            h = multibody.gait_harmonics(preset, p, angle)
            out = {}
            if {"speed", "heading_rate", "power"} & set(quantities):
                res = multibody.swim(body, h, p.frequency, fluid=fluid)
                out.update(speed=jnp.log(jnp.abs(res.speed)), heading_rate=res.heading_rate, power=jnp.log(res.power))
            if "thrust" in quantities:
                out["thrust"] = jnp.log(jnp.abs(multibody.towed(body, h, p.frequency, 0.0, fluid=fluid).thrust))
            return jnp.stack([out[q] for q in quantities])

    def both(theta, fixed, fitted, p):
        jac, value = jax.jacfwd(lambda th: (predict(th, fixed, fitted, p),) * 2, has_aux=True)(theta)
        return value, jac

    return jax.jit(jax.vmap(both, in_axes=(None, None, None, 0)))


def _evaluator(preset, model, names, quantities, angle, gait_list, heading=None):
    """``theta (p,) -> (pred (n, Q), jac (n, Q, p))`` over the trials for the fitted ``names``,
    grouped by gait form (and a fin's heading model, ``heading`` (n,): ``heading_models``'s, decided
    here where None); the other coefficients held at the robot's values."""
    if model == "fin":  # speed, thrust and power at once (cheap, one compile); the hull where asked
        computed = tuple(q for q in PREDICTS[model] if q != "heading_rate" or q in quantities)
        if "heading_rate" not in quantities:
            heading = (None,) * len(gait_list)
        elif heading is None:
            heading = heading_models(preset, gait_list, angle)[0]
    else:
        computed, heading = quantities, (None,) * len(gait_list)
    every = DEFAULTS[model]
    idx_p = np.array([every.index(n) for n in names])
    idx_q = np.array([computed.index(q) for q in quantities])
    fixed = jnp.asarray([float(getattr(preset, FIELDS[n][0])) for n in every])
    fitted = jnp.asarray([n in names for n in every])
    groups = {}
    for i, g in enumerate(gait_list):
        groups.setdefault((jax.tree_util.tree_structure(g), heading[i]), []).append(i)
    stacked = [(_predictor(preset, model, computed, angle, kind), idx,
                jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *[gait_list[i] for i in idx]))
               for (_, kind), idx in groups.items()]
    n, q, p = len(gait_list), len(quantities), len(names)

    def evaluate(theta):
        full = np.zeros(len(every))
        full[idx_p] = theta
        pred, jac = np.full((n, q), np.nan), np.full((n, q, p), np.nan)
        for fn, idx, g in stacked:
            v, j = fn(jnp.asarray(full, dtype=float), fixed, fitted, g)
            pred[idx], jac[idx] = np.asarray(v)[:, idx_q], np.asarray(j)[:, idx_q][:, :, idx_p]
        return pred, jac

    return evaluate


@functools.lru_cache(maxsize=4)
def _prepared(preset, model, names, quantities, angle, source, gaits_only):
    """The checked gaits' evaluator, kept for refits of the same trials' gaits (new measurements), and
    each trial's heading model (``heading_models``; None where the model predicts no heading rate)."""
    rows = trials_mod.Trials(gaits_only, source, "")
    gait_list = check_trials(preset, rows, model, angle)
    heading = (heading_models(preset, gait_list, angle)[0] if model == "fin" and "heading_rate" in quantities
               else (None,) * len(gait_list))
    return _evaluator(preset, model, names, quantities, angle, gait_list, heading), heading


@dataclasses.dataclass(frozen=True)
class Fit:
    """A calibration: ``names`` (``[hydro]`` keys), ``values`` (the MAP estimate) and ``low`` /
    ``high`` (their 95 % intervals) in those keys' units, ``method`` each interval's ("profile", or
    "laplace" where not asked for or not found), ``log_covariance`` (p, p, the posterior's at the
    MAP, prior included), ``correlation`` (p, p), the measured and ``predicted`` values (n, Q) of
    ``quantities`` (m/s, rad/s, N, W; NaN where not measured), ``fitted`` (n, Q) which of them the
    fit used, ``loo`` (n, Q) each value predicted with its trial left out, ``residual_sd`` quantity
    -> the scatter (log units; rad/s for the heading rate), ``estimated`` whether a scatter was
    estimated, ``dof`` (the values less the coefficients the trials determine, rounded),
    ``quantile`` (the interval's), ``iterations``, ``cost`` (half the sum of squared scaled
    residuals, the prior's rows included), ``heading`` (n,) each trial's heading model on a fin
    (``heading_models``: "periodic" or "as_swum"; None where no heading rate is predicted);
    ``prior_width`` (a factor at one sd) and ``prior_centre`` (p,, the keys' units) the prior's,
    ``shrink`` (p,) the fraction of each prior variance the trials removed, ``held`` the
    coefficients held by the prior (``HELD_SHRINK``), ``directions`` how many independent
    combinations of the log coefficients the trials determine (by the same measure; 1 to p),
    ``p_eff`` the effective number of coefficients they determine (the hat matrix's trace)."""

    model: str
    names: tuple[str, ...]
    values: np.ndarray
    low: np.ndarray
    high: np.ndarray
    method: tuple[str, ...]
    log_covariance: np.ndarray
    correlation: np.ndarray
    quantities: tuple[str, ...]
    measured: np.ndarray
    predicted: np.ndarray
    fitted: np.ndarray
    loo: np.ndarray
    residual_sd: dict
    estimated: bool
    dof: int
    quantile: float
    iterations: int
    cost: float
    heading: tuple = ()
    prior_width: float = PRIOR_WIDTH
    prior_centre: np.ndarray | None = None
    shrink: np.ndarray | None = None
    held: tuple[str, ...] = ()
    directions: int = 0
    p_eff: float = 0.0

    def loo_error(self, quantity: str):
        """(median, worst) leave-one-out error of a quantity: % for speed, thrust, power (of the
        measured value), rad/s for the heading rate; ``None`` where the quantity was not fitted."""
        k = self.quantities.index(quantity)
        ok = self.fitted[:, k]
        if not ok.any():
            return None
        m, p = self.measured[ok, k], self.loo[ok, k]
        err = np.abs(p - m) if quantity == "heading_rate" else 100 * np.abs(p / m - 1)
        return float(np.median(err)), float(np.max(err))


def _transformed(data, quantities):
    """Measured (n, Q) in fit units (log |v|; heading rate as is), the given sd in those units
    (NaN where none), the raw values, and which values the fit uses."""
    n, q = len(data.trials), len(quantities)
    y, sd, raw, use = np.zeros((n, q)), np.full((n, q), np.nan), np.full((n, q), np.nan), np.zeros((n, q), bool)
    for i, t in enumerate(data.trials):
        for k, name in enumerate(quantities):
            v = t.value(name)
            if v is None:
                continue
            raw[i, k] = v
            use[i, k] = not (name == "power" and t.power_kind == "electrical")
            y[i, k] = v if name == "heading_rate" else math.log(abs(v))
            s = t.sd_of(name)
            if s is not None:
                sd[i, k] = s if name == "heading_rate" else s / abs(v)
    return y, sd, raw, use


def _to_raw(pred, quantities, data):
    out = np.array(pred, dtype=float)
    for k, name in enumerate(quantities):
        if name != "heading_rate":
            sign = np.array([-1.0 if (t.backward and name in ("speed", "thrust")) else 1.0 for t in data.trials])
            out[:, k] = sign * np.exp(pred[:, k])
    return out


def check_prior_width(width, what: str = "--prior-width") -> float:
    """The prior's width (a factor at one standard deviation), checked: a finite number above 1
    and at most ``MAX_PRIOR_WIDTH``; ``ValueError`` in one line."""
    if isinstance(width, bool) or not isinstance(width, (int, float)) or not math.isfinite(width) \
            or not 1.0 < width <= MAX_PRIOR_WIDTH:
        raise ValueError(f"{what} {width!r} must be a factor above 1 and at most {MAX_PRIOR_WIDTH:g} (the prior's "
                         f"width at one standard deviation: {PRIOR_WIDTH:g} means each coefficient within a factor "
                         f"{PRIOR_WIDTH:g} of its default, about 2 in 3 times)")
    return float(width)


def prior_centre(preset, names) -> np.ndarray:
    """Each coefficient's prior centre, SI (n,): its uncalibrated default, never a calibrated
    file's value (which would count the trials behind it twice).

    A dimensionless coefficient: the model's default (``robots.Preset``'s, 0 as ``START_IF_ZERO``).
    The drag area: the robot's own (the file's, a chain's default pi/4 max width x max height
    where it has been calibrated). A calibrated file that records its prior (``[calibration]
    prior_centre``) keeps that centre for the coefficients it fitted."""
    cal = preset.calibration
    kept = dict(zip(cal.parameters, cal.prior_centre)) if cal is not None and cal.prior_centre else {}
    calibrated_ = set(cal.parameters) if cal is not None else set()
    default = {f.name: f.default for f in dataclasses.fields(type(preset))}
    out = []
    for n in names:
        field, unit = FIELDS[n]
        if n in kept:
            v = float(kept[n]) / unit
        elif field == "drag_area":
            ch = preset.chain
            if n in calibrated_ and ch is not None and ch.widths is not None and ch.heights is not None:
                v = math.pi / 4 * max(ch.widths) * max(ch.heights)
            else:
                v = float(preset.drag_area)
        else:
            v = float(default[field])
        out.append(v if v > 0 else START_IF_ZERO[n] / unit)
    return np.asarray(out, dtype=float)


def fit(preset, data: trials_mod.Trials, *, names=None, angle: str = "paper", iterations: int = ITERATIONS,
        leave_one_out: bool = True, prior_width: float = PRIOR_WIDTH, strict: bool = False,
        profile: bool = True) -> Fit:
    """The MAP fit of the robot's model coefficients ``names`` (default ``DEFAULTS``) to the
    trials, under a log-normal prior about each one's uncalibrated default (module doc).

    ``prior_width``: the prior's factor at one standard deviation (``PRIOR_WIDTH``). ``strict``:
    refuse (``ValueError``) unless the trials determine every coefficient (none held by the
    prior, as many informative trials as coefficients). ``profile``: the intervals from the
    profile posterior (False: the Laplace intervals, at no extra cost). ``ValueError`` where the
    trials determine none of them."""
    model = model_of(preset)
    names = parameters(model, names)
    prior_width = check_prior_width(prior_width, "prior_width")
    quantities = data.quantities
    p = len(names)
    if strict and len(data.trials) < p:
        raise ValueError(f"{len(data.trials)} trials for {p} parameters ({', '.join(names)}): the parameters "
                         f"are not identifiable; give --params with at most {len(data.trials)} of them, or more trials "
                         "(or drop --strict: the prior then holds what the trials do not determine)")
    from diffgait import _budget

    heavy = "fin_heading_rate" if model == "fin" and "heading_rate" in quantities else model
    _budget.check_memory("calibrate: the model and its Jacobian over every trial at once", len(data.trials),
                         BYTES_PER_TRIAL[heavy], "trials")
    evaluate, heading = _prepared(preset, model, names, quantities, angle, data.source,
                                  tuple(dataclasses.replace(t, measured=(), sd=()) for t in data.trials))
    y, sd, raw, use = _transformed(data, quantities)
    if not use.any():
        raise ValueError(f"{data.source}: nothing to fit: every measured value is an electrical power (the models "
                         "predict the mechanical power on the water)")
    units = np.array([FIELDS[n][1] for n in names])
    centre = prior_centre(preset, names)
    mu = np.log(centre)
    s0 = math.log(prior_width)
    start = []
    for n in names:
        field, unit = FIELDS[n]
        v = float(getattr(preset, field))
        start.append(math.log(v if v > 0 else START_IF_ZERO[n] / unit))
    theta0 = np.asarray(start)
    pred0, jac0 = evaluate(theta0)
    bad = np.argwhere(use & ~np.isfinite(pred0))
    if bad.size:
        i, k = bad[0]
        t = data.trials[i]
        raise ValueError(f"{data.source} line {t.row} ({t.label}): the {model} model predicts no {quantities[k]} for "
                         "this gait (it does not swim); leave the cell empty or change the gait")
    informative = [i for i in range(len(data.trials))
                   if np.any(use[i] & (np.max(np.abs(jac0[i]), axis=-1) > 1e-9))]
    if not informative or (strict and len(informative) < p):
        raise ValueError(f"{len(informative)} informative trial(s) for {p} parameters ({', '.join(names)}): the "
                         f"trials do not determine them; give --params with at most {len(informative)} of them, "
                         "or more trials" + (" (or drop --strict)" if strict and informative else ""))
    estimated = bool(np.any(use & ~np.isfinite(sd)))
    n_used = int(use.sum())
    sigma = {q: 0.1 for q in quantities}  # first pass: 10 % (0.1 rad/s) where no sd is given
    kinds = [k for k in range(len(quantities)) if np.any(use[:, k] & ~np.isfinite(sd[:, k]))]
    passes = 3 if kinds else 1  # the estimated scales weigh the trials against each other and the prior

    def weights():
        w = np.zeros_like(y)
        for k, q in enumerate(quantities):
            w[:, k] = np.where(use[:, k], 1.0 / np.where(np.isfinite(sd[:, k]), sd[:, k], sigma[q]), 0.0)
        return w

    def residuals_of(w):
        def residuals(theta):  # the trials' scaled residuals, then the prior's rows
            pred, jac = evaluate(theta)
            r = np.where(use, (pred - y) * w, 0.0).ravel()
            J = np.where(use[..., None], jac * w[..., None], 0.0).reshape(-1, p)
            return np.concatenate([r, (theta - mu) / s0]), np.vstack([J, np.eye(p) / s0]), (pred, jac)
        return residuals

    def whitened(J_data):  # the trials' information in the prior's units: eigenvalues lam, directions V
        lam, V = np.linalg.eigh(s0**2 * (J_data.T @ J_data))
        return np.maximum(lam, 0.0), V

    def effective(J_data):  # the parameters the trials determine: the trace of the hat matrix
        lam, _ = whitened(J_data)
        return float(np.sum(lam / (1 + lam)))

    theta, p_eff = theta0, float(p)
    for _ in range(passes):
        theta, r, J, (pred, jac), cost, steps = _lsq.levenberg_marquardt(residuals_of(weights()), theta, iterations)
        p_eff = effective(J[:-p])
        if estimated:
            for k, q in enumerate(quantities):
                free = use[:, k] & ~np.isfinite(sd[:, k])
                nk = int(free.sum())
                if nk:
                    rss = float(np.sum((pred[free, k] - y[free, k]) ** 2))
                    sigma[q] = math.sqrt(max(rss / max(nk - p_eff * nk / n_used, 1e-9), 1e-24))  # round-off at least
    if not (math.isfinite(p_eff) and np.all(np.isfinite(theta))):
        raise ValueError(f"the {model} model gave no finite prediction or derivative near the fitted "
                         f"{', '.join(names)}: the trials ask for coefficients far from the robot file's; check the "
                         "trials' units, or fit fewer --params")
    dof_real = n_used - p_eff
    if estimated and dof_real < 0.5:
        raise ValueError(f"{n_used} measured value(s) for the {p_eff:.2g} coefficient(s) the trials determine of "
                         f"{', '.join(names)}: the scatter cannot be estimated; give more trials, fewer --params, or "
                         "*_sd columns")
    dof = max(1, int(round(dof_real)))
    residuals = residuals_of(weights())  # the final scatter's: the covariance is scaled by the estimated variance
    r, J, (pred, jac) = residuals(theta)
    cost = 0.5 * float(r @ r)
    lam, V = whitened(J[:-p])
    cov = s0**2 * (V / (1 + lam)) @ V.T  # (J^T J + I / s0^2)^-1, well conditioned however much the trials know
    cov = 0.5 * (cov + cov.T)  # symmetric to the last digit (the file's table is checked for it)
    sd_log = np.sqrt(np.diag(cov))
    shrink = 1.0 - sd_log**2 / s0**2  # how much the trials shrank each prior variance
    held = tuple(n for i, n in enumerate(names) if shrink[i] < HELD_SHRINK)
    # the directions the trials determine: the trials' information in the prior's units, eigenvalue
    # lam shrinks the prior variance along its direction by lam / (1 + lam)
    directions = int(np.sum(lam / (1 + lam) >= HELD_SHRINK))
    if directions == 0:
        raise ValueError(f"the trials do not determine any of {', '.join(names)}, nor a combination of them: each "
                         f"direction keeps more than {100 * (1 - HELD_SHRINK):.0f} % of its prior variance (a factor "
                         f"{prior_width:g}); add trials that vary the gait more (or measure thrust or power too)")
    if strict and held:
        raise ValueError(f"the trials do not determine {', '.join(held)} (held by the prior: the trials shrink its "
                         f"variance by less than {100 * HELD_SHRINK:.0f} %); fit fewer --params, add trials that vary "
                         "the gait more, or drop --strict to keep them at their prior")
    # the quantile's degrees of freedom: each estimated scatter rests on its own quantity's values
    # (n_k - p_eff n_k / n), so the fewest of them, not the pooled n - p_eff, bound what the weights know
    dof_q = min([dof_real] + [int(np.sum(use[:, k] & ~np.isfinite(sd[:, k]))) * (1 - p_eff / n_used) for k in kinds])
    quantile = t_quantile(max(1, int(dof_q))) if estimated else Z95
    values = np.exp(theta) * units
    corr = cov / np.outer(sd_log, sd_log)
    residual_sd = {}  # the scatter of one trial about the fit, for a prediction interval
    for k, q in enumerate(quantities):
        nk = int(use[:, k].sum())
        if nk:
            rk = pred[use[:, k], k] - y[use[:, k], k]
            residual_sd[q] = math.sqrt(float(np.sum(rk * rk)) / max(nk - p_eff * nk / n_used, 1e-9))
    low, high = np.exp(theta - quantile * sd_log) * units, np.exp(theta + quantile * sd_log) * units
    method = ["laplace"] * p
    if profile:  # the profile posterior's ends: they follow the model's curvature (module doc)
        estimate = _budget.Estimate("calibrate: the profile intervals")  # said once, if over a minute
        for i in range(p):
            estimate.update(i, p)
            ends = [_lsq.profile_end(residuals, theta, cost, cov, i, quantile, side) for side in (-1, 1)]
            if all(ok for _, ok in ends):
                low[i], high[i] = math.exp(ends[0][0]) * units[i], math.exp(ends[1][0]) * units[i]
                method[i] = "profile"
    loo = np.full_like(pred, np.nan)
    if leave_one_out:  # one Gauss-Newton step from the fit without the trial (exact for a linear model)
        Jt = J[:-p].reshape(len(data.trials), len(quantities), p)
        rt = r[:-p].reshape(len(data.trials), len(quantities))
        H = J.T @ J
        for i in range(len(data.trials)):
            Ji, ri = Jt[i], rt[i]
            Hi = H - Ji.T @ Ji
            if np.linalg.matrix_rank(Hi) < p:
                continue
            step = np.linalg.solve(Hi, Ji.T @ ri)  # the gradient of the others' cost is -Ji^T ri at the fit
            loo[i] = pred[i] + jac[i] @ step
    return Fit(model=model, names=names, values=values, low=low, high=high, method=tuple(method), log_covariance=cov,
               correlation=corr, quantities=quantities, measured=raw, predicted=_to_raw(pred, quantities, data),
               fitted=use, loo=np.where(np.isfinite(loo), _to_raw(np.nan_to_num(loo), quantities, data), np.nan),
               residual_sd=residual_sd, estimated=estimated, dof=dof, quantile=quantile, iterations=steps,
               cost=float(cost), heading=heading, prior_width=prior_width, prior_centre=centre * units,
               shrink=shrink, held=held, directions=directions, p_eff=p_eff)


def calibrated(preset, result: Fit, data: trials_mod.Trials, source: str | None = None):
    """The robot with the fitted coefficients in its ``[hydro]`` and the ``[calibration]`` record."""
    changes = {FIELDS[n][0]: float(v) / FIELDS[n][1] for n, v in zip(result.names, result.values)}
    out = dataclasses.replace(preset, **changes)
    # the values as the robot file writes them (in the key's unit), so they read back equal
    values = tuple(float(getattr(out, FIELDS[n][0])) * FIELDS[n][1] for n in result.names)
    cal = trials_mod.Calibration(
        model=result.model, parameters=result.names, values=values,
        log_covariance=tuple(float(v) for v in result.log_covariance.ravel()), trials=len(data.trials), dof=result.dof,
        residual_sd=tuple((q, float(v)) for q, v in result.residual_sd.items()),
        source=source if source is not None else data.source, source_sha256=data.sha256,
        prior_width=result.prior_width, prior_centre=tuple(float(v) for v in result.prior_centre), held=result.held)
    return dataclasses.replace(out, calibration=cal)


def figure_intervals(preset, figures, kinds: dict) -> dict:
    """95 % prediction intervals of a calibrated robot's figures, by the delta method through JAX.

    ``figures``: ``values (field -> traced coefficient) -> {name: figure}``; ``kinds``: name ->
    the trials' quantity it predicts (its residual scatter is added: a prediction interval for a
    new trial) or None (the coefficients' uncertainty alone). Positive figures get their interval
    in log space (``exp(log v +- q sd)``), others ``v +- q sd``. Returns name -> (low, high); {}
    for a robot with no calibration.
    """
    cal = preset.calibration
    if cal is None:
        return {}
    fields = [FIELDS[n][0] for n in cal.parameters]
    theta = jnp.log(jnp.asarray([float(getattr(preset, f)) for f in fields]))

    def f(th):
        return figures({fl: jnp.exp(th[i]) for i, fl in enumerate(fields)})

    value, jac = jax.jit(lambda th: (f(th), jax.jacfwd(f)(th)))(theta)
    cov = cal.covariance()
    q = t_quantile(cal.dof) if cal.dof >= 1 else Z95
    residual = dict(cal.residual_sd)
    out = {}
    for name, v in value.items():
        v, g = float(v), np.asarray(jac[name], dtype=float)
        if not (math.isfinite(v) and np.all(np.isfinite(g))):
            continue
        kind = kinds.get(name)
        logged = v != 0 and kind != "heading_rate"
        g = g / v if logged else g
        var = float(g @ cov @ g) + (residual.get(kind, 0.0) ** 2 if kind else 0.0)
        sd = math.sqrt(max(var, 0.0))
        if sd == 0.0 or (not logged and abs(v) < 1e-9 and q * sd < 1e-9):  # a figure the coefficients do not
            continue  # move (an efficiency at rest, the round-off heading rate of a symmetric gait): no interval
        if logged:
            lo, hi = sorted((v * math.exp(-q * sd), v * math.exp(q * sd)))
        else:
            lo, hi = v - q * sd, v + q * sd
        out[name] = (lo, hi)
    return out


def evaluate_intervals(preset, params, model: str, angle: str, self_propelled: bool, speed) -> dict:
    """``evaluate``'s 95 % prediction intervals on a robot calibrated on the fin model: thrust_N,
    power_W, efficiency and (self-propelled) speed_m_s -> (low, high); {} otherwise. A figure
    the trials measured (the self-propelled speed and power, the thrust at rest) gets the trials'
    scatter added; the others carry the coefficients' uncertainty alone."""
    cal = preset.calibration
    if cal is None or cal.model != model or model != "fin":
        return {}

    def figures(values):
        coef = fin_coefficients(preset, values)
        at = hydro.performance_fn(preset, params, model="fin", angle=angle, coefficients=coef)
        u = hydro.self_propelled_speed_of(at, preset, coef) if self_propelled else jnp.asarray(float(speed))
        perf = at(u)
        out = {"thrust_N": perf.thrust, "power_W": perf.power, "efficiency": perf.efficiency}
        if self_propelled:
            out["speed_m_s"] = perf.speed
        return out

    kinds = {"speed_m_s": "speed", "power_W": "power" if self_propelled else None,
             "thrust_N": "thrust" if not self_propelled and float(speed) == 0.0 else None}
    return figure_intervals(preset, figures, kinds)


def swim_intervals(preset, params, angle: str) -> dict:
    """``evaluate --model multibody``'s 95 % prediction intervals on a robot calibrated on that
    model: speed_m_s, heading_rate_rad_s, power_w -> (low, high); {} otherwise."""
    from diffgait import multibody

    cal = preset.calibration
    if cal is None or cal.model != "multibody":
        return {}
    body = multibody.preset_body(preset)
    h = multibody.gait_harmonics(preset, params, angle)

    def figures(values):
        res = multibody.swim(body, h, params.frequency, fluid=preset_fluid(preset, values))
        return {"speed_m_s": res.speed, "heading_rate_rad_s": res.heading_rate, "power_w": res.power}

    return figure_intervals(preset, figures, {"speed_m_s": "speed", "heading_rate_rad_s": "heading_rate",
                                              "power_w": "power"})
