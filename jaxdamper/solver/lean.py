"""`lean_solve`: one `lax.while_loop` for the path every sweep point and `period_metrics` take
without reverse mode — `Tsit5Unrolled`, the valve seats (`SeatedSolver`), the optional period
monitor, the PID step-size control with the landings aimed (`LandingController`), an ODE on an
array state, nothing saved but the end state (and the monitor's values), `throw=False`.

diffrax's `diffeqsolve` serves every solver, term structure, save pattern, event and adjoint;
its loop body carries and selects what this path never uses (save buffers, dense output
indices, event values, progress meter, made-jump flags, the results of the solver and of the
controller separately) and the controller runs the PID twice per step (`LandingController`:
once on the error estimate, once with the overshoots cleared). `lean_solve` runs exactly the
same step sequence (issue 21; tests/test_lean_loop.py compares step counts and metrics with
the diffrax path) with only what that path needs in the carry:

* the initial step is diffrax's own (`PIDController.init` → `_select_initial_step` on the
  term wrapped as `diffeqsolve` wraps it, which makes it diffrax's fixed first guess of
  0.01 s), clipped to t1;
* each iteration is `SeatedSolver.step` (the seven Tsit5 stages with first-same-as-last, the
  seat projection, `_dip`, restitution, the FSAL invalidation after a projection, the
  monitor's update on the step's interior states), then the step-size decision: with
  `one_norm` (the default) the scaled error e_i = err_i/(atol + rtol·max(|y0_i|, |y1_i|)) is
  formed once and feeds both the PID proposal (RMS of e) and the "overshoots cleared" proposal
  (RMS of e with the seats' coded overshoots zeroed), `LandingController.aim` then aims the
  landing; without it, `LandingController.adapt_step_size` is called as diffrax calls it;
* accept/reject by selects on (t, y, solver state, PID state), the clip of the next step to t1
  within 100 ulps (diffrax's `_clip_to_end`), accepted and rejected counts;
* the loop stops at t1 or after `max_steps` iterations (accepted + rejected, as diffrax
  counts), and a solve that has not reached t1 then ends with `Status.MAX_STEPS_REACHED`
  (the code `status_code` gives for diffrax's `max_steps_reached`).

Forward mode (`jax.jvp`/`jacfwd`) passes through `lax.while_loop`; the step sizes are
`stop_gradient`ed, as in diffrax's PID and `LandingController`. Reverse mode is not supported
(a `while_loop` has no transpose): `jaxdamper.metrics.period` keeps diffrax for it.
"""

from __future__ import annotations

import functools
import threading

import diffrax
import jax
import jax.numpy as jnp
from diffrax._term import WrapTerm  # diffrax 0.7's term wrapper (see lean_solve)

from jaxdamper.solver.landing import LandingController
from jaxdamper.solver.status import Status

# Below this many vmapped lanes `period_metrics` keeps diffrax's loop (`batch_lanes`): one lane
# of the lean loop is ~2x slower than diffrax's (its stages component by component are laid out
# for a batch), from 4 lanes on it is as fast or faster (docs/benchmarks.md "The lean loop").
LEAN_MIN_LANES = 4
_LANE_COUNTS = threading.local()  # the open `batch_lanes` calls of this thread, innermost last


@jax.custom_batching.custom_vmap
def _lane_probe(*leaves):
    return leaves


@_lane_probe.def_vmap
def _lane_probe_vmap(axis_size, in_batched, *leaves):
    # runs while the caller is traced, once per vmap the leaves are batched over (innermost
    # first): multiply this vmap's size in, and probe again for the vmaps outside it
    counts = getattr(_LANE_COUNTS, "stack", None)
    if counts and any(in_batched):
        counts[-1] *= axis_size
    return _lane_probe(*leaves), tuple(in_batched)


def batch_lanes(tree) -> int:
    """How many lanes the array leaves of `tree` are batched over by `jax.vmap`, read while the
    caller is traced: 1 outside any vmap, the product of the sizes of every vmap over them
    inside (nested vmaps), from a `jax.custom_batching.custom_vmap` identity whose batching rule
    counts. Gradients do not see it (the leaves pass `stop_gradient` first); a vmap over
    tangents alone (`jax.jacfwd` of one point) is not counted. Inside a `jit` that a vmap
    wraps from outside (`vmap(jit(f))`) the leaves are unbatched: 1."""
    leaves = [jax.lax.stop_gradient(x) for x in jax.tree_util.tree_leaves(tree)
              if isinstance(x, (jax.Array, jax.core.Tracer))
              and jnp.issubdtype(x.dtype, jnp.inexact)]
    if not leaves:
        return 1
    stack = getattr(_LANE_COUNTS, "stack", None)
    if stack is None:
        stack = _LANE_COUNTS.stack = []
    stack.append(1)
    try:
        _lane_probe(*leaves)
    finally:
        lanes = stack.pop()
    return lanes


def _clip_to_end(tprev, tnext, t1, t1_clip_floor, keep):
    # diffrax's `_clip_to_end` (diffrax/_integrate.py): a next step ending within 100 ulps of
    # t1 ends at t1 (accepted) or halves towards it (rejected)
    clip = tnext > t1_clip_floor
    tclip = jnp.where(keep, t1, tprev + 0.5 * (t1 - tprev))
    return jnp.where(clip, tclip, tnext)


def _floats_before(x, n: int):
    """The float64 `n` floats below `x` — diffrax's clip floor, `eqxi.prevbefore` applied `n`
    times (diffrax/_integrate.py) — in one step: a positive float's bit pattern read as an
    integer grows with its value, binade boundaries included, so it is the pattern minus `n`.
    Exact for `x` above `n` floats over the smallest normal (a solve's end time t1 > 0);
    smaller `x` (never a t1 here) get x − n·tiny. The loop of `prevbefore` it replaces was
    ~1,000 of the kernel's ~10,400 StableHLO ops (two solves; docs/benchmarks.md)."""
    x = jax.lax.stop_gradient(jnp.asarray(x, jnp.float64))  # only compared with step ends
    bits = jax.lax.bitcast_convert_type(x, jnp.int64)
    tiny = jnp.finfo(jnp.float64).tiny
    below = jax.lax.bitcast_convert_type(bits - n, jnp.float64)
    return jnp.where(x > (n + 1) * tiny, below, x - n * tiny)


def _scaled_error(controller, y0, y1, y_error):
    """diffrax's `PIDController.adapt_step_size._scale`: the error over
    atol + rtol·max(|y0|, |y1|) (a NaN candidate falls back to y0), as a list of the state's
    components (each a [lanes] array under vmap, like `Tsit5Unrolled`'s stages)."""
    n = y0.shape[-1]
    nan = functools.reduce(jnp.logical_or, [jnp.isnan(y1[j]) for j in range(n)])
    out = []
    for j in range(n):
        y = jnp.maximum(jnp.abs(y0[j]), jnp.abs(jnp.where(nan, y0[j], y1[j])))
        out.append(y_error[j] / (controller.atol + y * controller.rtol))
    return out


def _rms(e):
    # optimistix/lineax `rms_norm` of the components `e`: sqrt(Σ e²)/sqrt(n)
    n = len(e)
    return jnp.sqrt(sum(x * x for x in e)) / (n ** 0.5) if n > 1 else jnp.abs(e[0])


def pid_step(pid: diffrax.PIDController, t0, t1, scaled_error, error_order, state):
    """diffrax's `PIDController.adapt_step_size` from the norm of the scaled error: keep?,
    next (t0, t1), new PID state. The same formula, coefficient for coefficient (pcoeff,
    icoeff, dcoeff, factormin/max, safety, dtmax; `lean_solve` refuses a dtmin)."""
    prev_inv, prev_prev_inv, at_dtmin = state
    keep = scaled_error < 1
    inv = jax.lax.stop_gradient(1 / jnp.asarray(scaled_error))
    zero = lambda c: isinstance(c, (int, float)) and c == 0  # noqa: E731
    c1 = (pid.icoeff + pid.pcoeff + pid.dcoeff) / error_order
    c2 = -(pid.pcoeff + 2 * pid.dcoeff) / error_order
    c3 = pid.dcoeff / error_order
    f1 = 1 if zero(c1) else inv ** c1
    f2 = 1 if zero(c2) else prev_inv ** c2
    f3 = 1 if zero(c3) else prev_prev_inv ** c3
    fmin = jnp.where(keep, 1, pid.factormin)
    fmax = jnp.where(keep, pid.factormax, pid.safety)
    factor = jax.lax.stop_gradient(jnp.clip(pid.safety * f1 * f2 * f3, min=fmin, max=fmax))
    h = t1 - t0
    dt = h * factor.astype(jnp.result_type(h))
    if pid.dtmax is not None:
        dt = jnp.minimum(dt, pid.dtmax)
    inv = jnp.where((inv == 0) | jnp.isinf(inv), 1, inv)
    next_t0 = jnp.where(keep, t1, t0)
    new_inv = jnp.where(keep, inv, prev_inv)
    new_prev = jnp.where(keep, prev_inv, prev_prev_inv)
    return keep, next_t0, next_t0 + dt, (new_inv, new_prev, at_dtmin)


def _decide(controller, t0, t1, y0, y1, y_error, error_order, state, one_norm):
    """(keep, next_t0, next_t1, controller state) of the step [t0, t1]."""
    if not one_norm:
        keep, nt0, nt1, _, state, _ = controller.adapt_step_size(
            t0, t1, y0, y1, None, y_error, error_order, state)
        return keep, nt0, nt1, state
    landing = isinstance(controller, LandingController)
    pid = controller.controller if landing else controller
    order = pid._get_error_order(error_order)
    e = _scaled_error(pid, y0, y1, jax.lax.stop_gradient(y_error))
    keep, nt0, nt1, new_state = pid_step(pid, t0, t1, _rms(e), order, state)
    if not landing or not controller.seats:
        return keep, nt0, nt1, new_state
    # the PID's proposal with the seats' coded overshoots cleared (the same scaled error,
    # those components zeroed: 0/x = 0, as `LandingController` zeroes them before scaling)
    seat_x = {xi for xi, _ in controller.seats}
    e_trunc = [jnp.where(y_error[j] < 0.0, 0.0, x) if j in seat_x else x
               for j, x in enumerate(e)]
    _, t0_trunc, t1_trunc, _ = pid_step(pid, t0, t1, _rms(e_trunc), order, state)
    keep, nt0, nt1 = controller.aim(t0, t1, y0, y1, y_error, keep, nt0, nt1,
                                    t1_trunc - t0_trunc)
    return keep, nt0, nt1, new_state


def lean_solve(term, solver, controller, t0, t1, y0, args, max_steps: int,
               one_norm: bool = True):
    """Integrate `term` (a `diffrax.ODETerm` on an array state) from `t0` to `t1` with `solver`
    (`Tsit5Unrolled`, or a `SeatedSolver` around it, with or without a monitor) and
    `controller` (`diffrax.PIDController` or `LandingController`), as
    `diffrax.diffeqsolve(..., dt0=None, saveat=SaveAt(t1=True, solver_state=True),
    max_steps=max_steps, throw=False)` does (module docstring).

    **Returns:** `(y at t1, final solver state, n_accepted, n_rejected, status)` with status a
    `jaxdamper.solver.Status` code (int32: 0, or `MAX_STEPS_REACHED`).
    """
    # diffeqsolve hands its solver and controller the term wrapped for the direction of
    # integration (`WrapTerm`, here forwards); `_select_initial_step` then takes its fixed
    # 0.01 s first guess (it estimates a step only for a bare `ODETerm`): the same here
    term = WrapTerm(term, jnp.asarray(1))
    pid = controller.controller if isinstance(controller, LandingController) else controller
    if not isinstance(pid, diffrax.PIDController) or pid.dtmin is not None:
        raise ValueError(f"lean_solve: controller {type(pid).__name__} is not supported: "
                         "allowed are diffrax.PIDController without dtmin, or a "
                         "LandingController around one")
    error_order = solver.error_order(term)
    tnext, cstate = controller.init(term, t0, t1, y0, None, args, solver.func, error_order)
    tnext = jnp.minimum(tnext, t1)
    sstate = solver.init(term, t0, tnext, y0, args)
    floor = _floats_before(t1, 100)
    zero = jnp.zeros((), int)  # int64 under x64, as diffrax counts its steps

    def cond(c):
        tprev, _, _, _, _, n_acc, n_rej = c
        return (tprev < t1) & (n_acc + n_rej < max_steps)

    def body(c):
        tprev, tnext, y, sstate, cstate, n_acc, n_rej = c
        y1, y_error, _, sstate1, _ = solver.step(term, tprev, tnext, y, args, sstate, False)
        y_error = jnp.where(jnp.isnan(y_error), jnp.inf, y_error)
        keep, tp, tn, cstate = _decide(controller, tprev, tnext, y, y1, y_error, error_order,
                                       cstate, one_norm)
        tp = jnp.minimum(tp, t1)
        tn = _clip_to_end(tp, tn, t1, floor, keep)
        y = jnp.where(keep, y1, y)
        sstate = jax.tree_util.tree_map(lambda a, b: jnp.where(keep, a, b), sstate1, sstate)
        return (tp, tn, y, sstate, cstate, n_acc + jnp.where(keep, 1, 0),
                n_rej + jnp.where(keep, 0, 1))

    c = (t0, tnext, y0, sstate, cstate, zero, zero)
    tprev, _, y, sstate, _, n_acc, n_rej = jax.lax.while_loop(cond, body, c)
    status = jnp.where(tprev < t1, jnp.int32(Status.MAX_STEPS_REACHED), jnp.int32(0))
    return y, sstate, n_acc, n_rej, status
