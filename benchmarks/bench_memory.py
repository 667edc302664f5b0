"""Does a sweep's memory stay flat as the grid grows? Peak RSS of `jaxdamper sweep` against the
number of points at a fixed cost per point.

    python benchmarks/bench_memory.py [--sizes 32,100,316]

Cheap points (β 3e-9 … 1e-8, one period of eq 41) so that 10⁵ points fit the time; an n × n
β × d grid for each size, a fresh process each (2 workers, compile included, cold cache); peak
RSS of the whole process tree (main + workers) sampled every 0.1 s.
"""

from __future__ import annotations

import argparse

from _common import Result, beta_d_text, run_sweep_cli


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="32,100,316", help="n of the n × n grids")
    args = ap.parse_args()
    res = Result("memory", "Does a sweep's peak memory stay flat as the grid grows from 10³ to "
                 "10⁵ points?", __file__)
    rows = []
    for n in (int(x) for x in args.sizes.split(",")):
        r = run_sweep_cli(beta_d_text(n, n, beta=(3e-9, 1e-8), periods=1))
        res.raw.setdefault("runs", []).append(r)
        rows.append([n * n, r["wall_s"], r["cpu_s"], r["peak_rss_mb"], r["failures"],
                     r["load_start"]])
        print(rows[-1], flush=True)
    res.table("Peak RSS against grid size (cheap points, one period)",
              ["points", "wall [s]", "CPU, all processes [s]", "peak RSS [MB]", "failures",
               "load at start"], rows)
    peaks = [r[3] for r in rows]
    res.value("peak_rss_mb_max", max(peaks),
              f"Peak RSS {min(peaks):.0f}–{max(peaks):.0f} MB from {rows[0][0]:,} to "
              f"{rows[-1][0]:,} points: the pool keeps 2·jobs chunks in flight and writes each "
              "chunk as it finishes.")
    res.save()


if __name__ == "__main__":
    main()
