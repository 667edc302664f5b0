"""How should a sweep's points be batched: does ordering by predicted cost pay, and which chunk
size?

    python benchmarks/bench_batching.py [--n 32] [--parts order,chunk]

* `order`: the n × n β × d grid of sweeps/beta_d.toml in one process, chunk by chunk (compile
  excluded), once in cost order (`order = "cost"`, the default) and once in grid order with d
  outer (chunks then mix all β values). Chunk efficiency = useful / paid point-steps (under vmap
  a chunk runs until its slowest point is done) of these two and, from the same step counts,
  of β-outer grid order, a random order and the oracle (sorted by the measured steps); the rank
  correlation of predicted cost and steps.
* `chunk`: the same grid end to end (`jaxdamper sweep`, fresh process, 2 workers, compile
  included, cold cache) with chunks of 32, 128 and 512 points.
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import Result, beta_d_config, beta_d_text, run_sweep_cli, timed

import jaxdamper as jd


def efficiency(steps, order, cs):
    x = steps[order]
    paid = sum(x[i:i + cs].max() * cs for i in range(0, len(x), cs))
    return float(x.sum() / paid)


def part_order(res, n):
    from scipy.stats import spearmanr

    c = beta_d_config(n, n)
    g = c.to_dict()
    g.update(order="grid", grid={"d": g["grid"]["d"], "beta": g["grid"]["beta"]})
    c_grid = jd.SweepConfig.from_dict(g)
    jd.run_chunk(c, 0)  # compile once: the same kernel serves both orders
    rows, steps = [], np.empty(c.n_points)
    for label, cc in (("predicted cost", c), ("grid, d outer", c_grid)):
        def run_all(cc=cc):
            return [jd.run_chunk(cc, i)["n_steps"] for i in range(cc.n_chunks)]
        wall, cpu, out = timed(run_all)
        if cc is c:
            for i, s in enumerate(out):
                steps[c.chunk_points(i)] = s
        paid = sum(s.max() * c.chunk_size for s in out)
        rows.append([label, wall, cpu, float(sum(s.sum() for s in out) / paid)])
        print(rows[-1], flush=True)
    res.table(f"Measured: the {n} × {n} grid in one process, chunks of {c.chunk_size}",
              ["order", "wall [s]", "CPU [s]", "chunk efficiency"], rows)
    res.value("order_speedup", rows[1][2] / rows[0][2],
              f"Cost order {rows[1][2] / rows[0][2]:.1f}× less CPU than grid order with d "
              f"outer on the {n} × {n} grid.")
    cs, idx = c.chunk_size, np.arange(c.n_points)
    eff = [["predicted cost", efficiency(steps, c.order_index, cs)],
           ["grid, β outer", efficiency(steps, idx, cs)],
           ["grid, d outer", efficiency(steps, idx.reshape(n, n).T.ravel(), cs)],
           ["random", efficiency(steps, np.random.default_rng(0).permutation(idx), cs)],
           ["oracle (sorted by measured steps)", efficiency(steps, np.argsort(steps), cs)]]
    rho = float(spearmanr(c.point_costs(), steps).statistic)
    res.table("Chunk efficiency of other orders, from the same step counts", ["order",
              "efficiency"], eff, note=f"Spearman rank correlation of predicted cost and "
              f"measured steps: {rho:.2f}.")
    res.raw["steps"] = steps.tolist()


def part_chunk(res, n):
    rows = []
    for cs in (32, 128, 512):
        r = run_sweep_cli(beta_d_text(n, n, chunk=cs))
        rows.append([cs, r["wall_s"], r["cpu_s"], r["peak_rss_mb"], r["load_start"]])
        print(rows[-1], flush=True)
    res.table(f"Chunk size: the {n} × {n} grid end to end (fresh process, 2 workers, compile "
              "included)", ["chunk", "wall [s]", "CPU, all processes [s]", "peak RSS [MB]",
                            "load at start"], rows)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=32)
    ap.add_argument("--parts", default="order,chunk")
    args = ap.parse_args()
    res = Result("batching", "How should a sweep's points be batched: does ordering by "
                 "predicted cost pay, and which chunk size?", __file__)
    for p in args.parts.split(","):
        dict(order=part_order, chunk=part_chunk)[p](res, args.n)
    res.save()


if __name__ == "__main__":
    main()
