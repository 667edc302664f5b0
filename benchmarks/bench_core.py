"""Core benchmark and accuracy table: writes benchmarks/results/core.md.

1. One full-model (M7) run of two periods of eq 41 at the reference set: jaxdamper (Tsit5 and
   Kvaerno5 inside `SeatedSolver`) against SciPy LSODA and Radau running the event-located
   hybrid reference of tests/test_references.py, side by side in this one process. Accuracy is
   matched: each solver's error is measured against a very tight event-located reference
   (DOP853, rtol 1e-12) as the max force error over the run divided by the peak force, and each
   SciPy method gets the loosest rtol (scanned by decades) whose error is no larger than
   jaxdamper's at its default rtol 1e-6. Timings are medians of `REPEATS` runs.
2. The measured error of jaxdamper against the event-located references at every check point of
   issue 2 (the numbers quoted in the README's models section).

Run: `python benchmarks/bench_core.py` (about 2–4 minutes on 2 cores).
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))

import diffrax  # noqa: E402
import jax  # noqa: E402
import optimistix as optx  # noqa: E402
from test_references import (  # noqa: E402
    PERIOD,
    POINTS,
    REF,
    eq41_np,
    last_period_energy,
    m5_reference,
    m6_reference,
    m7_reference,
)

import jaxdamper as jd  # noqa: E402

REPEATS = 7
N_SAVE = 2001


def round_robin_medians(fns, repeats=REPEATS):
    """Median wall time of each callable, timed in interleaved rounds so that a change of
    machine load during the benchmark affects every row alike."""
    times = [[] for _ in fns]
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            times[i].append(time.perf_counter() - t0)
    return [statistics.median(t) for t in times]


def trace_error(force, f_ref):
    return float(np.max(np.abs(force - f_ref)) / np.max(np.abs(f_ref)))


def benchmark(lines):
    ts = np.linspace(0.0, 2 * PERIOD, N_SAVE)
    truth, _ = m7_reference(REF, eq41_np, ts[-1], ts, rtol=1e-12)
    f_true = REF["A"] * truth[:, 0]
    rows, fns = [], []
    newton = diffrax.Kvaerno5(root_finder=optx.Newton(rtol=1e-8, atol=1e-10))
    for name, solver in (("Tsit5", diffrax.Tsit5()), ("Kvaerno5", diffrax.Kvaerno5()),
                         ("Kvaerno5 + Newton root finder", newton)):
        def run(solver=solver):
            return jd.simulate(jd.Params(), jd.eq41(), n_save=N_SAVE, solver=solver)
        t0 = time.perf_counter()
        tr = run()
        first = time.perf_counter() - t0
        fns.append(run)
        rows.append(dict(name=f"jaxdamper {name} (rtol 1e-6, atol 1e-8)", first=first,
                         steps=f"{tr.n_steps} (+{tr.n_rejected} rejected)",
                         err=trace_error(tr["force"], f_true)))
    target = rows[0]["err"]
    for method in ("LSODA", "Radau"):
        chosen = None
        for rtol in (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10):
            out, _ = m7_reference(REF, eq41_np, ts[-1], ts, rtol=rtol, method=method)
            err = trace_error(REF["A"] * out[:, 0], f_true)
            if err <= target:
                chosen = (rtol, err)
                break
        rtol, err = chosen
        st = {}
        m7_reference(REF, eq41_np, ts[-1], ts, rtol=rtol, method=method, stats=st)
        fns.append(lambda rtol=rtol, method=method: m7_reference(
            REF, eq41_np, ts[-1], ts, rtol=rtol, method=method))
        rows.append(dict(name=f"SciPy {method}, event-located (rtol {rtol:g})", first=None,
                         steps=f"{st['steps']} ({st['nfev']} RHS calls)", err=err))
    for r, med in zip(rows, round_robin_medians(fns)):
        r["run"] = med
        r["compile"] = None if r["first"] is None else r["first"] - med
    base = rows[0]["run"]
    lines += [
        "## One full-model run: two periods of eq 41, reference set, 2001 saved samples",
        "",
        f"Error = max |F − F_ref| / max |F_ref| against the event-located DOP853 reference at "
        f"rtol 1e-12. SciPy methods run the same hybrid model with event location; each got the "
        f"loosest rtol (by decades, atol scaled alike) whose error is at most jaxdamper Tsit5's "
        f"({target:.2e}). Run time: median of {REPEATS} rounds, every row timed once per round "
        f"(interleaved). Compile = first call − median run.",
        "",
        "| solver | compile [s] | run, median [s] | steps | error / peak | run time ÷ Tsit5 |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        comp = "–" if r["compile"] is None else f"{r['compile']:.2f}"
        lines.append(f"| {r['name']} | {comp} | {r['run']:.4f} | {r['steps']} | "
                     f"{r['err']:.2e} | {r['run'] / base:.1f} |")
    m6 = {}
    for name, solver in (("default", diffrax.Kvaerno5()), ("Newton", newton)):
        tr = jd.simulate(jd.Params(), jd.eq41(), model="compressible", n_save=N_SAVE,
                         solver=solver)
        m6[name] = f"{tr.n_steps} accepted / {tr.n_rejected} rejected"
    lines += ["", "Kvaerno5's rejections are not caused by the seat: M6 (no valve) on the same "
              f"problem shows them too ({m6['default']}). They come from its default chord root "
              f"finder (`VeryChord`, frozen Jacobian): with `optimistix.Newton` M6 takes "
              f"{m6['Newton']}, and M7 fewer steps but with a larger error at the same rtol "
              "(row 3).", ""]


def accuracy(lines):
    lines += [
        "## Accuracy of M7 against the event-located reference (all issue-2 points)",
        "",
        "Reference: DOP853 rtol 1e-10, closed mode (z) / open mode (z, X, Ẋ), events "
        "A_v|z| = kX_c and X = 0 with Ẋ reset to 0. jaxdamper: Tsit5 in `SeatedSolver`, "
        "atol = rtol/100. Trace = max force error over two periods / peak force; peak = relative "
        "error of max F; energy = relative error of the work over the second period.",
        "",
        "| point | openings (ref) | rtol | steps | trace | peak | energy |",
        "|---|---|---|---|---|---|---|",
    ]
    ts = np.linspace(0.0, 2 * PERIOD, 4001)
    for name, change in POINTS.items():
        p = dict(REF, **change)
        ref, openings = m7_reference(p, eq41_np, ts[-1], ts)
        f_ref = p["A"] * ref[:, 0]
        for rtol in (1e-6, 1e-9):
            tr = jd.simulate(jd.Params(**change), jd.eq41(), n_save=len(ts), rtol=rtol,
                             atol=rtol * 1e-2, max_steps=2_000_000)
            peak = abs(np.max(tr["force"]) - np.max(f_ref)) / np.max(f_ref)
            e_ref = last_period_energy(ts, ref[:, 3])
            energy = abs(last_period_energy(ts, tr["work"]) - e_ref) / abs(e_ref)
            lines.append(f"| {name} | {openings} | {rtol:g} | {tr.n_steps} | "
                         f"{trace_error(tr['force'], f_ref):.1e} | {peak:.1e} | {energy:.1e} |")
            print(lines[-1], flush=True)
    lines.append("")
    # M6 and M5
    lines += ["## M6 and M5 against solve_ivp references", "",
              "| model, point | rtol | trace error / peak |", "|---|---|---|"]
    ts = np.linspace(0.0, 2 * PERIOD, 2001)
    z = m6_reference(REF, eq41_np, ts)
    for rtol in (1e-6, 1e-10):
        tr = jd.simulate(jd.Params(), jd.eq41(), model="compressible", n_save=len(ts), rtol=rtol,
                         atol=rtol * 1e-2)
        lines.append(f"| M6, reference set, eq 41 | {rtol:g} | "
                     f"{trace_error(tr['force'], REF['A'] * z):.1e} |")
    ts = np.linspace(0.0, 2 * PERIOD, 1601)
    for name in ("reference", "delta -60%"):
        p = dict(REF, **POINTS[name])
        f_ref, _ = m5_reference(p, eq41_np, ts[-1], ts)
        for rtol in (1e-6, 1e-9):
            tr = jd.simulate(jd.Params(**POINTS[name]), jd.eq41(), model="valve-flow",
                             n_save=len(ts), rtol=rtol, atol=rtol * 1e-2)
            lines.append(f"| M5 (brentq split), {name} | {rtol:g} | "
                         f"{trace_error(tr['force'], f_ref):.1e} |")
    lines.append("")


def main():
    load0 = os.getloadavg()[0]
    lines = [
        "# Core: full-model run vs SciPy, and accuracy against event-located references",
        "",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPU cores "
        f"(shared), jax {jax.__version__} on {jax.default_backend()}, diffrax "
        f"{diffrax.__version__}, float64. Produced by `python benchmarks/bench_core.py`.",
        "",
    ]
    benchmark(lines)
    lines.insert(4, f"Load average (1 min) at start {load0:.1f}, after the timing table "
                    f"{os.getloadavg()[0]:.1f}: other jobs shared the cores, so compile times "
                    f"are noisy; the run-time rows were timed interleaved in this one process.")
    lines.insert(5, "")
    accuracy(lines)
    path = os.path.join(HERE, "results", "core.md")
    with open(path, "w") as fh:
        fh.write("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
