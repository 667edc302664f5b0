"""The quarter-car's call of the solver core: `jaxdamper.solve.solve_ode` (same solvers, same
`SeatedSolver` valve seats, tolerances traced) with a largest step `dtmax`.

Why a largest step: a vehicle standing still on a flat road ahead of a bump has zero
derivatives, so an adaptive controller lengthens its steps without bound and can step over the
whole bump without ever evaluating the right-hand side on it. `dtmax` (default 5 ms, 18 steps
per wheel-hop period of the default truck corner) keeps every road feature longer than a few
ms in view; it costs nothing on rough roads, where the accuracy limits the step far below it.
"""

from __future__ import annotations

from typing import Optional

import diffrax

from jaxdamper.solve import DEFAULT_MAX_STEPS, solve_ode

__all__ = ["DEFAULT_DTMAX", "solve_vehicle"]

DEFAULT_DTMAX = 5e-3


def solve_vehicle(model, args, ts, solver, rtol, atol, max_steps: int = DEFAULT_MAX_STEPS,
                  adjoint: Optional[diffrax.AbstractAdjoint] = None, t0=None,
                  dtmax=DEFAULT_DTMAX):
    """Integrate the `QuarterCar` `model` with `args` from `t0` (default `ts[0]`), save at `ts`:
    `jaxdamper.solve.solve_ode` with the largest step `dtmax`.

    **Returns:** `(states [n, n_state], outputs dict of [n] arrays, stats dict)` as
    `jaxdamper.solve.solve_ode`; never raises on solver failure (check `stats["result"]`).
    """
    return solve_ode(model, args, ts, solver, rtol, atol, max_steps, adjoint, t0, dtmax=dtmax)
