"""How long do the shipped force-driven host files take end to end (docs/models.md §10.5)?

    python benchmarks/bench_hosts.py

Each in a fresh process (`jaxdamper sweep …` / `jaxdamper optimize …`), cold (an empty
persistent compilation cache) and then warm (the cache the cold run filled):
sweeps/drop_test.toml (20 points), sweeps/storey.toml (12 points, a 5 s Kanai–Tajimi record) and
sweeps/drop_test_design.toml (2 starts, 80 augmented-Lagrangian steps with forward-mode
derivatives through the solve, the check). Wall and CPU seconds (process and children), peak
RSS, the 1-minute load at the start (the machine is shared), the solver steps.
Writes results/hosts.json (→ hosts.md by render.py).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile

from _common import ROOT, Result, run_process, run_sweep_cli

SWEEPS = ("drop_test", "storey")


def main():
    res = Result("hosts", "How long do the shipped drop-test and storey sweeps and the drop-test "
                 "design take end to end, cold and warm?", __file__)
    rows = []
    tmp = tempfile.mkdtemp(prefix="bench_hosts_")
    try:
        for name in SWEEPS:
            with open(os.path.join(ROOT, "sweeps", f"{name}.toml")) as fh:
                text = fh.read()
            cache = os.path.join(tmp, f"cache_{name}")
            for kind in ("cold", "warm"):
                r = run_sweep_cli(text, cache=cache, extra=("--jobs", "1"))
                rows.append([f"sweep sweeps/{name}.toml", kind, r["points"], r["wall_s"],
                             r["cpu_s"], r["peak_rss_mb"], r["load_start"], r["steps_total"]])
                res.raw[f"{name}_{kind}"] = {k: v for k, v in r.items() if k != "arrays"}
        cache = os.path.join(tmp, "cache_design")
        for kind in ("cold", "warm"):
            out = os.path.join(tmp, f"design_{kind}")
            r = run_process([sys.executable, "-m", "jaxdamper", "optimize",
                             os.path.join(ROOT, "sweeps", "drop_test_design.toml"), "--out",
                             out, "--json", "--quiet"],
                            env=dict(JAXDAMPER_JAX_CACHE=cache))
            with open(os.path.join(out, "result.json")) as fh:
                design = json.load(fh)
            rows.append(["optimize sweeps/drop_test_design.toml", kind, 2, r["wall_s"],
                         r["cpu_s"], r["peak_rss_mb"], r["load_start"],
                         int(design["metrics"]["n_steps"])])
            res.raw[f"design_{kind}"] = dict(wall_s=r["wall_s"], cpu_s=r["cpu_s"],
                                             peak_rss_mb=r["peak_rss_mb"],
                                             load_start=r["load_start"],
                                             params=design["params"],
                                             objective_value=design["objective_value"],
                                             stroke_max=design["metrics"]["stroke_max"],
                                             iterations=design["iterations"],
                                             check_passed=design["check"]["passed"])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    res.table("End to end, one fresh process each", ["run", "cache", "points / starts",
                                                      "wall [s]", "CPU [s]", "peak RSS [MB]",
                                                      "load at start", "solver steps"],
              rows, formats=["", "", "d", ".1f", ".1f", ".0f", ".2f", ",d"],
              note="--jobs 1 for the sweeps; the design's steps are its optimum's run. Wall "
                   "times on a shared machine: read the CPU column beside them.")
    for r in rows:
        key = r[0].split("/")[-1].removesuffix(".toml") + "_" + r[1]
        res.value(f"{key}_cpu_s", round(r[4], 1))
    d = res.raw["design_warm"]
    res.value("design_check_passed", d["check_passed"],
              f"drop-test design: {d['objective_value']:.3f} g at stroke "
              f"{d['stroke_max'] * 1e3:.1f} mm (limit 70 mm), check passed: "
              f"{d['check_passed']}")
    res.save()


if __name__ == "__main__":
    main()
