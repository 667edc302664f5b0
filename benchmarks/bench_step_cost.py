"""What does one solver step cost in a vmapped sweep chunk: the fixed cost of a loop iteration
against the lane count, and µs per point-step on BD-10k's cheap, median and chatter chunks?
(issue 21 item 2)

    python benchmarks/bench_step_cost.py [--lanes 1,8,64,128,256,512,1024,2048] [--repeats 3]

1. Lanes: one BD-10k point (the median chunk's median point) in every lane of a chunk of 1 …
   2048 lanes (a grid of that point repeated), so every lane takes the same steps and the loop
   runs the same iterations at every width. CPU seconds per iteration against lanes: at one
   lane it is the loop's fixed machinery (controller, seat, monitor, XLA's per-op dispatch)
   plus one lane's arithmetic, an upper bound of the fixed cost; µs per point-step at each
   width.
2. Chunks: BD-10k's own 128-point chunks in cost order, the first (costliest: low-β chatter),
   the middle one and the last full one (cheapest): CPU seconds per paid point-step (lanes ×
   the slowest lane's accepted steps: under vmap a chunk runs until its slowest point is
   done), per useful point-step (the sum of accepted steps) and the chunk efficiency.
One process, compile excluded (first call, reported apart); best of `--repeats` calls (CPU
time of this process, all threads).
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import Result, beta_d_config, timed

import jaxdamper as jd


def best_cpu(fn, repeats):
    cpus, out = [], None
    for _ in range(repeats):
        _, c, out = timed(fn)
        cpus.append(c)
    return min(cpus), cpus, out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--lanes", default="1,8,64,128,256,512,1024,2048")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--tag", default="", help="write results/step_cost_TAG.json (e.g. a run "
                    "with JAXDAMPER_LEAN=1 JAXDAMPER_KERNEL_STORE=0: the lean loop)")
    args = ap.parse_args()
    res = Result("step_cost" + (f"_{args.tag}" if args.tag else ""),
                 "What does one solver step cost: the fixed cost of a loop "
                 "iteration against lanes, and µs per point-step on BD-10k's chunks?", __file__)
    bd = beta_d_config()
    mid = bd.chunk_points(bd.n_chunks // 2)
    cols = bd.flat_columns(mid)
    i = int(np.argsort(bd.point_costs()[mid])[len(mid) // 2])
    beta, d = float(cols["beta"][i]), float(cols["d"][i])
    rows, raw = [], {}
    for lanes in (int(x) for x in args.lanes.split(",")):
        g = bd.to_dict()
        g.update(chunk_size=lanes, grid={"beta": {"values": [beta]}, "d": {"values": [d] * lanes}})
        c = jd.SweepConfig.from_dict(g)
        w0, c0, _ = timed(lambda: jd.run_chunk(c, 0))
        cpu, cpus, r = best_cpu(lambda: jd.run_chunk(c, 0), args.repeats)
        steps = int(r["n_steps"][0])
        raw[str(lanes)] = dict(cpu_s=cpus, steps=steps, first_call_wall_s=w0,
                               first_call_cpu_s=c0)
        rows.append([lanes, steps, c0 - cpu, cpu, cpu / steps * 1e6,
                     cpu / (steps * lanes) * 1e6])
        print(rows[-1], flush=True)
    res.table(f"One point (β = {beta:.3g} Pa⁻¹, d = {d * 1e3:.3g} mm) in every lane",
              ["lanes", "accepted steps", "compile CPU [s] (first − best call)",
               "solve CPU [s]", "µs per iteration", "µs per point-step"], rows,
              note="Every lane the same point: the while loop runs the same iterations at "
              "every width. CPU of this process, best of the repeats, compile excluded.")
    one = rows[0]
    by = {r[0]: r for r in rows}
    if 128 in by and len(rows) > 1:  # the headline needs a narrower width than 128 first
        res.value("fixed_us_per_iteration", one[4])
        res.value("fixed_share_at_128", one[4] / by[128][4],
                  f"One loop iteration costs {one[4]:.1f} µs at {one[0]} lane(s) (the loop's "
                  f"fixed machinery plus {one[0]} lane's arithmetic), {by[128][4]:.0f} µs at 128 "
                  f"lanes: the fixed part is at most {one[4] / by[128][4]:.0%} of a 128-lane "
                  f"step; per point-step {min(r[5] for r in rows[1:]):.2f}–"
                  f"{max(r[5] for r in rows[1:]):.2f} µs from {rows[1][0]} to {rows[-1][0]} "
                  "lanes: the cost grows with the lanes, it is not per-iteration overhead.")
    rows = []
    for label, ci in (("chatter (first in cost order)", 0), ("median", bd.n_chunks // 2),
                      ("cheap (last full)", bd.n_points // bd.chunk_size - 1)):
        jd.run_chunk(bd, ci)
        cpu, cpus, r = best_cpu(lambda: jd.run_chunk(bd, ci), args.repeats)
        s = r["n_steps"]
        paid, useful = int(s.max()) * len(s), int(s.sum())
        rows.append([label, ci, len(s), int(s.max()), cpu, cpu / paid * 1e6,
                     cpu / useful * 1e6, useful / paid])
        raw[f"chunk{ci}"] = dict(cpu_s=cpus, steps=s.tolist())
        print(rows[-1], flush=True)
        res.value(f"us_per_point_step_{label.split()[0]}", cpu / paid * 1e6)
    res.table("BD-10k's chunks (128 points, sweeps/beta_d.toml, cost order)",
              ["chunk", "index", "points", "slowest lane's steps", "CPU [s]",
               "µs per paid point-step", "µs per useful point-step", "efficiency"], rows,
              note="Paid = points × the slowest lane's accepted steps; useful = the sum of "
              "accepted steps. Rejected attempts are included in the time, not in the counts.")
    res.d.setdefault("headline", []).append(
        f"µs per paid point-step: chatter {rows[0][5]:.2f}, median {rows[1][5]:.2f}, cheap "
        f"{rows[2][5]:.2f} (issue 21 target ≤ 0.2 on the median chunk: "
        f"{'met' if rows[1][5] <= 0.2 else 'not met'}).")
    res.raw.update(raw, point=dict(beta=beta, d=d), repeats=args.repeats)
    res.save()


if __name__ == "__main__":
    main()
