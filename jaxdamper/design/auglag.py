"""The generic optimizer behind `jaxdamper optimize`: maximise an objective under inequality
constraints over a box, several starts at once, by an augmented Lagrangian (PHR) with Adam inner
steps on log-parameters (method: see `jaxdamper.design.energy`). It knows nothing of dampers:
`fun(x, data) -> (objective, constraints, aux)` is any pure JAX function.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Callable, Optional

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

METHODS = ("augmented-lagrangian", "penalty")


# ---- the generic optimizer ----------------------------------------------------------------


def check_box(names, lower, upper) -> None:
    """The optimizer's box in ln p needs one finite 0 < low < high per variable (SI); raises
    ValueError naming the variable otherwise (the damper and the quarter-car designs)."""
    if not (len(lower) == len(upper) == len(names)):
        raise ValueError("one lower and one upper bound per design variable")
    for n, a, b in zip(names, lower, upper):
        if not (math.isfinite(a) and math.isfinite(b) and 0 < a < b):
            raise ValueError(f"bounds of {n!r}: need 0 < low < high (finite, SI), got "
                             f"[{a!r}, {b!r}]")


@dataclasses.dataclass(frozen=True)
class OptimizerSettings:
    """`method` (see module doc), `max_steps`, `learning_rate` (Adam, in the unit box; `b2` its
    second-moment decay, shorter than optax's 0.999 so that the large gradients of an early
    infeasible phase are forgotten within ~10 steps),
    decaying along a cosine to `lr_final`·`learning_rate` at `max_steps`, `inner_steps` between
    multiplier updates, `mu` initial penalty weight, `mu_growth`, `mu_max`, `tol` relative
    change of the objective and `xtol` largest move (unit box) between two updates for
    convergence, `constraint_tol` allowed violation (relative to the limit)."""

    method: str = "augmented-lagrangian"
    max_steps: int = 200
    learning_rate: float = 0.03
    lr_final: float = 1e-3
    b2: float = 0.9
    inner_steps: int = 25
    mu: float = 10.0
    mu_growth: float = 2.0
    mu_max: float = 1e4
    tol: float = 1e-6
    xtol: float = 2e-4
    constraint_tol: float = 1e-3

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}: allowed are {', '.join(METHODS)}")
        for name in ("max_steps", "inner_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}={v!r} is invalid: must be an integer >= 1")
        for name in ("learning_rate", "lr_final", "mu", "tol", "xtol", "constraint_tol",
                     "mu_max"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}={v!r} is invalid: must be a finite number > 0")
        if not (math.isfinite(self.mu_growth) and self.mu_growth >= 1):
            raise ValueError(f"mu_growth={self.mu_growth!r} is invalid: must be a number >= 1")


class Optimizer:
    """Maximise `fun(x, data)[0]` subject to `fun(x, data)[1] <= 0` over the box
    `lower <= x <= upper` (x is, for the damper, ln p), several starts at once.

    `fun(x, data) -> (objective scalar, constraints [m], aux dict of scalars)` must be a pure
    JAX function of `x` (shape `[n]`) and the pytree `data`; it is differentiated in forward
    mode. One jitted, vmapped step serves every iteration (`n_traces` counts its tracings).
    """

    def __init__(self, fun: Callable, lower, upper, settings: Optional[OptimizerSettings] = None):
        self.fun = fun
        self.lower = np.asarray(lower, float)
        self.upper = np.asarray(upper, float)
        if self.lower.shape != self.upper.shape or self.lower.ndim != 1:
            raise ValueError("lower and upper must be 1-D arrays of the same length")
        if not np.all(self.lower < self.upper):
            i = int(np.argmax(~(self.lower < self.upper)))
            raise ValueError(f"bound {i}: lower={self.lower[i]!r} must be < upper="
                             f"{self.upper[i]!r}")
        self.settings = settings or OptimizerSettings()
        st = self.settings
        self.tx = optax.adam(optax.cosine_decay_schedule(st.learning_rate, st.max_steps,
                                                         alpha=st.lr_final), b2=st.b2)
        self.n_traces = 0
        # filter_jit: array leaves of `data` are traced, Python scalars (an input's ω) static.
        self._step = eqx.filter_jit(jax.vmap(self._one_step, in_axes=(0, 0, 0, 0, 0, None)))
        self._eval = eqx.filter_jit(jax.vmap(self._value, in_axes=(0, None)))

    # x = lower + u (upper - lower), u in [0, 1]
    def _x(self, u):
        return jnp.asarray(self.lower) + u * jnp.asarray(self.upper - self.lower)

    def _x_host(self, u):
        return self.lower[None, :] + np.asarray(u) * (self.upper - self.lower)[None, :]

    def _value(self, u, data):
        obj, g, aux = self.fun(self._x(u), data)
        return obj, g, aux

    def _one_step(self, u, opt_state, lam, mu, scale, data):
        self.n_traces += 1  # a Python side effect: runs only when JAX traces the step

        def pieces(u):
            obj, g, aux = self.fun(self._x(u), data)
            return (obj, g), (obj, g, aux)

        (dobj, dg), (obj, g, aux) = jax.jacfwd(pieces, has_aux=True)(u)
        # L = -obj/scale + sum(max(0, lam + mu g)^2 - lam^2) / (2 mu); its gradient:
        act = jnp.maximum(0.0, lam + mu * g)
        grad = -dobj / scale + act @ dg
        lagr = -obj / scale + jnp.sum(act**2 - lam**2) / (2.0 * mu)
        updates, opt_state = self.tx.update(grad, opt_state, u)
        u_new = jnp.clip(optax.apply_updates(u, updates), 0.0, 1.0)
        return u_new, opt_state, dict(objective=obj, constraints=g, lagrangian=lagr,
                                      grad_norm=jnp.linalg.norm(grad), aux=aux)

    def run(self, x0, data, *, callback: Optional[Callable] = None) -> dict:
        """Optimize from the starts `x0` (`[S, n]`, clipped into the box).

        **Returns:** dict with `x` `[S, n]` final points, `objective` `[S]`, `constraints`
        `[S, m]`, `aux` dict of `[S]`, `history` (list of per-iteration dicts of numpy arrays),
        `iterations`, `converged`, `best` (index of the best feasible start, or of the least
        infeasible one), `wall_time_s`.
        """
        st = self.settings
        x0 = np.clip(np.atleast_2d(np.asarray(x0, float)), self.lower, self.upper)
        u = jnp.asarray((x0 - self.lower) / (self.upper - self.lower))
        n_starts = u.shape[0]
        t0 = time.perf_counter()
        obj0, g0, _ = self._eval(u, data)
        scale = jnp.maximum(jnp.abs(obj0), 1e-300)
        lam = jnp.zeros_like(g0)
        mu = jnp.full((n_starts,), float(st.mu))
        opt_state = jax.vmap(self.tx.init)(u)
        history = []
        prev_obj, prev_viol = None, np.max(np.maximum(np.asarray(g0), 0.0), axis=1)
        prev_u = np.asarray(u)
        converged = False
        it = 0
        for it in range(1, st.max_steps + 1):
            u_new, opt_state, info = self._step(u, opt_state, lam, mu, scale, data)
            # `info` belongs to the point before the step (u): record that point.
            rec = dict(iteration=it - 1, x=self._x_host(u),
                       objective=np.asarray(info["objective"]),
                       constraints=np.asarray(info["constraints"]),
                       lagrangian=np.asarray(info["lagrangian"]),
                       grad_norm=np.asarray(info["grad_norm"]), lam=np.asarray(lam),
                       mu=np.asarray(mu), aux={k: np.asarray(v) for k, v in info["aux"].items()})
            history.append(rec)
            if callback is not None:
                callback(rec)
            u = u_new
            if it % st.inner_steps == 0:
                g = rec["constraints"]
                viol = np.max(np.maximum(g, 0.0), axis=1)
                if st.method == "augmented-lagrangian":
                    lam = jnp.maximum(0.0, lam + mu[:, None] * jnp.asarray(g))
                grow = (viol > st.constraint_tol) & (viol > 0.5 * prev_viol)
                mu = jnp.where(jnp.asarray(grow), jnp.minimum(mu * st.mu_growth, st.mu_max), mu)
                prev_viol = viol
                obj = rec["objective"]
                feas = viol <= st.constraint_tol
                moved = np.max(np.abs(np.asarray(u) - prev_u), axis=1)
                if prev_obj is not None and np.any(feas):
                    rel = np.abs(obj - prev_obj) / np.maximum(np.abs(prev_obj), 1e-300)
                    b = int(np.argmax(np.where(feas, obj, -np.inf)))
                    if rel[b] < st.tol and moved[b] < st.xtol:
                        converged = True
                        break
                prev_obj, prev_u = obj, np.asarray(u)
        obj, g, aux = self._eval(u, data)
        obj, g = np.asarray(obj), np.asarray(g)
        final = dict(iteration=it, x=self._x_host(u), objective=obj, constraints=g,
                     lagrangian=np.full(n_starts, np.nan), grad_norm=np.full(n_starts, np.nan),
                     lam=np.asarray(lam), mu=np.asarray(mu),
                     aux={k: np.asarray(v) for k, v in aux.items()})
        history.append(final)
        if callback is not None:
            callback(final)
        viol = np.max(np.maximum(g, 0.0), axis=1) if g.size else np.zeros(n_starts)
        feas = viol <= st.constraint_tol
        best = int(np.argmax(np.where(feas, obj, -np.inf))) if np.any(feas) else int(
            np.argmin(viol))
        return dict(x=final["x"], objective=obj, constraints=g, aux=final["aux"],
                    history=history, iterations=it, converged=converged, best=best,
                    feasible=feas, wall_time_s=time.perf_counter() - t0)
