"""Compile of the sweep kernel (issue 21 item 1): where a worker's start goes, and what the
persistent compilation cache saves.

    python benchmarks/bench_compile.py                  # all parts (~3 min on 2 cores)
    python benchmarks/bench_compile.py --parts stages

Every measurement is a fresh process (`--child`), so nothing is cached in memory:

* `stages`: the BD-10k kernel (sweeps/beta_d.toml, chunk 128, the chunk-0 point set) traced,
  lowered and compiled with `jax.stages` (`jit(f).trace(...).lower().compile()`), wall and CPU
  seconds of each stage, the size of the HLO before and after XLA's optimisation (instructions,
  while loops, text characters); first with an empty persistent cache (a cold compile), then
  in a second process with the cache the first wrote (what a second local worker, a restarted
  worker or the next sweep pays), then with one `[base]` value changed (the fixed parameters
  are compiled in as constants: a new cache key, a full compile).
* `pool`: `run_sweep` with 2 local workers on a 256-point slice of BD-10k, empty cache: the
  cache entries both workers wrote (identical keys: one entry), and the same sweep again with
  the cache warm.

Results: benchmarks/results/compile.json and compile.md. The machine is shared (2 cores, other
jobs): CPU seconds are given beside wall seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
RESULTS_JSON = os.path.join(HERE, "results", "compile.json")
RESULTS_MD = os.path.join(HERE, "results", "compile.md")
BETA_D = os.path.join(ROOT, "sweeps", "beta_d.toml")


def _config_text(extra_base: str = "", n=(100, 100)) -> str:
    text = open(BETA_D).read()
    text = text.replace("logspace = [1e-10, 1e-8, 100]", f"logspace = [1e-10, 1e-8, {n[0]}]")
    text = text.replace("linspace = [1e-4, 2.5e-3, 100]", f"linspace = [1e-4, 2.5e-3, {n[1]}]")
    if extra_base:  # the [base] line carries a comment in sweeps/beta_d.toml
        text = re.sub(r"^\[base\].*$", lambda m: m.group(0) + "\n" + extra_base, text,
                      count=1, flags=re.M)
    return text


def _hlo_stats(text: str) -> dict:
    lines = [ln for ln in text.splitlines() if " = " in ln]
    return dict(chars=len(text), instructions=len(lines),
                while_loops=sum(" while(" in ln for ln in lines),
                constants=sum(" constant(" in ln for ln in lines))


def child(args) -> dict:
    """One fresh process: trace, lower and compile the BD-10k kernel (chunk 0's points)."""
    t_start = time.perf_counter()
    os.environ.setdefault("EQX_ON_ERROR", "nan")  # as the sweep's workers (sweep/pool.py)
    import jax

    import jaxdamper  # noqa: F401  (float64)
    from jaxdamper.sweep import chunk as _chunk
    from jaxdamper.sweep.config import load_config

    t_import = time.perf_counter() - t_start
    _chunk.enable_compile_cache(args.cache or None)
    import jax.numpy as jnp
    import numpy as np

    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
        fh.write(_config_text(args.extra_base))
    config = load_config(fh.name)
    os.unlink(fh.name)
    flat = config.chunk_points(0)
    cols = {k: jnp.asarray(v, dtype=jnp.float64)
            for k, v in config.flat_columns(np.asarray(flat)).items()}
    base = config.base_params()
    key = (config.model, False, config.input, config.metrics, config.sensitivities,
           config.chunk_solver(0), config.periods, config.max_steps, _chunk._frozen(base))
    fn = _chunk._kernel(*key)
    out = dict(import_s=t_import, points=len(flat))

    def stage(name, f):
        w, c = time.perf_counter(), time.process_time()
        r = f()
        out[name + "_wall_s"] = time.perf_counter() - w
        out[name + "_cpu_s"] = time.process_time() - c
        return r

    rtol, atol = jnp.asarray(config.rtol), jnp.asarray(config.atol)
    traced = stage("trace", lambda: fn.trace(None, cols, rtol, atol))
    lowered = stage("lower", lambda: traced.lower())
    out["hlo_in"] = _hlo_stats(lowered.as_text())
    compiled = stage("compile", lambda: lowered.compile())
    try:
        out["hlo_opt"] = _hlo_stats(compiled.as_text())
    except Exception as e:  # an executable loaded from the cache may hold no HLO text
        out["hlo_opt"] = dict(error=type(e).__name__)
    res = stage("first_chunk", lambda: jax.block_until_ready(compiled(None, cols, rtol, atol)))
    out["steps_max"] = int(np.max(np.asarray(res["n_steps"])))
    out["point_steps"] = int(np.sum(np.asarray(res["n_steps"])))
    if args.cache:
        out["cache_entries"] = len([f for f in os.listdir(args.cache)
                                    if not f.startswith(".")])
    return out


def run_child(cache: str, extra_base: str = "") -> dict:
    cmd = [sys.executable, os.path.abspath(__file__), "--child", "--cache", cache,
           "--extra-base", extra_base]
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    if p.returncode != 0:
        raise RuntimeError(p.stderr[-2000:])
    return json.loads(p.stdout.strip().splitlines()[-1])


def part_stages(res, args):
    with tempfile.TemporaryDirectory(prefix="bench_compile_") as tmp:
        cache = os.path.join(tmp, "cache")
        rows = {}
        rows["cold"] = run_child(cache)
        rows["warm (second process, same cache)"] = run_child(cache)
        rows["[base] delta = 61 (new constants)"] = run_child(cache, "delta = 61.0")
        rows["no persistent cache"] = run_child("")
    res["stages"] = rows


def part_pool(res, args):
    import resource

    sys.path.insert(0, ROOT)
    from jaxdamper.sweep.config import load_config

    rows = {}
    with tempfile.TemporaryDirectory(prefix="bench_compile_pool_") as tmp:
        cache = os.path.join(tmp, "cache")
        cfg = os.path.join(tmp, "c.toml")
        with open(cfg, "w") as fh:
            fh.write(_config_text(n=(16, 16)))
        n_chunks = load_config(cfg).n_chunks
        for label in ("empty cache", "warm cache"):
            out = os.path.join(tmp, label.replace(" ", "_") + ".zarr")
            env = dict(os.environ, JAXDAMPER_JAX_CACHE=cache,
                       PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
            ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            p = subprocess.run([sys.executable, "-m", "jaxdamper", "sweep", cfg, "--out", out,
                                "--jobs", "2", "--json", "--no-progress"], capture_output=True,
                               text=True, env=env, check=False)
            wall = time.perf_counter() - t0
            ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            if p.returncode != 0:
                raise RuntimeError(p.stderr[-2000:])
            rows[label] = dict(wall_s=wall, cpu_s=(ru1.ru_utime - ru0.ru_utime)
                               + (ru1.ru_stime - ru0.ru_stime),
                               cache_entries=len(os.listdir(cache)), chunks=n_chunks)
    res["pool"] = rows


PARTS = {"stages": part_stages, "pool": part_pool}


def write_md(res):
    L = ["# Compile of the sweep kernel (issue 21)", "",
         f"`python benchmarks/bench_compile.py` — machine: {platform.machine()}, "
         f"{os.cpu_count()} CPUs, {platform.system()}; load average at start {res['load']}. "
         "The machine was shared with other jobs: CPU seconds beside wall seconds; every row "
         "is a fresh process.", ""]
    st = res.get("stages")
    if st:
        L += ["## Stages of the BD-10k kernel (chunk 128, chunk 0's points)", "",
              "| case | import [s] | trace wall / CPU [s] | lower wall / CPU [s] | "
              "compile wall / CPU [s] | first chunk wall / CPU [s] | cache entries |",
              "|---|---:|---:|---:|---:|---:|---:|"]
        for k, r in st.items():
            L.append(f"| {k} | {r['import_s']:.1f} | {r['trace_wall_s']:.2f} / "
                     f"{r['trace_cpu_s']:.2f} | {r['lower_wall_s']:.2f} / {r['lower_cpu_s']:.2f}"
                     f" | {r['compile_wall_s']:.2f} / {r['compile_cpu_s']:.2f} | "
                     f"{r['first_chunk_wall_s']:.2f} / {r['first_chunk_cpu_s']:.2f} | "
                     f"{r.get('cache_entries', '–')} |")
        r = st["cold"]
        hi, ho = r["hlo_in"], r["hlo_opt"]
        L += ["", "HLO of the kernel: "
              f"{hi['instructions']:,} operations ({hi['chars']:,} characters of StableHLO) as "
              "lowered; "
              + (f"{ho['instructions']:,} instructions ({ho['while_loops']} while loops) after "
                 "XLA's optimisation." if "instructions" in ho else "")
              + f" Chunk 0: {r['points']} points, {r['point_steps']:,} point-steps, "
              f"{r['steps_max']:,} steps for the slowest point.", ""]
    pl = res.get("pool")
    if pl:
        L += ["## Two local workers (`jaxdamper sweep --jobs 2`, 256 points of BD-10k, 2 chunks)",
              "", "| cache | wall [s] | CPU, all processes [s] | cache entries after |",
              "|---|---:|---:|---:|"]
        for k, r in pl.items():
            L.append(f"| {k} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | {r['cache_entries']} |")
        L.append("")
    L += res.get("notes", [])
    with open(RESULTS_MD, "w") as fh:
        fh.write("\n".join(L) + "\n")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--parts", default=",".join(PARTS))
    ap.add_argument("--child", action="store_true")
    ap.add_argument("--cache", default="")
    ap.add_argument("--extra-base", default="")
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args)))
        return
    res = {}
    if os.path.exists(RESULTS_JSON):
        with open(RESULTS_JSON) as fh:
            res = json.load(fh)
    if not args.report_only:
        res["load"] = round(os.getloadavg()[0], 1)
        for part in args.parts.split(","):
            PARTS[part](res, args)
            with open(RESULTS_JSON, "w") as fh:
                json.dump(res, fh, indent=1)
    write_md(res)


if __name__ == "__main__":
    main()
