"""The quarter-car's call of the solver core: `jaxdamper.solve`'s diffrax setup (same solvers,
same `SeatedSolver` valve seats, tolerances traced), plus a largest step `dtmax`.

Why a largest step: a vehicle standing still on a flat road ahead of a bump has zero
derivatives, so an adaptive controller lengthens its steps without bound and can step over the
whole bump without ever evaluating the right-hand side on it. `dtmax` (default 5 ms, 18 steps
per wheel-hop period of the default truck corner) keeps every road feature longer than a few
ms in view; it costs nothing on rough roads, where the accuracy limits the step far below it.
"""

from __future__ import annotations

from typing import Optional

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from jaxdamper.models.seat import SeatedSolver
from jaxdamper.solve import DEFAULT_MAX_STEPS, _result_code, as_traced, solver_for_adjoint

__all__ = ["DEFAULT_DTMAX", "solve_vehicle"]

DEFAULT_DTMAX = 5e-3


def solve_vehicle(model, args, ts, solver, rtol, atol, max_steps: int = DEFAULT_MAX_STEPS,
                  adjoint: Optional[diffrax.AbstractAdjoint] = None, t0=None,
                  dtmax=DEFAULT_DTMAX):
    """Integrate the `QuarterCar` `model` with `args` from `t0` (default `ts[0]`), save at `ts`.

    **Returns:** `(states [n, n_state], outputs dict of [n] arrays, stats dict)` as
    `jaxdamper.solve.solve_ode`; never raises on solver failure (check `stats["result"]`).
    """
    args = as_traced(args)
    return _solve(model, args, ts, solver, rtol, atol, max_steps, adjoint, t0,
                  jnp.asarray(dtmax, dtype=jnp.float64))


@eqx.filter_jit
def _solve(model, args, ts, solver, rtol, atol, max_steps, adjoint, t0, dtmax):
    solver, adjoint = solver_for_adjoint(solver, adjoint)
    solver = SeatedSolver(solver, seats=model.seats) if model.seats else solver
    controller = diffrax.PIDController(rtol=rtol, atol=atol, dtmax=dtmax)
    t_start = ts[0] if t0 is None else t0
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(model.rhs), solver, t0=t_start, t1=ts[-1],
        dt0=jnp.minimum(dtmax, 1e-4), y0=model.initial_state(args), args=args,
        saveat=diffrax.SaveAt(ts=ts), stepsize_controller=controller, max_steps=max_steps,
        throw=False, adjoint=adjoint,
    )
    outputs = jax.vmap(model.outputs, in_axes=(0, 0, None))(ts, sol.ys, args)
    stats = dict(n_steps=sol.stats["num_accepted_steps"],
                 n_rejected=sol.stats["num_rejected_steps"], result=_result_code(sol.result))
    return sol.ys, outputs, stats
