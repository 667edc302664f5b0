"""How fast and how accurate is one run of each ODE model against SciPy's event-located
references?

1. Speed at matched accuracy (M7, the full model).
Two periods of eq 41 at the reference set, 2001 saved samples: jaxdamper (Tsit5 and Kvaerno5
inside `SeatedSolver`) against SciPy LSODA and Radau running the event-located hybrid
reference of tests/scipy_reference.py, side by side in this one process. Accuracy is matched:
each solver's error is the max force error over the run divided by the peak force, against a
very tight event-located reference (DOP853, rtol 1e-12), and each SciPy method gets the
loosest rtol (scanned by decades) whose error is no larger than jaxdamper's at its default
rtol 1e-6. Run times: medians of `REPEATS` interleaved rounds; compile = first call − median.
2. Accuracy of M7 at every point of issue 2 and of M6 and M5 against their SciPy references
   (the numbers docs/verification.md quotes).

    python benchmarks/bench_core.py       # about 1–2 minutes on 2 cores
"""

from __future__ import annotations

import os
import sys

import diffrax
import numpy as np
import optimistix as optx
from _common import ROOT, Result, interleaved, med, timed

import jaxdamper as jd

sys.path.insert(0, os.path.join(ROOT, "tests"))
from scipy_reference import (  # noqa: E402
    PERIOD,
    POINTS,
    REF,
    eq41_np,
    last_period_energy,
    m5_reference,
    m6_reference,
    m7_reference,
)

REPEATS = 7
N_SAVE = 2001


def trace_error(force, f_ref):
    return float(np.max(np.abs(force - f_ref)) / np.max(np.abs(f_ref)))


def main():
    res = Result("core", "How fast and how accurate is one run of each ODE model against "
                 "SciPy's event-located references?", __file__)
    ts = np.linspace(0.0, 2 * PERIOD, N_SAVE)
    truth, _ = m7_reference(REF, eq41_np, ts[-1], ts, rtol=1e-12)
    f_true = REF["A"] * truth[:, 0]
    rows, fns = {}, {}
    newton = diffrax.Kvaerno5(root_finder=optx.Newton(rtol=1e-8, atol=1e-10))
    for name, solver in (("Tsit5", diffrax.Tsit5()), ("Kvaerno5", diffrax.Kvaerno5()),
                         ("Kvaerno5 + Newton root finder", newton)):
        def run(solver=solver):
            return jd.simulate(jd.Params(), jd.eq41(), n_save=N_SAVE, solver=solver)
        first, _, tr = timed(run)
        label = f"jaxdamper {name} (rtol 1e-6, atol 1e-8)"
        fns[label] = run
        rows[label] = dict(first=first, steps=f"{tr.n_steps} (+{tr.n_rejected} rejected)",
                           err=trace_error(tr["force"], f_true))
    target = next(iter(rows.values()))["err"]
    for method in ("LSODA", "Radau"):
        for rtol in (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10):
            st = {}
            out, _ = m7_reference(REF, eq41_np, ts[-1], ts, rtol=rtol, method=method, stats=st)
            err = trace_error(REF["A"] * out[:, 0], f_true)
            if err <= target:
                label = f"SciPy {method}, event-located (rtol {rtol:g})"
                break
        else:
            label = f"SciPy {method}, event-located (rtol {rtol:g}: Tsit5's error not reached)"
        fns[label] = lambda rtol=rtol, method=method: m7_reference(
            REF, eq41_np, ts[-1], ts, rtol=rtol, method=method)
        rows[label] = dict(first=None, steps=f"{st['steps']} ({st['nfev']} RHS calls)", err=err)
    samples = interleaved(fns, REPEATS)
    base = med(samples[next(iter(rows))]["wall"])
    table = []
    for label, r in rows.items():
        run = med(samples[label]["wall"])
        table.append([label, None if r["first"] is None else r["first"] - run, run,
                      med(samples[label]["cpu"]), r["steps"], r["err"], run / base])
    res.table("One full-model run: two periods of eq 41, reference set, 2001 saved samples",
              ["solver", "compile [s]", "run, median wall [s]", "run, median CPU [s]",
               "steps", "error / peak", "run time ÷ Tsit5"], table,
              note=f"Error = max |F − F_ref| / max |F_ref| against the event-located DOP853 "
              f"reference at rtol 1e-12; each SciPy method at the loosest rtol (by decades) "
              f"whose error is at most jaxdamper Tsit5's ({target:.2e}). Median of {REPEATS} "
              "interleaved rounds.")
    lsoda = next(r for r in table if "LSODA" in r[0])
    res.value("lsoda_over_tsit5", lsoda[6],
              f"One run: Tsit5 {table[0][2] * 1e3:.1f} ms; SciPy LSODA {lsoda[6]:.1f}× slower "
              "at matched accuracy.")
    m6 = {}
    for name, solver in (("default", diffrax.Kvaerno5()), ("Newton", newton)):
        tr = jd.simulate(jd.Params(), jd.eq41(), model="compressible", n_save=N_SAVE,
                         solver=solver)
        m6[name] = f"{tr.n_steps} accepted / {tr.n_rejected} rejected"
    res.note("Kvaerno5's rejections are not caused by the seat: M6 (no valve) on the same "
             f"problem shows them too ({m6['default']}). They come from its default chord root "
             f"finder (`VeryChord`, frozen Jacobian): with `optimistix.Newton` M6 takes "
             f"{m6['Newton']}.")
    res.raw["samples"] = samples
    accuracy(res)
    res.save()


def accuracy(res):
    ts = np.linspace(0.0, 2 * PERIOD, 4001)
    rows = []
    for name, change in POINTS.items():
        p = dict(REF, **change)
        ref, openings = m7_reference(p, eq41_np, ts[-1], ts)
        f_ref, e_ref = p["A"] * ref[:, 0], last_period_energy(ts, ref[:, 3])
        for rtol in (1e-6, 1e-9):
            tr = jd.simulate(jd.Params(**change), jd.eq41(), n_save=len(ts), rtol=rtol,
                             atol=rtol * 1e-2, max_steps=2_000_000)
            rows.append([name, openings, rtol, tr.n_steps, trace_error(tr["force"], f_ref),
                         abs(np.max(tr["force"]) - np.max(f_ref)) / np.max(f_ref),
                         abs(last_period_energy(ts, tr["work"]) - e_ref) / abs(e_ref)])
            print(rows[-1], flush=True)
    res.table("Accuracy of M7 against the event-located reference (all issue-2 points)",
              ["point", "openings (ref)", "rtol", "steps", "trace", "peak", "energy"], rows,
              note="Reference: DOP853 rtol 1e-10, closed mode (z) / open mode (z, X, Ẋ), events "
              "A_v|z| = kX_c and X = 0 with Ẋ reset to 0. jaxdamper: Tsit5 in `SeatedSolver`, "
              "atol = rtol/100. Trace = max force error over two periods / peak force; peak = "
              "relative error of max F; energy = relative error of the second period's work.")
    rows = []
    ts = np.linspace(0.0, 2 * PERIOD, 2001)
    z = m6_reference(REF, eq41_np, ts)
    for rtol in (1e-6, 1e-10):
        tr = jd.simulate(jd.Params(), jd.eq41(), model="compressible", n_save=len(ts),
                         rtol=rtol, atol=rtol * 1e-2)
        rows.append(["M6, reference set, eq 41", rtol, trace_error(tr["force"], REF["A"] * z)])
    ts = np.linspace(0.0, 2 * PERIOD, 1601)
    for name in ("reference", "delta -60%"):
        f_ref, _ = m5_reference(dict(REF, **POINTS[name]), eq41_np, ts[-1], ts)
        for rtol in (1e-6, 1e-9):
            tr = jd.simulate(jd.Params(**POINTS[name]), jd.eq41(), model="valve-flow",
                             n_save=len(ts), rtol=rtol, atol=rtol * 1e-2)
            rows.append([f"M5 (brentq split), {name}", rtol, trace_error(tr["force"], f_ref)])
    res.table("M6 and M5 against solve_ivp references", ["model, point", "rtol",
              "trace error / peak"], rows)


if __name__ == "__main__":
    main()
