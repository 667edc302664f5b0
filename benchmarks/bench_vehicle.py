"""How long does the 1000-point quarter-car comfort map take through the sweep engine, and
where does its kernel's time go? (issue 13)

    python benchmarks/bench_vehicle.py [--workers 2] [--repeats 1] [--cpu] [--profile]
                                       [--chunk-cpu 100,250] [--from-json]

1. The map of sweeps/quarter_car_map.toml (d × k, full model, ISO 8608 class C at 20 m/s, 5 s
   measured) through `run_sweep` with `--workers` spawned processes: wall time end to end
   (worker start, compile, solve, store), median of `--repeats`; `--cpu` adds the CPU seconds
   of every chunk measured inside its worker; the map → docs/figures/vehicle_map.png.
2. `--profile`: CPU per lane-step of the map's solve by solver (diffrax's Tsit5 vs the unrolled
   one) and road evaluation (indexed vs in-bounds gathers) at 25/100/250 lanes, and ns per
   right-hand-side call with road/filter variants; `--chunk-cpu`: the whole map in one process
   by chunk size.
Writes results/vehicle.json (raw: the parts' dicts; → vehicle.md by render.py); parts not rerun
are kept from the file; `--from-json` only rebuilds the tables.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np
from _common import ROOT, Result

FIG = os.path.join(ROOT, "docs", "figures")
MAP_TOML = os.path.join(ROOT, "sweeps", "quarter_car_map.toml")


def comfort_map(workers: int):
    """The map through the sweep engine (`run_sweep`, as `jaxdamper sweep` runs it): spawned
    workers, cost order, zarr store; wall time of the whole call (worker start, compile —
    unless JAX's persistent cache already holds the kernel — solve, store, finalise)."""
    import shutil
    import tempfile

    from jaxdamper.sweep import load_config, open_dataset, run_sweep

    cfg = load_config(MAP_TOML)
    tmp = tempfile.mkdtemp(prefix="bench_vehicle_")
    out = os.path.join(tmp, "map.zarr")
    try:
        t0 = time.perf_counter()
        summary = run_sweep(cfg, out, progress=False, jobs=workers)
        wall = time.perf_counter() - t0
        ds = open_dataset(out)
        flat = {v: np.asarray(ds[v].values) for v in cfg.variables}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return cfg, flat, wall, summary


def _chunk_cpu(args):
    cfg_dict, i = args
    import jaxdamper  # noqa: F401
    from jaxdamper.sweep import SweepConfig, run_chunk

    cfg = SweepConfig.from_dict(cfg_dict)
    c0 = time.process_time()
    out = run_chunk(cfg, i)
    return i, out, time.process_time() - c0


def cpu_seconds(workers: int):
    """CPU seconds of every chunk, each measured inside its worker (`time.process_time`: all
    of the process's threads), so the work is known even when other jobs share the cores;
    the first chunk of each worker includes its compile."""
    import concurrent.futures as cf
    import multiprocessing

    from jaxdamper.sweep import load_config
    from jaxdamper.toml_io import read_toml

    d = read_toml(MAP_TOML)
    cfg = load_config(MAP_TOML)
    ctx = multiprocessing.get_context("spawn")
    cpu = []
    with cf.ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        for _, _, c in pool.map(_chunk_cpu, [(d, i) for i in range(cfg.n_chunks)]):
            cpu.append(c)
    return cpu


# ---- profile of the map's kernel (issue 13: measure before optimising) ----------------------
def _indexed_road():
    """The ISO 8608 road as it was evaluated before: plain indexing of the spline table
    (XLA's bounds handling in every gather)."""
    import jax.numpy as jnp

    from jaxdamper.vehicle.roads import ProfileRoad

    class IndexedRoad(ProfileRoad):
        def __call__(self, t):
            x = self.speed * t
            n = self.coef.shape[1]
            i = jnp.clip(jnp.floor(x / self.dx).astype(jnp.int32), 0, n - 1)
            s = x - i * self.dx
            c3, c2, c1, c0 = self.coef[0, i], self.coef[1, i], self.coef[2, i], self.coef[3, i]
            h = ((c3 * s + c2) * s + c1) * s + c0
            dh = (3.0 * c3 * s + 2.0 * c2) * s + c1
            return h, self.speed * dh

    return IndexedRoad


def _map_points(n, seed=1):
    """n points of the map's d × k plane around its median cost (d 1.8–2.2 mm, k ~1e5 N/m)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(1.8e-3, 2.2e-3, n), 10 ** rng.uniform(4.9, 5.1, n)


def _solve_cost(lanes, solver, road, t_end=3.0, repeats=2):
    """CPU seconds of the map's solve over `lanes` points (vmapped, best of `repeats` after
    the compile), accepted and rejected steps and the Wk RMS of each point."""
    import jax
    import jax.numpy as jnp

    from jaxdamper.vehicle.metrics import metrics_from_run
    from jaxdamper.vehicle.quarter_car import quarter_car
    from jaxdamper.vehicle.solve import solve_vehicle
    from jaxdamper.vehicle.sweep import build

    model = quarter_car("full")

    def one(d, k):
        v, p = build({"d": d, "k": k})
        args = model.make_args(v, p, road, t_meas=2.0)
        ys, out, st = solve_vehicle(model, args, jnp.array([2.0, t_end]), solver,
                                    jnp.asarray(1e-4), jnp.asarray(1e-6), 200_000,
                                    t0=jnp.zeros(()))
        wk = metrics_from_run(model, ys, out)["rms_body_acc_wk"]
        return st["n_steps"], st["n_rejected"], wk

    d, k = (jnp.asarray(x) for x in _map_points(lanes))
    f = jax.jit(jax.vmap(one))
    jax.block_until_ready(f(d, k))
    best = float("inf")
    for _ in range(repeats):
        c0 = time.process_time()
        n, nr, wk = jax.block_until_ready(f(d, k))
        best = min(best, time.process_time() - c0)
    n, nr = np.asarray(n), np.asarray(nr)
    return best, n, nr, np.asarray(wk)


def _rhs_cost(road, lanes=250, n_iter=4000, no_wk=False):
    """CPU nanoseconds per lane and right-hand-side call of the full quarter-car (best of 5)."""
    import sys as _sys

    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from jaxdamper.vehicle.quarter_car import quarter_car
    from jaxdamper.vehicle.sweep import build

    qc = _sys.modules["jaxdamper.vehicle.quarter_car"]
    model = quarter_car("full")
    d, k = (jnp.asarray(x) for x in _map_points(lanes))

    def mk(d, k):
        v, p = build({"d": d, "k": k})
        a = model.make_args(v, p, road, t_meas=2.0)
        return eqx.tree_at(lambda a: a.road, a, 0.0 * d)   # the road stays unbatched

    args = jax.vmap(mk)(d, k)
    s0 = 1e-4 * jnp.asarray(np.random.default_rng(0).standard_normal((lanes, model.n_state)))
    t0 = 2.0 + 0.37 * jnp.arange(lanes) / lanes

    def one(t, s, a):
        return model.rhs(t, s, eqx.tree_at(lambda a: a.road, a, road))

    def loop(s, t):
        def it(i, c):
            s, t = c
            return s + 1e-9 * jax.vmap(one)(t, s, args), t + 1e-4
        return jax.lax.fori_loop(0, n_iter, it, (s, t))[0]

    orig = qc.wk_rhs
    if no_wk:
        qc.wk_rhs = lambda x, u: (jnp.zeros_like(x), u)
    try:
        g = jax.jit(loop)
        jax.block_until_ready(g(s0, t0))
        best = float("inf")
        for _ in range(5):
            c0 = time.process_time()
            jax.block_until_ready(g(s0, t0))
            best = min(best, time.process_time() - c0)
    finally:
        qc.wk_rhs = orig
    return best / (n_iter * lanes) * 1e9


def chunk_cpu(sizes):
    """CPU seconds of the whole map computed in this one process, chunk by chunk, for each
    chunk size (the compile excluded: one chunk is run first), and the mean ratio of the
    slowest lane's steps to the median lane's in a chunk (lanes that wait for the slowest)."""
    import dataclasses

    from jaxdamper.sweep import load_config, run_chunk

    cfg0 = load_config(MAP_TOML)
    out = []
    for cs in sizes:
        cfg = dataclasses.replace(cfg0, chunk_size=int(cs))
        run_chunk(cfg, cfg.n_chunks - 1)
        tot, waste = 0.0, []
        for i in range(cfg.n_chunks):
            c0 = time.process_time()
            r = run_chunk(cfg, i)
            tot += time.process_time() - c0
            waste.append(float(np.max(r["n_steps"]) / np.median(r["n_steps"])))
        out.append(dict(chunk_size=int(cs), chunks=cfg.n_chunks, cpu_s=tot,
                        slowest_over_median=float(np.mean(waste)), load=os.getloadavg()[0]))
        print(out[-1], flush=True)
    return out


def profile():
    """Where the map's time goes (written to the report's profile section)."""
    import diffrax
    import equinox as eqx

    from jaxdamper.solve import default_solver
    from jaxdamper.vehicle.roads import SineRoad, parse_road

    road, _ = parse_road("iso8608:C:20:0", t_end=7.0)
    indexed = _indexed_road()(coef=road.coef, dx=road.dx, speed=road.speed)

    class ZeroRoad(eqx.Module):
        def __call__(self, t):
            return 0.0 * t, 0.0 * t

    out = dict(load_before=os.getloadavg(), solver_now=type(default_solver()).__name__)
    rows = []
    for label, solver, rd in (("diffrax.Tsit5, indexed road (before)", diffrax.Tsit5(), indexed),
                              ("unrolled Tsit5, indexed road", default_solver(), indexed),
                              ("unrolled Tsit5, in-bounds gathers (now)", default_solver(), road)):
        for lanes in (25, 100, 250):
            cpu, n, nr, wk = _solve_cost(lanes, solver, rd)
            attempts = int(np.max(n + nr))
            rows.append(dict(label=label, lanes=lanes, cpu_s=cpu,
                             accepted_median=float(np.median(n)),
                             rejected_median=float(np.median(nr)), attempts_max=attempts,
                             us_per_lane_step=cpu / (lanes * attempts) * 1e6,
                             wk_median=float(np.median(wk))))
            print(rows[-1], flush=True)
    out["solve"] = rows
    out["rhs_ns"] = {lab: _rhs_cost(rd, no_wk=nw) for lab, rd, nw in (
        ("full right-hand side, road as now", road, False),
        ("road as before (indexed)", indexed, False),
        ("road as a sine (2 transcendentals)", SineRoad(0.01, 1.0), False),
        ("no road (h = 0)", ZeroRoad(), False),
        ("no Wk filter (8 states frozen)", road, True))}
    print(out["rhs_ns"], flush=True)
    # the metric change of the unrolled solver: the map's 7 s, 25 points, both solvers
    a = _solve_cost(25, diffrax.Tsit5(), road, t_end=7.0, repeats=1)
    b = _solve_cost(25, default_solver(), road, t_end=7.0, repeats=1)
    out["wk_rel_change_max"] = float(np.max(np.abs(b[3] / a[3] - 1.0)))
    out["steps_7s"] = [float(np.median(a[1])), float(np.median(b[1]))]
    out["load_after"] = os.getloadavg()
    return out


def map_figure(cfg, flat, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxdamper._atomic import atomic_path

    D, K = np.meshgrid(cfg.coords[0] * 1e3, cfg.coords[1], indexing="ij")
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True)
    for a, var, lab in ((ax[0], "rms_body_acc_wk", "Wk-weighted RMS body acc. [m/s²]"),
                        (ax[1], "rms_tyre_load_ratio", "RMS dynamic tyre load / static")):
        c = a.contourf(D, K, flat[var], levels=20, cmap="viridis")
        fig.colorbar(c, ax=a, label=lab)
        a.contour(D, K, flat["max_travel"], levels=[0.025], colors="w", linestyles="--")
        a.set_yscale("log")
        a.set_xlabel("orifice diameter d [mm]")
    ax[0].set_ylabel("valve spring k [N/m]")
    ax[0].set_title("comfort (dashed: max travel = 25 mm)", fontsize=9)
    ax[1].set_title("road holding", fontsize=9)
    fig.suptitle("full damper (M7) in a heavy-truck corner, ISO 8608 class C, 20 m/s", fontsize=10)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def to_result(r: dict, res: Result) -> Result:
    m = r.get("map")
    if m:
        res.table("1000-point comfort map (sweeps/quarter_car_map.toml), end to end",
                  ["points", "chunks", "chunk size", "workers", "wall [s] (runs)", "median [s]",
                   "target [s]", "points/s", "steps median", "steps max", "failed",
                   "lift-off points", "load before/after each run"],
                  [[m["points"], m["chunks"], m.get("chunk_size"), m["workers"], m["wall_s"],
                    m["median_s"], 60.0, m["points_per_s"], m["steps_median"], m["steps_max"],
                    m["failed"], m["lift_off_points"], m.get("loads")]],
                  note="Full model (M7) in the default truck corner, ISO 8608 class C at 20 m/s, "
                  "7 s simulated (5 s measured), d (40) × k (25), Tsit5 rtol 1e-4, cost order, "
                  "`run_sweep` with spawned workers (what `jaxdamper sweep` does): worker start, "
                  "compile, solve, zarr store, finalise.")
        res.value("map_median_s", m["median_s"],
                  f"1000-point comfort map: {m['median_s']:.1f} s median wall (target ≤ 60 s: "
                  f"{'met' if m['median_s'] <= 60 else 'not met'}).")
        if "cpu_s_total" in m:
            res.note(f"CPU time of the map's chunks, each measured inside its worker "
                     f"(compile included): {m['cpu_s_total']:.1f} s in all, median "
                     f"{m['cpu_s_chunk_median']:.2f} s per chunk; ≈ {m['idle_estimate_s']:.0f} "
                     f"s of wall time on {m['workers']} idle cores. Before issue 13's changes "
                     "(chunks of 25, diffrax's Tsit5, the road gathered with bounds handling; "
                     "commit 7691f39): 263 CPU-s in the chunks.")
        for e in m.get("earlier_runs", []):
            res.note("Earlier runs of the same config: " + "; ".join(
                f"{w:.1f} s at load {a:.1f}/{b:.1f}" for w, (a, b) in zip(e["wall_s"],
                                                                         e["loads"])) + ".")
        res.note(f"Wk-weighted RMS body acceleration over the map: {m['wk_range'][0]:.3f} … "
                 f"{m['wk_range'][1]:.3f} m/s² (docs/figures/vehicle_map.png).")
    pr = r.get("profile")
    if pr and "solve" in pr:
        res.table("Profile of the map's kernel: CPU per lane-step",
                  ["solver and road", "lanes", "accepted steps (median)",
                   "rejected steps (median)", "CPU [s]", "µs per lane-step"],
                  [[w["label"], w["lanes"], w["accepted_median"], w["rejected_median"],
                    w["cpu_s"], w["us_per_lane_step"]] for w in pr["solve"]],
                  note="Points around the map's median cost (d 1.8–2.2 mm, k ≈ 1e5 N/m), 3 s "
                  "simulated, vmapped over `lanes` points; best of 2 after the compile. Cost "
                  "per lane-step = CPU / (lanes × the largest number of attempted steps).")
        base = pr["rhs_ns"]["full right-hand side, road as now"]
        res.table("One right-hand-side call of the coupled model (25 states, 250 lanes)",
                  ["variant", "ns per lane-call", "vs now"],
                  [[k, v, v - base] for k, v in pr["rhs_ns"].items()], formats=["", ".0f", "+.0f"])
        res.note(f"Unrolled Tsit5 vs diffrax's on the map's 7 s over 25 points: median accepted "
                 f"steps {pr['steps_7s'][0]:.0f} vs {pr['steps_7s'][1]:.0f}, Wk RMS changed by "
                 f"at most {pr['wk_rel_change_max']:.1e} (relative; the tolerance is 1e-4).")
    if pr and "chunk_cpu" in pr:
        res.table("The whole map in one process by chunk size (compile excluded)",
                  ["chunk size", "chunks", "CPU [s]", "slowest / median lane steps", "load"],
                  [[c["chunk_size"], c["chunks"], c["cpu_s"], c["slowest_over_median"],
                    c["load"]] for c in pr["chunk_cpu"]])
    res.raw.update(r)
    return res


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--skip-map", action="store_true")
    ap.add_argument("--profile", action="store_true",
                    help="profile the map's kernel (chunk size, road, Wk filter, solver)")
    ap.add_argument("--chunk-cpu", default="",
                    help="comma-separated chunk sizes: CPU seconds of the whole map for each")
    ap.add_argument("--cpu", action="store_true",
                    help="also measure the CPU seconds of every chunk (a load-free estimate)")
    ap.add_argument("--from-json", action="store_true", help="only rebuild the tables")
    a = ap.parse_args(argv)
    import jaxdamper  # noqa: F401

    res = Result("vehicle", "How long does the 1000-point quarter-car comfort map take, and "
                 "where does its kernel's time go?", __file__)
    old = res.previous()
    report = {k: v for k, v in old.get("raw", {}).items() if k in ("map", "profile")}
    if a.from_json:
        res.rebuilt_from(old)
        to_result(report, res).save()
        return 0
    fresh = set()
    if a.profile:
        report["profile"] = profile()
        fresh.add("profile")
    if a.chunk_cpu:
        report.setdefault("profile", {})["chunk_cpu"] = chunk_cpu(
            [int(x) for x in a.chunk_cpu.split(",")])
    if not a.skip_map:
        walls, loads = [], []
        for _ in range(a.repeats):
            load0 = os.getloadavg()
            cfg, flat, wall, summary = comfort_map(a.workers)
            walls.append(wall)
            loads.append([load0[0], os.getloadavg()[0]])
            print(f"map: {cfg.n_points} points in {wall:.1f} s (load {loads[-1]})", flush=True)
        steps = flat["n_steps"]
        old_map = report.get("map", {})
        report["map"] = dict(points=cfg.n_points, chunks=cfg.n_chunks, workers=a.workers,
                             wall_s=walls, loads=loads, chunk_size=cfg.chunk_size,
                             eqx_on_error=os.environ.get("EQX_ON_ERROR", ""),
                             median_s=statistics.median(walls),
                             points_per_s=cfg.n_points / statistics.median(walls),
                             steps_median=float(np.median(steps)), steps_max=float(steps.max()),
                             failed=int(np.sum(flat["status"] != 0)),
                             wk_range=[float(np.nanmin(flat["rms_body_acc_wk"])),
                                       float(np.nanmax(flat["rms_body_acc_wk"]))],
                             lift_off_points=int(np.nansum(flat["tyre_lift_off"])))
        if old_map.get("chunk_size") == cfg.chunk_size and "loads" in old_map:
            report["map"]["earlier_runs"] = ([dict(wall_s=old_map["wall_s"],
                                                   loads=old_map["loads"])]
                                             + old_map.get("earlier_runs", []))[:3]
        map_figure(cfg, flat, os.path.join(FIG, "vehicle_map.png"))
        if a.cpu:
            cpu = cpu_seconds(a.workers)
            report["map"].update(cpu_s_total=float(np.sum(cpu)),
                                 cpu_s_chunk_median=float(np.median(cpu)),
                                 idle_estimate_s=float(np.sum(cpu)) / a.workers)
    res.kept(set(report) - fresh - ({"map"} if not a.skip_map else set()), old)
    to_result(report, res).save()
    return 0


if __name__ == "__main__":
    sys.exit(main())
