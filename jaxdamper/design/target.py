"""Design to a damper curve: the parameters whose dyno curve (`jaxdamper.dyno`) matches a target.

**Problem.** A target curve gives, at peak speeds vᵢ of a sine test at stroke S, the peak
compression force Tᶜᵢ > 0 and rebound force Tʳᵢ < 0 (`TargetCurve`). Free variables x (damper
parameters, or adjuster positions mapped to parameters by any traceable `param_map`) within
bounds [lo, hi] minimise the weighted relative least squares

    J(x) = Σᵢ wᵢ [(Fᶜᵢ(x)/Tᶜᵢ − 1)² + (Fʳᵢ(x)/Tʳᵢ − 1)²] / Σᵢ 2wᵢ

subject to the optional constraints max Fᶜ ≤ F_max, max |Fʳ| ≤ F_min (smooth, a quadratic
penalty μ·max(0, g)² with g = F/F_lim − 1, μ ×10 while violated) and valve_openings ≤ N at
every speed (a count, piecewise constant: it is a feasibility filter on the starts, not a
gradient term). The reported `curve_rms_relative` is the unweighted RMS of the 2·S relative
errors (docs/cli.md).

**Method: projected Levenberg–Marquardt on the unit box, several starts as one vmapped batch.**
Each variable is mapped to u ∈ [0, 1] (log scale for positive parameters, linear for adjuster
positions); the residuals r(u) (2·S curve terms and the penalty terms) and their Jacobian come
from one forward-mode pass through the vmapped dyno batch (`jax.jacfwd`, diffrax `ForwardMode`:
n tangents, the speeds and the starts as vmapped lanes). The step solves
(JᵀJ + λ·diag(JᵀJ) + λ·10⁻⁹·I)·δ = −Jᵀr with the variables held that sit on a bound and whose
descent direction points out of it; u ← clip(u + δ); a step that lowers the cost is taken and λ
divided by 3, otherwise λ is multiplied by 4. Gauss–Newton converges in a few tens of
iterations where plain gradient steps would need hundreds. The step function is jitted once
(every number traced; `n_traces` counts it).

**What binds, and how far the target is.** At the answer a bound binds when the variable sits on
it and the cost's gradient pushes outward; its `sensitivity` is ∂J/∂u there (what widening that
bound would buy, per unit of its normalised range). `curve_rms_relative`, the per-point
relative errors and the largest one say how far the target is from the reachable set.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import Callable, Optional, Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxdamper.batch import SolveOptions, check_names, model_for, with_values
from jaxdamper.derivatives.sensitivity import _tangent_solver, as_arrays, effective_value
from jaxdamper.dyno import DEFAULT_CYCLES, DEFAULT_STROKE, check_test, curve_metrics
from jaxdamper.params import Params
from jaxdamper.solve import default_solver

__all__ = ["TargetCurve", "Variable", "CurveProblem", "CurveEvaluator", "fit_curve",
           "curve_report"]


@dataclasses.dataclass(frozen=True)
class TargetCurve:
    """A target damper curve: `speeds` [m/s], `force_compression` [N, > 0], `force_rebound`
    [N, < 0], at `stroke` [m, peak-to-peak], `weights` per speed (default 1), `cycles` of the
    dyno test (the last evaluated)."""

    speeds: tuple
    force_compression: tuple
    force_rebound: tuple
    stroke: float = DEFAULT_STROKE
    weights: Optional[tuple] = None
    cycles: int = DEFAULT_CYCLES

    def __post_init__(self):
        check_test(self.stroke, self.speeds, self.cycles)
        n = len(self.speeds)
        for name in ("force_compression", "force_rebound") + (("weights",) if self.weights
                                                               is not None else ()):
            v = getattr(self, name)
            if len(v) != n:
                raise ValueError(f"target {name}: {len(v)} values for {n} speeds: give one per "
                                 "speed")
            for x in v:
                if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                    raise ValueError(f"target {name}: {x!r} is not a finite number")
        if any(f <= 0 for f in self.force_compression):
            raise ValueError("target force_compression: every value must be > 0 (N, peak force "
                             "at + velocity)")
        if any(f >= 0 for f in self.force_rebound):
            raise ValueError("target force_rebound: every value must be < 0 (N, peak force at − "
                             "velocity)")
        if self.weights is not None and (any(w < 0 for w in self.weights)
                                         or sum(self.weights) <= 0):
            raise ValueError("target weights: must be >= 0 with a positive sum")

    @property
    def w(self) -> np.ndarray:
        return np.ones(len(self.speeds)) if self.weights is None else np.array(self.weights,
                                                                                float)


@dataclasses.dataclass(frozen=True)
class Variable:
    """A free variable: `name`, bounds `low` < `high`; `integer` (an adjuster's clicks);
    `scale` `log` (positive physical parameters, the default) or `linear` (positions)."""

    name: str
    low: float
    high: float
    integer: bool = False
    scale: str = "log"

    def __post_init__(self):
        if self.scale not in ("log", "linear"):
            raise ValueError(f"variable {self.name!r}: scale {self.scale!r}, allowed log, linear")
        a, b = self.low, self.high
        if not (math.isfinite(a) and math.isfinite(b) and a < b):
            raise ValueError(f"bounds of {self.name!r}: need low < high (finite), got "
                             f"[{a!r}, {b!r}]")
        if self.scale == "log" and a <= 0:
            raise ValueError(f"bounds of {self.name!r}: need 0 < low on a log scale, got {a!r}")
        if self.integer and (a != int(a) or b != int(b)):
            raise ValueError(f"bounds of integer variable {self.name!r} must be integers, got "
                             f"[{a!r}, {b!r}]")


@dataclasses.dataclass(frozen=True)
class CurveProblem:
    """Match `target` with `variables`; constraints: `force_max_limit` [N] on max Fᶜ,
    `force_min_limit` [N] on max |Fʳ|, `max_openings` valve openings per cycle at every speed."""

    target: TargetCurve
    variables: tuple
    force_max_limit: Optional[float] = None
    force_min_limit: Optional[float] = None
    max_openings: Optional[float] = None

    def __post_init__(self):
        if not self.variables:
            raise ValueError("no free variables: name at least one")
        names = [v.name for v in self.variables]
        dup = [n for n in names if names.count(n) > 1]
        if dup:
            raise ValueError(f"variable {dup[0]!r} is given twice")
        for n in ("force_max_limit", "force_min_limit", "max_openings"):
            v = getattr(self, n)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{n}={v!r} is invalid: must be a finite number > 0")

    @property
    def names(self) -> tuple:
        return tuple(v.name for v in self.variables)

    @property
    def constraint_names(self) -> tuple:
        return tuple(n for n, v in (("force_max", self.force_max_limit),
                                    ("force_min", self.force_min_limit),
                                    ("valve_openings", self.max_openings)) if v is not None)

    def to_unit(self, x) -> np.ndarray:
        x = np.asarray(x, float)
        out = np.empty_like(x)
        for j, v in enumerate(self.variables):
            if v.scale == "log":
                out[..., j] = (np.log(x[..., j]) - math.log(v.low)) / (math.log(v.high)
                                                                        - math.log(v.low))
            else:
                out[..., j] = (x[..., j] - v.low) / (v.high - v.low)
        return out

    def from_unit(self, u):
        """x from u (numpy or traced; elementwise per variable)."""
        xp = np if isinstance(u, np.ndarray) else jnp
        cols = []
        for j, v in enumerate(self.variables):
            if v.scale == "log":
                lo, hi = math.log(v.low), math.log(v.high)
                cols.append(xp.exp(lo + u[..., j] * (hi - lo)))
            else:
                cols.append(v.low + u[..., j] * (v.high - v.low))
        return xp.stack(cols, axis=-1)


def names_map(names: Sequence[str]) -> Callable:
    """The default `param_map`: the variables are parameters of docs/models.md §1."""
    names = check_names(names)
    return lambda base, x: with_values(base, names, x)


class CurveEvaluator:
    """The dyno curve, residuals and constraints of a `CurveProblem` at many points, jitted once:
    `evaluate(U)` (`[B, n]` unit-box points, vmapped, chunked) and `jacobian(U)` (forward mode).

    `param_map(base, x) -> Params` turns the variables into parameters (traceable in x)."""

    def __init__(self, problem: CurveProblem, params: Optional[Params] = None, *,
                 model="full", param_map: Optional[Callable] = None,
                 options: Optional[SolveOptions] = None):
        self.problem = problem
        self.base = params if params is not None else Params()
        self.param_map = param_map if param_map is not None else names_map(problem.names)
        self.custom_map = param_map is not None
        self.model = model_for(model, self.base, problem.names if param_map is None else ()) \
            if isinstance(model, str) else model
        opts = _tangent_solver(options or SolveOptions())
        self.opts = opts
        # plain evaluations (the click sweep) take the primal solver, Tsit5 with its stages
        # written out (`solve.default_solver`): the same method, cheaper a step under vmap
        self.primal_solver = (options.solver if options is not None and options.solver
                              is not None else default_solver())
        t = problem.target
        self.data = (as_arrays(self.base), jnp.asarray(t.stroke), jnp.asarray(t.speeds),
                     jnp.asarray(t.force_compression), jnp.asarray(t.force_rebound),
                     jnp.sqrt(jnp.asarray(t.w / (2.0 * t.w.sum()))), jnp.asarray(opts.rtol),
                     jnp.asarray(opts.atol))
        self.n_traces = 0
        self._eval = eqx.filter_jit(jax.vmap(functools.partial(self._pieces, primal=True),
                                             in_axes=(0, None)))
        self._jac = eqx.filter_jit(jax.vmap(self._pieces_jac, in_axes=(0, None)))

    def _pieces(self, u, data, primal: bool = False):
        self.n_traces += 1  # Python side effect: counts tracings only
        base, stroke, speeds, tfc, tfr, sw, rtol, atol = data
        pb = self.problem
        p = self.param_map(base, pb.from_unit(u))
        m = curve_metrics(self.model, p, stroke, speeds, pb.target.cycles,
                          solver=self.primal_solver if primal else self.opts.solver,
                          rtol=rtol, atol=atol, max_steps=self.opts.max_steps,
                          adjoint=None if primal else diffrax.ForwardMode())
        fc, fr = m["force_compression"], m["force_rebound"]
        r = jnp.concatenate([sw * (fc / tfc - 1.0), sw * (fr / tfr - 1.0)])
        g = []
        if pb.force_max_limit is not None:
            g.append(jnp.max(fc) / pb.force_max_limit - 1.0)
        if pb.force_min_limit is not None:
            g.append(-jnp.min(fr) / pb.force_min_limit - 1.0)
        g = jnp.stack(g) if g else jnp.zeros(0)
        aux = dict(force_compression=fc, force_rebound=fr, energy=m["energy"],
                   valve_openings=m["valve_openings"], status=m["status"],
                   n_steps=m["n_steps"])
        return r, g, aux

    def _pieces_jac(self, u, data):
        def f(u):
            r, g, aux = self._pieces(u, data)
            return (r, g), (r, g, aux)

        (jr, jg), (r, g, aux) = jax.jacfwd(f, has_aux=True)(u)
        return r, g, aux, jr, jg

    def evaluate(self, U, chunk: int = 256) -> dict:
        """Residuals `r` `[B, 2S]`, smooth constraints `g` `[B, m]` and the curve (`aux`) at
        the unit-box points `U` (`[B, n]`), in padded chunks of `chunk` (one compile)."""
        U = np.atleast_2d(np.asarray(U, float))
        chunk = max(1, min(int(chunk), U.shape[0]))
        parts = []
        for s in range(0, U.shape[0], chunk):
            part = U[s:s + chunk]
            pad = chunk - part.shape[0]
            if pad:
                part = np.concatenate([part, np.repeat(part[-1:], pad, axis=0)])
            r, g, aux = self._eval(jnp.asarray(part), self.data)
            parts.append(jax.tree_util.tree_map(lambda a: np.asarray(a)[:chunk - pad],
                                                (r, g, aux)))
        r = np.concatenate([p[0] for p in parts])
        g = np.concatenate([p[1] for p in parts])
        aux = {k: np.concatenate([p[2][k] for p in parts]) for k in parts[0][2]}
        return dict(r=r, g=g, aux=aux)

    def jacobian(self, U):
        r, g, aux, jr, jg = self._jac(jnp.asarray(np.atleast_2d(U)), self.data)
        return (np.asarray(r), np.asarray(g), {k: np.asarray(v) for k, v in aux.items()},
                np.asarray(jr), np.asarray(jg))

    def feasible(self, ev: dict, tol: float = 1e-3) -> np.ndarray:
        """Feasibility of evaluated points: solves succeeded, smooth constraints within `tol`,
        valve openings at most `max_openings` at every speed."""
        ok = np.all(ev["aux"]["status"] == 0, axis=-1)
        if ev["g"].size:
            ok &= np.all(ev["g"] <= tol, axis=-1)
        if self.problem.max_openings is not None:
            ok &= np.all(ev["aux"]["valve_openings"] <= self.problem.max_openings, axis=-1)
        return ok

    def cost(self, ev: dict) -> np.ndarray:
        """J per point (the weighted relative least squares), NaN where a solve failed."""
        c = np.sum(ev["r"] ** 2, axis=-1)
        return np.where(np.all(ev["aux"]["status"] == 0, axis=-1), c, np.nan)


def _lm_step(J, r, lam, U, frozen):
    """One projected LM step per start (numpy): J `[S, m, n]`, r `[S, m]`."""
    S, _, n = J.shape
    delta = np.zeros((S, n))
    for s in range(S):
        free = ~frozen[s]
        if not free.any():
            continue
        Jf = J[s][:, free]
        A = Jf.T @ Jf
        g = Jf.T @ r[s]
        d = np.diag(A)
        M = A + lam[s] * np.diag(d + 1e-9 * max(d.max(), 1e-300))
        try:
            delta[s, free] = -np.linalg.solve(M, g)
        except np.linalg.LinAlgError:
            delta[s, free] = -g / (np.diag(M) + 1e-300)
    return np.clip(U + delta, 0.0, 1.0)


def _full(r, g, jr, jg, mu):
    """Residuals with the penalty terms sqrt(μ)·max(0, g), and their Jacobian."""
    act = (g > 0).astype(float)
    rc = np.sqrt(mu)[:, None] * np.maximum(g, 0.0)
    R = np.concatenate([r, rc], axis=1)
    if jr is None:
        return R, None
    Jc = np.sqrt(mu)[:, None, None] * act[:, :, None] * jg
    return R, np.concatenate([jr, Jc], axis=1)


def fit_curve(problem: CurveProblem, params: Optional[Params] = None, *, model="full",
              param_map: Optional[Callable] = None, options: Optional[SolveOptions] = None,
              starts: int = 4, seed: int = 0, x0: Optional[np.ndarray] = None,
              max_iter: int = 40, tol: float = 1e-6, mu: float = 1e3, cost_tol: float = 1e-12,
              evaluator: Optional[CurveEvaluator] = None,
              callback: Optional[Callable] = None) -> dict:
    """Find the variables whose dyno curve matches `problem.target` (module doc), from
    `starts` starts (start 0 the base values, or `x0` `[S, n]`; the others seeded uniform draws
    in the unit box), integer variables treated as continuous (see `jaxdamper.design.clicks`).
    Stops when every start has stalled (no step lowering J by more than `tol`, relative, three
    times running) or a feasible start has J ≤ `cost_tol` (an exact match: RMS 1e-6).

    **Returns:** dict `x` `[S, n]` final points, `cost` `[S]`, `feasible` `[S]`, `best`,
    `evaluation` (residuals and curve at the final points), `history` (per iteration: cost,
    λ per start), `iterations`, `converged`, `wall_time_s`, `evaluator`.
    """
    ev = evaluator or CurveEvaluator(problem, params, model=model, param_map=param_map,
                                     options=options)
    base = ev.base
    n = len(problem.variables)
    rng = np.random.default_rng(seed)
    if x0 is None:
        if int(starts) < 1:
            raise ValueError(f"starts={starts!r} is invalid: must be an integer >= 1")
        first = []
        if not ev.custom_map:
            first = [np.clip(problem.to_unit([effective_value(base, v.name)
                                              for v in problem.variables]), 0.0, 1.0)]
        U = np.vstack(first + [rng.random(n) for _ in range(int(starts) - len(first))])
    else:
        U = np.clip(problem.to_unit(np.atleast_2d(x0)), 0.0, 1.0)
    S = U.shape[0]
    t0 = time.perf_counter()
    mus = np.full(S, float(mu))
    lam = np.full(S, 1e-2)
    r, g, aux, jr, jg = ev.jacobian(U)
    ok = np.all(aux["status"] == 0, axis=1)
    R, J = _full(r, g, jr, jg, mus)
    cost = np.where(ok, np.sum(R**2, axis=1), np.inf)
    history, converged, it = [], False, 0
    stall = np.zeros(S, int)
    for it in range(1, max_iter + 1):
        grad = np.einsum("smn,sm->sn", J, R)
        frozen = ((U <= 0.0) & (grad > 0)) | ((U >= 1.0) & (grad < 0))
        U_try = _lm_step(J, R, lam, U, frozen)
        r2, g2, aux2, jr2, jg2 = ev.jacobian(U_try)
        R2, J2 = _full(r2, g2, jr2, jg2, mus)
        ok2 = np.all(aux2["status"] == 0, axis=1)
        c2 = np.where(ok2, np.sum(R2**2, axis=1), np.inf)
        acc = c2 < cost
        rel = np.where(acc, (cost - c2) / np.maximum(cost, 1e-300), 0.0)
        stall = np.where(acc & (rel > tol), 0, stall + 1)
        U = np.where(acc[:, None], U_try, U)
        R = np.where(acc[:, None], R2, R)
        J = np.where(acc[:, None, None], J2, J)
        r, g = np.where(acc[:, None], r2, r), np.where(acc[:, None], g2, g)
        jr, jg = np.where(acc[:, None, None], jr2, jr), np.where(acc[:, None, None], jg2, jg)
        aux = {k: np.where(acc[:, None], aux2[k], aux[k]) for k in aux}
        cost = np.where(acc, c2, cost)
        lam = np.where(acc, np.maximum(lam / 3.0, 1e-9), np.minimum(lam * 4.0, 1e12))
        # raise the penalty weight of starts that still violate a smooth constraint
        if g.size and it % 5 == 0:
            viol = np.max(np.maximum(g, 0.0), axis=1)
            grow = viol > 1e-3
            if grow.any():
                mus = np.where(grow, np.minimum(mus * 10.0, 1e9), mus)
                R, J = _full(r, g, jr, jg, mus)
                cost = np.where(np.isfinite(cost), np.sum(R**2, axis=1), cost)
                stall = np.where(grow, 0, stall)
        rec = dict(iteration=it, cost=cost.copy(), lam=lam.copy(),
                   x=problem.from_unit(U), aux={k: v.copy() for k, v in aux.items()})
        history.append(rec)
        if callback is not None:
            callback(rec)
        done = (stall >= 3) | (lam >= 1e12)
        hit = np.isfinite(cost) & (np.sum(r**2, axis=1) <= cost_tol) & ev.feasible(
            dict(r=r, g=g, aux=aux))
        if np.all(done) or hit.any():
            converged = True
            break
    final = dict(r=r, g=g, aux=aux)
    feas = ev.feasible(final) & np.isfinite(cost)
    fit_cost = np.sum(r**2, axis=1)
    pick = np.where(feas, fit_cost, np.inf)
    best = int(np.argmin(pick)) if np.isfinite(pick).any() else int(np.argmin(
        np.where(np.isfinite(cost), cost, np.inf)))
    grad = 2.0 * np.einsum("smn,sm->sn", J, R)  # dJ/du
    return dict(x=problem.from_unit(U), u=U, cost=fit_cost, feasible=feas, best=best,
                evaluation=final, grad=grad, history=history, iterations=it,
                converged=converged, wall_time_s=time.perf_counter() - t0, evaluator=ev)


def binding_bounds(problem: CurveProblem, u, grad, eps: float = 1e-9) -> list:
    """The bounds that bind at the unit-box point `u`: the variable on the bound with the
    cost's gradient `grad` (∂J/∂u) pointing out of the box."""
    out = []
    for j, v in enumerate(problem.variables):
        if u[j] <= eps and grad[j] > 0:
            out.append(dict(name=v.name, bound="low", value=v.low, sensitivity=float(grad[j])))
        elif u[j] >= 1 - eps and grad[j] < 0:
            out.append(dict(name=v.name, bound="high", value=v.high,
                            sensitivity=float(-grad[j])))
    return out


def curve_report(problem: CurveProblem, x, aux_row: dict, g_row=None, u=None, grad=None
                 ) -> dict:
    """The JSON pieces of one design: `curve` (the achieved dyno JSON), `curve_rms_relative`,
    `relative_errors`, `max_relative_error`, `binding_bounds`, `constraints`."""
    t = problem.target
    fc = np.asarray(aux_row["force_compression"], float)
    fr = np.asarray(aux_row["force_rebound"], float)
    ec = fc / np.asarray(t.force_compression) - 1.0
    er = fr / np.asarray(t.force_rebound) - 1.0
    rms = float(np.sqrt(np.mean(np.concatenate([ec, er]) ** 2)))
    curve = dict(stroke=float(t.stroke), speeds=[float(v) for v in t.speeds],
                 frequency=[float(2.0 * v / t.stroke / (2 * math.pi)) for v in t.speeds],
                 force_compression=[float(v) for v in fc], force_rebound=[float(v) for v in fr],
                 energy=[float(v) for v in aux_row["energy"]],
                 valve_openings=[int(v) for v in aux_row["valve_openings"]],
                 protocol="sine", cycles=int(t.cycles))
    cons = {}
    for j, name in enumerate(n for n in problem.constraint_names if n != "valve_openings"):
        lim = problem.force_max_limit if name == "force_max" else problem.force_min_limit
        val = float(np.max(fc)) if name == "force_max" else float(-np.min(fr))
        cons[name] = dict(limit=lim, value=val, active=bool(val >= lim * (1 - 1e-3)))
    if problem.max_openings is not None:
        val = int(np.max(aux_row["valve_openings"]))
        cons["valve_openings"] = dict(limit=problem.max_openings, value=val,
                                      active=bool(val >= problem.max_openings),
                                      holds=bool(val <= problem.max_openings))
    out = dict(params={v.name: (int(round(float(x[j]))) if v.integer else float(x[j]))
                       for j, v in enumerate(problem.variables)},
               curve=curve, curve_rms_relative=rms,
               relative_errors=dict(compression=[float(v) for v in ec],
                                    rebound=[float(v) for v in er]),
               max_relative_error=float(np.max(np.abs(np.concatenate([ec, er])))),
               constraints=cons)
    if u is not None and grad is not None:
        out["binding_bounds"] = binding_bounds(problem, u, grad)
    return out
