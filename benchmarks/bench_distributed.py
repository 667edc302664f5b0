"""What does a 2-worker Dask cluster give over one process and the local pool, what does each
chunk cost on it, and what would 10⁶ points take on N machines? (results/distributed.json)

Side by side in one run, on the sweep of `sweeps/beta_d.toml` (or a subset of its d values,
`--d-every K`, so that it fits the time; the scaled-up figure is then an extrapolation and the
file says so):

1. End to end, interleaved repeats: one process (`run_sweep(jobs=1)`), the local process pool
   (`run_sweep(jobs=2)`), and a 2-worker local Dask cluster (`run_sweep_distributed(workers=2)`,
   cluster start, worker start-up and compilation included).
2. Per-chunk costs: compilation in a fresh worker (persistent cache cold, warm, and warm but
   with equinox's callback checks left on), a chunk's steady compute time, task dispatch (a
   no-op round trip) and a chunk's result round trip through the scheduler, and the client's
   store write per chunk.
3. On paper: wall time and throughput of a 10⁶-point sweep on N machines from those costs.

Run: `python benchmarks/bench_distributed.py --d-every 5 --repeats 2 --whole-once` (about 25 min
on the shared 2-core machine; without `--whole-once` about 12 min).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import statistics
import sys
import tempfile
import time

import numpy as np
from _common import BETA_D, Result


def _noop():
    return None


def _chunk_like(n, variables):
    return {v: np.zeros(n) for v in variables}


def subset_config(config, d_every: int):
    """The config with every `d_every`-th value of its `d` axis (the whole grid for 1)."""
    if d_every == 1:
        return config
    coords = tuple(c[::d_every] if n == "d" else c for n, c in zip(config.dims, config.coords))
    return dataclasses.replace(config, coords=coords)


def median(xs):
    return statistics.median(xs) if xs else float("nan")


def cheapest_chunk(config) -> int:
    """The chunk whose costliest point has the lowest predicted cost (it compiles the same
    kernel as any other chunk, and its short run keeps first − steady a clean compile time)."""
    cost = config.point_costs()
    return int(np.argmin([cost[config.chunk_points(i)].max() for i in range(config.n_chunks)]))


def first_chunk_costs(config, cache_dir, eqx_on_error, label):
    """Start a 2-worker cluster; time its start, chunk 0 on each fresh worker, then again."""
    from distributed import Client

    from jaxdamper.sweep.distributed import run_chunk_task, start_local_cluster

    old = os.environ.get("EQX_ON_ERROR")
    os.environ["EQX_ON_ERROR"] = eqx_on_error
    try:
        t0 = time.perf_counter()
        cluster = start_local_cluster(2)
        client = Client(cluster)
        client.wait_for_workers(2)
        t_start = time.perf_counter() - t0
    finally:
        if old is None:
            os.environ.pop("EQX_ON_ERROR")
        else:
            os.environ["EQX_ON_ERROR"] = old
    text = json.dumps(config.to_dict(), sort_keys=True)
    addrs = sorted(client.scheduler_info()["workers"])
    c = cheapest_chunk(config)
    try:
        # each worker runs the cheapest chunk first (compile + run), then 3 times more (run)
        first = client.gather([client.submit(run_chunk_task, text, c, cache_dir, workers=[a],
                                             pure=False) for a in addrs])
        again = []
        for _ in range(3):
            again += client.gather([client.submit(run_chunk_task, text, c, cache_dir,
                                                  workers=[a], pure=False) for a in addrs])
    finally:
        client.close()
        cluster.close()
    f = [r[2]["seconds"] for r in first]
    s = [r[2]["seconds"] for r in again]
    return dict(label=label, start_s=t_start, first_s=median(f), steady_s=median(s))


def dispatch_costs(config, n=200):
    """Round trips on a warm 2-worker cluster: a no-op task and a chunk-sized result."""
    from distributed import Client

    from jaxdamper.sweep.distributed import start_local_cluster

    cluster = start_local_cluster(2)
    client = Client(cluster)
    client.wait_for_workers(2)
    try:
        client.submit(_noop, pure=False).result()
        t_noop, t_vals = [], []
        for _ in range(n):
            t0 = time.perf_counter()
            client.submit(_noop, pure=False).result()
            t_noop.append(time.perf_counter() - t0)
        for _ in range(n // 4):
            t0 = time.perf_counter()
            client.submit(_chunk_like, config.chunk_size, config.variables, pure=False).result()
            t_vals.append(time.perf_counter() - t0)
        # throughput of many small tasks in flight (what the scheduler adds per task)
        m = 1000
        t0 = time.perf_counter()
        client.gather(client.map(lambda i: i, range(m), pure=False))
        per_task = (time.perf_counter() - t0) / m
    finally:
        client.close()
        cluster.close()
    return dict(noop_s=median(t_noop), values_s=median(t_vals), pipelined_s=per_task)


def store_write_cost(config, tmp, n=40):
    from jaxdamper.sweep import storage as _storage
    path = os.path.join(tmp, "write.zarr")
    _storage.create_store(path, config, resume=False)
    ts = []
    for i in range(min(n, config.n_chunks)):
        vals = {v: np.zeros(len(config.chunk_points(i)), dtype=np.int64 if v in
                            ("n_steps", "status") else float) for v in config.variables}
        t0 = time.perf_counter()
        _storage.write_chunk(path, config, i, vals)
        ts.append(time.perf_counter() - t0)
    shutil.rmtree(path)
    return median(ts)


_RUNNER = """
import json, sys
from jaxdamper.sweep.config import SweepConfig
from jaxdamper.sweep.pool import run_sweep
from jaxdamper.sweep.distributed import run_sweep_distributed
if __name__ == "__main__":
    cfg_path, out, mode, cache = sys.argv[1:5]
    config = SweepConfig.from_dict(json.load(open(cfg_path)))
    if mode == "dask":
        s = run_sweep_distributed(config, out, workers=2, progress=False, cache_dir=cache)
    else:
        s = run_sweep(config, out, progress=False, jobs=int(mode))
    print(json.dumps(s.to_dict()))
"""


MODES = {"one process (jobs=1)": "1", "process pool (jobs=2)": "2", "dask, 2 workers": "dask"}


def end_to_end(config, tmp, repeats, cache_dir):
    """Each run is a fresh process (as from the command line), so every mode pays its imports
    and compilation; the modes are interleaved, repeat by repeat."""
    import subprocess

    from jaxdamper.sweep.storage import open_dataset

    cfg_path = os.path.join(tmp, "config.json")
    with open(cfg_path, "w") as fh:
        json.dump(config.to_dict(), fh)
    script = os.path.join(tmp, "runner.py")
    with open(script, "w") as fh:
        fh.write(_RUNNER)
    modes = MODES
    rows = {k: [] for k in modes}
    summaries = {}
    ref = None
    mismatches = []
    for r in range(repeats):
        for name, mode in modes.items():
            out = os.path.join(tmp, f"e2e-{r}.zarr")
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, script, cfg_path, out, mode, cache_dir],
                                  capture_output=True, text=True, check=True)
            rows[name].append(time.perf_counter() - t0)
            summaries[name] = json.loads(proc.stdout.strip().splitlines()[-1])
            ds = open_dataset(out).load()
            if ref is None:
                ref = ds
            elif not ds.identical(ref):  # every mode, every repeat: the same dataset
                mismatches.append(f"{name}, repeat {r + 1}")
            shutil.rmtree(out)
            print(f"  {name}: {rows[name][-1]:.1f} s", flush=True)
    return rows, summaries, mismatches


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--d-every", type=int, default=5, help="keep every K-th d value (1: all)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--whole-once", action="store_true",
                    help="also run each mode once on the whole 10^4-point grid")
    args = ap.parse_args(argv)

    from jaxdamper.sweep.config import load_config

    full = load_config(BETA_D)
    res = Result("distributed", "What does a 2-worker Dask cluster give over one process and "
                 "the local pool, what does a chunk cost on it, and what would 10⁶ points take "
                 "on N machines?", __file__)
    config = subset_config(full, args.d_every)
    tmp = tempfile.mkdtemp(prefix="bench-dist-")
    cache = os.path.join(tmp, "jax-cache")
    try:
        print(f"grid {config.shape} = {config.n_points} points, {config.n_chunks} chunks",
              flush=True)
        print("compile costs", flush=True)
        comp = [first_chunk_costs(config, cache, "nan", "cache cold (first sweep)"),
                first_chunk_costs(config, cache, "nan", "cache warm"),
                first_chunk_costs(config, cache, "raise",
                                  "cache warm, EQX_ON_ERROR=raise (callbacks: not cacheable)")]
        for c in comp:
            print(" ", c, flush=True)
        print("dispatch", flush=True)
        disp = dispatch_costs(config)
        print(" ", disp, flush=True)
        t_write = store_write_cost(config, tmp)
        print("  store write", t_write, flush=True)
        print("end to end", flush=True)
        rows, summaries, mismatches = end_to_end(config, tmp, args.repeats, cache)
        whole = None
        if args.whole_once and config is not full:
            print("whole grid, once", flush=True)
            whole = end_to_end(full, tmp, 1, cache)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    write_results(res, args, full, config, comp, disp, t_write, rows, summaries, mismatches,
                  whole)
    res.save()


def write_results(res, args, full, config, comp, disp, t_write, rows, summaries, mismatches,
                  whole):
    med = {k: median(v) for k, v in rows.items()}
    base = med["one process (jobs=1)"]
    dask_s = summaries["dask, 2 workers"]
    # steady compute per chunk: the workers' busy time less one (warm-cache) compile per worker
    # that compiled, over all chunks (a worker's first chunk is not a typical one: with
    # costliest-first order it is the costliest)
    w = dask_s["workers"].values()
    compile_warm = max(0.0, comp[1]["first_s"] - comp[1]["steady_s"])
    n_first = sum(r["first_chunk_s"] is not None for r in w)
    busy = sum(r["busy_s"] for r in w) - n_first * compile_warm
    t_chunk = busy / dask_s["chunks_computed"]
    if dask_s["chunks_computed"] <= n_first or t_chunk <= 0:
        # every worker ran only its first (compiling) chunk: no steady chunk was seen
        t_chunk = comp[0]["steady_s"]
        res.note("The Dask run had no steady chunk (each worker ran only its first); the "
                 "projection uses the compiled cheapest chunk's time instead.")
    # the client's serial work per chunk, measured in the Dask run: fetch result + write store
    t_client = (dask_s["client_fetch_s"] + dask_s["client_write_s"]) / dask_s["chunks_computed"]
    scale = full.n_points / config.n_points
    res.note("Every run's dataset is identical to the first." if not mismatches else
             f"**Datasets differing from the first run: {'; '.join(mismatches)}**.")
    sub = "the whole grid" if args.d_every == 1 else (
        f"every {args.d_every}th d value (1/{scale:.0f} of the points)")
    res.table(f"End to end: `sweeps/beta_d.toml`, {sub}: {config.n_points} points, "
              f"{config.n_chunks} chunks", ["mode", "median [s]", "runs [s]",
                                            "speed-up vs one process", "points/s"],
              [[k, med[k], v, base / med[k], config.n_points / med[k]] for k, v in rows.items()],
              note="Fresh processes, compile and (for Dask) cluster start included; modes "
              "interleaved, repeat by repeat.")
    res.value("dask_speedup_subset", base / med["dask, 2 workers"])
    if whole is not None:
        wrows, _, wmis = whole
        wbase = wrows["one process (jobs=1)"][0]
        res.table(f"The whole grid ({full.n_points} points), one run of each mode"
                  + (f" (differing datasets: {'; '.join(wmis)})" if wmis else ""),
                  ["mode", "wall [s]", "speed-up vs one process", "points/s"],
                  [[k, v[0], wbase / v[0], full.n_points / v[0]] for k, v in wrows.items()])
    res.table("Per-worker throughput of the last Dask run", ["worker", "chunks", "points",
              "busy [s]", "points/s", "first chunk [s]"],
              [[a, r["chunks"], r["points"], r["busy_s"], r["points_per_s"], r["first_chunk_s"]]
               for a, r in sorted(dask_s["workers"].items())])
    costs = [[f"2-worker cluster start ({c['label']})", c["start_s"]] for c in comp]
    costs += [[f"first chunk in a fresh worker, {c['label']}", c["first_s"]] for c in comp]
    costs += [[f"same chunk again (compiled; the cheapest chunk, {cheapest_chunk(config)})",
               comp[0]["steady_s"]],
              ["mean steady chunk of this grid (Dask run: busy time less compiles)", t_chunk],
              ["task dispatch: no-op round trip, one at a time", disp["noop_s"]],
              ["task dispatch: many tasks in flight, per task", disp["pipelined_s"]],
              [f"chunk result round trip ({len(config.variables)} variables × "
               f"{config.chunk_size} points)", disp["values_s"]],
              ["store write by the client, per chunk (alone)", t_write],
              ["the client's serial work per chunk in the Dask run (fetch + write)", t_client]]
    res.table("Per-chunk costs", ["cost", "seconds"], costs)
    warm, cold = comp[1]["first_s"], comp[0]["first_s"]
    res.note(f"A fresh worker's first chunk: {cold:.1f} s with a cold persistent cache, "
             f"{warm:.1f} s warm, {comp[2]['first_s']:.1f} s with `EQX_ON_ERROR=raise` (host "
             "callbacks: JAX does not cache the kernel; workers run with `EQX_ON_ERROR=nan`).")
    n_chunks = -(-10**6 // config.chunk_size)
    t_start, proj = comp[1]["start_s"], []
    for n in (1, 2, 4, 8, 16, 32, 64, 128):
        w = 2 * n
        per = max(t_chunk / w, t_client)
        proj.append([n, w, config.chunk_size / per, _fmt_time(t_start + cold + n_chunks * per),
                     "workers" if t_chunk / w >= t_client else "client (store writes)"])
    res.table("On paper: a 10⁶-point sweep on N machines (2 workers each)",
              ["machines N", "workers W", "points/s", "wall for 10⁶ points", "limited by"], proj,
              note=f"Wall ≈ start + compile + {n_chunks}·max(t_c / W, t_s): steady chunk t_c = "
              f"{t_chunk:.2f} s, the client's serial work per chunk t_s = {t_client * 1e3:.1f} "
              f"ms, compile {cold:.1f} s, cluster start {t_start:.1f} s, all measured above. "
              "Not included: network transfer, a slower shared filesystem, the tail.")


def _fmt_time(s):
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


if __name__ == "__main__":
    sys.exit(main())
