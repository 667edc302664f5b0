"""Gradient design of the damper (and vehicle) for ride comfort under road-holding and travel
limits: minimise the ISO 2631-1 Wk-weighted RMS body acceleration subject to, e.g.,
rms_tyre_load_ratio ≤ 0.3 and max_travel ≤ a limit, over any vehicle and damper parameters.

The optimizer is the project's generic one (`jaxdamper.design.auglag.Optimizer`: augmented
Lagrangian with Adam on log-parameters in a box, several starts as one vmapped batch, forward-
mode derivatives through the diffrax solve, compiled once): it maximises, so the objective is
−metric. Constraints are relative, gⱼ = metricⱼ/limitⱼ − 1 ≤ 0. The derivatives run through
the road, the vehicle and the damper (valve seat included) by `diffrax.ForwardMode`.

`check_vehicle_design` verifies an optimum independently: a local factorial sweep around it
(`vehicle_batch`, no feasible neighbour may be better by more than `tolerance`) and a
re-simulation with `simulate_vehicle` at tighter tolerances (the limits must hold).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping, Optional, Sequence

import numpy as np

from jaxdamper.design.auglag import check_box
from jaxdamper.design.hosted import (
    HostedDesignCheck,
    HostedDesignResult,
    multistart_points,
    write_design_report,
)
from jaxdamper.vehicle.metrics import (
    DEFAULT_T_END,
    DEFAULT_T_START,
    VEHICLE_METRICS,
    VEHICLE_THERMAL_METRICS,
    check_thermal_metrics,
)

__all__ = ["VehicleDesignProblem", "VehicleDesignResult", "VehicleDesignCheck",
           "optimize_vehicle_design", "check_vehicle_design", "write_vehicle_design",
           "SMOOTH_VEHICLE_METRICS", "load_vehicle_design"]

SMOOTH_VEHICLE_METRICS = tuple(m for m in VEHICLE_METRICS if m != "tyre_lift_off")


@dataclasses.dataclass(frozen=True)
class VehicleDesignProblem:
    """Minimise `objective` over `names` in [`lower`, `upper`] (SI) subject to
    metric ≤ limit for each (metric, limit) in `limits`; the simulation setting: `road` spec,
    `damper_model`, window [`t_start`, `t_end`] [s], tolerances, `base` {name: value}."""

    names: tuple
    lower: tuple
    upper: tuple
    limits: tuple = (("rms_tyre_load_ratio", 0.3),)
    objective: str = "rms_body_acc_wk"
    road: str = "iso8608:C:20"
    damper_model: str = "full"
    t_end: float = DEFAULT_T_END
    t_start: float = DEFAULT_T_START
    rtol: float = 1e-6
    atol: float = 1e-8
    max_steps: int = 200_000
    n_save: int = 2
    base: tuple = ()

    @property
    def used_metrics(self) -> tuple:
        """The metrics a design run computes: the smooth ride metrics and the temperature
        metrics its objective or constraints name."""
        return _used_metrics(self)

    def __post_init__(self):
        from jaxdamper.vehicle.roads import parse_road
        from jaxdamper.vehicle.sweep import ALL_VEHICLE_NAMES, build

        if not self.names:
            raise ValueError("no design variables: name at least one parameter")
        for n in self.names:
            if n not in ALL_VEHICLE_NAMES:
                raise ValueError(f"unknown design variable {n!r}: allowed names are "
                                 f"{', '.join(ALL_VEHICLE_NAMES)}")
        if len(set(self.names)) != len(self.names):
            raise ValueError("a design variable is named twice")
        check_box(self.names, self.lower, self.upper)
        allowed = SMOOTH_VEHICLE_METRICS + VEHICLE_THERMAL_METRICS
        heated = "C_th" in dict(self.base) or "C_th" in self.names
        if self.objective not in allowed:
            raise ValueError(f"objective {self.objective!r}: allowed are "
                             f"{', '.join(allowed)}")
        check_thermal_metrics((self.objective,), heated, "objective")
        for m, lim in self.limits:
            if m not in allowed:
                raise ValueError(f"constraint on {m!r}: allowed are "
                                 f"{', '.join(allowed)}")
            check_thermal_metrics((m,), heated, "constraint")
            if not (math.isfinite(lim) and lim > 0):
                raise ValueError(f"limit {m} <= {lim!r} is invalid: must be a finite number > 0")
        base = dict(self.base)
        build(base)
        for n, a, b in zip(self.names, self.lower, self.upper):  # both ends physical (issue 23)
            for v in (a, b):
                try:
                    build({**base, n: float(v)})
                except ValueError as e:
                    raise ValueError(f"bounds of {n!r} [{a:g}, {b:g}]: {e}") from None
        parse_road(self.road, t_end=self.t_end)


def _used_metrics(problem) -> tuple:
    """The smooth ride metrics and the temperature metrics the objective or a constraint
    names (with self-heating)."""
    named = (problem.objective,) + tuple(c for c, _ in problem.limits)
    return SMOOTH_VEHICLE_METRICS + tuple(m for m in dict.fromkeys(named)
                                          if m in VEHICLE_THERMAL_METRICS)


def _fun(problem: VehicleDesignProblem):
    import diffrax
    import jax.numpy as jnp

    from jaxdamper.solve import default_solver
    from jaxdamper.vehicle.metrics import vehicle_metrics
    from jaxdamper.vehicle.quarter_car import quarter_car
    from jaxdamper.vehicle.sweep import build

    model = quarter_car(problem.damper_model)
    solver = default_solver()
    names = problem.names

    def fun(x, data):
        base_vals, road, rtol, atol = data
        vals = dict(base_vals)
        vals.update(zip(names, jnp.exp(x)))
        v, p = build(vals)
        m = vehicle_metrics(model, v, p, road, t_end=problem.t_end, t_start=problem.t_start,
                            n_save=problem.n_save, solver=solver, rtol=rtol, atol=atol,
                            max_steps=problem.max_steps, adjoint=diffrax.ForwardMode())
        g = jnp.stack([m[c] / lim - 1.0 for c, lim in problem.limits])
        aux = {k: m[k] for k in problem.used_metrics + ("n_steps", "status")}
        return -m[problem.objective], g, aux

    return fun


@dataclasses.dataclass(frozen=True)
class VehicleDesignResult(HostedDesignResult):
    """An optimized quarter-car design (`optimize_vehicle_design`): the multi-start optimizer's
    run (`x` `[S, n]` final points in ln p, `objective` `[S]` (−metric, maximised),
    `constraints` `[S, m]`, `aux` per-start metrics, `history`, `iterations`, `converged`,
    `best` start, `feasible` `[S]`, `wall_time_s`) and the best start's `names`, `params`
    (SI), `metrics` and `objective_value` (the metric, minimised); `optimizer` counts its
    compilations (`n_traces`). Mapping access as the dict it replaces. The fields are
    `design.hosted.HostedDesignResult`'s, shared with the drop test's and the storey's."""


@dataclasses.dataclass(frozen=True)
class VehicleDesignCheck(HostedDesignCheck):
    """The check of a quarter-car optimum (`check_vehicle_design`): the local factorial sweep
    (`sweep_points`, `sweep_feasible`, `sweep_better`: feasible neighbours better by more than
    `tolerance`, `sweep_best`), the optimum's value (`optimum`), the re-simulation's metrics
    (`resim`), `constraint_holds` (within `constraint_tol`), `no_better_neighbour`, `passed`
    (`design.hosted.HostedDesignCheck`'s fields)."""


def optimize_vehicle_design(problem: VehicleDesignProblem, *, settings=None, starts: int = 2,
                            seed: int = 0, callback=None) -> VehicleDesignResult:
    """Run the optimization (module doc). **Returns:** a `VehicleDesignResult`."""
    import jax.numpy as jnp

    from jaxdamper.design.auglag import Optimizer
    from jaxdamper.vehicle.roads import parse_road
    from jaxdamper.vehicle.sweep import _base_values

    if isinstance(starts, bool) or int(starts) < 1:
        raise ValueError(f"starts={starts!r} is invalid: must be an integer >= 1")
    base = dict(problem.base)
    bv = _base_values(base, problem.names)
    x0 = np.log([bv[n] for n in problem.names])
    lo, hi = np.log(problem.lower), np.log(problem.upper)
    x0s = multistart_points(x0, lo, hi, starts, seed)
    road, _ = parse_road(problem.road, t_end=problem.t_end)
    data = ({k: jnp.asarray(v) for k, v in bv.items()
             if k not in problem.names and not k.startswith("reb_")},
            road, jnp.asarray(problem.rtol), jnp.asarray(problem.atol))
    opt = Optimizer(_fun(problem), lo, hi, settings)
    res = dict(opt.run(x0s, data, callback=callback))
    b = res["best"]
    return VehicleDesignResult(
        **res, names=problem.names,
        params={n: float(v) for n, v in zip(problem.names, np.exp(res["x"][b]))},
        metrics={k: float(v[b]) for k, v in res["aux"].items()},
        objective_value=-float(res["objective"][b]), optimizer=opt)


def check_vehicle_design(problem: VehicleDesignProblem, result, *,
                         steps: Sequence[float] = (0.02, 0.1), tolerance: float = 2e-3,
                         constraint_tol: float = 5e-3) -> VehicleDesignCheck:
    """Verify an optimum (module doc) given a `VehicleDesignResult` (or a mapping with its
    `params` and `objective_value`). **Returns:** a `VehicleDesignCheck`."""
    from jaxdamper.design.energy import factorial_neighbours
    from jaxdamper.vehicle.simulate import simulate_vehicle
    from jaxdamper.vehicle.sweep import build, vehicle_batch

    names = problem.names
    vals = factorial_neighbours([result["params"][n] for n in names], problem.lower,
                                problem.upper, steps)
    sw = vehicle_batch({n: vals[:, i] for i, n in enumerate(names)}, dict(problem.base),
                       road=problem.road, damper_model=problem.damper_model,
                       t_end=problem.t_end, t_start=problem.t_start, rtol=problem.rtol,
                       atol=problem.atol, max_steps=problem.max_steps, chunk=len(vals),
                       metrics=problem.used_metrics)
    feas = sw["status"] == 0
    for c, lim in problem.limits:
        feas &= sw[c] <= lim
    obj = sw[problem.objective]
    v_opt = result["objective_value"]
    better = feas & (obj < v_opt - tolerance * abs(v_opt))
    design = dict(problem.base)
    design.update(result["params"])
    v, p = build(design)
    run = simulate_vehicle(v, p, problem.road, damper_model=problem.damper_model,
                           t_end=problem.t_end, t_start=problem.t_start, n_save=4001,
                           rtol=min(problem.rtol, 1e-8), atol=min(problem.atol, 1e-10),
                           max_steps=4 * problem.max_steps)
    holds = run.status == 0 and all(run.metrics[c] <= lim * (1 + constraint_tol)
                                    for c, lim in problem.limits)
    no_better = bool(better.sum() == 0)
    return VehicleDesignCheck(
        sweep_points=int(len(vals)), sweep_feasible=int(feas.sum()),
        sweep_better=int(better.sum()),
        sweep_best=float(np.min(obj[feas])) if feas.any() else None,
        optimum=v_opt, resim={k: (bool(x) if isinstance(x, bool) else float(x))
                              for k, x in run.metrics.items()},
        constraint_holds=bool(holds), no_better_neighbour=no_better, tolerance=tolerance,
        constraint_tol=constraint_tol, passed=bool(holds) and no_better)


def write_vehicle_design(out_dir: str, problem: VehicleDesignProblem,
                         result: VehicleDesignResult, check: Optional[VehicleDesignCheck],
                         provenance: Mapping) -> dict:
    """The design report of `jaxdamper optimize` on a quarter-car config: `out_dir/result.json`
    (docs/cli.md `optimize`: the optimum's params, metrics, objective, limits, iterations,
    convergence, compilations, the check, provenance) and `out_dir/history.csv` (every start's
    iterate: design values, objective metric, constraint metrics), each written atomically.
    **Returns:** the result.json dict."""
    out = dict(model="quarter-car", damper_model=problem.damper_model, road=problem.road,
               params=result["params"], metrics=result["metrics"], objective=problem.objective,
               objective_value=result["objective_value"], limits=dict(problem.limits),
               iterations=result["iterations"], converged=bool(result["converged"]),
               n_traces=result["optimizer"].n_traces, wall_time_s=result["wall_time_s"],
               check=None if check is None else dict(check), provenance=dict(provenance))
    return write_design_report(out_dir, out, problem.names, problem.objective,
                               [c for c, _ in problem.limits], result["history"], -1.0)


DESIGN_KEYS = ("model", "damper_model", "input", "road", "t_end", "t_start", "objective",
               "rtol", "atol", "max_steps", "n_save", "variables", "constraints")


def load_vehicle_design(design: Mapping, params: Optional[Mapping] = None,
                        where: str = "design") -> VehicleDesignProblem:
    """A `VehicleDesignProblem` from a config's `[design]` table (model = "quarter-car"):
    `damper_model`, `input` (the road), `t_end`, `t_start`, `objective` (default
    rms_body_acc_wk, minimised), `rtol`, `atol`, `max_steps`, `n_save`, `[design.variables]`
    {name = {low, high}}, `[design.constraints]` {metric = limit} (metric ≤ limit), and the
    flat `[params]` base."""
    from jaxdamper.toml_io import reject_unknown

    reject_unknown(where, design, DESIGN_KEYS, "key", f" in [{where}]")
    var = design.get("variables")
    if not isinstance(var, Mapping) or not var:
        raise ValueError(f"[{where}.variables] is missing or empty: give e.g. d = "
                         "{ low = 6e-4, high = 2e-3 }")
    names, lower, upper = [], [], []
    for n, b in var.items():
        if not isinstance(b, Mapping) or set(b) != {"low", "high"}:
            raise ValueError(f"{where}.variables.{n} must be {{ low = …, high = … }}")
        names.append(n)
        lower.append(float(b["low"]))
        upper.append(float(b["high"]))
    cons = design.get("constraints", {"rms_tyre_load_ratio": 0.3})
    if not isinstance(cons, Mapping):
        raise ValueError(f"[{where}.constraints] must be a table metric = limit")
    for k, v in cons.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{where}.constraints.{k}={v!r} is invalid: must be a number")
    road = design.get("road", design.get("input", "iso8608:C:20"))
    kw = {k: design[k] for k in ("damper_model", "t_end", "t_start", "objective", "rtol",
                                 "atol", "max_steps", "n_save") if k in design}
    return VehicleDesignProblem(names=tuple(names), lower=tuple(lower), upper=tuple(upper),
                                limits=tuple((k, float(v)) for k, v in cons.items()),
                                road=road, base=tuple((params or {}).items()), **kw)


def optimise_vehicle_design(*args, **kwargs):
    """Deprecated spelling of `optimize_vehicle_design`; same arguments."""
    import warnings

    warnings.warn("optimise_vehicle_design is renamed optimize_vehicle_design",
                  DeprecationWarning, stacklevel=2)
    return optimize_vehicle_design(*args, **kwargs)
