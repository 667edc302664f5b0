"""How long does BD-10k (`jaxdamper sweep sweeps/beta_d.toml`, 10⁴ points) take end to end, cold
and warm, and how does its cost per point compare with a SciPy LSODA loop at matched accuracy?

    python benchmarks/bench_sweep.py [--repeats 3] [--n-sample 30] [--n 100]

(`--n`: an n × n grid of the same ranges instead of 100 × 100, for a quick check.)

1. End to end: fresh `jaxdamper sweep` processes (2 jobs: the sweep's own process and a
   spawned worker; compile included), cold =
   an empty persistent compilation cache, warm = the cache a previous run wrote; rounds
   alternate warm and cold. Wall, CPU of all processes, peak RSS of the process tree, failures.
2. A SciPy loop: `--n-sample` points drawn at random from the grid, each solved by
   `solve_ivp(LSODA)` with the seat by event location (tests/scipy_reference.py, written from
   the equations, not from jaxdamper's right-hand side) at rtol 1e-5 … 1e-8. Accuracy of
   the sweep and of every LSODA setting: the energy of the measured period against the same
   event-located reference with DOP853 at rtol 1e-10. Matched accuracy = the loosest LSODA rtol
   whose median error is at most the sweep's; the speed-up is its seconds per point over the
   sweep's (wall of the median cold run / 10⁴, compile included). Beside them, a Python loop
   of single `jd.period_metrics` solves of the same points (jitted once, compile excluded).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time

import numpy as np
from _common import ROOT, Result, beta_d_config, beta_d_text, med, run_sweep_cli

sys.path.insert(0, os.path.join(ROOT, "tests"))


def scipy_energy(beta, d, rtol, method):
    """Energy of the last of two eq 41 periods at (β, d), event-located SciPy M7 [J]."""
    import scipy_reference as S

    p = dict(S.REF, beta=beta, d=d)
    ts = np.array([S.PERIOD, 2 * S.PERIOD])
    y, _ = S.m7_reference(p, S.eq41_np, ts[-1], ts, rtol=rtol, method=method)
    return float(y[1, 3] - y[0, 3])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--n-sample", type=int, default=30)
    ap.add_argument("--n", type=int, default=100)
    args = ap.parse_args()
    res = Result("sweep", "How long does BD-10k take end to end, cold and warm, and how much "
                 "faster per point is it than a SciPy LSODA loop at matched accuracy?", __file__)
    text = beta_d_text(args.n, args.n)
    n_points = args.n * args.n
    cache = tempfile.mkdtemp(prefix="bench_sweep_cache_")
    runs = dict(cold=[], warm=[])
    order = ["cold"] + ["warm", "cold"] * (args.repeats - 1) + ["warm"]
    for i, kind in enumerate(order):
        # the first cold run writes the cache every warm run reads
        r = run_sweep_cli(text, cache=cache if i == 0 else (cache if kind == "warm" else None),
                          keep=("energy",) if i == 0 else ())
        if i == 0:
            energy = r.pop("arrays")["energy"]
        r.pop("arrays", None)
        runs[kind].append(r)
        print(kind, {k: r[k] for k in ("wall_s", "cpu_s", "peak_rss_mb", "load_start")},
              flush=True)
    shutil.rmtree(cache, ignore_errors=True)
    rows = []
    for kind in ("cold", "warm"):
        rs = runs[kind]
        w = med([r["wall_s"] for r in rs])
        rows.append([kind, len(rs), w, [round(r["wall_s"], 1) for r in rs],
                     med([r["cpu_s"] for r in rs]), n_points / w,
                     max(r["peak_rss_mb"] for r in rs), rs[0]["steps_total"],
                     sum(r["failures"] for r in rs), [r["load_start"] for r in rs]])
        res.value(f"{kind}_wall_s", w)
        res.value(f"{kind}_cpu_s", rows[-1][4])
    res.table(f"End to end: `jaxdamper sweep sweeps/beta_d.toml` ({n_points:,} points, 2 "
              "jobs)",
              ["cache", "runs", "median wall [s]", "walls [s]", "median CPU, all processes [s]",
               "points/s", "peak RSS [MB]", "accepted steps (sum)", "failures",
               "load at each start"], rows,
              note="Fresh processes, compile included; cold = empty persistent compilation "
              "cache, warm = the cache of the first cold run. Rounds alternate.")
    cold, warm = res.d["values"]["cold_wall_s"], res.d["values"]["warm_wall_s"]
    name = "BD-10k" if args.n == 100 else f"{args.n} × {args.n} grid"
    res.d.setdefault("headline", []).append(
        f"{name}: {cold:.1f} s cold, {warm:.1f} s warm (medians of {args.repeats}; issue 21 "
        f"targets ≤ 20 s cold, ≤ 14 s warm: {'met' if cold <= 20 else 'not met'} / "
        f"{'met' if warm <= 14 else 'not met'}).")

    c = beta_d_config(args.n, args.n)
    rng = np.random.default_rng(1)
    flat = np.sort(rng.choice(c.n_points, args.n_sample, replace=False))
    cols = c.flat_columns(flat)
    t0 = time.perf_counter()
    ref = np.array([scipy_energy(b, d, 1e-10, "DOP853") for b, d in zip(cols["beta"],
                                                                        cols["d"])])
    print(f"DOP853 reference: {time.perf_counter() - t0:.0f} s", flush=True)
    err_sweep = np.abs(energy[flat] / ref - 1)
    sweep_s = cold / c.n_points
    rows = [["sweep (vmapped chunks, 2 jobs; cold wall / points)", sweep_s * 1e3, 1.0,
             float(np.median(err_sweep)), float(err_sweep.max())]]
    # a Python loop of single solves, as a user would write it (jitted once; compile apart)
    import jax

    import jaxdamper as jd

    one = jax.jit(lambda b, d: jd.period_metrics(jd.FullModel(), jd.Params(beta=b, d=d),
                                                 jd.eq41(), rtol=c.rtol, atol=c.atol,
                                                 max_steps=c.max_steps)["energy"])
    jax.block_until_ready(one(cols["beta"][0], cols["d"][0]))
    t0 = time.perf_counter()
    for b, d in zip(cols["beta"], cols["d"]):
        jax.block_until_ready(one(b, d))
    loop_s = (time.perf_counter() - t0) / len(flat)
    rows.append(["Python loop of single jaxdamper solves (`jd.period_metrics`, jitted once)",
                 loop_s * 1e3, loop_s / sweep_s, None, None])
    lsoda = {}
    for rtol in (1e-5, 1e-6, 1e-7, 1e-8):
        t0 = time.perf_counter()
        e = np.array([scipy_energy(b, d, rtol, "LSODA") for b, d in zip(cols["beta"],
                                                                        cols["d"])])
        s = (time.perf_counter() - t0) / len(flat)
        err = np.abs(e / ref - 1)
        lsoda[rtol] = dict(s_per_point=s, err_median=float(np.median(err)),
                           err=err.tolist())
        rows.append([f"SciPy LSODA rtol {rtol:g}, event-located", s * 1e3, s / sweep_s,
                     float(np.median(err)), float(err.max())])
        print(rows[-1], flush=True)
    matched = [r for r in lsoda if lsoda[r]["err_median"] <= np.median(err_sweep)]
    best = max(matched) if matched else min(lsoda)
    ratio = lsoda[best]["s_per_point"] / sweep_s
    res.table(f"Per point: the sweep against a SciPy loop ({len(flat)} random points of the "
              "grid)", ["method", "ms per point", "× the sweep", "energy error median",
                        "energy error max"], rows,
              note="Error: |E / E_ref − 1| of the last period's energy, E_ref by DOP853 rtol "
              "1e-10 with event location. The loop runs in one process on one core.")
    res.value("speedup_vs_lsoda", ratio,
              f"Per point {ratio:.0f}× a SciPy LSODA loop at "
              f"{'matched' if matched else 'NOT matched (tightest tried)'} accuracy (rtol "
              f"{best:g}; issue 21 target ≥ 400×: {'met' if ratio >= 400 else 'not met'}).")
    res.raw.update(runs=runs, sample=flat.tolist(), energy_ref=ref.tolist(),
                   energy_sweep=energy[flat].tolist(), lsoda={str(k): v for k, v in
                                                              lsoda.items()})
    res.save()


if __name__ == "__main__":
    main()
