"""Metrics of one damper over the last input period: the quantities sweeps, sensitivities and
design work with. Everything here is pure JAX (jit, vmap, jvp/grad).

`period_metrics` integrates `periods` input periods from rest and measures the last one,
[t_s, t_end] with t_end = periods·T_in and t_s = t_end − T_in (after the start-up transient).
The metrics are taken by the integration itself (`jaxdamper.metrics.monitor.PeriodMonitor`,
docs/metrics.md),
not read off an output grid, so they do not depend on any sampling density:

* `energy` [J]: work dissipated over the last period, W = ∫F·ẏ dt (docs/models.md §5), the
  difference of the work state the ODE models carry (integrated by the solver to its
  tolerance) between t_end and t_s (the solve is split at t_s, `solve_period`).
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
* `temperature_max` [K]: with self-heating only (`C_th`, docs/models.md §10; absent from the
  metrics otherwise): the largest oil temperature in the last period, over every accepted
  step's ends and interior samples, parabola-refined (as the force);
  `temperature_end` [K]: the oil temperature at t_end; `temperature_rise` [K]: T(t_end) − T0,
  the rise over the whole run from rest (`periods` periods).
* `n_steps`, `status`: accepted solver steps; a `jaxdamper.solver.Status` code (0 = success).

`force_max`/`force_min`/`valve_travel_max`/`temperature_max` are maxima over steps and
differentiate like `jnp.max`; `energy`, `temperature_end` and `temperature_rise` are smooth.
`valve_open_fraction` and `valve_openings` are piecewise constant in the parameters
(zero derivative almost everywhere; the sensitivities refuse them).
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from typing import Any, Optional

import diffrax
import equinox as eqx
import jax.numpy as jnp

from jaxdamper.metrics.monitor import PeriodMonitor
from jaxdamper.models.coupling import damper_temperature
from jaxdamper.results import MappingResult
from jaxdamper.solve import (
    DEFAULT_ATOL,
    DEFAULT_MAX_STEPS,
    DEFAULT_RTOL,
    as_traced,
    step_controller,
)
from jaxdamper.solver import SeatedSolver, Tsit5Unrolled
from jaxdamper.solver.choice import default_solver, solver_for_adjoint
from jaxdamper.solver.lean import LEAN_MIN_LANES, batch_lanes, lean_solve
from jaxdamper.solver.status import status_code

METRICS = ("energy", "force_max", "force_min", "valve_open_fraction", "valve_openings",
           "valve_travel_max", "valve_impacts", "valve_impact_velocity_max")
UNITS = {"energy": "J", "force_max": "N", "force_min": "N", "valve_open_fraction": "1",
         "valve_openings": "1/period", "valve_travel_max": "m", "valve_impacts": "1/period",
         "valve_impact_velocity_max": "m/s", "n_steps": "1", "status": "1",
         "temperature_max": "K", "temperature_end": "K", "temperature_rise": "K"}
# the metrics of a self-heating damper (`C_th`): present only then (docs/models.md §10)
THERMAL_METRICS = ("temperature_max", "temperature_end", "temperature_rise")


def check_heated(metrics, heated: bool, what: str = "metric",
                 give: str = "with the damper's parameters") -> None:
    """A temperature metric (`THERMAL_METRICS`) exists only with self-heating: a one-line
    `ValueError` naming the first one of `metrics` when the damper is not `heated` (C_th not
    given; `give` says where it goes)."""
    hot = next((m for m in metrics if m in THERMAL_METRICS), None)
    if hot is not None and not heated:
        raise ValueError(f"{what} {hot!r} needs self-heating: give C_th (J/K) {give} "
                         "(docs/models.md §10.3)")


def solve_period(model, args, t_s, t_end, solver, rtol, atol,
                 max_steps: int = DEFAULT_MAX_STEPS,
                 adjoint: Optional[diffrax.AbstractAdjoint] = None, samples: int = 1):
    """Integrate `model` from 0 to `t_end` and measure [t_s, t_end] during the solve
    (`jaxdamper.metrics.monitor.PeriodMonitor`): nothing is saved but the state at t_s and t_end.

    Two solves: 0 → t_s without the monitor (the start-up transient, at the bare solver's
    cost; skipped when t_s = 0), then t_s → t_end with it, so the monitor's work is paid only
    in the measured period and the work state at t_s is the solver's own value there.
    `max_steps` bounds each of the two.

    **Returns:** `(end state, monitor values dict, stats dict)`; the values include `y_start`
    (the state at t_s) and `w_start` (its work state); stats as `_solve_ode` (the steps of
    both solves; the first failure's code).
    """
    args = as_traced(args)
    t_s_a, t_end_a = jnp.asarray(t_s, float), jnp.asarray(t_end, float)
    solver = with_loop(solver, args, t_s_a, t_end_a, rtol, atol)
    return _solve_period(model, args, t_s_a, t_end_a, solver, rtol, atol, max_steps, adjoint,
                         samples, not (isinstance(t_s, (int, float)) and t_s == 0))


def with_loop(solver, *traced):
    """`solver` with its integration loop chosen: a `Tsit5Unrolled()` (its `lean` None) gets
    an explicit `lean` from `lean_by_default`, by the lanes the arrays `traced` (the solve's
    traced inputs) are vmapped over; any other solver is returned as it is. Called outside
    `_solve_period`'s jit, which is traced at one lane's shapes even under vmap: every caller
    of `_solve_period` (`solve_period`, `jaxdamper.dyno.cycle_metrics`) passes its solver
    through here."""
    if isinstance(solver, Tsit5Unrolled) and solver.lean is None:
        return dataclasses.replace(solver, lean=lean_by_default(lambda: batch_lanes(traced)))
    return solver


def lean_by_default(lanes) -> bool:
    """The loop of a `Tsit5Unrolled()` (its `lean` None): `JAXDAMPER_LEAN=0` diffrax's,
    `JAXDAMPER_LEAN=1` the lean one (read at trace time); otherwise by the lanes of the vmap
    the solve is traced under (`lanes()`, `jaxdamper.solver.lean.batch_lanes`): the lean loop
    from `LEAN_MIN_LANES` lanes (the sweeps' chunks, the dyno's speeds, the design's starts),
    diffrax's loop for one point (or 2–3), where the lean loop is ~2x slower a step."""
    env = os.environ.get("JAXDAMPER_LEAN")
    if env in ("0", "1"):
        return env == "1"
    return lanes() >= LEAN_MIN_LANES


def use_lean(solver, adjoint) -> bool:
    """Whether `_solve_period` runs `jaxdamper.solver.lean` (one lean while loop, the stages
    component by component) instead of `diffrax.diffeqsolve`: for `Tsit5Unrolled(lean=True)`
    (`solve_period` resolves a `Tsit5Unrolled()` by `lean_by_default`: by lane count), without
    reverse mode (adjoint None or `diffrax.ForwardMode`): the path of the sweep's kernel and of
    vmapped `period_metrics`."""
    if not isinstance(solver, Tsit5Unrolled):
        return False
    on = solver.lean if solver.lean is not None else lean_by_default(lambda: 1)
    return on and (adjoint is None or isinstance(adjoint, diffrax.ForwardMode))


@eqx.filter_jit
def _solve_period(model, args, t_s, t_end, solver, rtol, atol, max_steps, adjoint,
                  samples, transient: bool = True):
    controller = step_controller(model, rtol, atol)
    lean = use_lean(solver, adjoint)
    if lean:
        # the stages as [lanes] arrays under vmap (`Tsit5Unrolled.by_component`)
        solver = dataclasses.replace(solver, by_component=True)
    solver, adjoint = solver_for_adjoint(solver, adjoint)
    term = diffrax.ODETerm(model.rhs)
    y0 = model.initial_state(args)

    def solve(solver, t0, t1, y0, with_state):
        if lean:
            y1, state, n_acc, n_rej, code = lean_solve(term, solver, controller, t0, t1, y0,
                                                       args, max_steps)
            return y1, state, n_acc, n_rej, code
        sol = diffrax.diffeqsolve(
            term, solver, t0=t0, t1=t1, dt0=None, y0=y0, args=args,
            saveat=diffrax.SaveAt(t1=True, solver_state=with_state),
            stepsize_controller=controller, max_steps=max_steps, throw=False, adjoint=adjoint,
        )
        return (sol.ys[-1], sol.solver_state, sol.stats["num_accepted_steps"],
                sol.stats["num_rejected_steps"], status_code(sol.result))

    n_steps = n_rejected = 0
    result = jnp.zeros((), jnp.int32)
    if transient:
        first = SeatedSolver(solver, seats=model.seats) if model.seats else solver
        y0, _, n_steps, n_rejected, result = solve(first, jnp.zeros_like(t_end), t_s, y0,
                                                   False)
    # each valve's lift at the solver's resolution (atol on its scaled travel)
    tol_state = jnp.zeros_like(y0[:-1])
    for xi, _ in model.seats:
        tol_state = tol_state.at[xi].set(atol)
    lift_thr = tuple(model.valve_lifts(tol_state, args)) if model.seats else ()
    monitor = PeriodMonitor(model, lift_thr, samples)
    y1, (_, values), n_acc, n_rej, code = solve(
        SeatedSolver(solver, seats=model.seats, monitor=monitor), t_s, t_end, y0, True)
    values = dict(values, w_start=y0[-1], y_start=y0)
    stats = dict(n_steps=n_steps + n_acc, n_rejected=n_rejected + n_rej,
                 result=jnp.where(result != 0, result, code))
    return y1, values, stats


class PeriodMetrics(MappingResult, eqx.Module):
    """The metrics of the last period (module docstring): a pytree of scalars (of arrays under
    `jax.vmap`), read as attributes or as a mapping (`m["energy"]`, `m.keys()`,
    `m.to_dict()`). `status` is a `jaxdamper.solver.Status` code. The `THERMAL_METRICS` are
    None (and absent from the mapping) without self-heating."""

    _optional = THERMAL_METRICS

    energy: Any
    force_max: Any
    force_min: Any
    valve_open_fraction: Any
    valve_openings: Any
    valve_travel_max: Any
    valve_impacts: Any
    valve_impact_velocity_max: Any
    n_steps: Any
    status: Any
    temperature_max: Any = None
    temperature_end: Any = None
    temperature_rise: Any = None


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
                   samples: int = 1) -> PeriodMetrics:
    """Solve `model` (an ODE model object, e.g. `FullModel()`) for `params` over `drive` and
    return the metrics of the last period, a `PeriodMetrics` (see module docstring).

    Pure and traceable: vmap it over a batch of `Params`, or differentiate it (jvp for a few
    parameters; grad with `adjoint=diffrax.RecursiveCheckpointAdjoint()`, `jaxdamper.solver`
    picks the matching default solver). Solver failure is reported in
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
    solver = solver if solver is not None else default_solver(adjoint=adjoint)
    y_end, mon, stats = solve_period(model, args, t_end - period, t_end, solver,
                                     jnp.asarray(rtol), jnp.asarray(atol), max_steps, adjoint,
                                     samples)
    thermal = {}
    if "T_max" in mon:
        T_end = damper_temperature(y_end[:-1], args)
        thermal = dict(temperature_max=mon["T_max"], temperature_end=T_end,
                       temperature_rise=T_end - args.th[3])
    return PeriodMetrics(energy=(y_end[-1] - mon["w_start"]) * args.work_scale,
                         force_max=mon["f_max"], force_min=mon["f_min"],
                         valve_open_fraction=mon["open_time"] / period,
                         valve_openings=mon["openings"], valve_travel_max=mon["x_max"],
                         valve_impacts=mon["impacts"], valve_impact_velocity_max=mon["v_impact"],
                         n_steps=stats["n_steps"], status=stats["result"], **thermal)
