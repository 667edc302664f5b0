"""Gradient-based design: maximise the energy dissipated per cycle under a peak-force limit.

**Problem.** Choose design parameters p (any of docs/models.md §1, e.g. d, k, x_pre, δ, d_v) within
bounds [p_lo, p_hi] to maximise W(p) = ∮F dy over the last input period (docs/models.md §5, the
`energy` of `period_metrics`) subject to force_max(p) ≤ F_lim and, optionally,
|force_min(p)| ≤ F_lim,reb (rebound) and, for a self-heating damper (`C_th`, docs/models.md
§10), T_max(p) ≤ T_lim (`temperature_max`, the peak oil temperature of the last period).

**Method: augmented Lagrangian on log-parameters, Adam inner steps, projected bounds.**

* Variables u ∈ [0, 1]ⁿ, ln p = ln p_lo + u·(ln p_hi − ln p_lo): one Adam step size suits
  parameters of any magnitude; bounds are kept by projection (clip) after every step.
* Constraints in relative form gⱼ = Fⱼ/F_lim,j − 1 ≤ 0, the temperature's relative to the
  allowed rise, g_T = (T_max − T_lim)/(T_lim − T0) ≤ 0 (so `constraint_tol` is a share of the
  rise, not of the absolute temperature); objective scaled J = W/W₀ (W₀ = |W| at the start of
  each run) so that the multipliers are O(1).
* PHR augmented Lagrangian (Hestenes–Powell–Rockafellar, for inequalities):
  L(u; λ, μ) = −J(u) + Σⱼ [max(0, λⱼ + μ gⱼ)² − λⱼ²] / (2μ).
  Every `inner_steps` Adam steps on L the multipliers are updated, λⱼ ← max(0, λⱼ + μ gⱼ), and μ
  is multiplied by `mu_growth` (up to `mu_max`) while the violation has not halved.
  `method = "penalty"` keeps λ = 0 (a quadratic penalty with growing μ) for comparison.
* Value and gradient of (W, g) in one forward-mode pass (`jax.jacfwd`, `diffrax.ForwardMode`;
  n tangents for n design variables).
* Multi-start: S starts (the base point clipped into the bounds, then seeded log-uniform
  draws) run side by side as one vmapped batch; each has its own λ, μ and Adam state.
* The step is `jax.jit`-compiled once per problem structure: parameters, multipliers and
  penalty weight are traced arguments, so no step recompiles (`Optimizer.n_traces` counts
  traces; tests/test_design.py checks it stays 1).

Stopping: after `max_steps` steps, or at a multiplier update where, for the best feasible start,
the objective changed by less than `tol` (relative) since the previous update and the
violation is below `constraint_tol`.

**Checking the answer** (`check_design`): (1) a local sweep, a full factorial of ln p* ± δ (two
sizes δ) clipped to the bounds, solved as one vmapped batch: no feasible neighbour may beat the
optimum by more than `tolerance` (relative); (2) an independent re-simulation with `simulate`
at tighter tolerance, sampled at `samples_per_period` points of the last period: its sampled
force must satisfy the limit to within `constraint_tol` (the optimizer constrains the peak the
monitor takes inside every step, docs/metrics.md; the two differ by the solver tolerance and
O(sample spacing²)).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Optional, Sequence

import diffrax
import jax.numpy as jnp
import numpy as np

from jaxdamper.derivatives.sensitivity import (
    SMOOTH_METRICS,
    SolveOptions,
    _tangent_solver,
    as_arrays,
    batch_metrics,
    check_names,
    effective_value,
    model_for,
    static_options,
    with_values,
)
from jaxdamper.design.auglag import (  # noqa: F401
    METHODS,
    Optimizer,
    OptimizerSettings,
    check_box,
)
from jaxdamper.inputs import eq41
from jaxdamper.metrics import period_metrics
from jaxdamper.params import Params
from jaxdamper.results import MappingResult

# ---- the damper design problem ------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class DesignProblem:
    """Maximise `objective` (a smooth period metric, default `energy` [J]) over `names` within
    `lower`/`upper` (SI) subject to force_max ≤ `force_max_limit` [N] and, if given,
    |force_min| ≤ `force_min_limit` [N] and temperature_max ≤ `temperature_limit` [K] (a
    self-heating damper, `C_th`; the config's `T_limit`)."""

    names: tuple
    lower: tuple
    upper: tuple
    force_max_limit: Optional[float] = None
    force_min_limit: Optional[float] = None
    objective: str = "energy"
    temperature_limit: Optional[float] = None

    def __post_init__(self):
        check_names(self.names)
        if self.objective not in SMOOTH_METRICS:
            raise ValueError(f"objective {self.objective!r}: allowed are "
                             f"{', '.join(SMOOTH_METRICS)}")
        check_box(self.names, self.lower, self.upper)
        for n in ("force_max_limit", "force_min_limit"):
            v = getattr(self, n)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{n}={v!r} is invalid: must be a finite force > 0 (N)")
        v = self.temperature_limit
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ValueError(f"temperature_limit={v!r} is invalid: must be a finite absolute "
                             f"temperature > 0 (K)")
        if (self.force_max_limit is None and self.force_min_limit is None
                and self.temperature_limit is None):
            raise ValueError("no constraint: give a force_max (and/or force_min) limit in N, "
                             "or a temperature limit T_limit in K")

    @property
    def constraint_names(self) -> tuple:
        out = ()
        if self.force_max_limit is not None:
            out += ("force_max",)
        if self.force_min_limit is not None:
            out += ("force_min",)
        if self.temperature_limit is not None:
            out += ("temperature_max",)
        return out

    def check_params(self, p: Params) -> None:
        """A temperature limit needs a self-heating damper above whose start temperature it
        lies (one-line `ValueError` otherwise)."""
        if self.temperature_limit is None:
            return
        if not p.has_heating:
            raise ValueError("a temperature limit (T_limit) needs self-heating: give the heat "
                             "capacity C_th (J/K) in [params] (docs/models.md §10)")
        T0 = float(np.asarray(p.thermal()[3]))
        if not self.temperature_limit > T0:
            raise ValueError(f"T_limit={self.temperature_limit!r} is invalid: must be above "
                             f"the oil's start temperature T0 = {T0:g} K")


def _damper_fun(model, problem: DesignProblem, opts: SolveOptions):
    names = problem.names

    def fun(x, data):
        base, drive, rtol, atol = data
        p = with_values(base, names, jnp.exp(x))
        m = period_metrics(model, p, drive, periods=opts.periods, solver=opts.solver, rtol=rtol,
                           atol=atol, max_steps=opts.max_steps, adjoint=diffrax.ForwardMode())
        g = []
        if problem.force_max_limit is not None:
            g.append(m["force_max"] / problem.force_max_limit - 1.0)
        if problem.force_min_limit is not None:
            g.append(-m["force_min"] / problem.force_min_limit - 1.0)
        if problem.temperature_limit is not None:
            T_lim = problem.temperature_limit
            g.append((m["temperature_max"] - T_lim) / (T_lim - p.thermal()[3]))
        aux = {k: m[k] for k in ("energy", "force_max", "force_min", "valve_openings",
                                 "n_steps", "status", "temperature_max") if k in m}
        return m[problem.objective], jnp.stack(g), aux

    return fun


def optimize_design(problem: DesignProblem, params: Optional[Params] = None, drive=None, *,
                    model: str = "full", options: Optional[SolveOptions] = None,
                    settings: Optional[OptimizerSettings] = None, starts: int = 4,
                    seed: int = 0, callback: Optional[Callable] = None) -> "DesignResult":
    """Run the augmented-Lagrangian design optimization (module doc) from `starts` starts.

    **Returns:** a `DesignResult`.
    """
    opts = options or SolveOptions()
    p = params if params is not None else Params()
    problem.check_params(p)
    m = model_for(model, p, problem.names)
    drive = drive if drive is not None else eq41()
    lo, hi = np.log(problem.lower), np.log(problem.upper)
    if int(starts) < 1:
        raise ValueError(f"starts={starts!r} is invalid: must be an integer >= 1")
    x0 = np.log([effective_value(p, n) for n in problem.names])
    rng = np.random.default_rng(seed)
    x0s = np.vstack([np.clip(x0, lo, hi)] + [lo + rng.random(len(lo)) * (hi - lo)
                                             for _ in range(int(starts) - 1)])
    fun = _damper_fun(m, problem, static_options(_tangent_solver(opts)))
    opt = Optimizer(fun, lo, hi, settings)
    data = (as_arrays(p), drive, jnp.asarray(opts.rtol), jnp.asarray(opts.atol))
    res = opt.run(x0s, data, callback=callback)
    b = res["best"]
    design = {n: float(v) for n, v in zip(problem.names, np.exp(res["x"][b]))}
    return DesignResult(**res, names=problem.names, params=design,
                        energy=float(res["aux"]["energy"][b]),
                        force_max=float(res["aux"]["force_max"][b]),
                        force_min=float(res["aux"]["force_min"][b]), base=p.replace(**design),
                        optimizer=opt,
                        temperature_max=float(res["aux"]["temperature_max"][b])
                        if "temperature_max" in res["aux"] else None)


@dataclasses.dataclass(frozen=True)
class DesignResult(MappingResult):
    """An optimized design (`optimize_design`): the multi-start optimizer's run (`x` `[S, n]`
    final points in ln p, `objective` `[S]`, `constraints` `[S, m]`, `aux` per-start metrics,
    `history`, `iterations`, `converged`, `best` start, `feasible` `[S]`, `wall_time_s`),
    and the best start's `names`, `params` (dict, SI), `energy` [J], `force_max`,
    `force_min` [N], `base` (the full `Params` at the optimum), `optimizer` (its
    `n_traces` counts compilations) and, with a self-heating damper, `temperature_max` [K].
    Mapping access as the dict it replaces."""

    _optional = ("temperature_max",)

    x: Any
    objective: Any
    constraints: Any
    aux: dict
    history: list
    iterations: int
    converged: bool
    best: int
    feasible: Any
    wall_time_s: float
    names: tuple
    params: dict
    energy: float
    force_max: float
    force_min: float
    base: Params
    optimizer: Any
    temperature_max: Optional[float] = None


@dataclasses.dataclass(frozen=True)
class DesignCheck(MappingResult):
    """The check of an optimum (`check_design`, module doc): the local factorial sweep
    (`sweep_points`, `sweep_feasible`, `sweep_best_energy` [J] of the best feasible
    neighbour, `sweep_better`: feasible neighbours better than the optimum by more than
    `tolerance`), the independent re-simulation (`resim_energy` [J], `resim_force_max`,
    `resim_force_min` [N], `resim_status`, with a temperature limit `resim_temperature_max`
    [K]), `constraint_tol`, `optimum_energy`, and the verdicts `constraint_holds`,
    `no_better_neighbour`, `passed`."""

    _optional = ("resim_temperature_max",)

    sweep_points: int
    sweep_feasible: int
    sweep_best_energy: Optional[float]
    sweep_better: int
    tolerance: float
    constraint_tol: float
    optimum_energy: float
    resim_energy: float
    resim_force_max: float
    resim_force_min: float
    resim_status: int
    constraint_holds: bool
    no_better_neighbour: bool
    passed: bool
    resim_temperature_max: Optional[float] = None


def factorial_neighbours(x, lower, upper, steps: Sequence[float]) -> np.ndarray:
    """The neighbours of the point `x` (D positive values) that the optimum checks sweep: for
    each relative step h in `steps`, every corner, edge and face point x·exp(±h or 0, …) of
    the 3^D factorial in log space except x itself, clipped to [lower, upper]; sorted,
    duplicates removed. **Returns:** `[M, D]`."""
    import itertools

    lx = np.log(np.asarray(x, dtype=float))
    lo, hi = np.log(lower), np.log(upper)
    pts = set()
    for h in steps:
        for offs in itertools.product((-h, 0.0, h), repeat=len(lx)):
            if any(offs):
                pts.add(tuple(np.clip(lx + np.array(offs), lo, hi)))
    pts.discard(tuple(lx))
    return np.exp(np.array(sorted(pts)))


def check_design(problem: DesignProblem, result: dict, drive=None, *, model: str = "full",
                 options: Optional[SolveOptions] = None, steps: Sequence[float] = (0.01, 0.05),
                 tolerance: float = 1e-3, constraint_tol: float = 2e-3,
                 samples_per_period: int = 4000) -> dict:
    """Verify an optimum (module doc): local factorial sweep and independent re-simulation.

    **Returns:** a `DesignCheck`.
    """
    from jaxdamper.solve import simulate

    opts = options or SolveOptions()
    drive = drive if drive is not None else eq41()
    names = problem.names
    base = result["base"]
    vals = factorial_neighbours([result["params"][n] for n in names], problem.lower,
                                problem.upper, steps)
    sw = batch_metrics(names, vals, base, drive, model=model, options=opts, chunk=len(vals))
    e_opt = result["energy"]
    feas = (sw["status"] == 0)
    if problem.force_max_limit is not None:
        feas &= sw["force_max"] <= problem.force_max_limit
    if problem.force_min_limit is not None:
        feas &= -sw["force_min"] <= problem.force_min_limit
    if problem.temperature_limit is not None:
        feas &= sw["temperature_max"] <= problem.temperature_limit
    obj = sw[problem.objective]
    v_opt = float(result["objective"][result["best"]])
    better = feas & (obj > v_opt + tolerance * abs(v_opt))
    # independent re-simulation: the public `simulate`, tighter tolerance, finer sampling
    n_per = int(samples_per_period)
    periods = opts.periods
    n_save = int(round(n_per * periods)) + 1
    traj = simulate(base, drive, model=model, periods=periods, n_save=n_save,
                    rtol=min(opts.rtol, 1e-8), atol=min(opts.atol, 1e-10))
    last = slice(n_save - 1 - n_per, n_save)
    f = traj["force"][last]
    resim = dict(resim_energy=float(traj["work"][-1] - traj["work"][n_save - 1 - n_per]),
                 resim_force_max=float(np.max(f)), resim_force_min=float(np.min(f)),
                 resim_status=int(traj.status))
    holds = traj.status == 0
    if problem.force_max_limit is not None:
        holds &= resim["resim_force_max"] <= problem.force_max_limit * (1 + constraint_tol)
    if problem.force_min_limit is not None:
        holds &= -resim["resim_force_min"] <= problem.force_min_limit * (1 + constraint_tol)
    if problem.temperature_limit is not None:
        T_lim, T0 = problem.temperature_limit, float(np.asarray(base.thermal()[3]))
        resim["resim_temperature_max"] = float(np.max(traj["temperature"][last]))
        holds &= resim["resim_temperature_max"] <= T_lim + constraint_tol * (T_lim - T0)
    no_better = bool(better.sum() == 0)
    return DesignCheck(sweep_points=int(len(vals)), sweep_feasible=int(feas.sum()),
                       sweep_best_energy=float(np.max(obj[feas])) if feas.any() else None,
                       sweep_better=int(better.sum()), tolerance=tolerance,
                       constraint_tol=constraint_tol, optimum_energy=e_opt, **resim,
                       constraint_holds=bool(holds), no_better_neighbour=no_better,
                       passed=bool(holds) and no_better)


def optimise_design(*args, **kwargs):
    """Deprecated spelling of `optimize_design` (the CLI's `optimize`); same arguments."""
    import warnings

    warnings.warn("optimise_design is renamed optimize_design", DeprecationWarning, stacklevel=2)
    return optimize_design(*args, **kwargs)
