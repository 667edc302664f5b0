"""`PeriodMonitor`: the metrics of one period, taken by the integration itself.

A monitor rides inside `jaxdamper.solver.SeatedSolver`: after every step the solver hands it
the step's end points and its own dense interpolant at the monitor's `thetas`, and the monitor
updates running values (extremes, counts, durations) carried in the solver state, so a step
diffrax rejects leaves no trace (docs/metrics.md). `refined_max` is the parabola-refined
maximum over a step's samples that this monitor and the hosts' monitor share.
"""

from __future__ import annotations

import functools
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from jaxdamper.models.coupling import damper_temperature
from jaxdamper.solver.seated import BOUNCE_MIN, seat_restitution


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


# interior points of a step at which a monitor evaluates the solver's dense interpolant, by
# its `samples`
THETAS = {1: (0.5,), 3: (0.25, 0.5, 0.75)}

_BIG = 1e300


class PeriodMonitor(eqx.Module):
    """Metrics of the measured period, updated after every solver step of a solve that covers
    exactly that period (`jaxdamper.metrics.period.solve_period` integrates up to its start t_s
    without a monitor and from t_s to t_end with one), inside `jaxdamper.solver.SeatedSolver`.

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
      step's end velocity before the projection (docs/models.md §10);
    * `T_max`: with a self-heating damper only (`args.th`, docs/models.md §10), the largest oil
      temperature [K] over the step's samples (parabola-refined, as the force), from t_s on.

    Every update is elementwise (no stacking, no reductions over arrays), so that under vmap it
    fuses into a few XLA kernels per step (benchmarks/results/sweep_profile_after.md).
    """

    model: Any = eqx.field(static=True)
    lift_thr: tuple = ()
    samples: int = eqx.field(static=True, default=1)
    # `update` takes the input at its sample times from the solver (`kins`, SeatedSolver)
    takes_inputs = True

    @property
    def thetas(self) -> tuple:
        """The interior points θ of a step at which `SeatedSolver` interpolates for us."""
        return THETAS[self.samples]

    def _force(self, t, y, args, kin=None):
        # kin: the input at t, evaluated with the step's stages (`SeatedSolver`), else here
        return self.model.damper_force(t, y[:-1], args, args.drive(t) if kin is None else kin(t))

    @staticmethod
    def _temperature(y, args):
        return damper_temperature(y[:-1], args)

    def init(self, t0, y0, args) -> dict:
        z = jnp.zeros((), y0.dtype)
        n = len(self.model.seats)
        m = dict(f_max=z - _BIG, f_min=z + _BIG, openings=z, open_time=z, x_max=z,
                 f_now=self._force(t0, y0, args), landed=(z,) * n, armed=(z,) * n,
                 impacts=z, v_impact=z)
        if getattr(args, "th", None) is not None:
            m["T_max"] = self._temperature(y0, args)
        return m

    def update(self, m: dict, t0, t1, y0, y1, interior, landed, args, impact=None,
               kins=None) -> dict:
        """New running values after the accepted-or-not step [t0, t1] (y1 after the seat
        projection, `interior` the interpolated states at `THETAS`, `landed` a tuple with
        1.0 for each valve projected onto its seat at t1, else 0.0, `impact` a tuple with each
        valve's closing speed at t1 before the projection, in units of its scaled velocity;
        `kins`: the input at the interior times and at t1, a `jaxdamper.inputs.Fixed` each,
        when the solver evaluated it with its stages, else None: evaluated here)."""
        h = t1 - t0
        thetas = THETAS[self.samples]
        ys = [y0, *interior, y1]
        ts = [t0] + [t0 + th * h for th in thetas] + [t1]
        kins = [None] * (len(ys) - 1) if kins is None else list(kins)
        # force: carried value at t0, interior samples, end
        f1 = self._force(t1, y1, args, kins[-1])
        fs = [m["f_now"]] + [self._force(ts[i], ys[i], args, kins[i - 1])
                             for i in range(1, len(ys) - 1)] + [f1]
        out = dict(m, f_max=jnp.maximum(m["f_max"], refined_max(fs)),
                   f_min=jnp.minimum(m["f_min"], -refined_max([-f for f in fs])), f_now=f1)
        if "T_max" in m:
            out["T_max"] = jnp.maximum(m["T_max"], refined_max(
                [self._temperature(y, args) for y in ys]))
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
            # every landing counts, bounces included (valve_impacts), with its closing speed;
            # with restitution, a contact slower than the seat's BOUNCE_MIN (which it ends as a
            # rest, not a bounce) is no impact: such contacts come after a bounce train's last
            # landing, when the valve resting under a pressure at its preload leaves the seat
            # by less than the solver resolves, and their number follows the last bit of the
            # state (tests/test_physics.py: 18 impacts as the event-located reference, either
            # integration loop, every window; 20 or 21 with them counted)
            counted = new_landed[-1]
            if impact is not None and seat_restitution(args) is not None:
                counted = jnp.where(impact[i] >= BOUNCE_MIN, counted, zero)
            impacts = impacts + counted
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
