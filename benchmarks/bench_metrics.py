"""How accurate are the sweep's metrics (peaks, energy, openings) against the event-located
SciPy reference, at the sweep's default tolerances, and how do the chatter points converge as
rtol falls? (issue 9)

    python benchmarks/bench_metrics.py     # ~5 min on 2 cores

Writes benchmarks/results/metrics_accuracy.json (→ .md by render.py; quoted in
docs/metrics.md). The points
and the reference are the tests' (tests/test_metrics_exact.py, tests/scipy_reference.py:
DOP853 with exact seat events, rtol 1e-10, 200 001 dense samples of the last of two eq 41
periods). Errors are relative, jaxdamper against the reference.
"""

from __future__ import annotations

import os
import sys

from _common import ROOT, Result

sys.path.insert(0, os.path.join(ROOT, "tests"))

import test_metrics_exact as T  # noqa: E402  (the tests' points and batch runner)

CHATTER = ("beta=1e-10 (issue)", "beta=3e-10,d=0.4mm (issue)", "beta=2e-10,d=1.5mm (issue)",
           "beta=1e-10,d=0.1mm", "beta=3e-10,k=4e5,delta=60,x_pre=1.1mm", "beta=1e-10,d=2.5mm",
           "beta=5e-10,d=1mm")
RTOLS = (1e-4, 3e-5, 1e-5, 3e-6, 1e-6, 1e-7, 1e-8)


def err(g, r, m):
    return g[m] / r[m] - 1.0


def main():
    res = Result("metrics_accuracy", "How accurate are the sweep's metrics against the "
                 "event-located SciPy reference, and how do chatter points converge with rtol?",
                 __file__)
    names = tuple(T.POINTS)
    refs = {n: T.reference(n) for n in names}
    got = T.jax_metrics(names)
    rows, worst, conditioned = [], dict(force=0.0, energy=0.0), []
    for i, n in enumerate(names):
        g = {k: float(v[i]) for k, v in got.items()}
        r = refs[n]
        rows.append([n, r["valve_openings"], int(r["lift_offs"] - r["valve_openings"]),
                     int(g["valve_openings"]), r["force_max"], err(g, r, "force_max"),
                     r["force_min"], err(g, r, "force_min"), r["energy"],
                     err(g, r, "energy"), int(g["n_steps"])])
        fe = max(abs(err(g, r, "force_max")), abs(err(g, r, "force_min")))
        worst["energy"] = max(worst["energy"], abs(err(g, r, "energy")))
        if fe > 5e-3:
            spread = max(T.reference_spread(n, m) / abs(r[m]) for m in ("force_max", "force_min"))
            conditioned.append(f"Ill-conditioned (tested as 0.5 % beyond the reference's "
                               f"spread): {n}: force extremes {100 * fe:.2f} % off; the "
                               f"reference's own extremes move by {100 * spread:.2f} % when β "
                               f"changes by {T.BETA_PERTURBATION:g} (relative).")
            continue
        worst["force"] = max(worst["force"], fe)
    res.table(f"{len(names)} points at the sweep's defaults (rtol 1e-5, atol 1e-7, Tsit5)",
              ["point", "ref openings", "ref bounces", "openings", "force_max ref [N]", "err",
               "force_min ref [N]", "err", "energy ref [J]", "err", "steps"], rows,
              formats=["", "", "", "", ".0f", "+.1e", ".0f", "+.1e", ".2f", "+.1e", ""],
              note="One vmapped batch of `period_metrics`. Reference: tests/scipy_reference.py "
              "(DOP853, exact seat events, rtol 1e-10, 200 001 samples of the last period). "
              "Bounces: the reference's lift-offs right after a landing (not openings).")
    res.value("energy_err_max", worst["energy"])
    res.value("force_err_max", worst["force"],
              f"Energy within {worst['energy']:.1e} at all {len(names)} points; force extremes "
              f"within {worst['force']:.1e} at {len(names) - len(conditioned)} of them.")
    for c in conditioned:
        res.note(c)
    rows = [["reference (rtol 1e-10)"] + [int(refs[n]["valve_openings"]) for n in CHATTER]]
    for rt in RTOLS:
        g = T.jax_metrics(CHATTER, rt, rt / 100)
        cells = []
        for i, n in enumerate(CHATTER):
            gi = {k: float(v[i]) for k, v in g.items()}
            if gi["status"] != 0:  # diffrax's code 1: max_steps reached (400 000)
                cells.append(f"solver failed (code {gi['status']:.0f}, "
                             f"{gi['n_steps']:.0f} accepted steps)")
                continue
            fe = max(abs(err(gi, refs[n], "force_max")), abs(err(gi, refs[n], "force_min")))
            cells.append(f"{gi['valve_openings']:.0f} ({100 * fe:.2f} %, "
                         f"{abs(err(gi, refs[n], 'energy')):.0e})")
        rows.append([rt] + cells)
        print(rows[-1], flush=True)
    res.table("Chatter points against rtol", ["rtol"] + list(CHATTER), rows,
              note="Vmapped batch of the chatter points, atol = rtol/100. Cells: openings "
              "(largest force-extreme error, energy error); a failed cell is a solver failure.")
    res.save()


if __name__ == "__main__":
    main()
