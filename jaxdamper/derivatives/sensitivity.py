"""Derivatives of the period metrics with respect to physical parameters, through the solve.

The metrics are those of `jaxdamper.metrics.period_metrics` (energy per cycle W = ∮F dy,
docs/models.md §5, peak forces, valve travel) of an ODE model (M5–M7, eq 13–37) over an input.
Derivatives are
taken through the diffrax solve ("discretise then differentiate"):

* **forward mode** (default): `jax.jacfwd` with `diffrax.ForwardMode()`; one tangent solve
  per parameter, the cheap choice for a handful of parameters.
* **reverse mode**: `jax.grad` with `diffrax.RecursiveCheckpointAdjoint()` (checkpointed
  backpropagation through the solver's steps); one backward pass per metric.

Both return the absolute gradient ∂M/∂p (SI: metric unit per parameter unit) and the
normalised (logarithmic) sensitivity ∂lnM/∂lnp = (p/M)·∂M/∂p, which is dimensionless and
comparable across parameters (None where p = 0 or M = 0).

**Where derivatives are not meaningful.**

* `valve_open_fraction` and `valve_openings` are counts of samples/transitions: piecewise
  constant in every parameter, their derivative is 0 almost everywhere and undefined at the
  jumps. They are refused (`ValueError`) as the metric of a derivative.
* The valve seat makes the solution Lipschitz but not smooth in the parameters: a metric has
  a kink wherever a parameter change adds or removes a valve opening (blow-off onset, a chatter
  bounce appearing). Automatic differentiation then returns the one-sided derivative of the
  branch it is on, and in irregular chatter (many openings whose number changes under small
  perturbations) the metric is rough on the scale of the perturbation and no derivative
  describes it. The tool detects this with a **finite-difference consistency check**: it
  re-solves at p·(1 ± h) for every parameter (h = `fd_step`, default 1e-3, in log space) and
  reports `fd_error` = |AD − FD| per parameter, normalised by the largest |p·∂M/∂p| of the
  metric, plus flags: `fd_mismatch` (an error above `fd_tol`, default 2e-2), `openings_change`
  (valve_openings differs between p and p·(1 ± h): an event boundary lies within the step),
  `solver_failed` (a nonzero diffrax status). `consistent` is True when there is no flag.
  For reference, eq 41 gives 4 regular openings per period (two pressure peaks each way) at the
  reference set; a sine gives 2; chatter gives many more.
"""

from __future__ import annotations

import dataclasses
from typing import Optional, Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxdamper.batch import (  # noqa: F401  (re-exported)
    SolveOptions,
    _batch_metrics,
    _check_points,
    _rebound_base,
    as_arrays,
    batch_metrics,
    check_names,
    model_for,
    point_metrics,
    static_options,
    with_values,
)
from jaxdamper.inputs import eq41
from jaxdamper.metrics import METRICS, THERMAL_METRICS, UNITS
from jaxdamper.params import PARAM_FIELDS, REBOUND_FIELDS, Params
from jaxdamper.solver.choice import ADJOINTS, Adjoint

# the temperature metrics exist with self-heating only (`C_th`, docs/models.md §10)
SMOOTH_METRICS = ("energy", "force_max", "force_min", "valve_travel_max", "temperature_max",
                  "temperature_end", "temperature_rise")
PIECEWISE_CONSTANT_METRICS = ("valve_open_fraction", "valve_openings", "valve_impacts")
MODES = ADJOINTS  # the `Adjoint` strategies by name: forward, reverse
# Models that a host layer provides: name -> function with `sensitivity`'s signature; filled by
# `jaxdamper.extensions.register_hosts` ("quarter-car"), through `register_host_model`.
HOST_MODELS: dict = {}


def register_host_model(name: str, fn) -> None:
    """Make `sensitivity(model=name, ...)` call `fn` with its arguments."""
    HOST_MODELS[name] = fn


# ---- parameters as a traced vector --------------------------------------------------------


def _mode(mode) -> Adjoint:
    """`"forward"`, `"reverse"` or an `Adjoint` -> the `Adjoint` strategy (one-line
    `ValueError` naming the allowed ones otherwise)."""
    try:
        return Adjoint(mode)
    except ValueError:
        raise ValueError(f"unknown mode {mode!r}: allowed are {', '.join(MODES)}") from None


def check_metric(metric: str) -> str:
    """Validate the metric of a derivative: smooth metrics only (see module docstring)."""
    if metric in PIECEWISE_CONSTANT_METRICS:
        raise ValueError(f"metric {metric!r} is piecewise constant in the parameters (a count), "
                         f"its derivative is not meaningful: allowed are "
                         f"{', '.join(SMOOTH_METRICS)}")
    if metric not in SMOOTH_METRICS:
        raise ValueError(f"unknown metric {metric!r}: allowed are {', '.join(SMOOTH_METRICS)}")
    return metric


def check_metric_params(metric: str, p: Params) -> None:
    """A temperature metric needs self-heating (`C_th`, docs/models.md §10): one-line error."""
    if metric in THERMAL_METRICS and not p.has_heating:
        raise ValueError(f"metric {metric!r} needs self-heating: give the heat capacity C_th "
                         f"(J/K) of the damper (docs/models.md §10)")


def effective_value(p: Params, name: str) -> float:
    """Current value of `name` in `p`, resolving optional fields to what the model uses
    (`d_reb` → `d`, `l_reb` → `l`, `f_crit` → A·k·X_c/A_v, `reb_*` → the symmetric valve)."""
    if name in REBOUND_FIELDS:
        return float(getattr(p.rebound_valve, name[4:]))
    v = getattr(p, name)
    if v is None:
        v = {"d_reb": p.d, "l_reb": p.l, "f_crit": p.critical_force}[name]
    return float(np.asarray(v))


def _tangent_solver(opts):
    # ForwardMode needs a Runge–Kutta stage scan it can jvp through. Both modes default to
    # diffrax's own Tsit5: reverse mode needs it (`solve.solver_for_adjoint`), and forward and
    # reverse then take the same steps and agree to rounding.
    s = opts.solver if opts.solver is not None else diffrax.Tsit5()
    if getattr(s, "scan_kind", "lax") is None:
        s = eqx.tree_at(lambda x: x.scan_kind, s, "lax", is_leaf=lambda x: x is None)
    return dataclasses.replace(opts, solver=s)


def _value_and_grad_impl(model, base, names, values, drive, metric, mode, opts, rtol, atol):
    """(metrics dict, ∂metric/∂values [n]) at one point. `metric` None (forward mode only):
    the derivatives of every smooth metric the model has, {metric: [n]} — the tangents of the
    solve are the same whichever metric is asked for, so one compiled kernel serves them all."""
    adjoint = mode.diffrax_adjoint()

    def f(v):
        m = point_metrics(model, base, names, v, drive, opts, adjoint, rtol, atol)
        if metric is None:
            return {k: m[k] for k in SMOOTH_METRICS if k in m}, m
        return m[metric], m

    transform = mode.transform
    g, m = transform(f, has_aux=True)(values)
    return m, g


# `names`, `metric`, `mode`, `opts` (without tolerances) are static; values, base parameters,
# input and tolerances are traced: a new point or tolerance does not recompile.
_value_and_grad = eqx.filter_jit(_value_and_grad_impl)


@eqx.filter_jit
def _batch_value_and_grad(model, base, names, values, drive, metric, mode, opts, rtol, atol):
    fn = lambda v: _value_and_grad_impl(model, base, names, v, drive, metric, mode, opts, rtol,
                                        atol)
    return jax.vmap(fn)(values)


# ---- public API ---------------------------------------------------------------------------

@dataclasses.dataclass
class Sensitivity:
    """Result of `sensitivity`. **Attributes:** `metric`, `unit`, `value` (SI), `values` of the
    parameters (SI), `gradient` ∂M/∂p (SI), `normalised` ∂lnM/∂lnp (None where p or M is 0),
    `mode`, `metrics` (all metrics at the point), and the finite-difference check: `fd_gradient`
    (∂M/∂p by central differences), `fd_error` (per parameter, see module docstring),
    `fd_step`, `flags` (list of strings) and `consistent` (None without the check)."""

    metric: str
    unit: str
    value: float
    values: dict
    gradient: dict
    normalised: dict
    mode: str
    metrics: dict
    fd_gradient: Optional[dict] = None
    fd_error: Optional[dict] = None
    fd_step: Optional[float] = None
    flags: list = dataclasses.field(default_factory=list)

    @property
    def consistent(self) -> Optional[bool]:
        """No flag raised; None when the finite-difference check was skipped and no other
        flag (solver failure, non-finite gradient) was raised."""
        if self.flags:
            return False
        return None if self.fd_gradient is None else True

    def to_json(self) -> dict:
        out = dict(metric=self.metric, unit=self.unit, value=self.value, gradient=self.gradient,
                   normalised=self.normalised, mode=self.mode, values=self.values,
                   valve_openings=self.metrics.get("valve_openings"),
                   n_steps=self.metrics.get("n_steps"))
        if self.fd_gradient is not None:
            out["fd_check"] = dict(step=self.fd_step, gradient=self.fd_gradient,
                                   error=self.fd_error)
        out.update(flags=list(self.flags), consistent=self.consistent)
        return out


def batch_sensitivity(metric: str, unit: str, names: tuple, x, run, *, fd_check: bool = True,
                      fd_step: float = 1e-3, fd_tol: float = 2e-2) -> Sensitivity:
    """A `Sensitivity` of a host's metric from its batch evaluator (the quarter-car's
    `vehicle_batch`, the drop test's and the storey's `host_batch`): `run(values, sens,
    check)` evaluates the points `values` {name: [k]}, with forward-mode derivatives to the
    names `sens` (the point itself, `check` False: every metric) or without (the 2·n
    finite-difference neighbours p·(1 ± fd_step), `check` True: `metric` only), and returns
    {metric: [k], d_<metric>_d_<name>: [k], status: [k], …}. `fd_error` = |AD − FD|·p
    normalised by the largest |p·∂M/∂p|, flagged above `fd_tol` (module docstring)."""
    x = np.asarray(x, dtype=float)
    r = run({n: [v] for n, v in zip(names, x)}, names, False)
    metrics = {k: float(v[0]) for k, v in r.items() if not k.startswith("d_")}
    value = metrics[metric]
    g = np.array([float(r[f"d_{metric}_d_{n}"][0]) for n in names])
    out = Sensitivity(metric=metric, unit=unit, value=value,
                      values=dict(zip(names, map(float, x))),
                      gradient=dict(zip(names, map(float, g))),
                      normalised={n: (None if v == 0 or value == 0 else float(gi * v / value))
                                  for n, gi, v in zip(names, g, x)}, mode="forward",
                      metrics=metrics)
    if metrics["status"] != 0:
        out.flags.append("solver_failed")
    if not np.all(np.isfinite(g)):
        out.flags.append("nonfinite_gradient")
    if fd_check:
        pts = []
        for i in range(len(names)):
            for s in (1 + fd_step, 1 - fd_step):
                pts.append(x * np.where(np.arange(len(names)) == i, s, 1.0))
        pts = np.array(pts)
        fd_r = run({n: pts[:, i] for i, n in enumerate(names)}, (), True)
        f = fd_r[metric]
        fd = np.array([(f[2 * i] - f[2 * i + 1]) / (2 * fd_step * x[i])
                       for i in range(len(names))])
        scale = max(np.max(np.abs(g * x)), 1e-300)
        err = np.abs(g - fd) * np.abs(x) / scale
        out.fd_gradient = dict(zip(names, map(float, fd)))
        out.fd_error = dict(zip(names, map(float, err)))
        out.fd_step = fd_step
        if np.any(err > fd_tol):
            out.flags.append("fd_mismatch")
        if np.any(fd_r["status"] != 0):
            out.flags.append("solver_failed")
    return out


def _normalised(grad, values, value):
    return [None if (v == 0 or value == 0) else float(g * v / value)
            for g, v in zip(grad, values)]


def sensitivity(metric: str = "energy", wrt: Sequence[str] = ("beta", "d", "delta", "k"),
                params: Optional[Params] = None, drive=None, *, model: str = "full",
                mode: str = "forward", options: Optional[SolveOptions] = None,
                fd_check: bool = True, fd_step: float = 1e-3, fd_tol: float = 2e-2
                ) -> Sensitivity:
    """Derivative of one period metric with respect to physical parameters (see module doc).

    **Arguments:**
    - `metric`: one of `SMOOTH_METRICS` (energy [J], force_max, force_min [N],
      valve_travel_max [m]; with self-heating temperature_max, temperature_end,
      temperature_rise [K]).
    - `wrt`: parameter names (`jaxdamper.ALL_NAMES`), SI.
    - `params`: the point (default the reference set); `drive`: input (default eq 41).
    - `model`: `full`, `compressible` or `valve-flow`.
    - `mode`: an `Adjoint` strategy or its name: `forward` (jacfwd + ForwardMode) or `reverse`
      (grad + RecursiveCheckpointAdjoint).
    - `options`: `SolveOptions` (periods, samples, solver, tolerances).
    - `fd_check`, `fd_step`, `fd_tol`: the finite-difference consistency check.

    **Returns:** a `Sensitivity`.
    """
    if model in HOST_MODELS:
        return HOST_MODELS[model](metric, wrt, params, drive, mode=mode, options=options,
                                   fd_check=fd_check, fd_step=fd_step, fd_tol=fd_tol)
    metric = check_metric(metric)
    names = check_names(wrt)
    mode = _mode(mode)
    if not (np.isfinite(fd_step) and 0 < fd_step < 0.5):
        raise ValueError(f"fd_step={fd_step!r} is invalid: must be a number in (0, 0.5)")
    opts = options or SolveOptions()
    p = _rebound_base(params if params is not None else Params(), names)
    check_metric_params(metric, p)
    m = model_for(model, p, names)
    drive = drive if drive is not None else eq41()
    vals = np.array([effective_value(p, n) for n in names])
    base = as_arrays(p)
    forward = mode is Adjoint.FORWARD
    copts = _tangent_solver(opts) if forward else opts
    # forward mode: one kernel for every metric at this configuration (the metric is not a
    # compile-time constant: a second metric at the same point costs a solve, not a compile)
    res, g = _value_and_grad(m, base, names, jnp.asarray(vals), drive,
                             None if forward else metric, mode, static_options(copts),
                             jnp.asarray(opts.rtol), jnp.asarray(opts.atol))
    if forward:
        g = g[metric]
    metrics = {k: float(v) for k, v in res.items()}
    g = np.asarray(g, dtype=float)
    value = metrics[metric]
    out = Sensitivity(metric=metric, unit=UNITS[metric], value=value,
                      values=dict(zip(names, map(float, vals))),
                      gradient=dict(zip(names, map(float, g))),
                      normalised=dict(zip(names, _normalised(g, vals, value))),
                      mode=mode.value, metrics=metrics)
    if metrics["status"] != 0:
        out.flags.append("solver_failed")
    if not np.all(np.isfinite(g)):
        out.flags.append("nonfinite_gradient")
    if fd_check:
        _fd_check(out, m, base, names, vals, g, drive, opts, fd_step, fd_tol)
    return out


def _fd_check(out, model, base, names, vals, g, drive, opts, h, tol):
    n = len(names)
    idx = [i for i in range(n) if vals[i] != 0]
    pts = []
    for i in idx:
        for sgn in (1.0, -1.0):
            v = vals.copy()
            v[i] = vals[i] * np.exp(sgn * h)
            pts.append(v)
    if not pts:
        return
    res = _batch_metrics(model, base, names, jnp.asarray(np.stack(pts)), drive,
                         static_options(opts),
                         jnp.asarray(opts.rtol), jnp.asarray(opts.atol))
    mv = np.asarray(res[out.metric])
    fd = {nm: None for nm in names}
    log_ad = g * vals                                  # p·∂M/∂p = ∂M/∂lnp
    log_fd = np.zeros(n)
    for k, i in enumerate(idx):
        log_fd[i] = (mv[2 * k] - mv[2 * k + 1]) / (2 * h)
        fd[names[i]] = float(log_fd[i] / vals[i])
    scale = max(np.max(np.abs(log_ad[idx])), np.max(np.abs(log_fd[idx])), 1e-300)
    err = {nm: None for nm in names}
    for i in idx:
        err[names[i]] = float(abs(log_ad[i] - log_fd[i]) / scale)
    out.fd_gradient, out.fd_error, out.fd_step = fd, err, h
    if any(e > tol for e in err.values() if e is not None):
        out.flags.append("fd_mismatch")
    if np.any(np.asarray(res["valve_openings"]) != out.metrics["valve_openings"]):
        out.flags.append("openings_change")
    if np.any(np.asarray(res["status"]) != 0):
        out.flags.append("solver_failed_fd")


def sensitivity_batch(metric: str, wrt: Sequence[str], values, params: Optional[Params] = None,
                      drive=None, *, model: str = "full", mode: str = "forward",
                      options: Optional[SolveOptions] = None) -> tuple:
    """Gradients at a batch of points in one vmapped, jitted call (no finite-difference check).

    `values` shape `[B, n]` (SI) for the parameters `wrt`, the rest from `params`.
    **Returns:** `(metrics dict of [B] arrays, gradient [B, n] = ∂metric/∂p)` as numpy arrays.
    """
    metric = check_metric(metric)
    names = check_names(wrt)
    mode = _mode(mode)
    opts = options or SolveOptions()
    p = _rebound_base(params if params is not None else Params(), names)
    check_metric_params(metric, p)
    m = model_for(model, p, names)
    vals = np.asarray(values, dtype=float)
    if vals.ndim != 2 or vals.shape[1] != len(names):
        raise ValueError(f"values must have shape [B, {len(names)}], got {vals.shape}")
    _check_points(names, vals)
    copts = _tangent_solver(opts) if mode is Adjoint.FORWARD else opts
    res, g = _batch_value_and_grad(m, as_arrays(p), names, jnp.asarray(vals),
                                   drive if drive is not None else eq41(), metric, mode,
                                   static_options(copts),
                                   jnp.asarray(opts.rtol), jnp.asarray(opts.atol))
    return {k: np.asarray(v) for k, v in res.items()}, np.asarray(g)


__all__ = ["METRICS", "SMOOTH_METRICS", "PIECEWISE_CONSTANT_METRICS", "SolveOptions",
           "Sensitivity", "sensitivity", "sensitivity_batch", "batch_sensitivity",
           "batch_metrics", "check_names", "check_metric", "effective_value", "PARAM_FIELDS"]
