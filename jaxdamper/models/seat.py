"""The valve seat: exact hybrid semantics inside a diffrax solve.

docs/models.md §2 (eq 37): the valve is closed (X = Ẋ = 0) and held there while A_v|z| <= k·X_c;
it opens when the pressure force exceeds the preload and closes, inelastically, when X returns
to 0. jaxdamper treats the two halves of this differently:

* **Resting on the seat and lifting off** are written into the right-hand side: on the seat
  (X <= 0, Ẋ <= 0) the seat reaction cancels any net closing force, so the valve acceleration is
  max(F_net, 0)/m_v. A closed valve therefore stays exactly at (0, 0) — every Runge–Kutta stage
  sees zero derivatives — and lifts off, with zero velocity, at the instant A_v|z| crosses k·X_c.
  The right-hand side is continuous there (its acceleration grows from 0), so no event is needed.
* **Landing on the seat** is a velocity jump (inelastic impact), which no right-hand side can
  produce. `SeatedSolver` wraps any diffrax solver: after each step whose valve travel went
  below zero it projects the state back onto the seat (X = 0, Ẋ = 0), and it reports the overshoot
  |X| as a local error, so the step-size controller rejects and shrinks the step until the
  landing is located to within the tolerance (`atol` on the scaled travel). `LandingController`
  aims those tries: a rejected landing is retried at the secant estimate of the landing time,
  and a step after which a closing valve would reach its seat within the next step is cut to
  end just past it (docs/benchmarks.md: 55 % fewer step attempts at five chatter points). In a
  step in which the valve turned round, the travel is checked inside the step too (`_dip`: the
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

**Metrics from the integration itself.** With a `PeriodMonitor`, the wrapper also measures the
last input period [t_s, t_end] while it integrates (`jaxdamper.metrics`): after each step it
updates running extremes of the force, the valve's lift-offs, its time off the seat and its
largest lift, from the step's end points and the wrapped solver's own dense interpolant inside
the step. These running values are carried in the solver state, not in the ODE state: diffrax
keeps the old solver state when it rejects a step, so a rejected step's update vanishes, and the
step-size control (error norm, initial step) and an implicit solver's Newton system see exactly
the model's states.
"""

from __future__ import annotations

import functools
from typing import Any, Optional

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np


def seat_acceleration(x, v, acc):
    """Valve acceleration with the seat reaction: on the seat a closing force is cancelled."""
    on_seat = (x <= 0.0) & (v <= 0.0)
    return jnp.where(on_seat, jnp.maximum(acc, 0.0), acc)


def refined_max(f):
    """Largest of equally spaced samples `f` (a sequence of K >= 3 arrays of one shape),
    refined by parabolas.

    Through every three consecutive samples a parabola is fitted; where it is concave and its
    vertex lies within those samples' span, the vertex value estimates a local maximum between
    the samples. Returns the largest sample or vertex, elementwise (differentiable almost
    everywhere, like `jnp.max`; the division is guarded so a straight line gives no NaN
    gradient). Written as elementwise operations only, so that XLA fuses it with the rest of
    the monitor's update into a few kernels per solver step.
    """
    f = list(f)
    best = functools.reduce(jnp.maximum, f)
    for fl, fc, fr in zip(f[:-2], f[1:-1], f[2:]):
        a = 0.5 * (fl - 2.0 * fc + fr)
        b = 0.5 * (fr - fl)
        a_safe = jnp.where(a < 0.0, a, -1.0)
        # concave, and the vertex u = -b/(2a) within [-1, 1]
        ok = (a < 0.0) & (jnp.abs(b) <= -2.0 * a_safe)
        best = jnp.where(ok, jnp.maximum(best, fc - b * b / (4.0 * a_safe)), best)
    return best


# interior points of a step at which the monitor evaluates the dense interpolant, by
# `PeriodMonitor.samples`
THETAS = {1: (0.5,), 3: (0.25, 0.5, 0.75)}
_WEIGHTS = {}


def _interior_states(interp, dense_info, t0, h, thetas):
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


_BIG = 1e300


class PeriodMonitor(eqx.Module):
    """Metrics of the measured period, updated after every solver step of a solve that covers
    exactly that period (`solve.solve_period` integrates up to its start t_s without a
    monitor and from t_s to t_end with one).

    Per step [t0, t1] the monitor looks at the end points and at t0 + θ·(t1 − t0) for θ = 1/2
    (`samples` = 1, the default) or 1/4, 1/2, 3/4 (`samples` = 3) from the solver's own
    interpolant (the one diffrax uses for dense output), so it sees the solution the solver
    resolved, at no extra right-hand-side call:

    * `f_max`, `f_min`: running extremes of the force `model.damper_force` over the step's
      samples (force at θ = 0 carried as `f_now` from the previous step), refined by
      `refined_max`;
    * `openings`: lift-offs after a rest, once per valve: a valve is *armed* when it rests on
      its seat (lift == 0 exactly, which the right-hand side keeps, `seat_acceleration`) at
      the start of a step without having landed there (it sat on the seat for at least the
      whole previous step; a valve resting on its seat at t_s is armed), and an armed valve
      counts one opening when its lift first exceeds the solver's resolution (`lift_thr`, the
      lift of each valve at atol on its scaled travel). A landing followed at once by a new
      lift (a bounce: the valve lands under a pressure above the preload, the reference's
      "open mode again at once") is not a new opening, nor is a lift below the resolution (a
      pressure grazing the preload); a rest shorter than the step after a landing is missed
      (docs/metrics.md measures the counts);
    * `open_time`: time with any valve off its seat (trapezoid of the indicator over the
      samples; an error of at most a fraction of the step at each lift-off and landing);
    * `x_max`: largest valve lift (samples + parabola);
    * `impacts`, `v_impact`: landings (every projection onto the seat of a valve that was off
      it in the step, bounces included) and the largest closing speed at one [m/s], from the
      step's end velocity before the projection (docs/models.md §10).

    Every update is elementwise (no stacking, no reductions over arrays), so that under vmap it
    fuses into a few XLA kernels per step (benchmarks/results/sweep_profile_after.md).
    """

    model: Any = eqx.field(static=True)
    lift_thr: tuple = ()
    samples: int = eqx.field(static=True, default=1)

    def _force(self, t, y, args):
        return self.model.damper_force(t, y[:-1], args, args.drive(t))

    def init(self, t0, y0, args) -> dict:
        z = jnp.zeros((), y0.dtype)
        n = len(self.model.seats)
        return dict(f_max=z - _BIG, f_min=z + _BIG, openings=z, open_time=z, x_max=z,
                    f_now=self._force(t0, y0, args), landed=(z,) * n, armed=(z,) * n,
                    impacts=z, v_impact=z)

    def update(self, m: dict, t0, t1, y0, y1, interior, landed, args, impact=None) -> dict:
        """New running values after the accepted-or-not step [t0, t1] (y1 after the seat
        projection, `interior` the interpolated states at `THETAS`, `landed` a tuple with
        1.0 for each valve projected onto its seat at t1, else 0.0, `impact` a tuple with each
        valve's closing speed at t1 before the projection, in units of its scaled velocity)."""
        h = t1 - t0
        thetas = THETAS[self.samples]
        ys = [y0, *interior, y1]
        ts = [t0] + [t0 + th * h for th in thetas] + [t1]
        # force: carried value at t0, interior samples, end
        f1 = self._force(t1, y1, args)
        fs = [m["f_now"]] + [self._force(ts[i], ys[i], args)
                             for i in range(1, len(ys) - 1)] + [f1]
        out = dict(m, f_max=jnp.maximum(m["f_max"], refined_max(fs)),
                   f_min=jnp.minimum(m["f_min"], -refined_max([-f for f in fs])), f_now=f1)
        if not self.model.seats:
            return out
        lifts = [self.model.valve_lifts(y[:-1], args) for y in ys]  # [sample][valve]
        one = jnp.ones((), h.dtype)
        zero = jnp.zeros((), h.dtype)
        new_landed, new_armed, lifted, off = [], [], zero, [False] * len(ys)
        impacts, v_impact = m["impacts"], m["v_impact"]
        scales = getattr(self.model, "valve_speed_scales", None)
        scales = scales(args) if scales is not None else (one,) * len(self.lift_thr)
        for i, thr in enumerate(self.lift_thr):
            xs = [lift[i] for lift in lifts]
            up = functools.reduce(jnp.logical_or, [x > thr for x in xs[1:]])
            # a landing of a valve that was off its seat in this step (a seated valve whose
            # unprojected end state dips below the seat without any positive sample is a
            # rounding blip at a pressure grazing the preload: no landing)
            was_off = functools.reduce(jnp.logical_or, [x > 0.0 for x in xs[:-1]])
            new_landed.append(jnp.where(was_off, landed[i], zero))
            # every landing counts, bounces included (valve_impacts), with its closing speed
            impacts = impacts + new_landed[-1]
            if impact is not None:
                v_impact = jnp.maximum(v_impact, jnp.where(new_landed[-1] > 0.0,
                                                           impact[i] * scales[i], zero))
            armed = (m["armed"][i] > 0.0) | ((xs[0] == 0.0) & (m["landed"][i] == 0.0))
            lifted = lifted + jnp.where(armed & up, one, zero)
            new_armed.append(jnp.where(armed & ~up, one, zero))
            off = [o | (x > 0.0) for o, x in zip(off, xs)]
        # trapezoid of the "any valve off its seat" indicator over the sub-intervals
        offs = [jnp.where(o, one, zero) for o in off]
        widths = np.diff((0.0,) + thetas + (1.0,))
        t_off = h * sum(float(w) * 0.5 * (offs[j] + offs[j + 1]) for j, w in enumerate(widths))
        x_step = refined_max([functools.reduce(jnp.maximum, lift) for lift in lifts])
        out.update(openings=m["openings"] + lifted, open_time=m["open_time"] + t_off,
                   x_max=jnp.maximum(m["x_max"], x_step), landed=tuple(new_landed),
                   armed=tuple(new_armed), impacts=impacts, v_impact=v_impact)
        return out


class SeatedSolver(diffrax.AbstractAdaptiveSolver, diffrax.AbstractWrappedSolver):
    """Wrap a diffrax solver so that valve travel states land inelastically on their seat.

    **Arguments:**
    - `solver`: the wrapped diffrax solver (explicit or implicit).
    - `seats`: tuple of `(x_index, v_index)` pairs into the state vector, one per valve.
    - `overshoot_weight`: factor on the overshoot |X| added to the error estimate (1 = the
      landing is located to within `atol + rtol·|X|` of the scaled travel).
    - `monitor`: optional `PeriodMonitor`; its running values travel in the solver state as
      `(inner_state, values)` (read them with `SaveAt(solver_state=True)`).
    """

    solver: diffrax.AbstractSolver
    seats: tuple = eqx.field(static=True)
    overshoot_weight: float = eqx.field(static=True, default=1.0)
    # diffrax's ForwardMode/DirectAdjoint set `scan_kind` on Runge–Kutta solvers (they cannot
    # jvp through the default checkpointed stage scan); they find this wrapper is one, so it
    # carries the field and `step` passes it on to the wrapped solver.
    scan_kind: Any = None
    monitor: Optional[PeriodMonitor] = None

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
        y1, y_error, dense_info, solver_state, result = self._inner().step(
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
            reset = reset | (jnp.asarray(_onehot(n, xi, vi)) & hit)
            if err is not None:
                low = y1[xi] if ks is None else jnp.minimum(y1[xi], _dip(y0[xi], y1[xi],
                                                                          ks[0][xi], ks[-1][xi]))
                over = jnp.where(low < 0.0, -low * self.overshoot_weight, 0.0)
                # an overshoot is reported with a minus sign (the error norm squares it, so
                # the step is accepted or rejected exactly as for +over): `LandingController`
                # reads it as "the valve passed its seat by this much" and aims the next try
                # at the landing
                err = jnp.where(jnp.asarray(_onehot(n, xi)),
                                jnp.where(over > jnp.abs(err), -over, jnp.abs(err)), err)
                # a valve that ends the step below its seat is put at rest on it: its end
                # velocity is replaced, and the error estimate of that velocity (polluted by
                # the seat's reaction switching on in the stages below the seat) has no say
                err = jnp.where(jnp.asarray(_onehot(n, vi)) & hit, 0.0, err)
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
                y1p = jnp.where(jnp.asarray(_onehot(n, vi)) & hit, up, y1p)
        dense_info = _replace_y1(dense_info, y1p)
        solver_state = _invalidate_fsal(solver_state, landed)
        if self.monitor is not None:
            interp = self.interpolation_cls(t0=t0, t1=t1, **dense_info)
            interior = _interior_states(interp, dense_info, t0, t1 - t0,
                                        THETAS[self.monitor.samples])
            hit_f = tuple(jnp.where(hit, 1.0, 0.0).astype(y1.dtype) for hit in hits)
            values = self.monitor.update(values, t0, t1, y0, y1p, interior, hit_f, args,
                                         closing)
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
AIM = 0.1


class LandingController(diffrax.AbstractAdaptiveStepSizeController):
    """diffrax's PID step-size control, with the landings of `SeatedSolver` located by secant
    instead of by repeated step halving.

    `SeatedSolver` reports a step in which a valve passed its seat by an overshoot o > 0 as a
    local error -o on its travel. The PID rule alone shrinks a rejected step by
    0.9·(1/err)^(1/5), at least ×0.2 per try: an overshoot of 1000 tolerances takes 4 tries to
    come down and, as the step then ends short of the seat and grows again, a landing cost
    about 27 rejected tries (benchmarks/results/sweep.md). Here a step rejected for an
    overshoot is retried with the length at which the travel, interpolated linearly between
    X(t0) = x0 > 0 and X(t1) = -o, is -AIM·tol (tol = atol + rtol·x0, the travel's tolerance):

        h' = min(h·clip((x0 + AIM·tol)/(x0 + o), 10⁻⁴, 1), h_trunc)

    where h_trunc is the PID's proposal from the truncation error alone (the overshoots
    cleared) and the lower bound guards against an absurd overshoot from diffrax's first step
    guess. The accept/reject test is the PID's, unchanged (a landing is still located to within
    the tolerance on the scaled travel); only where the next try starts differs. One exception
    at the resolution of t: a landing tried with a step of ~100 ulps of t or less is taken (at
    tight tolerances a fast valve within atol of its seat lands in less than one ulp), and no
    step is proposed below that resolution. Not differentiated (like the PID's step sizes).

    With `predict` (the default), a step is also cut before it is tried: after an accepted
    step in which a valve closed throughout, the parabola through X(t1) with the step's rate
    and acceleration (from its own travel and end velocities) says when the valve lands; a
    next step that would end later ends AIM·tol past the landing instead (but not below h/20),
    so most landings need no rejected try at all.

    **Arguments:** `controller` (a `diffrax.PIDController`), `seats` (the `(x_index,
    v_index)` pairs of `SeatedSolver`).
    """

    controller: diffrax.PIDController
    seats: tuple = eqx.field(static=True)
    predict: bool = eqx.field(static=True, default=True)

    @property
    def rtol(self):
        return self.controller.rtol

    @property
    def atol(self):
        return self.controller.atol

    @property
    def norm(self):
        return self.controller.norm

    def wrap(self, direction):
        return LandingController(self.controller.wrap(direction), self.seats, self.predict)

    def init(self, terms, t0, t1, y0, dt0, args, func, error_order):
        return self.controller.init(terms, t0, t1, y0, dt0, args, func, error_order)

    def adapt_step_size(self, t0, t1, y0, y1_candidate, args, y_error, error_order,
                        controller_state):
        keep, next_t0, next_t1, jump, state, result = self.controller.adapt_step_size(
            t0, t1, y0, y1_candidate, args, y_error, error_order, controller_state)
        if y_error is None or not self.seats:
            return keep, next_t0, next_t1, jump, state, result
        h = t1 - t0
        h_next = next_t1 - next_t0
        # the PID's proposal from the truncation error alone (overshoots cleared): a retry
        # aimed at the landing must still satisfy it
        n = y_error.shape[-1]
        coded = jnp.asarray(_onehot(n, *[xi for xi, _ in self.seats])) & (y_error < 0.0)
        _, t0_trunc, t1_trunc, _, _, _ = self.controller.adapt_step_size(
            t0, t1, y0, y1_candidate, args, jnp.where(coded, 0.0, y_error), error_order,
            controller_state)
        h_trunc = t1_trunc - t0_trunc
        # the resolution of t: no step is proposed below it, and a landing tried at it is
        # taken (located to within ~100 ulps of t: at tight tolerances a fast valve that is
        # within atol of its seat lands in less than one ulp)
        res = 128.0 * jnp.finfo(jnp.result_type(h)).eps * jnp.maximum(jnp.abs(t0), jnp.abs(t1))
        forced = jnp.zeros((), dtype=bool)
        for xi, vi in self.seats:
            x0, over = y0[xi], -jnp.minimum(y_error[xi], 0.0)
            tol = self.atol + self.rtol * jnp.abs(x0)
            landing = (~keep) & (over > 0.0) & (x0 > 0.0)
            # the secant, within [h/10⁴, h]: an overshoot from a wild first step (diffrax's
            # initial step guess) must not cut the step below the resolution of t
            frac = (x0 + AIM * tol) / jnp.where(landing, x0 + over, 1.0)
            h_land = h * jnp.clip(frac, 1e-4, 1.0)
            h_next = jnp.where(landing, jnp.minimum(h_trunc, h_land), h_next)
            forced = forced | (landing & (h <= 2.0 * res))
            if self.predict:
                # after an accepted step in which the valve closed throughout (v0, v1 < 0): its
                # travel as a parabola through X(t1) with the rate and acceleration of the
                # step (X' = c·V; c from the step's own travel, x1 - x0 = c·h·(v0 + v1)/2,
                # exact for a constant acceleration); if it lands before the PID's next step
                # ends, that step ends just past the landing instead
                x1, v0, v1 = y1_candidate[xi], y0[vi], y1_candidate[vi]
                closing = keep & (v0 < 0.0) & (v1 < 0.0) & (x1 > 0.0) & (x1 < x0)
                c = 2.0 * (x1 - x0) / jnp.where(closing, h * (v0 + v1), -1.0)
                rate, curv = c * v1, c * (v1 - v0) / h  # X'(t1) < 0, X''
                tol1 = self.atol + self.rtol * x1
                reach = x1 + AIM * tol1
                disc = rate * rate - 2.0 * curv * reach  # < 0: it turns round before the seat
                lands = closing & (disc >= 0.0)
                s_land = 2.0 * reach / jnp.where(lands, jnp.sqrt(jnp.maximum(disc, 0.0)) - rate,
                                                 1.0)
                # never below h/20 (no chain of ever shorter steps)
                h_pred = jnp.maximum(s_land, 0.05 * h)
                h_next = jnp.where(lands, jnp.minimum(h_next, h_pred), h_next)
        keep = keep | forced
        next_t0 = jnp.where(forced, t1, next_t0)
        h_next = jnp.maximum(jnp.where(forced, h_trunc, h_next), res)
        h_next = jax.lax.stop_gradient(h_next)
        return keep, next_t0, next_t0 + h_next, jump, state, result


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
def _onehot(n: int, *idx: int) -> np.ndarray:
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
