"""What every force-driven host shares (docs/models.md §10, the paper's use ii): the damper's
states inside the host's state vector, the seat indices shifted, the solve with the seat
treatment of `jaxdamper.solver.SeatedSolver` and a monitor that takes the host's peaks from
the integration.

A host is a `jaxdamper.models.coupling.AbstractHost` (a `damper`, `N_HOST` leading states of
its own and trailing integrals; `make_args`, `initial_state`, `rhs`, `outputs`) with
`peaks(t, y, args)` (a dict of the
quantities whose running maxima the monitor keeps, plus `stroke` and `energy`: the energy
at the largest stroke is kept too, the landing-gear engineer's energy to maximum stroke).
"""

from __future__ import annotations

from typing import Any

import diffrax
import equinox as eqx
import jax.numpy as jnp

from jaxdamper.metrics.monitor import THETAS, refined_max
from jaxdamper.models.coupling import damper_initial, force_split, shifted_seats  # noqa: F401
from jaxdamper.solve import DEFAULT_MAX_STEPS, as_traced, step_controller
from jaxdamper.solver import SeatedSolver
from jaxdamper.solver.status import status_code

GRAVITY = 9.80665  # m/s^2 (standard gravity)
_BIG = 1e300


class HostMonitor(eqx.Module):
    """Running maxima of `host.peaks` over every step (end points and the interpolant at the
    step's middle), like `jaxdamper.metrics.PeriodMonitor` for a prescribed input; rejected steps'
    updates vanish with the solver state diffrax discards."""

    host: Any = eqx.field(static=True)
    samples: int = eqx.field(static=True, default=1)

    @property
    def thetas(self) -> tuple:
        return THETAS[self.samples]

    def init(self, t0, y0, args) -> dict:
        pk = self.host.peaks(t0, y0, args)
        out = {k: v for k, v in pk.items() if k != "energy"}
        out["energy_at_stroke"] = pk["energy"]
        return out

    def update(self, m, t0, t1, y0, y1, interior, landed, args, impact=None) -> dict:
        h = t1 - t0
        ts = [t0] + [t0 + th * h for th in self.thetas] + [t1]
        pks = [self.host.peaks(t, y, args) for t, y in zip(ts, [y0, *interior, y1])]
        out = dict(m)
        for k in pks[0]:
            if k != "energy":
                out[k] = jnp.maximum(m[k], refined_max([pk[k] for pk in pks]))
        # the energy at the deepest sample of the step, if it is deeper than before
        best_s, best_e = pks[0]["stroke"], pks[0]["energy"]
        for pk in pks[1:]:
            deeper = pk["stroke"] > best_s
            best_s = jnp.where(deeper, pk["stroke"], best_s)
            best_e = jnp.where(deeper, pk["energy"], best_e)
        out["energy_at_stroke"] = jnp.where(best_s > m["stroke"], best_e,
                                            m["energy_at_stroke"])
        return out


def solve_host(host, args, ts, solver=None, rtol=1e-6, atol=1e-8,
               max_steps: int = DEFAULT_MAX_STEPS, adjoint=None):
    """Integrate `host` with `args` and save at `ts`; the peaks come from the integration
    (`HostMonitor`). `adjoint`: diffrax's (default `RecursiveCheckpointAdjoint`;
    `diffrax.ForwardMode()` for forward-mode derivatives, as the engines of
    `jaxdamper.hosts.engine` take them). Returns (states [n, ·], outputs dict, peaks dict,
    stats dict)."""
    args = as_traced(args)
    solver = solver if solver is not None else diffrax.Tsit5()
    adjoint = adjoint if adjoint is not None else diffrax.RecursiveCheckpointAdjoint()
    return _solve_host(host, args, jnp.asarray(ts, float), solver, jnp.asarray(rtol),
                       jnp.asarray(atol), int(max_steps), adjoint)


@eqx.filter_jit
def _solve_host(host, args, ts, solver, rtol, atol, max_steps, adjoint):
    import jax

    monitor = HostMonitor(host)
    seated = SeatedSolver(solver, seats=host.seats, monitor=monitor)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(host.rhs), seated, t0=ts[0], t1=ts[-1], dt0=None,
        y0=host.initial_state(args), args=args,
        saveat=diffrax.SaveAt(ts=ts, solver_state=True),
        stepsize_controller=step_controller(host, rtol, atol), max_steps=max_steps,
        adjoint=adjoint, throw=False)
    _, peaks = sol.solver_state
    outputs = jax.vmap(host.outputs, in_axes=(0, 0, None))(ts, sol.ys, args)
    stats = dict(n_steps=sol.stats["num_accepted_steps"],
                 n_rejected=sol.stats["num_rejected_steps"], result=status_code(sol.result))
    return sol.ys, outputs, peaks, stats
