"""Gradient design with a force-driven host (docs/models.md §10): e.g. the landing gear's
lowest peak deceleration (or highest shock-absorber efficiency) with the stroke used within
the strut's available stroke, over the damper's orifice d, valve spring k, preload x_pre …;
the storey's smallest peak drift under a damper-force limit.

The optimizer is the project's generic one (`jaxdamper.design.auglag.Optimizer`: augmented
Lagrangian with Adam on log-parameters in a box, several starts as one vmapped batch, forward-
mode derivatives through the diffrax solve, compiled once: the design variables and the base
point are traced arguments, the host, its drive and the damper model static). It maximises,
so the objective is −metric for `goal = "min"` and +metric for `"max"`. Constraints are
relative, gⱼ = metricⱼ/limitⱼ − 1 ≤ 0.

`check_host_design` verifies an optimum independently of the optimizer: a local factorial
sweep around it (`engine.host_batch`; no feasible neighbour may be better by more than
`tolerance`) and a re-run at tighter tolerances (the limits must hold).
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
from jaxdamper.hosts.engine import (
    build_host,
    check_damper_model,
    check_drive,
    check_host_metrics,
    host_base_values,
    host_batch,
    host_names,
    host_spec,
    parse_drive,
)

__all__ = ["HostDesignProblem", "HostDesignResult", "HostDesignCheck", "optimize_host_design",
           "check_host_design", "write_host_design", "load_host_design", "HOST_DESIGN_KEYS"]

GOALS = ("min", "max")


@dataclasses.dataclass(frozen=True)
class HostDesignProblem:
    """Optimise `objective` (`goal` "min" or "max") of host `host` over `names` in
    [`lower`, `upper`] (SI) subject to metric ≤ limit for each (metric, limit) in `limits`;
    the setting: the storey's `input` (`engine.parse_drive`), `damper_model`, `t_end` [s]
    (None: the host's default), tolerances, `base` {name: value} (host and damper names)."""

    host: str
    names: tuple
    lower: tuple
    upper: tuple
    limits: tuple = ()
    objective: str = ""
    goal: str = "min"
    input: Optional[str] = None
    damper_model: str = "full"
    t_end: Optional[float] = None
    rtol: float = 1e-6
    atol: float = 1e-8
    max_steps: int = 200_000
    base: tuple = ()

    def __post_init__(self):
        spec = host_spec(self.host)
        if not self.names:
            raise ValueError("no design variables: name at least one parameter")
        allowed = host_names(self.host)
        for n in self.names:
            if n not in allowed or n.startswith("reb_"):
                raise ValueError(f"unknown design variable {n!r} for the {self.host}: allowed "
                                 "names are " + ", ".join(a for a in allowed
                                                          if not a.startswith("reb_")))
        if len(set(self.names)) != len(self.names):
            raise ValueError("a design variable is named twice")
        check_box(self.names, self.lower, self.upper)
        heated = "C_th" in dict(self.base) or "C_th" in self.names
        if self.objective not in spec.allowed_metrics:
            raise ValueError(f"objective {self.objective!r}: allowed are "
                             f"{', '.join(spec.allowed_metrics)}")
        check_host_metrics(self.host, (self.objective,), heated, "objective")
        if self.goal not in GOALS:
            raise ValueError(f"goal={self.goal!r} is invalid: allowed are min, max")
        if not self.limits:
            raise ValueError("no constraints: give at least one metric = limit, e.g. "
                             "stroke_max = 0.25")
        for m, lim in self.limits:
            if m not in spec.allowed_metrics:
                raise ValueError(f"constraint on {m!r}: allowed are "
                                 f"{', '.join(spec.allowed_metrics)}")
            check_host_metrics(self.host, (m,), heated, "constraint")
            if not (math.isfinite(lim) and lim > 0):
                raise ValueError(f"limit {m} <= {lim!r} is invalid: must be a finite number > 0")
        check_damper_model(self.host, self.damper_model)
        object.__setattr__(self, "t_end", check_drive(self.host, self.input, self.t_end))
        base = dict(self.base)
        build_host(self.host, base)
        for n, a, b in zip(self.names, self.lower, self.upper):  # both ends physical
            for v in (a, b):
                try:
                    build_host(self.host, {**base, n: float(v)})
                except ValueError as e:
                    raise ValueError(f"bounds of {n!r} [{a:g}, {b:g}]: {e}") from None

    @property
    def used_metrics(self) -> tuple:
        """The host's metrics and those the objective and the constraints name (a temperature
        metric with self-heating)."""
        used = host_spec(self.host).metrics + (self.objective,) + tuple(c for c, _ in
                                                                       self.limits)
        return tuple(dict.fromkeys(used))

    @property
    def sign(self) -> float:
        """+1 to maximise the metric, −1 to minimise it (the optimizer maximises)."""
        return 1.0 if self.goal == "max" else -1.0


def _fun(problem: HostDesignProblem):
    import diffrax
    import jax.numpy as jnp

    from jaxdamper.hosts.engine import host_point
    from jaxdamper.models.registry import damper_model
    from jaxdamper.solve import default_solver

    spec = host_spec(problem.host)
    host = spec.cls(damper=damper_model(problem.damper_model))
    drive = parse_drive(problem.host, problem.input)
    solver = default_solver()
    names = problem.names

    def fun(x, data):
        base_vals, rtol, atol = data
        vals = dict(base_vals)
        vals.update(zip(names, jnp.exp(x)))
        hp, p = build_host(problem.host, vals)
        m = host_point(problem.host, host, hp, p, drive, problem.t_end, solver=solver,
                       rtol=rtol, atol=atol, max_steps=problem.max_steps,
                       adjoint=diffrax.ForwardMode())
        g = jnp.stack([m[c] / lim - 1.0 for c, lim in problem.limits])
        aux = {k: m[k] for k in problem.used_metrics + ("n_steps", "status")}
        return problem.sign * m[problem.objective], g, aux

    return fun


@dataclasses.dataclass(frozen=True)
class HostDesignResult(HostedDesignResult):
    """An optimized host design (`optimize_host_design`), `design.hosted.HostedDesignResult`'s
    fields: `objective` `[S]` is ±metric (maximised), `objective_value` the metric."""


@dataclasses.dataclass(frozen=True)
class HostDesignCheck(HostedDesignCheck):
    """The check of a host optimum (`check_host_design`), `design.hosted.HostedDesignCheck`'s
    fields; `sweep_best` and `optimum` are the metric."""


def optimize_host_design(problem: HostDesignProblem, *, settings=None, starts: int = 2,
                         seed: int = 0, callback=None) -> HostDesignResult:
    """Run the optimization (module doc). **Returns:** a `HostDesignResult`."""
    import jax.numpy as jnp

    from jaxdamper.design.auglag import Optimizer

    bv = host_base_values(problem.host, dict(problem.base), problem.names)
    x0 = np.log([bv[n] for n in problem.names])
    lo, hi = np.log(problem.lower), np.log(problem.upper)
    x0s = multistart_points(x0, lo, hi, starts, seed)
    data = ({k: jnp.asarray(v) for k, v in bv.items()
             if k not in problem.names and not k.startswith("reb_")},
            jnp.asarray(problem.rtol), jnp.asarray(problem.atol))
    opt = Optimizer(_fun(problem), lo, hi, settings)
    res = dict(opt.run(x0s, data, callback=callback))
    b = res["best"]
    return HostDesignResult(
        **res, names=problem.names,
        params={n: float(v) for n, v in zip(problem.names, np.exp(res["x"][b]))},
        metrics={k: float(v[b]) for k, v in res["aux"].items()},
        objective_value=problem.sign * float(res["objective"][b]), optimizer=opt)


def check_host_design(problem: HostDesignProblem, result, *,
                      steps: Sequence[float] = (0.02, 0.1), tolerance: float = 2e-3,
                      constraint_tol: float = 5e-3) -> HostDesignCheck:
    """Verify an optimum (module doc) given a `HostDesignResult` (or a mapping with its
    `params` and `objective_value`). **Returns:** a `HostDesignCheck`."""
    from jaxdamper.design.energy import factorial_neighbours

    names = problem.names
    vals = factorial_neighbours([result["params"][n] for n in names], problem.lower,
                                problem.upper, steps)
    kw = dict(input=problem.input, damper_model=problem.damper_model, t_end=problem.t_end,
              max_steps=problem.max_steps, metrics=problem.used_metrics)
    sw = host_batch(problem.host, {n: vals[:, i] for i, n in enumerate(names)},
                    dict(problem.base), rtol=problem.rtol, atol=problem.atol, chunk=len(vals),
                    **kw)
    feas = sw["status"] == 0
    for c, lim in problem.limits:
        feas &= sw[c] <= lim
    obj = problem.sign * sw[problem.objective]         # larger is better
    v_opt = result["objective_value"]
    better = feas & (obj > problem.sign * v_opt + tolerance * abs(v_opt))
    # the re-run: the optimum alone at tighter tolerances and a larger step budget
    rest = {k: v for k, v in problem.base if k not in names}
    run = host_batch(problem.host, {n: [result["params"][n]] for n in names}, rest,
                     rtol=min(problem.rtol, 1e-8), atol=min(problem.atol, 1e-10), chunk=1,
                     **{**kw, "max_steps": 4 * problem.max_steps})
    resim = {k: float(v[0]) for k, v in run.items()}
    holds = resim["status"] == 0 and all(resim[c] <= lim * (1 + constraint_tol)
                                         for c, lim in problem.limits)
    no_better = bool(better.sum() == 0)
    best = problem.sign * float(np.max(obj[feas])) if feas.any() else None
    return HostDesignCheck(
        sweep_points=int(len(vals)), sweep_feasible=int(feas.sum()),
        sweep_better=int(better.sum()), sweep_best=best, optimum=v_opt, resim=resim,
        constraint_holds=bool(holds), no_better_neighbour=no_better, tolerance=tolerance,
        constraint_tol=constraint_tol, passed=bool(holds) and no_better)


def write_host_design(out_dir: str, problem: HostDesignProblem, result: HostDesignResult,
                      check: Optional[HostDesignCheck], provenance: Mapping) -> dict:
    """The design report of `jaxdamper optimize` on a host config: `out_dir/result.json`
    (the optimum's params, metrics, objective and goal, limits, iterations, convergence,
    compilations, the check, provenance) and `out_dir/history.csv` (every start's iterate:
    design values, objective metric, constraint metrics), each written atomically.
    **Returns:** the result.json dict."""
    out = dict(model=problem.host, damper_model=problem.damper_model,
               input=problem.input or "", t_end=problem.t_end, params=result["params"],
               metrics=result["metrics"], objective=problem.objective, goal=problem.goal,
               objective_value=result["objective_value"], limits=dict(problem.limits),
               iterations=result["iterations"], converged=bool(result["converged"]),
               n_traces=result["optimizer"].n_traces, wall_time_s=result["wall_time_s"],
               check=None if check is None else dict(check), provenance=dict(provenance))
    return write_design_report(out_dir, out, problem.names, problem.objective,
                               [c for c, _ in problem.limits], result["history"],
                               problem.sign)


HOST_DESIGN_KEYS = ("model", "damper_model", "input", "t_end", "objective", "goal", "rtol",
                    "atol", "max_steps", "variables", "constraints")
DEFAULT_OBJECTIVE = {"drop-test": "acceleration_max_g", "storey": "drift_max"}


def load_host_design(design: Mapping, params: Optional[Mapping] = None,
                     where: str = "design") -> HostDesignProblem:
    """A `HostDesignProblem` from a config's `[design]` table (`model = "drop-test"` or
    `"storey"`): `damper_model`, `input` (the storey's), `t_end`, `objective` (default
    acceleration_max_g / drift_max), `goal` ("min", default, or "max"), `rtol`, `atol`,
    `max_steps`, `[design.variables]` {name = {low, high}}, `[design.constraints]`
    {metric = limit} (metric ≤ limit), and the flat `[params]` base (host and damper names)."""
    from jaxdamper.toml_io import reject_unknown

    reject_unknown(where, design, HOST_DESIGN_KEYS, "key", f" in [{where}]")
    host = design.get("model")
    host_spec(host)
    var = design.get("variables")
    if not isinstance(var, Mapping) or not var:
        raise ValueError(f"[{where}.variables] is missing or empty: give e.g. d = "
                         "{ low = 1e-3, high = 4e-3 }")
    names, lower, upper = [], [], []
    for n, b in var.items():
        if not isinstance(b, Mapping) or set(b) != {"low", "high"}:
            raise ValueError(f"{where}.variables.{n} must be {{ low = …, high = … }}")
        for k in ("low", "high"):
            if isinstance(b[k], bool) or not isinstance(b[k], (int, float)):
                raise ValueError(f"{where}.variables.{n}.{k}={b[k]!r} is invalid: must be a "
                                 "number")
        names.append(n)
        lower.append(float(b["low"]))
        upper.append(float(b["high"]))
    cons = design.get("constraints", {})
    if not isinstance(cons, Mapping):
        raise ValueError(f"[{where}.constraints] must be a table metric = limit")
    for k, v in cons.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{where}.constraints.{k}={v!r} is invalid: must be a number")
    for k, kind in (("input", str), ("damper_model", str), ("goal", str), ("objective", str)):
        if k in design and not isinstance(design[k], kind):
            raise ValueError(f"{where}.{k}={design[k]!r} is invalid: must be a string")
    for k in ("t_end", "rtol", "atol"):
        v = design.get(k)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
            raise ValueError(f"{where}.{k}={v!r} is invalid: must be a number")
    ms = design.get("max_steps", 200_000)
    if isinstance(ms, bool) or not isinstance(ms, int) or ms < 1:
        raise ValueError(f"{where}.max_steps={ms!r} is invalid: must be an integer >= 1")
    params = dict(params or {})
    for k, v in params.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"params.{k}={v!r} is invalid: must be a number")
    kw = {k: design[k] for k in ("damper_model", "input", "t_end", "goal", "rtol", "atol")
          if k in design}
    return HostDesignProblem(host=host, names=tuple(names), lower=tuple(lower),
                             upper=tuple(upper),
                             limits=tuple((k, float(v)) for k, v in cons.items()),
                             objective=design.get("objective", DEFAULT_OBJECTIVE[host]),
                             max_steps=ms, base=tuple(params.items()), **kw)
