"""How long does the whole figure gallery (`jaxdamper figures`) take cold, and each figure in it?

    python benchmarks/bench_figures.py [--repeats 3]

Each run is a fresh process (JIT compilation included, as a user pays it); medians over the
repeats of the whole set and of each figure (from the CLI's --json report), the PNGs' sizes,
and the target (whole set ≤ 120 s on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

from _common import Result, med, run_process

TARGET_S = 120.0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    res = Result("figures", "How long does the whole figure gallery take cold, and each figure "
                 "in it?", __file__)
    runs, per = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            out = os.path.join(tmp, f"run{i}")
            r = run_process([sys.executable, "-m", "jaxdamper", "figures", "--out", out,
                             "--json"])
            for f in json.loads(r.pop("stdout"))["figures"]:
                per.setdefault(f["key"], []).append(f["seconds"])
            runs.append(r)
            print(f"run {i}: {r['wall_s']:.1f} s", flush=True)
        sizes = {f: os.path.getsize(os.path.join(out, f)) for f in sorted(os.listdir(out))}
    from jaxdamper.figures import FILE_NAMES

    walls = [r["wall_s"] for r in runs]
    res.table("Whole set, fresh processes", ["runs", "median wall [s]", "walls [s]",
              "median CPU [s]", "PNGs", "largest PNG [kB]", "target [s]"],
              [[len(runs), med(walls), walls, med([r["cpu_s"] for r in runs]), len(sizes),
                max(sizes.values()) / 1000, TARGET_S]])
    res.table("Per figure (the CLI's own timing, compile included)",
              ["figure", "median [s]", "PNG [kB]"],
              [[k, med(v), sizes.get(FILE_NAMES[k], 0) / 1000] for k, v in per.items()],
              note="The rest of the wall time is Python/JAX import and process start-up.")
    res.value("wall_s", med(walls), f"Whole gallery {med(walls):.1f} s cold (target ≤ "
              f"{TARGET_S:.0f} s: {'met' if med(walls) <= TARGET_S else 'NOT met'}).")
    res.raw.update(runs=runs, per_figure=per)
    res.save()


if __name__ == "__main__":
    main()
