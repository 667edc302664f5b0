"""Metrics of one damper over the last input period: the quantities sweeps, sensitivities and
design work with. Everything here is pure JAX (jit, vmap, jvp/grad).

`period_metrics` integrates `periods` input periods from rest and measures the last one,
[t_s, t_end] with t_end = periods·T_in and t_s = t_end − T_in (after the start-up transient).
The metrics are taken by the integration itself (`models.seat.PeriodMonitor`, docs/metrics.md),
not read off an output grid, so they do not depend on any sampling density:

* `energy` [J]: work dissipated over the last period, W = ∫F·ẏ dt (docs/models.md §5), the
  difference of the work state the ODE models carry (integrated by the solver to its
  tolerance) between t_end and t_s (the solve is split at t_s, `solve.solve_period`).
* `force_max`, `force_min` [N]: extremes of F over every accepted step of the last period,
  at the step's ends and inside it from the solver's own interpolant, parabola-refined.
* `valve_open_fraction` [–]: share of the last period with a valve off its seat (X > 0).
* `valve_openings` [1/period]: the solver's own lift-offs in the last period (a valve exactly
  on its seat at the start of a step and off it later in the step; with separate compression
  and rebound valves both count). 1 or 2 is regular blow-off, more is chatter.
* `valve_travel_max` [m]: largest valve lift in the last period.
* `valve_impacts` [1/period]: landings of a valve on its seat in the last period, bounces
  included (docs/models.md §10; `valve_openings` counts only lift-offs after a rest).
* `valve_impact_velocity_max` [m/s]: largest closing speed at a landing in the last period
  (the speed at the end of the step that located the landing, before the seat's projection).
* `n_steps`, `status`: accepted solver steps; 0 = success, else diffrax's result code.

`force_max`/`force_min`/`valve_travel_max` are maxima over steps and differentiate like
`jnp.max`; `energy` is smooth. `valve_open_fraction` and `valve_openings` are piecewise
constant in the parameters (zero derivative almost everywhere; the sensitivities refuse them).
"""

from __future__ import annotations

import warnings
from typing import Optional

import diffrax
import jax.numpy as jnp

from jaxdamper.solve import (
    DEFAULT_ATOL,
    DEFAULT_MAX_STEPS,
    DEFAULT_RTOL,
    default_solver,
    solve_period,
)

METRICS = ("energy", "force_max", "force_min", "valve_open_fraction", "valve_openings",
           "valve_travel_max", "valve_impacts", "valve_impact_velocity_max")
UNITS = {"energy": "J", "force_max": "N", "force_min": "N", "valve_open_fraction": "1",
         "valve_openings": "1/period", "valve_travel_max": "m", "valve_impacts": "1/period",
         "valve_impact_velocity_max": "m/s", "n_steps": "1", "status": "1"}


def last_period_times(period, periods, n_per_period: int):
    """`n_per_period + 1` times spanning the last of `periods` periods, endpoints included
    (for saving a trajectory to plot; the metrics do not use it)."""
    t_end = periods * period
    return jnp.linspace(t_end - period, t_end, n_per_period + 1)


def period_metrics(model, params, drive, *, periods: float = 2.0,
                   n_per_period: Optional[int] = None,
                   solver: Optional[diffrax.AbstractSolver] = None, rtol=DEFAULT_RTOL,
                   atol=DEFAULT_ATOL, max_steps: int = DEFAULT_MAX_STEPS,
                   adjoint: Optional[diffrax.AbstractAdjoint] = None,
                   samples: int = 1) -> dict:
    """Solve `model` (an ODE model object, e.g. `FullModel()`) for `params` over `drive` and
    return the metrics of the last period as a dict of scalars (see module docstring).

    Pure and traceable: vmap it over a batch of `Params`, or differentiate it (jvp for a few
    parameters, grad with the default checkpointed adjoint). Solver failure is reported in
    `status`, never raised, so one failed point of a batch leaves the others intact.
    `n_per_period` is deprecated and ignored (the metrics no longer sample an output grid).
    `samples` (1 or 3): interior points per step at which the monitor looks (docs/metrics.md).
    """
    if n_per_period is not None:
        warnings.warn("period_metrics: n_per_period is ignored; the metrics are taken by the "
                      "integration itself", DeprecationWarning, stacklevel=2)
    if samples not in (1, 3):
        raise ValueError(f"samples={samples!r} is invalid: allowed are 1, 3")
    args = model.make_args(params, drive)
    period = drive.period
    t_end = periods * period
    solver = solver if solver is not None else default_solver()
    y_end, mon, stats = solve_period(model, args, t_end - period, t_end, solver,
                                     jnp.asarray(rtol), jnp.asarray(atol), max_steps, adjoint,
                                     samples)
    res = dict(energy=(y_end[-1] - mon["w_start"]) * args.work_scale,
               force_max=mon["f_max"], force_min=mon["f_min"],
               valve_open_fraction=mon["open_time"] / period,
               valve_openings=mon["openings"], valve_travel_max=mon["x_max"],
               valve_impacts=mon["impacts"], valve_impact_velocity_max=mon["v_impact"])
    res["n_steps"] = stats["n_steps"]
    res["status"] = stats["result"]
    return res
