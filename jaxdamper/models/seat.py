"""The valve seat inside a model's right-hand side (docs/models.md §2, eq 37).

The valve is closed (X = Ẋ = 0) and held there while A_v|z| <= k·X_c: on the seat (X <= 0,
Ẋ <= 0) the seat reaction cancels any net closing force, so the valve acceleration is
max(F_net, 0)/m_v. A closed valve therefore stays exactly at (0, 0) — every Runge–Kutta stage
sees zero derivatives — and lifts off, with zero velocity, at the instant A_v|z| crosses k·X_c.
The right-hand side is continuous there, so no event is needed. Landing on the seat, a
velocity jump no right-hand side can produce, is the solver's part:
`jaxdamper.solver.SeatedSolver`.
"""

from __future__ import annotations

import jax.numpy as jnp


def seat_acceleration(x, v, acc):
    """Valve acceleration with the seat reaction: on the seat a closing force is cancelled."""
    on_seat = (x <= 0.0) & (v <= 0.0)
    return jnp.where(on_seat, jnp.maximum(acc, 0.0), acc)
