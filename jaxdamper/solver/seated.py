"""The valve seat's landings inside a diffrax solve: `SeatedSolver`.

docs/models.md §2 (eq 37): the valve is closed (X = Ẋ = 0) and held there while A_v|z| <= k·X_c;
it opens when the pressure force exceeds the preload and closes, inelastically, when X returns
to 0. jaxdamper treats the two halves of this differently:

* **Resting on the seat and lifting off** are written into the right-hand side
  (`jaxdamper.models.seat.seat_acceleration`): a closed valve stays exactly at (0, 0) and lifts
  off, with zero velocity, when A_v|z| crosses k·X_c; no event is needed.
* **Landing on the seat** is a velocity jump (inelastic impact), which no right-hand side can
  produce. `SeatedSolver` wraps any diffrax solver: after each step whose valve travel went
  below zero it projects the state back onto the seat (X = 0, Ẋ = 0), and it reports the overshoot
  |X| as a local error, so the step-size controller rejects and shrinks the step until the
  landing is located to within the tolerance (`atol` on the scaled travel).
  `LandingController` (`jaxdamper.solver.landing`) aims those tries: a rejected landing is
  retried at the secant estimate of the landing time, and a step after which a closing valve
  would reach its seat within the next step is cut to end just past it (docs/benchmarks.md:
  55 % fewer step attempts at five chatter points). In a step in which the valve turned
  round, the travel is checked inside the step too (`_dip`: the
  cubic Hermite interpolant through the step's end travels and slopes): a valve that lands
  under a pressure above the preload decelerates below the seat and would come back up within
  one step, an elastic bounce the end state alone cannot see. This is event
  location by step rejection; its error against event-located references is measured in the
  tests (tests/test_references.py, tests/test_metrics_exact.py) and in docs/metrics.md.

**Restitution** (docs/models.md §10, `e_seat`, off unless the model's args carry it): the
landing step's end state is put on the seat with the velocity reversed, Ẋ⁺ = −e·Ẋ⁻, instead of
at rest; a rebound slower than `BOUNCE_MIN` (scaled) lands inelastically, so a bounce train is
finite (no Zeno). The seat's right-hand side needs nothing new: a valve on its seat moving away
from it is in free flight. With `e_seat` absent (or a concrete 0) the code above is untouched.

For derivatives this is benign: the post-impact state (0, 0) does not depend on the parameters,
and the valve flow R(X) vanishes continuously at X = 0, so the solution is Lipschitz in the
parameters through a landing; the discrete projection is differentiated like any `where`.

**Metrics from the integration itself.** With a monitor (`jaxdamper.metrics.PeriodMonitor`
for a prescribed input, `jaxdamper.hosts.core.HostMonitor` for a host), the wrapper also
measures a period while it integrates: after each step it hands the monitor the step's end
points and the wrapped solver's own dense interpolant inside the step at the monitor's
`thetas`, and the monitor updates its running values (extremes of the force, lift-offs, time
off the seat, ...). These running values are carried in the solver state, not in the ODE
state: diffrax keeps the old solver state when it rejects a step, so a rejected step's update
vanishes, and the step-size control (error norm, initial step) and an implicit solver's Newton
system see exactly the model's states.
"""

from __future__ import annotations

import functools
from typing import Any, Optional

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

_WEIGHTS: dict = {}


def interior_states(interp, dense_info, t0, h, thetas):
    """The interpolant at t0 + θ·h for θ in `thetas`.

    Tsit5's interpolant is y0 + Σⱼ bⱼ(θ)·kⱼ (its stage increments kⱼ): at fixed θ the weights
    bⱼ(θ) are constants, computed once here, and the states are plain weighted sums (under
    vmap a dot product per lane would cost more than the whole right-hand side)."""
    cls = type(interp)
    if cls.__name__ == "_Tsit5Interpolation" and isinstance(dense_info, dict):
        if (cls, thetas) not in _WEIGHTS:
            with jax.ensure_compile_time_eval():
                unit = cls(t0=0.0, t1=1.0, y0=jnp.zeros(7), y1=None, k=jnp.eye(7))
                _WEIGHTS[cls, thetas] = np.array([np.asarray(unit.evaluate(th))
                                                  for th in thetas])
        y0, k = dense_info["y0"], dense_info["k"]
        return [y0 + sum(float(w) * k[j] for j, w in enumerate(row) if w != 0.0)
                for row in _WEIGHTS[cls, thetas]]
    return [interp.evaluate(t0 + th * h) for th in thetas]


class SeatedSolver(diffrax.AbstractAdaptiveSolver, diffrax.AbstractWrappedSolver):
    """Wrap a diffrax solver so that valve travel states land inelastically on their seat.

    **Arguments:**
    - `solver`: the wrapped diffrax solver (explicit or implicit).
    - `seats`: tuple of `(x_index, v_index)` pairs into the state vector, one per valve.
    - `overshoot_weight`: factor on the overshoot |X| added to the error estimate (1 = the
      landing is located to within `atol + rtol·|X|` of the scaled travel).
    - `monitor`: optional monitor (`init(t0, y0, args)`, `update(values, t0, t1, y0, y1,
      interior, landed, args, impact)` and `thetas`, the interior points of a step it looks
      at, e.g. `jaxdamper.metrics.PeriodMonitor`); its running values travel in the solver
      state as `(inner_state, values)` (read them with `SaveAt(solver_state=True)`).
    """

    solver: diffrax.AbstractSolver
    seats: tuple = eqx.field(static=True)
    overshoot_weight: float = eqx.field(static=True, default=1.0)
    # diffrax's ForwardMode/DirectAdjoint set `scan_kind` on Runge–Kutta solvers (they cannot
    # jvp through the default checkpointed stage scan); they find this wrapper is one, so it
    # carries the field and `step` passes it on to the wrapped solver.
    scan_kind: Any = None
    monitor: Optional[Any] = None

    @property
    def term_structure(self):
        return self.solver.term_structure

    @property
    def interpolation_cls(self):  # pyright: ignore
        return self.solver.interpolation_cls

    @property
    def term_compatible_contr_kwargs(self):
        return self.solver.term_compatible_contr_kwargs

    def order(self, terms):
        return self.solver.order(terms)

    def strong_order(self, terms):
        return self.solver.strong_order(terms)

    def error_order(self, terms):
        return self.solver.error_order(terms)

    @property
    def root_finder(self):
        return self.solver.root_finder

    @property
    def root_find_max_steps(self):
        return self.solver.root_find_max_steps

    def init(self, terms, t0, t1, y0, args):
        inner = self.solver.init(terms, t0, t1, y0, args)
        if self.monitor is None:
            return inner
        return inner, self.monitor.init(t0, y0, args)

    def func(self, terms, t0, y0, args):
        return self.solver.func(terms, t0, y0, args)

    def _inner(self):
        if self.scan_kind is None or not hasattr(self.solver, "scan_kind"):
            return self.solver
        return eqx.tree_at(lambda s: s.scan_kind, self.solver, self.scan_kind,
                           is_leaf=lambda x: x is None)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        if self.monitor is not None:
            solver_state, values = solver_state
        inner = self._inner()
        kins = None
        if getattr(self.monitor, "takes_inputs", False) and hasattr(inner, "step_sharing"):
            # the input at the monitor's sample times, evaluated with the stages' and read by
            # the monitor (`Tsit5Unrolled.step_sharing`; None where it is not shared)
            times = [t0 + th * (t1 - t0) for th in self.monitor.thetas] + [t1]
            (y1, y_error, dense_info, solver_state, result), kins = inner.step_sharing(
                terms, t0, t1, y0, args, solver_state, made_jump, times)
        else:
            y1, y_error, dense_info, solver_state, result = inner.step(
                terms, t0, t1, y0, args, solver_state, made_jump
            )
        # elementwise over the state vector (masks of the seats' components, no scatter), so
        # the projection fuses with the step's other operations
        n = y1.shape[-1]
        hits = [y1[xi] < 0.0 for xi, _ in self.seats]
        landed = functools.reduce(jnp.logical_or, hits) if hits else jnp.zeros((), dtype=bool)
        # A valve that reaches its seat with a closing velocity and a pressure force above the
        # preload would, under the right-hand side alone, pass through the seat and come back
        # (seat_acceleration only holds a valve at rest): an elastic bounce where the seat is
        # inelastic. A step that carries the whole excursion below the seat ends with X > 0,
        # so the travel inside a step whose valve turned round (closing at t0, opening at t1)
        # is checked too (`_dip`): a dip is reported as a local error, and the step shrinks
        # until it ends below the seat, where it is projected.
        ks = dense_info.get("k") if isinstance(dense_info, dict) else None
        reset = jnp.zeros(y1.shape, dtype=bool)
        err = y_error
        for (xi, vi), hit in zip(self.seats, hits):
            reset = reset | (jnp.asarray(onehot(n, xi, vi)) & hit)
            if err is not None:
                low = y1[xi] if ks is None else jnp.minimum(y1[xi], _dip(y0[xi], y1[xi],
                                                                          ks[0][xi], ks[-1][xi]))
                over = jnp.where(low < 0.0, -low * self.overshoot_weight, 0.0)
                # an overshoot is reported with a minus sign (the error norm squares it, so
                # the step is accepted or rejected exactly as for +over): `LandingController`
                # reads it as "the valve passed its seat by this much" and aims the next try
                # at the landing
                err = jnp.where(jnp.asarray(onehot(n, xi)),
                                jnp.where(over > jnp.abs(err), -over, jnp.abs(err)), err)
                # a valve that ends the step below its seat is put at rest on it: its end
                # velocity is replaced, and the error estimate of that velocity (polluted by
                # the seat's reaction switching on in the stages below the seat) has no say
                err = jnp.where(jnp.asarray(onehot(n, vi)) & hit, 0.0, err)
        y1p = jnp.where(reset, 0.0, y1) if self.seats else y1
        # closing speed of each valve at its landing (scaled units), before the projection
        closing = tuple(jnp.maximum(-y1[vi], 0.0) for _, vi in self.seats)
        e = seat_restitution(args)
        if e is not None and self.seats:
            # restitution (docs/models.md §10): the valve leaves its seat at e times its
            # closing speed; a rebound slower than BOUNCE_MIN (scaled) lands inelastically,
            # which ends every bounce train after finitely many bounces (no Zeno)
            for (_, vi), hit, c in zip(self.seats, hits, closing):
                up = e * c
                up = jnp.where(up >= BOUNCE_MIN, up, 0.0)
                y1p = jnp.where(jnp.asarray(onehot(n, vi)) & hit, up, y1p)
        dense_info = _replace_y1(dense_info, y1p)
        solver_state = _invalidate_fsal(solver_state, landed)
        if self.monitor is not None:
            interp = self.interpolation_cls(t0=t0, t1=t1, **dense_info)
            interior = interior_states(interp, dense_info, t0, t1 - t0, self.monitor.thetas)
            hit_f = tuple(jnp.where(hit, 1.0, 0.0).astype(y1.dtype) for hit in hits)
            values = self.monitor.update(values, t0, t1, y0, y1p, interior, hit_f, args,
                                         closing, *(() if kins is None else (kins,)))
            solver_state = (solver_state, values)
        return y1p, err, dense_info, solver_state, result


# the slowest rebound (in units of the valve's scaled velocity, v_ref = x_ref·ω_v) that a
# seat with restitution lets the valve leave with; a slower one lands inelastically
BOUNCE_MIN = 1e-3


def seat_restitution(args):
    """The coefficient of restitution `e_seat` a model's args carry (a host's args carry the
    damper's as `dargs`), or None: the paper's inelastic seat, left untouched."""
    e = getattr(args, "e_seat", None)
    if e is None and hasattr(args, "dargs"):
        e = getattr(args.dargs, "e_seat", None)
    return e


# where a landing is aimed: this fraction of the travel's tolerance past the seat


def _dip(x0, x1, m0, m1):
    """Lowest valve travel inside a step in which the valve turned round (m0 < 0 < m1), else
    +inf: the cubic Hermite interpolant of the travel through its end values x0, x1 and end
    slopes m0, m1 (per unit of step, h·dX/dt: a Runge-Kutta step's first and last stage
    increments), at the root of the linear interpolant of its slope and at the step's
    quarters. Exact for the parabola the travel follows near its turn (a constant
    acceleration); elementwise and cheap (no interpolation of the other states)."""
    turned = (m0 < 0.0) & (m1 > 0.0)
    theta_root = m0 / jnp.where(turned, m0 - m1, -1.0)

    def hermite(t):
        t2, t3 = t * t, t * t * t
        return ((2 * t3 - 3 * t2 + 1) * x0 + (t3 - 2 * t2 + t) * m0 + (3 * t2 - 2 * t3) * x1
                + (t3 - t2) * m1)

    low = functools.reduce(jnp.minimum, [hermite(t) for t in (theta_root, 0.25, 0.5, 0.75)])
    return jnp.where(turned, low, jnp.inf)


@functools.lru_cache(maxsize=None)
def onehot(n: int, *idx: int) -> np.ndarray:
    m = np.zeros(n, dtype=bool)
    m[list(idx)] = True
    return m


def _replace_y1(dense_info: Any, y1):
    if isinstance(dense_info, dict) and "y1" in dense_info:
        dense_info = dict(dense_info)
        dense_info["y1"] = y1
    return dense_info


def _invalidate_fsal(solver_state: Any, landed):
    # diffrax's Runge–Kutta solvers keep (first_step, f1) for first-same-as-last; after a
    # projection f1 belongs to the unprojected state, so force its re-evaluation.
    if (isinstance(solver_state, tuple) and len(solver_state) == 2
            and (isinstance(solver_state[0], bool)
                 or getattr(solver_state[0], "dtype", None) == jnp.dtype(bool))):
        first, f = solver_state
        return (first | landed, f)
    return solver_state
