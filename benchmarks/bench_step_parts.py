"""Where does a step of a vmapped sweep chunk go: the right-hand side, diffrax's Tsit5 loop and
step-size controller, the valve seat, the period monitor? (issue 21 item 2)

    python benchmarks/bench_step_parts.py [--chunk 39] [--repeats 3]

BD-10k's median chunk (128 points, cost order) solved over the same two periods of eq 41 in
four ways, each one jitted, vmapped call, compile excluded, best CPU of `--repeats` calls:

* `rhs`: the full model's right-hand side alone, 2,000 evaluations per lane in a `fori_loop`
  (the arithmetic a step needs six of);
* `tsit5`: diffrax's Tsit5 with the model's PID controller and no seat (the valve runs through
  its seat: not the physics, and the lanes run to `max_steps` — only the cost per step is read);
* `seated`: the same with `SeatedSolver` (the seat's projection and landing control);
* `metrics`: what the sweep ran before issue 21, `period_metrics` in diffrax's loop
  (`Tsit5Unrolled(lean=False)`: the seat plus the `PeriodMonitor`);
* `lean-seated-naive`, `lean-seated`: the `seated` solve in `jaxdamper.solver.lean`'s one
  while loop, first with the controller called as diffrax calls it (`one_norm=False`: the PID
  run twice, `LandingController.adapt_step_size`), then with one scaled error feeding both PID
  proposals (the default);
* `lean-metrics`: what the sweep runs now, `period_metrics` with `Tsit5Unrolled()` (the lean
  loop).

The tsit5/seated rows solve with `Tsit5Unrolled` too (the sweep's solver), under
`diffrax.ForwardMode` (the sweep's adjoint for the primal and forward mode).

µs per lane-step = CPU seconds / (lanes × the loop's iterations), where the iterations are the
slowest lane's accepted + rejected steps (under vmap the loop runs until its slowest lane is
done; `metrics` counts accepted steps, its rejected ones are not returned).
"""

from __future__ import annotations

import argparse
import os

import numpy as np
from _common import Result, beta_d_config, timed

os.environ.setdefault("EQX_ON_ERROR", "nan")


def kernels(config, chunk):
    import diffrax
    import jax
    import jax.numpy as jnp

    from jaxdamper.inputs import parse_input
    from jaxdamper.metrics import period_metrics
    from jaxdamper.params import replace_params
    from jaxdamper.solve import as_traced, ode_model, step_controller
    from jaxdamper.solver import SeatedSolver, Tsit5Unrolled
    from jaxdamper.solver.lean import lean_solve

    flat = config.chunk_points(chunk)
    cols = {k: jnp.asarray(v, dtype=jnp.float64)
            for k, v in config.flat_columns(np.asarray(flat)).items()}
    base, model, drive = config.base_params(), ode_model("full"), parse_input(config.input)
    rtol, atol, t_end = jnp.asarray(config.rtol), jnp.asarray(config.atol), 2 * drive.period
    n_rhs = 2000

    def point(kind, vals):
        p = as_traced(replace_params(base, vals))
        if kind in ("metrics", "lean-metrics"):
            solver = Tsit5Unrolled(lean=kind == "lean-metrics", by_component=True)
            r = period_metrics(model, p, drive, periods=config.periods, solver=solver,
                               rtol=rtol, atol=atol, max_steps=config.max_steps)
            return r["energy"], r["n_steps"]
        args = model.make_args(p, drive)
        y0 = model.initial_state(args)
        if kind == "rhs":
            y = jax.lax.fori_loop(0, n_rhs, lambda i, y: y + 1e-9 * model.rhs(i * 1e-5, y, args),
                                  y0)
            return y[0], jnp.asarray(n_rhs)
        t5 = Tsit5Unrolled(by_component=True)  # as period_metrics runs it
        solver = SeatedSolver(t5, seats=model.seats) if "seated" in kind else t5
        controller = step_controller(model, rtol, atol)
        if kind.startswith("lean"):
            y1, _, n_acc, n_rej, _ = lean_solve(diffrax.ODETerm(model.rhs), solver, controller,
                                                jnp.zeros(()), t_end, y0, args,
                                                config.max_steps,
                                                one_norm=kind != "lean-seated-naive")
            return y1[0], n_acc + n_rej
        sol = diffrax.diffeqsolve(diffrax.ODETerm(model.rhs), solver, t0=0.0, t1=t_end,
                                  dt0=None, y0=y0, args=args, saveat=diffrax.SaveAt(t1=True),
                                  stepsize_controller=controller, adjoint=diffrax.ForwardMode(),
                                  max_steps=config.max_steps, throw=False)
        return sol.ys[-1][0], (sol.stats["num_accepted_steps"]
                               + sol.stats["num_rejected_steps"])

    return {k: (jax.jit(jax.vmap(lambda v, k=k: point(k, v))), cols)
            for k in KINDS}


KINDS = ("rhs", "tsit5", "seated", "lean-seated-naive", "lean-seated", "metrics",
         "lean-metrics")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--chunk", type=int, default=39)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--kinds", default=",".join(KINDS))
    args = ap.parse_args()
    import jax

    res = Result("step_parts", "Where does a step of a vmapped sweep chunk go: the right-hand "
                 "side, diffrax's Tsit5 loop and controller, the valve seat, the monitor?",
                 __file__)
    config = beta_d_config()
    rows, per = [], {}
    kinds = args.kinds.split(",")
    for kind, (fn, cols) in kernels(config, args.chunk).items():
        if kind not in kinds:
            continue
        _, compile_cpu, _ = timed(lambda: jax.block_until_ready(fn(cols)))  # compile + 1 call
        cpus = []
        for _ in range(args.repeats):
            _, c, out = timed(lambda: jax.block_until_ready(fn(cols)))
            cpus.append(c)
        iters = int(np.max(np.asarray(out[1])))
        lanes = int(np.asarray(out[1]).shape[0])
        per[kind] = 1e6 * min(cpus) / (lanes * iters)
        unit = "evaluations" if kind == "rhs" else "steps"
        rows.append([kind, lanes, f"{iters:,} {unit}", min(cpus), per[kind],
                     compile_cpu - min(cpus)])
        print(rows[-1], flush=True)
    res.table(f"BD-10k chunk {args.chunk} (128 points), one vmapped call each",
              ["kernel", "lanes", "loop iterations (slowest lane)", "CPU [s], best",
               "µs per lane-iteration", "compile CPU [s] (first − best call)"], rows)
    if {"rhs", "tsit5", "seated", "metrics"} <= set(per):
        res.value("rhs_ns", 1e3 * per["rhs"])
        res.value("step_us_metrics", per["metrics"],
                  f"One right-hand side costs {1e3 * per['rhs']:.0f} ns a lane, six a step "
                  f"{6e3 * per['rhs']:.0f} ns; a Tsit5 step in diffrax's loop "
                  f"{per['tsit5']:.2f} µs, with the seat {per['seated']:.2f} µs, with the "
                  f"monitor {per['metrics']:.2f} µs: the right-hand sides are "
                  f"{100 * 6 * per['rhs'] / per['metrics']:.0f} % of a step, the rest is the "
                  "loop's own work.")
    if {"seated", "lean-seated", "metrics", "lean-metrics"} <= set(per):
        res.value("step_us_lean_metrics", per["lean-metrics"],
                  f"The lean loop (jaxdamper.solver.lean): seated {per['lean-seated']:.2f} µs "
                  f"a lane-step against diffrax's {per['seated']:.2f} (naive lean "
                  f"{per.get('lean-seated-naive', float('nan')):.2f}); with the monitor "
                  f"{per['lean-metrics']:.2f} against {per['metrics']:.2f} µs "
                  f"({per['metrics'] / per['lean-metrics']:.2f}×).")
    res.save()


if __name__ == "__main__":
    main()
