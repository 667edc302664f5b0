"""`LandingController`: diffrax's PID step-size control, with the valve landings of
`jaxdamper.solver.seated.SeatedSolver` located by secant and predicted from the closing
valve's travel (docs/benchmarks.md: 55 % fewer step attempts at five chatter points).
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from jaxdamper.solver.seated import onehot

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
        # the PID's proposal from the truncation error alone (overshoots cleared): a retry
        # aimed at the landing must still satisfy it
        _, t0_trunc, t1_trunc, _, _, _ = self.controller.adapt_step_size(
            t0, t1, y0, y1_candidate, args, jnp.where(self.coded(y_error), 0.0, y_error),
            error_order, controller_state)
        keep, next_t0, next_t1 = self.aim(t0, t1, y0, y1_candidate, y_error, keep, next_t0,
                                          next_t1, t1_trunc - t0_trunc)
        return keep, next_t0, next_t1, jump, state, result

    def coded(self, y_error):
        """Where `y_error` carries a seat's coded overshoot (`SeatedSolver`: a negative error
        on a valve's travel)."""
        n = y_error.shape[-1]
        return jnp.asarray(onehot(n, *[xi for xi, _ in self.seats])) & (y_error < 0.0)

    def aim(self, t0, t1, y0, y1_candidate, y_error, keep, next_t0, next_t1, h_trunc):
        """The PID's decision (`keep`, next step [next_t0, next_t1]) with the landings aimed
        (class docstring): the secant retry of a rejected landing, bounded by `h_trunc` (the
        PID's proposal with the overshoots cleared), the landing predicted after an accepted
        step, the resolution of t. Returns (keep, next_t0, next_t1). Shared by
        `adapt_step_size` and `jaxdamper.solver.lean` (which forms the two PID proposals from
        one scaled error)."""
        h = t1 - t0
        h_next = next_t1 - next_t0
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
        return keep, next_t0, next_t0 + h_next
