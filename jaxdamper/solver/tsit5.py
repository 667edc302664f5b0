"""Tsit5 with its stages written out: the same method as `diffrax.Tsit5`, cheaper per step.

diffrax runs a Runge–Kutta method's stages in a loop (`lax.scan`/fori over the Butcher
tableau's rows), with each stage's derivative written into a `[7, n_state]` buffer. For a
right-hand side as small as the damper's (4–9 states, tens of flops), that loop's bookkeeping
costs more than the right-hand side itself: profiled on a 128-point BD-10k chunk
(benchmarks/results/sweep_profile_after.md) the stage loop ran ~14 XLA kernels per stage, six
stages per step. `Tsit5Unrolled` computes the same seven stages, in the same order, with the
same coefficients (read from `diffrax.Tsit5.tableau`), as straight-line code that XLA fuses;
it is a drop-in `diffrax.Tsit5` (same interpolation class, same first-same-as-last solver state
`(first_step, f0)`, so `SeatedSolver` and diffrax's step-size control see no difference).
Results agree with `diffrax.Tsit5` to rounding (tests/test_metrics_exact.py).

It applies to a single term over an array state, which is what every jaxdamper model is; any
other structure falls back to diffrax's own step.

**Component by component** (`by_component=True`). For a 1-D state the stage sums
yᵢ = y0 + Σⱼ aᵢⱼ·kⱼ are formed per state component and stacked only where the right-hand
side takes its argument (it slices it again, which XLA folds away). Under `vmap` this keeps
every fused loop a [lanes] array. Formed on the stacked [lanes, n_state] arrays, each stage's
fused loop wrote the right-hand side's components interleaved (the `concatenate` of its
outputs along the last axis), a loop XLA could not vectorise along the lanes
(docs/benchmarks.md "The lean loop", issue 21: 0.34 against 0.59 µs a lane-step of the lean
loop on BD-10k's median chunk, measured side by side; the same arithmetic in the same order).
"""

from __future__ import annotations

from typing import Optional

import diffrax
import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
from diffrax._term import WrapTerm  # diffrax 0.7's term wrapper (see `_stage_inputs`)

from jaxdamper.inputs import shares_values, values_at

_TAB = diffrax.Tsit5.tableau
# stage i (1..6) starts from y0 + Σ_j A[i][j]·k_j at t0 + C[i]·h; the 7th stage's input is the
# 5th-order solution y1 (Tsit5 is "same stage as last"), its derivative the next step's first
_A = [tuple(float(a) for a in row) for row in _TAB.a_lower]
_C = tuple(float(c) for c in _TAB.c)
_B_ERR = tuple(float(b) for b in _TAB.b_error)


class Tsit5Unrolled(diffrax.Tsit5):
    """`diffrax.Tsit5` with the stage loop unrolled (see module docstring).

    `lean`: True, `jaxdamper.metrics.period` runs it in `jaxdamper.solver.lean`'s loop instead
    of `diffrax.diffeqsolve` where it can (no reverse mode), with the stages component by
    component (`by_component`); False keeps diffrax's loop and the whole-array stages; None
    (the default) picks by the lanes the solve is vmapped over (`LEAN_MIN_LANES` or more: the
    lean loop; one point: diffrax's, which is ~2x faster at one lane), unless the environment
    says `JAXDAMPER_LEAN=0` or `1` (read at trace time; `metrics.period.lean_by_default`).
    (It was off in the version that introduced it: a change of rounding moved the count of
    sub-resolution contacts after a bounce train's last landing, 18 → 20 against SciPy's 18;
    the monitor no longer counts contacts slower than the seat's `BOUNCE_MIN` as impacts, and
    both loops give the reference's 18 in every window, docs/benchmarks.md "The lean loop".)

    `by_component` (default False): the stage sums component by component (module docstring).
    Off, the stages are the whole-array sums of before.
    """

    lean: Optional[bool] = eqx.field(static=True, default=None)
    by_component: bool = eqx.field(static=True, default=False)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        return self.step_sharing(terms, t0, t1, y0, args, solver_state, made_jump)[0]

    def step_sharing(self, terms, t0, t1, y0, args, solver_state, made_jump, times=()):
        """`step`, and the input at the further `times` (a monitor's sample times): on the
        component-by-component path, for a model whose `args.drive` may be evaluated apart
        (`jaxdamper.inputs.shares_values`), the input is evaluated once at each distinct stage
        time (the two Tsit5 stages at t0 + h share one) and at `times`, by
        `jaxdamper.inputs.values_at`, and every stage's right-hand side reads its value
        (`jaxdamper.inputs.Fixed`) and the monitor its own: each value computed in one fused
        loop of XLA's for all its readers (issue 21, benchmarks/results/compile.md). The same
        values bit for bit. **Returns:** `(step's result, [a Fixed per time] or None)` (None:
        nothing was shared; the caller evaluates the input itself)."""
        if isinstance(terms, diffrax.MultiTerm) or not isinstance(y0, jax.Array):
            return super().step(terms, t0, t1, y0, args, solver_state, made_jump), None
        h = t1 - t0
        control = terms.contr(t0, t1)  # = h for an ODE term (diffeqsolve wraps it)
        first_step, f0 = solver_state
        by_component = y0.ndim == 1 and self.by_component
        stage_c = tuple(dict.fromkeys(_C))  # the distinct stage times t0 + c·h
        shared = (_stage_inputs(terms, args, [t0 + c * h for c in stage_c], times)
                  if by_component else None)
        if shared is None:
            stage_args, at_times = {c: args for c in stage_c}, None
        else:
            stage_args = dict(zip(stage_c, shared[0]))
            at_times = shared[1]
        # first step, after a jump or after a seat projection (`SeatedSolver`): the stored
        # derivative is stale. Evaluated for the whole batch when any point needs it
        # (`unvmap_any` keeps the branch a real branch under vmap); the input at t0 inside
        # the branch, only when it is taken. Only the points that need it take the new value:
        # diffrax hands it to every point of the batch, and the stored derivative (the last
        # stage, at t0 + 1·h of the step before) differs from f(t0, y0) by rounding, so a
        # point's solve depended on the points vmapped beside it (a sweep's values on its
        # chunk size: benchmarks/results/sweep.md, round 10).
        stale = first_step | made_jump
        fresh = eqxi.unvmap_any(stale)
        f0 = jax.lax.cond(fresh, lambda: jnp.where(stale, terms.vf(t0, y0, args), f0),
                          lambda: f0)
        if not by_component:
            return self._step_arrays(terms, t0, h, control, y0, args, first_step, f0), None
        # component by component (module docstring: the stage sums as [lanes] arrays, not
        # [lanes, n_state] ones, so that XLA's fused loops run along the lanes)
        n = y0.shape[0]
        y0c = [y0[j] for j in range(n)]
        ks = [[control * f0[j] for j in range(n)]]
        for row, c in zip(_A, _C):
            yic = [y0c[j] + sum(a * k[j] for a, k in zip(row, ks) if a != 0.0)
                   for j in range(n)]
            fi = terms.vf(t0 + c * h, jnp.stack(yic), stage_args[c])
            ks.append([control * fi[j] for j in range(n)])
        # the last row of A is the solution weights: y1 is the 7th stage's input
        y1 = jnp.stack(yic)
        y_error = jnp.stack([sum(b * k[j] for b, k in zip(_B_ERR, ks) if b != 0.0)
                             for j in range(n)])
        dense_info = dict(y0=y0, y1=y1, k=jnp.stack([jnp.stack(k) for k in ks]))
        return (y1, y_error, dense_info, (jnp.zeros_like(first_step), fi),
                diffrax.RESULTS.successful), at_times

    def _step_arrays(self, terms, t0, h, control, y0, args, first_step, f0):
        # the same stages on whole arrays
        ks = [terms.prod(f0, control)]
        for row, c in zip(_A, _C):
            yi = y0 + sum(a * k for a, k in zip(row, ks) if a != 0.0)
            fi = terms.vf(t0 + c * h, yi, args)
            ks.append(terms.prod(fi, control))
        y_error = sum(b * k for b, k in zip(_B_ERR, ks) if b != 0.0)
        dense_info = dict(y0=y0, y1=yi, k=jnp.stack(ks))
        return yi, y_error, dense_info, (jnp.zeros_like(first_step), fi), \
            diffrax.RESULTS.successful


def _stage_inputs(terms, args, stage_times, times):
    """`(args for each of `stage_times`, [Fixed per time of `times`])` with the input
    `args.drive` evaluated at all those times (`jaxdamper.inputs.values_at`), each stage's
    args carrying its time's value as its drive; or None where that cannot stand
    for the input (a term other than an `ODETerm`, directly or as diffeqsolve wraps it, or a
    drive `shares_values` refuses). A stage time reaches the right-hand side as the wrapped
    term hands it on (`WrapTerm.vf`: t·direction); `times` are taken as they are."""
    direction = None
    if isinstance(terms, WrapTerm):
        terms, direction = terms.term, terms.direction
    drive = getattr(args, "drive", None)
    if not isinstance(terms, diffrax.ODETerm) or not shares_values(drive):
        return None
    if direction is not None:
        stage_times = [t * direction for t in stage_times]
    values = values_at(drive, list(stage_times) + list(times))
    k = len(stage_times)
    with_drive = [eqx.tree_at(lambda a: a.drive, args, v) for v in values[:k]]
    return with_drive, values[k:]
