"""The best click setting of an adjustable damper for a target curve.

The adjusters of a real damper (e.g. hsc, hsr, lsc, lsr: high/low-speed compression/rebound,
docs/models.md §9) are integer click positions; a fitted adjuster model maps positions to the
damper's parameters (`param_map(base, positions) -> Params`, traceable in the positions, so
that the continuous relaxation has gradients). Any such map works here; the search never looks
inside it.

**Small grids: exhaustive.** When the click grid has at most `exhaustive_limit` settings, every
setting's dyno curve is computed (one vmapped, jitted batch per chunk of `chunk` settings, all
speeds as lanes: one compile) and the settings are ranked by the target's relative least squares
J (`jaxdamper.design.target`), infeasible ones (constraints, valve openings) last.

**Large grids: gradient, rounding, local search.** The positions are relaxed to real numbers and
`fit_curve` (projected Levenberg–Marquardt, several starts) finds continuous optima; each is
rounded to the nearest clicks, and from there a best-improvement local search moves over the
clicks' neighbourhood (every setting within one click in every adjuster, 3ⁿ − 1 of them, one
batch for all starts) until no neighbour is better. Every evaluated setting is kept, so the top
settings come from everything seen. Continuous variables of a mixed problem stay at the best
continuous optimum.
"""

from __future__ import annotations

import itertools
import time
from typing import Optional

import numpy as np

from jaxdamper.design.target import CurveEvaluator, CurveProblem, fit_curve

__all__ = ["click_grid", "grid_size", "search_clicks"]


def _integer_index(problem: CurveProblem) -> list:
    idx = [j for j, v in enumerate(problem.variables) if v.integer]
    if not idx:
        raise ValueError("no integer variable: a click search needs adjusters with integer = true")
    return idx


def grid_size(problem: CurveProblem) -> int:
    """Number of click settings of the integer variables."""
    return int(np.prod([int(problem.variables[j].high - problem.variables[j].low) + 1
                        for j in _integer_index(problem)], dtype=float))


def click_grid(problem: CurveProblem) -> np.ndarray:
    """Every click setting of the integer variables, `[G, n_int]` (the last varies fastest)."""
    axes = [np.arange(int(problem.variables[j].low), int(problem.variables[j].high) + 1)
            for j in _integer_index(problem)]
    return np.array(list(itertools.product(*axes)), float).reshape(-1, len(axes))


class _Cache:
    """Evaluated settings: full variable vectors -> (cost, feasible, curve row)."""

    def __init__(self, problem, ev, chunk):
        self.problem, self.ev, self.chunk = problem, ev, chunk
        self.rows = {}

    def evaluate(self, X: np.ndarray) -> None:
        new = [x for x in {tuple(x) for x in np.asarray(X, float)} if x not in self.rows]
        if not new:
            return
        Xn = np.array(new)
        e = self.ev.evaluate(self.problem.to_unit(Xn), chunk=self.chunk)
        cost = self.ev.cost(e)
        feas = self.ev.feasible(e)
        for i, x in enumerate(new):
            self.rows[x] = (float(cost[i]), bool(feas[i]),
                            {k: v[i] for k, v in e["aux"].items()}, e["g"][i])

    def key(self, x):
        c, f, _, _ = self.rows[tuple(x)]
        return (not f, c if np.isfinite(c) else np.inf)

    def ranked(self):
        return sorted(self.rows, key=self.key)


def search_clicks(problem: CurveProblem, evaluator: CurveEvaluator, *, top: int = 5,
                  exhaustive_limit: int = 20000, chunk: int = 256, starts: int = 4,
                  seed: int = 0, x_continuous: Optional[np.ndarray] = None,
                  max_iter: int = 30, max_moves: int = 50, continuous: Optional[dict] = None
                  ) -> dict:
    """The best click settings for `problem.target` (module doc).

    **Arguments:** `evaluator` the problem's `CurveEvaluator` (its `param_map` maps the
    variables, adjusters included, to parameters); `top` settings to return;
    `exhaustive_limit` the largest grid swept exhaustively; `chunk` settings per vmapped batch;
    `starts`, `seed`, `max_iter` of the continuous relaxation; `continuous` a `fit_curve`
    result to reuse (else it is run here when needed); `x_continuous` the values of the
    continuous variables (default: the relaxation's best, or the variables' midpoints).

    **Returns:** dict `method` (`exhaustive` or `gradient+rounding+local-search`), `grid_size`,
    `evaluated` (settings solved), `top` (list of dicts `x`, `cost`, `feasible`, `aux`, `g`),
    `continuous` (the relaxation's result, if run), `wall_time_s`.
    """
    t0 = time.perf_counter()
    idx = _integer_index(problem)
    n = len(problem.variables)
    G = grid_size(problem)
    cache = _Cache(problem, evaluator, chunk)
    lo = np.array([problem.variables[j].low for j in idx])
    hi = np.array([problem.variables[j].high for j in idx])
    rel = continuous
    if G > exhaustive_limit and rel is None:
        rel = fit_curve(problem, evaluator=evaluator, starts=starts, seed=seed,
                        max_iter=max_iter)
    if x_continuous is None:
        if rel is not None:
            x_continuous = np.asarray(rel["x"][rel["best"]], float)
        else:
            x_continuous = np.array([0.5 * (v.low + v.high) if v.scale == "linear" else
                                     float(np.sqrt(v.low * v.high)) for v in problem.variables])

    def full(P):
        X = np.repeat(np.asarray(x_continuous, float)[None, :], P.shape[0], axis=0)
        X[:, idx] = P
        return X

    if G <= exhaustive_limit:
        method = "exhaustive"
        cache.evaluate(full(click_grid(problem)))
    else:
        method = "gradient+rounding+local-search"
        P = np.clip(np.round(rel["x"][:, idx]), lo, hi)
        cache.evaluate(full(P))
        offs = np.array([o for o in itertools.product((-1, 0, 1), repeat=len(idx)) if any(o)],
                        float)
        current = [tuple(full(p[None])[0]) for p in P]
        for _ in range(max_moves):
            neigh = []
            for x in current:
                p = np.array(x)[idx]
                q = np.clip(p[None, :] + offs, lo, hi)
                neigh.append(full(np.unique(q, axis=0)))
            cache.evaluate(np.concatenate(neigh))
            moved = False
            nxt = []
            for x, nb in zip(current, neigh):
                best = min([tuple(r) for r in nb] + [x], key=cache.key)
                moved |= best != x
                nxt.append(best)
            current = nxt
            if not moved:
                break
    ranked = cache.ranked()[:int(top)]
    out = []
    for x in ranked:
        c, f, aux, g = cache.rows[x]
        out.append(dict(x=np.array(x), cost=c, feasible=f, aux=aux, g=g))
    return dict(method=method, grid_size=G, evaluated=len(cache.rows), top=out,
                continuous=rel, wall_time_s=time.perf_counter() - t0,
                n=n)
