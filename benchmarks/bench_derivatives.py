"""What does a gradient through the solve cost against a plain solve, how accurate is it, and
how long does the design optimiser take?

    python benchmarks/bench_derivatives.py [--repeats 5] [--batch 8] [--full]

Writes benchmarks/results/derivatives.json (→ .md by render.py). All timings are medians of
`--repeats` runs after a warm-up (compilation excluded, reported separately), measured side by
side in this process; ratios are against the plain solve measured in the same loop.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from _common import ROOT, Result, interleaved, timed

import jaxdamper  # noqa: F401  (float64)
from jaxdamper import FullModel, Params, eq41, sine
from jaxdamper.derivatives.sensitivity import (
    SolveOptions,
    _batch_metrics,
    _batch_value_and_grad,
    _tangent_solver,
    _value_and_grad,
    as_arrays,
    sensitivity,
    static_options,
)
from jaxdamper.metrics import period_metrics

NAMES = ("beta", "d", "delta", "k")


def bench_costs(batch, repeats):
    """Plain solve vs 4-parameter gradient (forward, reverse), single point and per point in a
    vmapped batch (β spread over 1–4e-9 1/Pa, d over 0.4–0.7 mm)."""
    base = as_arrays(Params())
    model, drive = FullModel(), eq41()
    opts = static_options(SolveOptions())
    fopts = static_options(_tangent_solver(SolveOptions()))
    rtol, atol = jnp.asarray(1e-6), jnp.asarray(1e-8)
    rng = np.random.default_rng(0)
    pts = np.column_stack([np.exp(rng.uniform(np.log(1e-9), np.log(4e-9), batch)),
                           rng.uniform(4e-4, 7e-4, batch), np.full(batch, 50.0),
                           np.full(batch, 2e5)])
    one = jnp.asarray(pts[:1])
    allp = jnp.asarray(pts)
    v0 = jnp.asarray(pts[0])
    cases = {
        "plain solve (metrics only)": (
            lambda: _batch_metrics(model, base, NAMES, one, drive, opts, rtol, atol),
            lambda: _batch_metrics(model, base, NAMES, allp, drive, opts, rtol, atol)),
        "gradient, forward (jacfwd + ForwardMode)": (
            lambda: _value_and_grad(model, base, NAMES, v0, drive, "energy", "forward", fopts,
                                    rtol, atol),
            lambda: _batch_value_and_grad(model, base, NAMES, allp, drive, "energy", "forward",
                                          fopts, rtol, atol)),
        "gradient, reverse (grad + RecursiveCheckpointAdjoint)": (
            lambda: _value_and_grad(model, base, NAMES, v0, drive, "energy", "reverse", opts,
                                    rtol, atol),
            lambda: _batch_value_and_grad(model, base, NAMES, allp, drive, "energy", "reverse",
                                          opts, rtol, atol)),
    }
    # forward mode through DirectAdjoint instead of ForwardMode (both allow jvp)
    def direct():
        f = lambda v: period_metrics(model, base.replace(**dict(zip(NAMES, v))), drive,
                                     solver=diffrax.Tsit5(scan_kind="lax"),
                                     adjoint=diffrax.DirectAdjoint(), max_steps=20_000)["energy"]
        return jax.jacfwd(f)(v0)

    cases["gradient, forward (jacfwd + DirectAdjoint, max_steps 2e4)"] = (
        eqx.filter_jit(direct), None)
    fns = {(name, kind): fn for name, pair in cases.items()
           for kind, fn in zip(("single", "batch"), pair) if fn is not None}
    first = {key: timed(lambda fn=fn: jax.block_until_ready(fn()))[0]
             for key, fn in fns.items()}
    # interleaved repeats, so that load from other jobs hits every case alike
    times = interleaved({key: (lambda fn=fn: jax.block_until_ready(fn()))
                         for key, fn in fns.items()}, repeats)
    med = {key: statistics.median(v["wall"]) for key, v in times.items()}
    rows = []
    for name in cases:
        tb = med.get((name, "batch"))
        rows.append((name, med[(name, "single")], None if tb is None else tb / batch,
                     first[(name, "single")], first.get((name, "batch"))))
    return rows


@eqx.filter_jit
def _metrics_logp(logp, drive, base):
    p = base.replace(**{n: jnp.exp(logp[i]) for i, n in enumerate(NAMES)})
    return period_metrics(FullModel(), p, drive, rtol=1e-10, atol=1e-12)


def bench_accuracy():
    """Normalised error |AD − FD| / max|FD| of ∂W/∂ln p (4 parameters) at the test points."""
    points = [("reference, eq 41", eq41(), {}), ("just past blow-off onset, eq 41 × 0.03",
                                                  eq41(0.03), {}),
              ("valve closed, eq 41 × 0.02", eq41(0.02), {}),
              ("sine 4 mm 30 rad/s, β = 4e-9, X_c = 0.8 mm", sine(4e-3, 30.0),
               {"beta": 4e-9, "x_pre": 8e-4})]
    rows = []
    for label, drive, over in points:
        p = Params().replace(**over)
        res = {tol: sensitivity("energy", NAMES, p, drive, options=SolveOptions(rtol=tol[0],
                                                                                 atol=tol[1]),
                                fd_check=(tol[0] == 1e-6))
               for tol in ((1e-10, 1e-12), (1e-6, 1e-8))}
        tight = res[(1e-10, 1e-12)]
        ad = np.array([tight.gradient[n] * tight.values[n] for n in NAMES])
        base = as_arrays(p)
        x0 = np.log([tight.values[n] for n in NAMES])
        h = 1e-4
        fd = []
        for i in range(4):
            e = np.zeros(4)
            e[i] = h
            fd.append((float(_metrics_logp(jnp.asarray(x0 + e), drive, base)["energy"])
                       - float(_metrics_logp(jnp.asarray(x0 - e), drive, base)["energy"]))
                      / (2 * h))
        fd = np.array(fd)
        err = np.max(np.abs(ad - fd)) / np.max(np.abs(fd))
        loose = res[(1e-6, 1e-8)]
        rows.append((label, tight.value, ad, err, max(v for v in loose.fd_error.values()),
                     loose.flags, int(tight.metrics["valve_openings"])))
    return rows


def bench_optimiser():
    from jaxdamper.design import DesignProblem, Optimizer, OptimizerSettings, optimize_design
    from jaxdamper.design import optimum_linear as ol

    rows = []

    def fun(x, data):
        d1, d2, eps, om, lim = data
        y = jnp.exp(x[0])
        w = ol.work_per_cycle(y, d1, d2, eps, om)
        return w, jnp.stack([eps / y / lim - 1.0]), dict(energy=w)

    lo, hi = (float(v) for v in ol.valid_strokes(2.0, 0.1))
    opt = Optimizer(fun, [np.log(lo) + 1e-9], [np.log(hi) - 1e-9],
                    OptimizerSettings(max_steps=300, learning_rate=0.05, inner_steps=10,
                                      tol=1e-7, xtol=1e-4))
    data = tuple(jnp.asarray(v) for v in (2.0, 0.1, 1.0, 1.0, 10.0))
    x0 = np.log([[0.8], [1.0], [2.0], [3.0]])
    t0 = time.perf_counter()
    opt.run(x0, data)
    first = time.perf_counter() - t0
    res = opt.run(x0, data)
    ref = ol.optimum(2.0, 0.1)
    rows.append(("section 6 (eq 44), 1 variable, 4 starts", res["wall_time_s"], first,
                 res["iterations"], res["converged"],
                 f"stroke {np.exp(res['x'][res['best'], 0]):.6f} m (closed form "
                 f"{ref['stroke']:.6f})", opt.n_traces))
    prob = DesignProblem(("x_pre",), (4e-4,), (2.5e-3,), force_max_limit=17000.0)
    t0 = time.perf_counter()
    r = optimize_design(prob, settings=OptimizerSettings(max_steps=150), starts=2)
    total = time.perf_counter() - t0
    rows.append(("damper M7, eq 41, x_pre, force_max <= 17 kN, 2 starts", r["wall_time_s"],
                 total, r["iterations"], r["converged"],
                 f"x_pre {r['params']['x_pre']:.5e} m, energy {r['energy']:.2f} J, force_max "
                 f"{r['force_max']:.1f} N", r["optimizer"].n_traces))
    return rows


def bench_full_example():
    from jaxdamper.design import check_design, load_config, optimize_design

    cfg = load_config(os.path.join(ROOT, "sweeps", "design.toml"))
    t0 = time.perf_counter()
    r = optimize_design(cfg["problem"], cfg["params"], cfg["drive"], options=cfg["options"],
                        settings=cfg["settings"], starts=cfg["starts"], seed=cfg["seed"])
    total = time.perf_counter() - t0
    t1 = time.perf_counter()
    chk = check_design(cfg["problem"], r, cfg["drive"], options=cfg["options"])
    return ("sweeps/design.toml (d, k, x_pre; force_max <= 15 kN; 3 starts)", r["wall_time_s"],
            total, r["iterations"], r["converged"],
            ", ".join(f"{n} {v:.4g}" for n, v in r["params"].items())
            + f"; energy {r['energy']:.2f} J; check {'passed' if chk['passed'] else 'FAILED'} "
              f"({time.perf_counter() - t1:.1f} s)", r["optimizer"].n_traces)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--full", action="store_true", help="also time sweeps/design.toml")
    a = ap.parse_args()
    costs = bench_costs(a.batch, a.repeats)
    acc = bench_accuracy()
    opt = bench_optimiser()
    if a.full:
        opt.append(bench_full_example())
    plain1, plainb = costs[0][1], costs[0][2]
    res = Result("derivatives", "What does a gradient through the solve cost against a plain "
                 "solve, how accurate is it, and how long does the design optimiser take?",
                 __file__)
    rows = []
    for name, t1, tb, c1, cb in costs:
        rows.append([name, 1e3 * t1, t1 / plain1, None if tb is None else 1e3 * tb,
                     None if tb is None else tb / plainb, c1, cb])
    res.table("Cost of a 4-parameter gradient (β, d, δ, k) of the energy per cycle",
              ["case", "single point [ms]", "× plain", "per point in batch [ms]", "× plain",
               "compile + first run, single [s]", "compile + first run, batch [s]"], rows,
              note=f"Full model (M7), eq 41, two periods, Tsit5, rtol 1e-6, atol 1e-8. Median "
              f"of {a.repeats} round-robin runs after a warm-up; per point in a vmapped batch "
              f"of {a.batch} points (β 1–4e-9 1/Pa, d 0.4–0.7 mm). Jacobian-vector products "
              "cannot go through `RecursiveCheckpointAdjoint` (a `custom_vjp`); forward mode "
              "uses `diffrax.ForwardMode()` (or `DirectAdjoint`).")
    res.value("forward_over_plain", rows[1][2])
    res.value("reverse_over_plain", rows[2][2],
              f"A 4-parameter gradient costs {rows[1][2]:.1f}× a plain solve forward, "
              f"{rows[2][2]:.1f}× reverse (single point).")
    res.table("Gradient accuracy: AD against central finite differences",
              ["point", "W [J]", "openings", "∂W/∂ln β, ∂W/∂ln d, ∂W/∂ln δ, ∂W/∂ln k [J]",
               "error (tight)", "check error (default tol)", "flags"],
              [[label, w, op, ", ".join(f"{v:.5g}" for v in ad), err, cerr,
                ", ".join(flags) or "none"] for label, w, ad, err, cerr, flags, op in acc],
              formats=["", ".5g", "", "", ".1e", ".1e", ""],
              note="∂W/∂ln p for p = β, d, δ, k. AD at rtol 1e-10; reference: central "
              "differences (step 1e-4 in ln p) of plain re-solves at rtol 1e-10. Error = max "
              "|AD − FD| / max |FD| over the four parameters. Last columns: the tool's own "
              "consistency check at the default rtol 1e-6 (step 1e-3).")
    res.table("Optimiser wall time", ["problem", "wall time to stop [s]", "incl. compile [s]",
                                      "iterations", "converged", "result", "step traces"],
              [list(r) for r in opt],
              note="Wall time of `Optimizer.run` until it stopped (converged or step limit). "
              "For the section 6 problem the step was compiled by a first run (second column); "
              "for the damper problems the first (compiling) run is the one timed, so both "
              "columns include compilation.")
    res.save()


if __name__ == "__main__":
    main()
