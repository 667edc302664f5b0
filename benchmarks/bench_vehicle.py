"""Benchmark and pictures of the damper in the quarter-car (issue 13).

1. The 1000-point comfort map of sweeps/quarter_car_map.toml (d × k, full model, ISO 8608 class
   C at 20 m/s, 5 s measured) through the sweep engine (`run_sweep`, `--workers` spawned
   processes). Wall time end to end (worker start, compile, solve, store), median of
   `--repeats`.
2. The comfort vs road-holding trade-off over the valve spring k at d = 2 mm with the
   gradient optimum (min Wk-weighted acceleration s.t. tyre load ratio <= 0.3, travel <= 25 mm)
   marked → docs/figures/vehicle_tradeoff.png; the map → docs/figures/vehicle_map.png.
3. Body-acceleration PSD with and without the blow-off valve → docs/figures/vehicle_psd.png.

    python benchmarks/bench_vehicle.py [--workers 2] [--repeats 1] [--skip-map] [--skip-figures]

Writes benchmarks/results/vehicle.md (and vehicle.json).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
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

    from jaxdamper.config import read_toml
    from jaxdamper.sweep import load_config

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


def tradeoff(report):
    from jaxdamper.design.optimizer import OptimizerSettings
    from jaxdamper.vehicle.design import (
        VehicleDesignProblem,
        check_vehicle_design,
        optimise_vehicle_design,
    )
    from jaxdamper.vehicle.figures import tradeoff_figure
    from jaxdamper.vehicle.sweep import vehicle_batch

    setting = dict(road="iso8608:C:20:0", t_end=7.0, t_start=2.0, rtol=1e-5, atol=1e-7)
    ks = np.geomspace(1e4, 1e6, 24)
    t = time.perf_counter()
    curves = []
    scans = {}
    for d in (1.5e-3, 2.0e-3, 3.0e-3):
        r = vehicle_batch({"k": ks}, {"d": d}, **setting, chunk=24)
        scans[d] = r
        curves.append((f"k swept, d = {d * 1e3:.1f} mm", r["rms_tyre_load_ratio"],
                       r["rms_body_acc_wk"], ks, "k"))
    t_scan = time.perf_counter() - t
    limits = (("rms_tyre_load_ratio", 0.3), ("max_travel", 0.025))
    prob = VehicleDesignProblem(names=("k",), lower=(1e4,), upper=(1e6,), limits=limits,
                                base=(("d", 2e-3),), **setting)
    st = OptimizerSettings(max_steps=80, inner_steps=10, learning_rate=0.05, mu=100.0)
    t = time.perf_counter()
    res = optimise_vehicle_design(prob, settings=st, starts=1)
    t_opt = time.perf_counter() - t
    chk = check_vehicle_design(prob, res)
    prob2 = VehicleDesignProblem(names=("d", "k"), lower=(1e-3, 1e4), upper=(3e-3, 1e6),
                                 limits=limits, **setting)
    t = time.perf_counter()
    res2 = optimise_vehicle_design(prob2, settings=st, starts=2)
    t_opt2 = time.perf_counter() - t
    chk2 = check_vehicle_design(prob2, res2)
    m = res["metrics"]
    m2 = res2["metrics"]
    tradeoff_figure(
        os.path.join(FIG, "vehicle_tradeoff.png"), curves,
        optimum=(m["rms_tyre_load_ratio"], m["rms_body_acc_wk"],
                 f"gradient optimum, d = 2 mm: k = {res['params']['k']:.3g} N/m "
                 "(travel ≤ 25 mm binds)"),
        limit=0.3,
        title="full damper (M7) in a heavy-truck corner on ISO 8608 class C at 20 m/s: "
              "comfort vs road holding")
    r20 = scans[2.0e-3]
    i_c = int(np.argmin(r20["rms_body_acc_wk"]))
    i_r = int(np.argmin(r20["rms_tyre_load_ratio"]))
    report.update(tradeoff=dict(
        scan_s=t_scan, k=ks.tolist(), d2mm={k: np.asarray(v).tolist() for k, v in r20.items()},
        comfort_best_k=float(ks[i_c]), comfort_best_wk=float(r20["rms_body_acc_wk"][i_c]),
        road_best_k=float(ks[i_r]), road_best_ratio=float(r20["rms_tyre_load_ratio"][i_r]),
        opt1=dict(params=res["params"], metrics=m, iterations=res["iterations"],
                  wall_s=t_opt, check=chk, n_traces=res["optimizer"].n_traces),
        opt2=dict(params=res2["params"], metrics=m2, iterations=res2["iterations"],
                  wall_s=t_opt2, check=chk2)))
    return res


def psd(report, k_opt):
    from jaxdamper.params import Params
    from jaxdamper.vehicle import simulate_vehicle
    from jaxdamper.vehicle.figures import psd_figure

    runs = []
    t = time.perf_counter()
    for label, p in ((f"blow-off valve working (d = 2 mm, k = {k_opt:.3g} N/m)",
                      Params(d=2e-3, k=k_opt)),
                     ("valve held shut (same orifice; preload 1 m)", Params(d=2e-3, k=k_opt,
                                                                            x_pre=1.0))):
        r = simulate_vehicle(params=p, road="iso8608:C:20:0", t_end=42.0, t_start=2.0,
                             n_save=16001, rtol=1e-6, atol=1e-8, max_steps=2_000_000)
        runs.append((label, r))
    psd_figure(os.path.join(FIG, "vehicle_psd.png"),
               [(f"{lab}: a_wk,rms = {r.metrics['rms_body_acc_wk']:.3g} m/s²", r["t"],
                 r["body_acc"]) for lab, r in runs],
               title="body acceleration, ISO 8608 class C at 20 m/s, 40 s measured")
    report["psd"] = dict(wall_s=time.perf_counter() - t, runs=[
        dict(label=lab, metrics=r.metrics, n_steps=r.n_steps) for lab, r in runs])


def write_markdown(r, path):
    L = ["# The damper in a quarter-car: benchmark and pictures (issue 13)", "",
         "Made by `python benchmarks/bench_vehicle.py` on this machine "
         f"({r['machine']['cpus']} CPU cores, Python {r['machine']['python']}); load average "
         f"before/after: {r['machine']['load_before'][0]:.1f} / "
         f"{r['machine']['load_after'][0]:.1f} (the cores are shared with other jobs: "
         "wall times are upper bounds for an idle machine).", ""]
    if "map" in r:
        m = r["map"]
        met = m["median_s"] <= 60.0
        earlier = ""
        if m.get("earlier_runs"):
            earlier = ("Earlier runs of the same config (kept from previous reports, "
                       "`earlier_runs`): " + "; ".join(
                           f"{w:.1f} s at load {a:.1f}/{b:.1f}" for e in m["earlier_runs"]
                           for w, (a, b) in zip(e["wall_s"], e["loads"])) + ".")
        loads = m.get("loads") or []
        L += ["## 1000-point comfort map (sweeps/quarter_car_map.toml)", "",
              f"**Target ≤ 60 s on the 2-core machine: {'met' if met else 'not met'}** "
              f"(median of {len(m['wall_s'])} runs: {m['median_s']:.1f} s"
              + ("; 1-minute load average before/after each run: "
                 + ", ".join(f"{a:.1f}/{b:.1f}" for a, b in loads) if loads else "")
              + "). Other jobs share the two cores; a load above 2 means the sweep's two "
              "workers did not have them to themselves.", "",
              "Full model (M7) in the default truck corner, ISO 8608 class C at 20 m/s, 7 s "
              "simulated (5 s measured), d (40) × k (25), Tsit5 rtol 1e-4, chunks of "
              f"{m.get('chunk_size', 25)} in cost order, `run_sweep` with {m['workers']} spawned "
              "worker processes (what `jaxdamper sweep` does), wall time of the whole call: "
              "worker start, compile, solve, zarr store, finalise"
              + (f"; EQX_ON_ERROR={m['eqx_on_error']} in the environment" if m.get(
                  "eqx_on_error") else "") + ".", "",
              "| points | chunks | wall [s] (runs) | median [s] | target | points/s "
              "| steps median / max | failed | lift-off points |",
              "|---|---|---|---|---|---|---|---|---|",
              f"| {m['points']} | {m['chunks']} | {', '.join(f'{w:.1f}' for w in m['wall_s'])} "
              f"| {m['median_s']:.1f} | ≤ 60 | {m['points_per_s']:.1f} | "
              f"{m['steps_median']:.0f} / {m['steps_max']:.0f} | {m['failed']} | "
              f"{m['lift_off_points']} |", "",
              *([f"CPU time of the map's chunks, each measured inside its worker process "
                 f"(`time.process_time`, compile included): {m['cpu_s_total']:.1f} s in all, "
                 f"median {m['cpu_s_chunk_median']:.2f} s per chunk; on "
                 f"{m['workers']} otherwise idle cores that is ≈ {m['idle_estimate_s']:.0f} s "
                 "of wall time (CPU seconds / cores, ignoring process start and the tail).",
                 ""] if "cpu_s_total" in m else []),
              "Before this work (the same map measured with chunks of 25, diffrax's Tsit5 and "
              "the road gathered with bounds handling; this file's history, commit 7691f39): "
              "165–286 s wall at load 4–11 and 263 CPU-s in the chunks. The CPU time is the "
              "load-robust comparison: the work fell "
              + (f"{263.2 / m['cpu_s_total']:.1f}x" if "cpu_s_total" in m else "")
              + " (`Profile` below says where); the remaining wall time over the CPU estimate "
              "is the other jobs' share of the cores.", "",
              *([earlier, ""] if earlier else []),
              f"Wk-weighted RMS body acceleration over the map: {m['wk_range'][0]:.3f} … "
              f"{m['wk_range'][1]:.3f} m/s². Picture: docs/figures/vehicle_map.png.", ""]
    if "profile" in r:
        pr = r["profile"]
        L += ["## Profile of the map's kernel", "",
              "CPU time (`time.process_time`, best of 2 after the compile; robust to the other "
              "jobs on the cores, unlike wall time) of the map's solve on points around its "
              "median cost (d 1.8–2.2 mm, k ≈ 1e5 N/m), 3 s simulated, vmapped over a chunk of "
              "`lanes` points. A vmapped solve runs until its slowest lane is done, so the cost "
              "per lane-step is CPU time / (lanes × the largest number of attempted, i.e. "
              "accepted + rejected, steps). Load average before/after: "
              f"{pr['load_before'][0]:.1f} / {pr['load_after'][0]:.1f}.", "",
              "| solver and road | lanes | accepted / rejected steps (median) | CPU [s] | "
              "µs per lane-step |", "|---|---|---|---|---|"]
        for row in pr["solve"]:
            L.append(f"| {row['label']} | {row['lanes']} | {row['accepted_median']:.0f} / "
                     f"{row['rejected_median']:.0f} | {row['cpu_s']:.2f} | "
                     f"{row['us_per_lane_step']:.2f} |")
        if "chunk_cpu" in pr:
            L += ["", "The whole map in one process, chunk by chunk (compile excluded), by chunk "
                  "size: a vmapped chunk runs until its slowest lane is done, so bigger chunks "
                  "amortise per-op overhead but wait longer:", "",
                  "| chunk size | chunks | CPU [s] | slowest / median lane steps | load |",
                  "|---|---|---|---|---|"]
            for c in pr["chunk_cpu"]:
                L.append(f"| {c['chunk_size']} | {c['chunks']} | {c['cpu_s']:.1f} | "
                         f"{c['slowest_over_median']:.3f} | {c['load']:.1f} |")
        rn = pr["rhs_ns"]
        base = rn["full right-hand side, road as now"]
        L += ["", "One right-hand-side call of the coupled model (full damper, 25 states), 250 "
              "lanes, CPU ns per lane and call (Tsit5 calls it 6 times per step):", "",
              "| variant | ns per lane-call | vs now |", "|---|---|---|"]
        for lab, v in rn.items():
            L.append(f"| {lab} | {v:.0f} | {v - base:+.0f} |")
        L += ["", "What bought what:", "",
              "* **Unrolled Tsit5** (`jaxdamper.models.tsit5.Tsit5Unrolled`, the lead's "
              "drop-in for `diffrax.Tsit5`, now `default_solver()`): diffrax runs the seven "
              "stages in an inner loop and forms each stage's argument as a small dot product "
              "with a dynamically indexed tableau row; written out as straight-line sums the "
              "step is 2–5x cheaper than diffrax's (rows 1 vs 2, most at few lanes). Same method: "
              f"on the map's 7 s over 25 points the median accepted steps are "
              f"{pr['steps_7s'][0]:.0f} (diffrax) vs {pr['steps_7s'][1]:.0f} (unrolled) and "
              f"the Wk RMS changes by at most {pr['wk_rel_change_max']:.1e} (relative; the "
              "solver tolerance is 1e-4).",
              "* **Road gathers without bounds handling** (`ProfileRoad.__call__`): the ISO "
              "8608 profile was already O(1) per call (a uniform grid: the interval is "
              "floor(x/dx), no searchsorted), but XLA's default gather clamps/fills out-of-range "
              "indices, and four such gathers cost more than the rest of the right-hand side. "
              "The index is clipped already, so `mode=\"promise_in_bounds\"` is exact (the "
              "same values bit for bit) and the right-hand side gets 2.3x cheaper here (road "
              "table above; 139 → 47 ns in an earlier profile; rows 2 vs 3 of the solve). "
              "A sum of sines would be dearer still: each sin/cos costs "
              "~50 ns per lane.",
              "* **Chunks of 100 instead of 25**: per-op overhead amortises over the lanes "
              "(µs per lane-step falls steeply from 25 to 100 lanes, little if at all from 100 "
              "to 250). Over the whole map 100 and 250 cost the same CPU within the noise of "
              "the shared cores (two measurements: 40.7 and 50.9 CPU-s at 100, 43.9 and 43.9 "
              "at 250), a chunk of 250 waits longer for its slowest lane (table above), and "
              "the map's 4 chunks of 250 balance badly over 2 workers when other jobs take "
              "turns on the cores (82 s wall at load 5–8 against 60–66 s for chunks of 100 at "
              "load 4–9), so the map keeps 100.",
              "* Not a lever: the Wk filter (its 8 states cost a few ns per call), the "
              "saving (two saved times; the metrics are integrals carried by the solver) and "
              "the step-size controller (PI coefficients trade rejected for accepted steps: "
              "total attempts within ±6 %). The solve is stability-limited, not "
              "accuracy-limited: with the valve off its seat the valve's damping δ/m_v = "
              "5000 1/s caps Tsit5's step near 0.6 ms, and ~40 % of the attempted steps are "
              "rejected (about a third of those locate valve landings, `SeatedSolver`). "
              "Window, tolerance and model are as before.",
              "* Compile: JAX's persistent cache never stores this kernel when run through "
              "`jaxdamper sweep`'s local pool, because equinox's runtime checks inside diffrax "
              "are host callbacks unless `EQX_ON_ERROR=nan` (the Dask path sets it, the local "
              "pool does not), so every worker compiles (~9 CPU-s) on every run.", ""]
    if "tradeoff" in r:
        t = r["tradeoff"]
        o1, o2 = t["opt1"], t["opt2"]
        L += ["## Comfort vs road holding (docs/figures/vehicle_tradeoff.png)", "",
              "Valve spring k swept (24 values, 1e4…1e6 N/m) at d = 1.5, 2, 3 mm, same road, "
              f"{t['scan_s']:.1f} s for the 72 points. At d = 2 mm comfort is best at "
              f"k = {t['comfort_best_k']:.3g} N/m (a_wk = {t['comfort_best_wk']:.3f} m/s²) and "
              f"road holding at k = {t['road_best_k']:.3g} N/m (ratio "
              f"{t['road_best_ratio']:.3f}): between the two lies the trade-off.", "",
              "Gradient design (min rms_body_acc_wk s.t. rms_tyre_load_ratio ≤ 0.3, "
              "max_travel ≤ 25 mm; augmented Lagrangian + Adam, forward mode through the solve):",
              "", "| variables | optimum | a_wk [m/s²] | tyre ratio | max travel [mm] | "
              "iterations | wall [s] | check |", "|---|---|---|---|---|---|---|---|"]
        for lab, o in (("k (d = 2 mm)", o1), ("d, k", o2)):
            mm = o["metrics"]
            L.append(f"| {lab} | " + ", ".join(f"{n} = {v:.4g}" for n, v in o["params"].items())
                     + f" | {mm['rms_body_acc_wk']:.4f} | {mm['rms_tyre_load_ratio']:.4f} | "
                     f"{1e3 * mm['max_travel']:.2f} | {o['iterations']} | {o['wall_s']:.0f} | "
                     f"{'passed' if o['check']['passed'] else 'FAILED'} "
                     f"({o['check']['sweep_better']} of {o['check']['sweep_points']} neighbours "
                     "better) |")
        L.append("")
    if "psd" in r:
        p = r["psd"]
        L += ["## Body-acceleration PSD with and without the blow-off valve "
              "(docs/figures/vehicle_psd.png)", "",
              "40 s measured on ISO 8608 class C at 20 m/s, d = 2 mm at the k optimum; "
              "'without' holds the valve shut (preload 1 m) with the same orifice.", "",
              "| run | a_rms [m/s²] | a_wk [m/s²] | tyre ratio | max travel [mm] | damper power "
              "[W] | steps |", "|---|---|---|---|---|---|---|"]
        for run in p["runs"]:
            mm = run["metrics"]
            L.append(f"| {run['label']} | {mm['rms_body_acc']:.3f} | {mm['rms_body_acc_wk']:.3f} "
                     f"| {mm['rms_tyre_load_ratio']:.3f} | {1e3 * mm['max_travel']:.1f} | "
                     f"{mm['damper_power']:.0f} | {run['n_steps']} |")
        L.append("")
    with open(path, "w") as fh:
        fh.write("\n".join(L))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--skip-map", action="store_true")
    ap.add_argument("--skip-figures", action="store_true")
    ap.add_argument("--profile", action="store_true",
                    help="profile the map's kernel (chunk size, road, Wk filter, solver)")
    ap.add_argument("--chunk-cpu", default="",
                    help="comma-separated chunk sizes: CPU seconds of the whole map for each")
    ap.add_argument("--cpu", action="store_true",
                    help="also measure the CPU seconds of every chunk (a load-free estimate)")
    a = ap.parse_args(argv)
    import jaxdamper  # noqa: F401

    os.makedirs(FIG, exist_ok=True)
    report = dict(machine=dict(cpus=os.cpu_count(), python=platform.python_version(),
                               load_before=os.getloadavg()))
    if a.profile:
        report["profile"] = profile()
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
        try:   # earlier runs of the same config and chunking, kept for the record
            with open(os.path.join(HERE, "results", "vehicle.json")) as fh:
                old_map = json.load(fh).get("map", {})
            if old_map.get("chunk_size") == cfg.chunk_size and "loads" in old_map:
                report["map"]["earlier_runs"] = (
                    [dict(wall_s=old_map["wall_s"], loads=old_map["loads"])]
                    + old_map.get("earlier_runs", []))[:3]
        except (OSError, ValueError):
            pass
        map_figure(cfg, flat, os.path.join(FIG, "vehicle_map.png"))
        if a.cpu:
            cpu = cpu_seconds(a.workers)
            report["map"].update(cpu_s_total=float(np.sum(cpu)),
                                 cpu_s_chunk_median=float(np.median(cpu)),
                                 idle_estimate_s=float(np.sum(cpu)) / a.workers)
    if not a.skip_figures:
        res = tradeoff(report)
        psd(report, res["params"]["k"])
    report["machine"]["load_after"] = os.getloadavg()
    if a.skip_map or a.skip_figures:   # keep the other half of an earlier full run
        try:
            with open(os.path.join(HERE, "results", "vehicle.json")) as fh:
                old = json.load(fh)
            for k in ("profile", "map", "tradeoff", "psd"):
                if k in old and k not in report:
                    report[k] = old[k]
        except (OSError, ValueError):
            pass
    write_markdown(report, os.path.join(HERE, "results", "vehicle.md"))
    with open(os.path.join(HERE, "results", "vehicle.json"), "w") as fh:
        json.dump(report, fh, indent=1, default=float)
    print(json.dumps({k: v for k, v in report.items() if k != "tradeoff"}, indent=1,
                     default=float))
    if "tradeoff" in report:
        t = report["tradeoff"]
        print(json.dumps({k: v for k, v in t.items() if k not in ("k", "d2mm")}, indent=1,
                         default=float))


if __name__ == "__main__":
    sys.exit(main())
