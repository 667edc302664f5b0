"""Accuracy of the sweep metrics (issue 9) against the event-located SciPy reference, at the
sweep's default tolerances, and the chatter points' convergence as rtol falls.

    python benchmarks/bench_metrics.py     # ~5 min on 2 cores

Writes benchmarks/results/metrics_accuracy.md (tables quoted in docs/metrics.md). The points
and the reference are the tests' (tests/test_metrics_exact.py, tests/scipy_reference.py:
DOP853 with exact seat events, rtol 1e-10, 200 001 dense samples of the last of two eq 41
periods). Errors are relative, jaxdamper against the reference.
"""

from __future__ import annotations

import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "tests"))

import test_metrics_exact as T  # noqa: E402  (the tests' points and batch runner)

OUT = os.path.join(HERE, "results", "metrics_accuracy.md")
CHATTER = ("beta=1e-10 (issue)", "beta=3e-10,d=0.4mm (issue)", "beta=2e-10,d=1.5mm (issue)",
           "beta=1e-10,d=0.1mm", "beta=3e-10,k=4e5,delta=60,x_pre=1.1mm", "beta=1e-10,d=2.5mm",
           "beta=5e-10,d=1mm")
RTOLS = (1e-4, 3e-5, 1e-5, 3e-6, 1e-6, 1e-7, 1e-8)


def err(g, r, m):
    return g[m] / r[m] - 1.0


def main():
    t0 = time.time()
    names = tuple(T.POINTS)
    refs = {n: T.reference(n) for n in names}
    got = T.jax_metrics(names)
    L = ["# Metrics against the event-located reference (issue 9)", "",
         f"`python benchmarks/bench_metrics.py`; {len(names)} points, one vmapped batch of "
         "`period_metrics` at the sweep's defaults rtol 1e-5, atol 1e-7 (Tsit5). Reference: "
         "tests/scipy_reference.py (DOP853, exact seat events, rtol 1e-10, 200 001 samples of "
         "the last period). \"bounces\": the reference's lift-offs right after a landing "
         "(not openings).", "",
         "| point | ref openings (bounces) | openings | force_max ref [N] | err | "
         "force_min ref [N] | err | energy ref [J] | err | steps |",
         "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    worst = dict(force=0.0, energy=0.0)
    conditioned = []
    for i, n in enumerate(names):
        g = {k: float(v[i]) for k, v in got.items()}
        r = refs[n]
        bounces = r["lift_offs"] - r["valve_openings"]
        L.append(f"| {n} | {r['valve_openings']:.1f} ({bounces:.0f}) | "
                 f"{g['valve_openings']:.0f} | {r['force_max']:.0f} | "
                 f"{err(g, r, 'force_max'):+.1e} | {r['force_min']:.0f} | "
                 f"{err(g, r, 'force_min'):+.1e} | {r['energy']:.2f} | "
                 f"{err(g, r, 'energy'):+.1e} | {g['n_steps']:.0f} |")
        fe = max(abs(err(g, r, "force_max")), abs(err(g, r, "force_min")))
        worst["energy"] = max(worst["energy"], abs(err(g, r, "energy")))
        if fe > 5e-3:
            spread = max(T.reference_spread(n, m) / abs(r[m]) for m in ("force_max", "force_min"))
            conditioned.append(f"- {n}: force extremes {100 * fe:.2f} % off; the reference's own "
                               f"extremes move by {100 * spread:.2f} % when β changes by "
                               f"{T.BETA_PERTURBATION:g} (relative).")
            continue
        worst["force"] = max(worst["force"], fe)
    L += ["", f"Energy within {worst['energy']:.1e} at all {len(names)} points; force extremes "
          f"within {worst['force']:.1e} at {len(names) - len(conditioned)} of them."]
    if conditioned:
        L += ["", "Ill-conditioned points (tested as 0.5 % beyond the reference's spread):", ""]
        L += conditioned
    L += ["",
          "## Chatter points against rtol", "",
          "Vmapped batch of the chatter points, atol = rtol/100. Cells: openings (largest "
          "force-extreme error, energy error).", "",
          "A failed cell would be a solver failure (max_steps reached).", "",
          "| rtol | " + " | ".join(CHATTER) + " |", "|---|" + "---:|" * len(CHATTER),
          "| reference (rtol 1e-10) | " + " | ".join(f"{refs[n]['valve_openings']:.0f}"
                                                    for n in CHATTER) + " |"]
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
        L.append(f"| {rt:g} | " + " | ".join(cells) + " |")
        print(L[-1], flush=True)
    L += ["", f"_{time.time() - t0:.0f} s._", ""]
    os.makedirs(os.path.dirname(OUT), exist_ok=True)
    with open(OUT, "w") as f:
        f.write("\n".join(L))
    print("\n".join(L))


if __name__ == "__main__":
    main()
