"""Sweep benchmark (issue 3): the 10^4-point beta x d sweep end to end, per point against a
SciPy loop and a loop of single diffrax solves, scaling, chunk size, ordering, solver choice,
peak memory and the solver overhead ratio.

    python benchmarks/bench_sweep.py                 # everything (~15 min on 2 cores)
    python benchmarks/bench_sweep.py --parts e2e,perpoint --n-sample 50

Raw numbers go to benchmarks/results/sweep.json (merged part by part), the report to
benchmarks/results/sweep.md. Timings are wall-clock medians where repeated; every comparison
is measured in the same run on the same machine.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
RESULTS_JSON = os.path.join(HERE, "results", "sweep.json")
RESULTS_MD = os.path.join(HERE, "results", "sweep.md")
BETA_D = os.path.join(ROOT, "sweeps", "beta_d.toml")


# ---- helpers --------------------------------------------------------------------------------
def tree_rss(proc) -> int:
    """Resident memory of a process and all its descendants [bytes]."""
    import psutil

    total = 0
    try:
        procs = [proc] + proc.children(recursive=True)
    except psutil.NoSuchProcess:
        return 0
    for p in procs:
        try:
            total += p.memory_info().rss
        except psutil.NoSuchProcess:
            pass
    return total


def run_cli_sweep(config_text: str, extra=(), tag="run") -> dict:
    """Run `jaxdamper sweep` in a fresh process (compile included), sampling the peak RSS of
    the whole process tree every 0.1 s. Returns the CLI's JSON summary plus wall/peak_rss."""
    import psutil

    tmp = tempfile.mkdtemp(prefix=f"bench_sweep_{tag}_")
    try:
        cfg = os.path.join(tmp, "c.toml")
        with open(cfg, "w") as fh:
            fh.write(config_text)
        cmd = [sys.executable, "-m", "jaxdamper", "sweep", cfg, "--out",
               os.path.join(tmp, "o.zarr"), "--json", "--no-progress", *extra]
        ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        # a cold persistent compilation cache: the wall time includes every compile
        env = dict(os.environ, JAXDAMPER_JAX_CACHE=os.path.join(tmp, "jax_cache"))
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=env)
        ps = psutil.Process(proc.pid)
        peak = [0]

        def sample():
            while proc.poll() is None:
                peak[0] = max(peak[0], tree_rss(ps))
                time.sleep(0.1)

        th = threading.Thread(target=sample, daemon=True)
        th.start()
        out, err = proc.communicate()
        wall = time.perf_counter() - t0
        ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        th.join()
        if proc.returncode != 0:
            raise RuntimeError(f"sweep failed ({proc.returncode}): {err.strip()[-500:]}")
        res = json.loads(out)
        # CPU seconds of the whole tree (workers are reaped by the CLI process, which we reap):
        # less sensitive than wall time to other jobs sharing the 2 cores
        cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
        res.update(wall=wall, cpu_s=cpu, peak_rss_mb=peak[0] / 2**20)
        import xarray as xr

        ds = xr.open_zarr(os.path.join(tmp, "o.zarr"))
        res["steps_total"] = int(ds.n_steps.sum())
        res["_steps"] = ds.n_steps.values.ravel().tolist()
        return res
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def beta_d_text(nb, nd, chunk=None, beta=(1e-10, 1e-8), periods=2, extra=""):
    text = open(BETA_D).read()
    text = text.replace("logspace = [1e-10, 1e-8, 100]",
                        f"logspace = [{beta[0]!r}, {beta[1]!r}, {nb}]")
    text = text.replace("linspace = [1e-4, 2.5e-3, 100]", f"linspace = [1e-4, 2.5e-3, {nd}]")
    text = text.replace("periods = 2", f"periods = {periods}")
    if chunk is not None:
        text = text.replace("chunk_size = 128", f"chunk_size = {chunk}")
    return text.replace("[base]", extra + "\n[base]")


def median_time(fn, repeat=3):
    ts = []
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), out


# ---- SciPy reference: compact right-hand side of eq 36/37 --------------------------------------
def scipy_point(beta, d, method, rtol, atol, n_per=200):
    """The full model (eq 36/37, symmetric valve, inelastic seat) with scipy.integrate.solve_ivp.

    Scaled states as jaxdamper (Z = z/ξ, X̂ = X/x_ref, V̂ = Ẋ/(x_ref ω_v), W/(fν)) so one atol
    means the same. Landing on the seat is a terminal event (X̂ = 0, falling); the solve
    restarts from (X̂, V̂) = (0, 0). Returns (energy of the last period [J], force_max [N],
    n_rhs evaluations).
    """
    from scipy.integrate import solve_ivp

    import jaxdamper as jd

    p = jd.Params(beta=beta, d=d)
    D1, D2 = float(p.D1), float(p.D2)
    xi = D1**2 / (4 * D2)
    A, V, zeta, rho = p.A, p.V, p.zeta, p.rho
    nu = beta * V * xi / ((1 + zeta) * A)
    f = A * xi
    x_ref = p.A_v * xi / p.k
    v_ref = x_ref * math.sqrt(p.k / p.m_v)
    kz = (1 + zeta) / (beta * V)
    rv = p.C_v * math.pi * p.d_v * math.sin(p.alpha) * math.sqrt(2 / rho)
    e = jd.eq41()
    a, b, om = np.asarray(e.a), np.asarray(e.b), float(e.omega)
    n = np.arange(1, len(a) + 1) * om

    def rhs(t, s):
        Z, Xh, Vh, _ = s
        z = xi * Z
        yd = float(np.dot(n, b * np.cos(n * t) - a * np.sin(n * t)))
        qo = 2 * z / (D1 + math.sqrt(D1 * D1 + 4 * D2 * abs(z)))
        X = max(x_ref * Xh, 0.0)
        gx = p.gamma * X
        qv = math.copysign(rv * gx / (1 + gx) * X * math.sqrt(abs(z)), z) if z != 0 else 0.0
        Xd = v_ref * Vh
        acc = (p.A_v * abs(z) - p.delta * Xd - p.k * (x_ref * Xh + p.x_pre)) / p.m_v
        if Xh <= 0 and Vh <= 0:
            acc = max(acc, 0.0)
        return [kz * (A * yd - qo - qv) / xi, Xd / x_ref, acc / v_ref, A * z * yd / (f * nu)]

    def land(t, s):
        # offset: solve_ivp counts g == 0 at both ends of a step as a crossing, and a valve
        # resting on its seat has X̂ = 0 exactly; 1e-12 of the scaled travel is negligible
        return s[1] + 1e-12

    land.terminal, land.direction = True, -1
    P = e.period
    t_eval = np.linspace(P, 2 * P, n_per + 1)
    t0, s0, nfev = 0.0, [0.0, 0.0, 0.0, 0.0], 0
    ts, ys = [], []
    while t0 < 2 * P:
        sol = solve_ivp(rhs, (t0, 2 * P), s0, method=method, rtol=rtol, atol=atol,
                        t_eval=t_eval[t_eval >= t0], events=land)
        nfev += sol.nfev
        if np.size(sol.t):
            ts.append(np.asarray(sol.t))
            ys.append(np.asarray(sol.y).reshape(4, -1))
        if sol.status == 1:
            t0 = float(sol.t_events[0][-1])
            s0 = list(sol.y_events[0][-1])
            s0[1] = s0[2] = 0.0
        elif sol.status == 0:
            break
        else:
            raise RuntimeError(f"solve_ivp failed: {sol.message}")
    t = np.concatenate(ts)
    y = np.concatenate(ys, axis=1)
    _, idx = np.unique(t, return_index=True)
    t, y = t[idx], y[:, idx]
    W = y[3] * f * nu
    energy = W[-1] - W[0]
    return energy, float(np.max(A * xi * y[0])), nfev


# ---- parts ------------------------------------------------------------------------------------
def part_e2e(res, args):
    """The 10^4 sweep end to end (fresh process, compile included), scaling 10^2..10^4."""
    out = {}
    sizes = ((10, 10), (32, 32), (100, 100)) if not args.only_10k else ((100, 100),)
    out = res.get("e2e", {}) if args.only_10k else out
    for nb, nd in sizes:
        runs = []
        for rep in range(args.repeat if nb * nd == 10_000 else 1):
            load = round(os.getloadavg()[0], 1)
            runs.append(run_cli_sweep(beta_d_text(nb, nd), tag=f"e2e{nb * nd}"))
            runs[-1]["load_start"] = load
            print(f"e2e {nb * nd} run {rep}: {runs[-1]['wall']:.1f} s (load {load})", flush=True)
        r = sorted(runs, key=lambda x: x["wall"])[len(runs) // 2]  # the median run
        r["walls"] = [round(x["wall"], 1) for x in runs]
        r["loads"] = [x["load_start"] for x in runs]
        steps = r.pop("_steps")
        for x in runs:
            x.pop("_steps", None)
        if nb * nd == 10_000:
            res["e2e_steps"] = steps
        out[str(nb * nd)] = r
        print(f"e2e {nb * nd}: {r['wall']:.1f} s, {r['points_per_s']:.1f} pt/s, "
              f"peak {r['peak_rss_mb']:.0f} MB, failures {r['failures']}", flush=True)
    res["e2e"] = out


def part_mem(res, args):
    """Peak RSS against grid size at a fixed point cost (cheap points: beta 3e-9..1e-8, one
    period), 10^3 / 10^4 / 10^5 points."""
    out = {}
    sizes = ((32, 32), (100, 100), (316, 316)) if not args.quick else ((10, 10), (32, 32))
    for nb, nd in sizes:
        text = beta_d_text(nb, nd, beta=(3e-9, 1e-8), periods=1)
        text = text.replace("n_per_period = 200", "n_per_period = 100")
        r = run_cli_sweep(text, tag=f"mem{nb * nd}")
        r.pop("_steps")
        out[str(nb * nd)] = r
        print(f"mem {nb * nd}: {r['wall']:.1f} s, peak {r['peak_rss_mb']:.0f} MB", flush=True)
    res["mem"] = out


def part_chunk(res, args):
    """Chunk size on the 32 x 32 grid (fresh process each, compile included)."""
    out = {}
    for cs in (32, 128, 512):
        r = run_cli_sweep(beta_d_text(32, 32, chunk=cs), tag=f"chunk{cs}")
        r.pop("_steps")
        out[str(cs)] = r
        print(f"chunk {cs}: {r['wall']:.1f} s, peak {r['peak_rss_mb']:.0f} MB", flush=True)
    res["chunk"] = out


def _config(nb=100, nd=100, **kw):
    from jaxdamper.sweep.config import SweepConfig, load_config

    d = load_config(BETA_D).to_dict()
    d["grid"] = {"beta": {"logspace": [1e-10, 1e-8, nb]}, "d": {"linspace": [1e-4, 2.5e-3, nd]}}
    d.update(kw)
    return SweepConfig.from_dict(d)


def part_order(res, args):
    """Does ordering by predicted cost pay? Chunk efficiency (useful / paid point-steps) of
    several orders from the 10^4 sweep's own step counts, and a measured wall time: the 32 x 32
    grid in cost order vs in plain grid order with d as the outer dimension (chunks then mix
    all beta values), both in one process."""
    from scipy.stats import spearmanr

    from jaxdamper.sweep.chunk import run_chunk
    from jaxdamper.sweep.config import SweepConfig

    c = _config(100, 100)
    # step counts of every point (one in-process run of the 10^4 grid would be the e2e part;
    # here the counts come from the Tsit5 kernel itself, chunk by chunk)
    steps = np.empty(c.n_points)
    if "e2e_steps" in res:
        steps = np.asarray(res["e2e_steps"])
    else:
        for i in range(c.n_chunks):
            steps[c.chunk_points(i)] = run_chunk(c, i)["n_steps"]
        res["e2e_steps"] = steps.tolist()
    cs = c.chunk_size

    def eff(order):
        x = steps[order]
        paid = sum(x[i:i + cs].max() * len(x[i:i + cs]) for i in range(0, len(x), cs))
        return float(x.sum() / paid)

    rng = np.random.default_rng(0)
    cost = c.point_costs()
    out = dict(
        eff_cost=eff(c.order_index), eff_grid_beta_outer=eff(np.arange(c.n_points)),
        eff_grid_d_outer=eff(np.arange(c.n_points).reshape(100, 100).T.ravel()),
        eff_random=eff(rng.permutation(c.n_points)), eff_oracle=eff(np.argsort(steps)),
        spearman_cost_steps=float(spearmanr(cost, steps).statistic))
    # measured: same 1024 points, cost order vs d-outer grid order
    d = c.to_dict()
    d["grid"] = {"beta": {"logspace": [1e-10, 1e-8, 32]}, "d": {"linspace": [1e-4, 2.5e-3, 32]}}
    c_cost = SweepConfig.from_dict(d)
    d2 = dict(d, order="grid", grid={"d": d["grid"]["d"], "beta": d["grid"]["beta"]})
    c_grid = SweepConfig.from_dict(d2)
    run_chunk(c_cost, 0)  # compile once (same kernel for both)
    for name, cc in (("cost", c_cost), ("grid_d_outer", c_grid)):
        t = time.perf_counter()
        paid = useful = 0
        for i in range(cc.n_chunks):
            s = run_chunk(cc, i)["n_steps"]
            paid += s.max() * len(s)
            useful += s.sum()
        out[f"wall_{name}"] = time.perf_counter() - t
        out[f"eff_measured_{name}"] = float(useful / paid)
    res["order"] = out
    print("order", out, flush=True)


def part_solver(res, args):
    """Tsit5 vs Kvaerno5 per bucket: the stiffest chunk (largest t_end/T), the costliest chunk
    (lowest beta) and a cheap chunk, 32 points each, at the sweep tolerance."""
    from jaxdamper.sweep.chunk import run_chunk
    from jaxdamper.sweep.cost import stiffness_ratio

    out = {}
    for rtol in (1e-5, 1e-6):
        base = _config(100, 100, chunk_size=32, rtol=rtol, atol=rtol * 1e-2)
        ratio = stiffness_ratio(base.base_params(), base.flat_columns(np.arange(base.n_points)),
                                base.periods, base.drive().period)
        stiffest = int(np.argmax([ratio[base.chunk_points(i)].max()
                                  for i in range(base.n_chunks)]))
        # the cost order is costliest first
        picks = dict(costliest=0, stiffest=stiffest, cheap=base.n_chunks - 1)
        for label, ci in picks.items():
            for solver in ("tsit5", "kvaerno5"):
                import dataclasses

                cc = dataclasses.replace(base, solver=solver)
                run_chunk(cc, ci)
                t, r = median_time(lambda: run_chunk(cc, ci), repeat=1 if args.quick else 2)
                key = f"rtol{rtol:g}_{label}_{solver}"
                out[key] = dict(wall=t, steps_max=int(r["n_steps"].max()),
                                steps_mean=float(r["n_steps"].mean()),
                                failures=int(np.count_nonzero(r["status"])),
                                t_over_T=float(ratio[cc.chunk_points(ci)].max()))
                print(key, out[key], flush=True)
    res["solver"] = out


def part_perpoint(res, args):
    """Per point: the sweep vs a Python loop of single diffrax solves vs a SciPy loop, on
    n_sample points drawn at random from the 10^4 grid; accuracy of each against a tight
    (rtol 1e-9, atol 1e-10) jaxdamper solve of the same points."""
    import jax
    import jax.numpy as jnp

    from jaxdamper.sweep.chunk import _kernel

    c = _config(100, 100)
    rng = np.random.default_rng(1)
    flat = np.sort(rng.choice(c.n_points, args.n_sample, replace=False))
    cols = c.flat_columns(flat)
    beta, d = cols["beta"], cols["d"]
    n = len(flat)

    fn = _kernel("full", False, "eq41", ("energy", "force_max"), (), "tsit5", 2.0, 2_000_000)
    base = c.base_params()

    def batch_run(rtol, atol, idx):
        o = fn(base, {"beta": jnp.asarray(beta[idx]), "d": jnp.asarray(d[idx])},
               jnp.asarray(rtol), jnp.asarray(atol))
        return {k: np.asarray(v) for k, v in o.items()}

    # tight reference (sorted by cost into batches of 10 to keep the slow points together)
    order = np.argsort(c.point_costs()[flat])
    ref = dict(energy=np.empty(n), force_max=np.empty(n))
    t = time.perf_counter()
    for i in range(0, n, 10):
        idx = order[i:i + 10]
        # atol 1e-10: at atol 1e-11 the seat projection stalls on chattering points (hundreds of
        # thousands of rejected steps, max steps reached; reported to the core)
        o = batch_run(1e-9, 1e-10, idx)
        ref["energy"][idx], ref["force_max"][idx] = o["energy"], o["force_max"]
    print(f"reference done in {time.perf_counter() - t:.0f} s", flush=True)
    out = dict(n_sample=n, reference_failures=int(np.isnan(ref["energy"]).sum()))
    # sweep tolerance, all points in one batch: accuracy of the sweep's numbers
    o = batch_run(c.rtol, c.atol, np.arange(n))
    err = np.abs(o["energy"] / ref["energy"] - 1)
    out["sweep_energy_relerr_median"] = float(np.nanmedian(err))
    out["sweep_energy_relerr_max"] = float(np.nanmax(err))
    o4 = batch_run(1e-4, 1e-6, np.arange(n))
    err4 = np.abs(o4["energy"] / ref["energy"] - 1)
    out["rtol1e-4_energy_relerr_median"] = float(np.nanmedian(err4))
    out["rtol1e-4_energy_relerr_max"] = float(np.nanmax(err4))
    errf = np.abs(o["force_max"] / ref["force_max"] - 1)
    out["sweep_force_max_relerr_median"] = float(np.nanmedian(errf))
    out["sweep_force_max_relerr_max"] = float(np.nanmax(errf))
    # Python loop of single (batch-1) diffrax solves, compiled once, sweep tolerance
    one = lambda i: fn(base, {"beta": jnp.asarray(beta[i:i + 1]), "d": jnp.asarray(d[i:i + 1])},
                        jnp.asarray(c.rtol), jnp.asarray(c.atol))
    jax.block_until_ready(one(0))
    t = time.perf_counter()
    for i in range(n):
        jax.block_until_ready(one(i))
    out["diffrax_loop_s_per_point"] = (time.perf_counter() - t) / n
    print("diffrax loop", out["diffrax_loop_s_per_point"], flush=True)
    # SciPy loop: LSODA and Radau; the loosest rtol whose median energy error is at most the
    # sweep's is the matched-accuracy setting
    scipy_res = {}
    # Radau is run on the first 10 points only: it is slow here, and wrong (see report)
    for method, tols, npts in (("LSODA", (1e-5, 1e-6, 1e-7), n), ("Radau", (1e-6,), 10)):
        for rtol in (tols if not args.quick else (1e-6,)):
            t = time.perf_counter()
            es, fs, nf = [], [], []
            for i in range(npts):
                e_, f_, k_ = scipy_point(beta[i], d[i], method, rtol, rtol * 1e-2)
                es.append(e_)
                fs.append(f_)
                nf.append(k_)
            dt = (time.perf_counter() - t) / npts
            er = np.abs(np.asarray(es) / ref["energy"][:npts] - 1)
            scipy_res[f"{method}_{rtol:g}"] = dict(n_points=npts,
                s_per_point=dt, energy_relerr_median=float(np.nanmedian(er)),
                energy_relerr_max=float(np.nanmax(er)), nfev_mean=float(np.mean(nf)))
            print(method, rtol, scipy_res[f"{method}_{rtol:g}"], flush=True)
    out["scipy"] = scipy_res
    matched = {k: v for k, v in scipy_res.items()
               if v["energy_relerr_median"] <= max(out["sweep_energy_relerr_median"], 1e-12)}
    pool = matched or scipy_res
    best = min(pool, key=lambda k: pool[k]["s_per_point"])
    out["scipy_best"] = best
    out["scipy_best_matched"] = bool(matched)
    res["perpoint"] = out


def part_overhead(res, args):
    """Solver overhead ratio on one 128-point chunk of the 10^4 grid: time per point-step of
    the batched solve ÷ time of the 6 right-hand-side evaluations a Tsit5 step needs (FSAL),
    evaluated on the same batch with per-point times."""
    import diffrax
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    import jaxdamper as jd
    from jaxdamper.metrics import last_period_times
    from jaxdamper.solve import solve_ode

    class RecurrenceHarmonic(eqx.Module):
        """eq 41 with cos/sin(nωt) by angle addition: 2 transcendentals per call, not 2N."""

        a: object
        b: object
        omega: float

        def __call__(self, t):
            th = self.omega * t
            c1, s1 = jnp.cos(th), jnp.sin(th)
            cs, ss = [c1], [s1]
            for _ in range(1, self.a.shape[0]):
                cs.append(cs[-1] * c1 - ss[-1] * s1)
                ss.append(ss[-1] * c1 + cs[-2] * s1)
            c, s = jnp.stack(cs), jnp.stack(ss)
            w = jnp.arange(1, self.a.shape[0] + 1, dtype=c.dtype) * self.omega
            ac_bs = self.a * c + self.b * s
            return jnp.sum(ac_bs), jnp.sum(w * (self.b * c - self.a * s)), -jnp.sum(w**2 * ac_bs)

        @property
        def period(self):
            return 2.0 * np.pi / float(self.omega)

    e = jd.eq41()
    c = _config(100, 100)
    ci = c.n_chunks // 2
    cols = c.flat_columns(c.chunk_points(ci))
    b, d = jnp.asarray(cols["beta"]), jnp.asarray(cols["d"])
    N = len(cols["beta"])
    model = jd.FullModel()
    out = {}
    for label, drive in (("recurrence", RecurrenceHarmonic(e.a, e.b, float(e.omega))),
                         ("harmonic", e)):
        ts = last_period_times(drive.period, 2.0, c.n_per_period)

        @jax.jit
        def solve(b, d):
            def one(b, d):
                args = model.make_args(jd.Params(beta=b, d=d), drive)
                _, _, st = solve_ode(model, args, ts, diffrax.Tsit5(), jnp.asarray(c.rtol),
                                     jnp.asarray(c.atol), c.max_steps, None, t0=jnp.zeros(()))
                return st["n_steps"] + st["n_rejected"]
            return jax.vmap(one)(b, d)

        K = 2000

        @jax.jit
        def rhs6(b, d):
            def one(b, d):
                args = model.make_args(jd.Params(beta=b, d=d), drive)

                def body(i, carry):
                    s, t = carry
                    for _ in range(6):
                        s = s + 1e-9 * model.rhs(t, s, args)
                    return s, t + 1e-5
                s0 = jnp.array([0.5, 0.1, 0.01, 0.0])
                return jax.lax.fori_loop(0, K, body, (s0, 0.01 + b * 1e6))[0]
            return jax.vmap(one)(b, d)

        iters = jax.block_until_ready(solve(b, d))
        jax.block_until_ready(rhs6(b, d))
        # interleaved, minimum of 5: the least disturbed measurement on a shared machine
        t_solve = t_rhs = float("inf")
        for _ in range(5):
            t_solve = min(t_solve, median_time(lambda: jax.block_until_ready(solve(b, d)), 1)[0])
            t_rhs = min(t_rhs, median_time(lambda: jax.block_until_ready(rhs6(b, d)), 1)[0])
        per_step = t_solve / (N * int(iters.max()))
        per_rhs6 = t_rhs / (N * K)
        out[label] = dict(batch=N, iterations=int(iters.max()), us_per_point_step=per_step * 1e6,
                          us_per_6rhs=per_rhs6 * 1e6, overhead_ratio=per_step / per_rhs6)
        print("overhead", label, out[label], flush=True)
    res["overhead"] = out


def part_stiff(res, args):
    """Stiff solvers on the stiffest bucket of BD-10k: the 16 points with the largest t_end/T
    (pressure time scales in the run) and, for contrast, the costliest 16 (lowest beta) and a
    cheap 16, at the sweep's tolerances. Tsit5 against Kvaerno3/4/5 with a Newton root finder
    (optimistix.Newton, Jacobian every iteration) and Kvaerno5 with diffrax's default chord
    iteration, all through the sweep's metrics path (`period_metrics`, vmapped)."""
    import diffrax
    import jax
    import jax.numpy as jnp
    import optimistix as optx

    import jaxdamper as jd
    from jaxdamper.metrics import period_metrics
    from jaxdamper.sweep.cost import stiffness_ratio

    c = _config(100, 100)
    cols = c.flat_columns(np.arange(c.n_points))
    ratio = stiffness_ratio(c.base_params(), cols, c.periods, c.drive().period)
    cost = c.point_costs()
    n = 16
    buckets = dict(stiffest=np.argsort(-ratio)[:n], costliest=np.argsort(-cost)[:n],
                   cheap=np.argsort(cost)[:n])

    def newton():
        return optx.Newton(rtol=1e-3, atol=1e-6)

    solvers = dict(tsit5=diffrax.Tsit5(),
                   kvaerno3_newton=diffrax.Kvaerno3(root_finder=newton()),
                   kvaerno4_newton=diffrax.Kvaerno4(root_finder=newton()),
                   kvaerno5_newton=diffrax.Kvaerno5(root_finder=newton()),
                   kvaerno5_chord=diffrax.Kvaerno5())
    only = args.stiff_buckets.split(",") if args.stiff_buckets else list(buckets)
    out = res.get("stiff", {})
    # accuracy yardstick: Tsit5 at rtol 1e-9, atol 1e-10 on the same points
    for label in only:
        idx = buckets[label]
        b, d = jnp.asarray(cols["beta"][idx]), jnp.asarray(cols["d"][idx])
        ref = None
        for name, solver in [("ref", diffrax.Tsit5())] + list(solvers.items()):
            rt, at = (1e-9, 1e-10) if name == "ref" else (c.rtol, c.atol)
            f = jax.jit(jax.vmap(lambda b, d, solver=solver, rt=rt, at=at: period_metrics(
                jd.FullModel(), jd.Params(beta=b, d=d), jd.eq41(), solver=solver, rtol=rt,
                atol=at, max_steps=400_000)))
            t = time.perf_counter()
            r = jax.block_until_ready(f(b, d))
            first = time.perf_counter() - t
            t = time.perf_counter()
            r = {k: np.asarray(v) for k, v in jax.block_until_ready(f(b, d)).items()}
            wall = time.perf_counter() - t
            if name == "ref":
                ref = r
                continue
            ok = r["status"] == 0
            err = np.abs(r["energy"] / ref["energy"] - 1)
            ferr = np.abs(r["force_max"] / ref["force_max"] - 1)
            key = f"{label}_{name}"
            out[key] = dict(wall=wall, compile=first - wall, steps_max=int(r["n_steps"].max()),
                            steps_mean=float(r["n_steps"].mean()), failures=int((~ok).sum()),
                            t_over_T=float(ratio[idx].max()),
                            energy_err_max=float(np.nanmax(np.where(ok, err, np.nan)))
                            if ok.any() else float("nan"),
                            force_max_err_max=float(np.nanmax(np.where(ok, ferr, np.nan)))
                            if ok.any() else float("nan"))
            print(key, out[key], flush=True)
            res["stiff"] = out


def _drive_variants():
    """eq 41 as the installed code evaluates it, by the angle-addition recurrence written out
    here (one sin/cos pair), and a cubic polynomial (no transcendental at all): the RHS cost
    split of the profile."""
    import equinox as eqx
    import jax.numpy as jnp

    import jaxdamper as jd

    e = jd.eq41()

    class Recurrence(eqx.Module):
        a: object
        b: object
        omega: float

        def __call__(self, t):
            th = self.omega * t
            c1, s1 = jnp.cos(th), jnp.sin(th)
            c, s = c1, s1
            y = yd = ydd = 0.0
            for i in range(self.a.shape[0]):
                w = (i + 1) * self.omega
                acs = self.a[i] * c + self.b[i] * s
                y, yd, ydd = y + acs, yd + w * (self.b[i] * c - self.a[i] * s), ydd - w * w * acs
                c, s = c * c1 - s * s1, s * c1 + c * s1
            return y, yd, ydd

        @property
        def period(self):
            return 2.0 * np.pi / float(self.omega)

    class Cubic(eqx.Module):
        def __call__(self, t):
            return 1e-3 * t * (1 - t * t), 1e-3 * (1 - 3 * t * t), -6e-3 * t

        @property
        def period(self):
            return e.period

    return dict(installed=e, recurrence=Recurrence(e.a, e.b, float(e.omega)), polynomial=Cubic())


def part_profile(res, args):
    """Where BD-10k's time goes, for the code on the path (run once with PYTHONPATH at the old
    tree and --label before, once on the new code with --label after):

    * end to end (fresh CLI process, compile included): wall, CPU of all processes, steps;
    * compile: first minus second call of `run_chunk` on the same chunk, in one process;
    * step cost: seconds per point-step of one 128-point chunk (mid cost order) after compile;
    * right-hand side: ns per point per call of the full model's `rhs` on 128 lanes, with the
      installed eq 41 input, the recurrence and a polynomial input;
    * saving: the same chunk's solve with the old 201-sample save grid vs the end state only.
    """
    import diffrax
    import jax
    import jax.numpy as jnp

    import jaxdamper as jd
    from jaxdamper.solve import solve_ode
    from jaxdamper.sweep.chunk import run_chunk
    from jaxdamper.sweep.config import load_config

    label = args.label
    out = dict(label=label, load_start=round(os.getloadavg()[0], 1),
               code=os.path.dirname(jd.__file__))
    if not args.no_e2e:
        walls = []
        for rep in range(args.repeat):
            r = run_cli_sweep(open(BETA_D).read(), tag=f"prof{label}{rep}")
            r.pop("_steps")
            walls.append(r)
            print(f"profile {label} e2e: {r['wall']:.1f} s, cpu {r['cpu_s']:.0f} s", flush=True)
        out["e2e"] = walls
    c = load_config(BETA_D)
    ci = c.n_chunks // 2
    t = time.perf_counter()
    run_chunk(c, ci)
    first = time.perf_counter() - t
    second, r = median_time(lambda: run_chunk(c, ci), repeat=2)
    out.update(compile_s=first - second, chunk_s=second, chunk_steps_max=int(r["n_steps"].max()),
               chunk_points=len(r["n_steps"]),
               s_per_point_step=second / (len(r["n_steps"]) * int(r["n_steps"].max())))
    print("profile chunk", out, flush=True)
    # right-hand side cost on the same chunk's points
    cols = c.flat_columns(c.chunk_points(ci))
    b, d = jnp.asarray(cols["beta"]), jnp.asarray(cols["d"])
    N = b.shape[0]
    model = jd.FullModel()
    K = 2000
    rhs_ns = {}
    for name, drive in _drive_variants().items():
        @jax.jit
        def rhs_loop(b, d):
            def one(b, d):
                a_ = model.make_args(jd.Params(beta=b, d=d), drive)

                def body(i, carry):
                    s, tt = carry
                    return s + 1e-9 * model.rhs(tt, s, a_), tt + 1e-5
                s0 = jnp.array([0.5, 0.1, 0.01, 0.0])
                return jax.lax.fori_loop(0, K, body, (s0, 0.01 + b * 1e6))[0]
            return jax.vmap(one)(b, d)

        jax.block_until_ready(rhs_loop(b, d))
        best = min(median_time(lambda: jax.block_until_ready(rhs_loop(b, d)), 1)[0]
                   for _ in range(5))
        rhs_ns[name] = best / (N * K) * 1e9
    out["rhs_ns_per_point"] = rhs_ns
    print("profile rhs", rhs_ns, flush=True)
    # saving: 201 samples of the last period (the old metrics path) vs end state only
    P = c.drive().period
    save = {}
    for name, ts in (("201 samples", jnp.linspace(P, 2 * P, 201)),
                     ("end only", jnp.array([P, 2 * P]))):
        @jax.jit
        def solve(b, d, ts=ts):
            def one(b, d):
                a_ = model.make_args(jd.Params(beta=b, d=d), c.drive())
                _, _, st = solve_ode(model, a_, ts, diffrax.Tsit5(), jnp.asarray(c.rtol),
                                     jnp.asarray(c.atol), c.max_steps, None, t0=jnp.zeros(()))
                return st["n_steps"] + st["n_rejected"]
            return jax.vmap(one)(b, d)

        it = jax.block_until_ready(solve(b, d))
        best = min(median_time(lambda: jax.block_until_ready(solve(b, d)), 1)[0]
                   for _ in range(3))
        save[name] = dict(s=best, us_per_point_step=best / (N * int(it.max())) * 1e6)
    out["save"] = save
    print("profile save", save, flush=True)
    out["load_end"] = round(os.getloadavg()[0], 1)
    res.setdefault("profile", {})[label] = out
    write_profile_md(out)


def write_profile_md(p):
    path = os.path.join(HERE, "results", f"sweep_profile_{p['label']}.md")
    L = [f"# BD-10k profile ({p['label']})", "",
         f"`python benchmarks/bench_sweep.py --parts profile --label {p['label']}` with the "
         f"package from `{p['code']}`; machine: {platform.machine()}, {os.cpu_count()} CPUs, "
         f"shared with other agents (load average {p['load_start']} at start, "
         f"{p['load_end']} at end).", ""]
    if "e2e" in p:
        L += ["## End to end (`jaxdamper sweep sweeps/beta_d.toml`, fresh process)", "",
              "| run | wall [s] | CPU, all processes [s] | solver steps (sum) | peak RSS [MB] |",
              "|---:|---:|---:|---:|---:|"]
        for i, r in enumerate(p["e2e"]):
            L.append(f"| {i + 1} | {r['wall']:.1f} | {r['cpu_s']:.0f} | {r['steps_total']:,} | "
                     f"{r['peak_rss_mb']:.0f} |")
        L.append("")
    L += ["## One 128-point chunk (middle of the cost order), in one process", "",
          f"* compile (first call − second call): **{p['compile_s']:.1f} s** (each spawn worker "
          "pays it once unless the persistent compilation cache has the kernel)",
          f"* solve after compile: {p['chunk_s']:.2f} s for {p['chunk_points']} points × "
          f"{p['chunk_steps_max']} steps (the chunk's slowest point) = "
          f"**{p['s_per_point_step'] * 1e6:.2f} µs per point-step**", "",
          "## Right-hand side of the full model, ns per point per call (128 lanes)", "",
          "| input | ns | × 6 per Tsit5 step [µs] |", "|---|---:|---:|"]
    for k, v in p["rhs_ns_per_point"].items():
        L.append(f"| {k} | {v:.0f} | {6 * v / 1e3:.2f} |")
    L += ["", "## Saving (same chunk, Tsit5, `solve_ode`)", "",
          "| saved | solve [s] | µs per point-step |", "|---|---:|---:|"]
    for k, v in p["save"].items():
        L.append(f"| {k} | {v['s']:.2f} | {v['us_per_point_step']:.2f} |")
    L += ["", "The chunk row is the shipped kernel. The right-hand-side and saving rows are "
          "standalone loops kept from the first profile for comparison (diffrax's Tsit5, the "
          "input variants of `_drive_variants`), not the shipped path. What the XLA kernel "
          "traces of the chunk showed, and what each change bought, measured commit by "
          "commit: `sweep.md` (\"Issue 9\", \"Which change bought what\")."]
    L.append("")
    with open(path, "w") as fh:
        fh.write("\n".join(L) + "\n")


# The speed changes of issue 9, one commit each, measured side by side on the same chunks.
LEVERS = (
    ("5d33ce7", "before (exact metrics in one solve, diffrax Tsit5, traced base parameters)"),
    ("10b593e", "+ Tsit5 with its stage loop written out (`Tsit5Unrolled`)"),
    ("e7dd1e8", "+ solve split at t_s (monitor only in the measured period), elementwise monitor"),
    ("495df0a", "+ fixed parameters compiled in as constants, eq 41's sin/cos from polynomials"),
    ("832f4b4", "+ ForwardMode as the primal adjoint (a plain while loop, no checkpointing)"),
    ("3bdfc35", "+ the seat's in-step check (no valve passes through its seat within a step: "
                "accuracy, at a CPU cost)"),
    ("613e79a", "+ `LandingController`: landings located by secant and predicted from the "
                "closing valve's parabola, not by step halving"),
)
_LEVER_CHILD = r"""
import sys, time, json
import jaxdamper
assert jaxdamper.__file__.startswith(sys.argv[2]), jaxdamper.__file__
try:
    from jaxdamper.sweep.chunk import run_chunk
    from jaxdamper.sweep.config import load_config
except ImportError:
    from jaxdamper.sweep.engine import load_config, run_chunk
c = load_config(sys.argv[1])
chunks = [int(c.n_chunks * f) for f in (0.1, 0.5, 0.9)]
t0 = time.process_time(); run_chunk(c, chunks[0]); first = time.process_time() - t0
cpu, steps = 0.0, 0
for ci in chunks:
    best = None
    for _ in range(2):
        t0 = time.process_time(); r = run_chunk(c, ci); dt = time.process_time() - t0
        best = dt if best is None else min(best, dt)
    cpu += best; steps += int(r["n_steps"].sum())
print(json.dumps(dict(first_call_cpu=first, chunks_cpu=cpu, steps=steps, chunks=chunks)))
"""


def part_levers(res, args):
    """Which change bought what: for each commit of `LEVERS`, a fresh process (code from a
    `git archive` of that commit, compilation cache off) runs three BD-10k chunks (10 %, 50 %,
    90 % of the cost order): CPU time of its first call (trace + compile + one chunk) and the
    best of two calls per chunk after that. Rounds alternate the commits (`--repeat`)."""
    tmp = tempfile.mkdtemp(prefix="levers_")
    trees = {}
    for commit, _ in LEVERS:
        d = os.path.join(tmp, commit)
        os.makedirs(d)
        arch = subprocess.run(["git", "-C", ROOT, "archive", commit, "jaxdamper"],
                              check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", d], input=arch, check=True)
        trees[commit] = d
    runs = {c: [] for c, _ in LEVERS}
    for rnd in range(max(args.repeat, 2)):
        for commit, _ in LEVERS:
            env = dict(os.environ, PYTHONPATH=trees[commit], JAXDAMPER_JAX_CACHE="")
            # cwd = the tree: `python -c` puts the working directory first on sys.path
            out = subprocess.run([sys.executable, "-c", _LEVER_CHILD, BETA_D, trees[commit]],
                                 env=env,
                                 cwd=trees[commit], check=True, capture_output=True,
                                 text=True).stdout
            r = json.loads(out.strip().splitlines()[-1])
            runs[commit].append(r)
            print(f"levers round {rnd} {commit}: {r}", flush=True)
    shutil.rmtree(tmp, ignore_errors=True)
    res["levers"] = dict(load=round(os.getloadavg()[0], 1), runs=runs)


def _levers_md(lv):
    L = ["## Which change bought what (issue 9)", "",
         "Three BD-10k chunks (10 %, 50 %, 90 % of the cost order, 128 points each), each commit "
         "in a fresh process from a `git archive` of it, compilation cache off, rounds "
         f"alternating (`--parts levers`; load average {lv['load']} at the end). CPU seconds of "
         "the process (`time.process_time`): the shared machine's load moves wall times more "
         "than CPU times. Medians over the rounds.", "",
         "| commit | change | chunks CPU [s] | vs previous | vs before | first call CPU [s] "
         "(trace + compile + chunk) | accepted steps |", "|---|---|---:|---:|---:|---:|---:|"]
    prev = first = None
    for commit, what in LEVERS:
        rs = lv["runs"][commit]
        cpu = float(np.median([r["chunks_cpu"] for r in rs]))
        fc = float(np.median([r["first_call_cpu"] for r in rs]))
        first = cpu if first is None else first
        vs_prev = "–" if prev is None else f"{prev / cpu:.2f}x"
        L.append(f"| `{commit}` | {what} | {cpu:.2f} | {vs_prev} | {first / cpu:.2f}x | "
                 f"{fc:.1f} | {rs[0]['steps']:,} |")
        prev = cpu
    return L + [""]


PARTS = dict(e2e=part_e2e, perpoint=part_perpoint, overhead=part_overhead, order=part_order,
             solver=part_solver, chunk=part_chunk, mem=part_mem, profile=part_profile,
             stiff=part_stiff, levers=part_levers)


# ---- report -----------------------------------------------------------------------------------
NOTES = """## Issue 9: metrics from the integration, and where BD-10k's time goes

The metrics are taken inside the solve (`PeriodMonitor`, docs/metrics.md); nothing but end
states is saved. Profiles: `sweep_profile_before.md` (the code before issue 9) and
`sweep_profile_after.md`. The end-to-end row above and the per-point table are the shipped code;
"Which change bought what" measures each change as its own commit, side by side.

Where the time went, found with `jax.profiler` traces of one 128-point chunk (XLA CPU thunks per
solver step, the scripts' method is `--parts profile`):

1. **diffrax's Runge–Kutta stage loop.** Tsit5's six stages per step ran as an inner loop with
   ~14 small XLA kernels per stage (dynamic slices of the `[7, n]` stage buffer, dot products
   with a tableau row, copies): more time than the right-hand side itself. `Tsit5Unrolled`
   (jaxdamper/models/tsit5.py) is the same method with the stages written out: XLA fuses each
   stage into one kernel.
2. **The monitor in the transient.** The monitor ran over both periods although only the last
   is measured, with masks for the step that straddles t_s and an interpolated W(t_s). The
   solve is now split at t_s (monitor only after it, W(t_s) is a state), and the monitor and
   the seat projection are elementwise (no stack, scatter or reductions), so they fuse.
3. **Traced fixed parameters.** The sweep kernel passed the `[base]` parameters as traced
   arguments; compiled in as constants, XLA folds them into the right-hand side (2.1x less
   CPU on the same chunk, measured alone).
4. **libm sin/cos.** XLA's float64 cos+sin cost 27 ns an element, a polynomial pair 2.5 ns
   (within 3e-16): eq 41's one sin/cos pair per right-hand side (`inputs.sincos`).
5. **The checkpointed loop.** `RecursiveCheckpointAdjoint` wraps even a primal solve in its
   checkpointing while loop; solves with `Tsit5Unrolled` default to `ForwardMode`, a plain
   while loop. (Reverse mode keeps diffrax's own Tsit5: its recomputation from checkpoints
   must reproduce the forward pass bit for bit, `solve.solver_for_adjoint`.)

Steps are unchanged by all of this (58.5 M accepted point-steps before and after): the gain is
cost per step. Stiff solvers never win here (table above); `solver = "auto"` keeps Tsit5 on
BD-10k's grid.

## Findings kept from issue 3

* **Ordering.** Sorting by predicted cost (the valve's frequency on spring + oil column,
  `predicted_cost`) is what makes chunked vmap pay on grids whose cost does not follow the
  grid order.
* **Seat solver at very tight tolerance.** With atol <= 1e-11 on the scaled travel, the seat
  projection stalls on chattering points (max steps reached); atol 1e-10 is fine.
* **Radau** gives wrong energies on this hybrid system and is slow; LSODA agrees with
  jaxdamper, so LSODA is the SciPy baseline.
""".splitlines()

def write_md(res):
    L = ["# Sweep benchmark (issue 3)", "",
         f"`python benchmarks/bench_sweep.py` — machine: {res.get('machine', '?')}. "
         "The machine is shared: other jobs ran at the same time (load average at start "
         f"{res.get('load', '?')}), so wall times are upper bounds; comparisons inside one "
         "table were measured in the same run.", ""]
    e2e = res.get("e2e")
    if e2e:
        L += ["## End to end: `jaxdamper sweep sweeps/beta_d.toml` (compile included)", "",
              "Fresh process, 2 spawn-started worker processes, Tsit5, rtol 1e-5 / atol 1e-7 on "
              "the scaled states, two periods of eq 41, chunk 128, cost order.", "",
              "| points | wall [s] | points/s | CPU, all processes [s] | solver steps (sum) | "
              "peak RSS, all processes [MB] | failures |", "|---:|---:|---:|---:|---:|---:|---:|"]
        for k, r in e2e.items():
            cpu = f"{r['cpu_s']:.0f}" if "cpu_s" in r else "–"
            L.append(f"| {int(k):,} | {r['wall']:.1f} | {int(k) / r['wall']:.0f} | {cpu} | "
                     f"{r['steps_total']:,} | {r['peak_rss_mb']:.0f} | {r['failures']} |")
        L.append("")
        r10 = e2e.get("10000", {})
        if "walls" in r10:
            L += [f"BD-10k: median of {len(r10['walls'])} fresh runs, cold compilation cache "
                  f"each: {r10['wall']:.1f} s (runs {', '.join(map(str, r10['walls']))} s; load "
                  f"average at their start {', '.join(map(str, r10['loads']))}). "
                  f"**Target <= 40 s: {'met' if r10['wall'] <= 40 else 'not met'}** "
                  "(aim 20 s).", ""]
    if res.get("levers"):
        L += _levers_md(res["levers"])
    pp = res.get("perpoint")
    if pp and e2e and "10000" in e2e:
        sweep_pp = e2e["10000"]["wall"] / 10000
        sc = pp["scipy"][pp["scipy_best"]]
        L += ["## Per point", "",
              f"{pp['n_sample']} points drawn at random from the 10^4 grid; reference: jaxdamper "
              "at rtol 1e-9, atol 1e-10. The sweep's per-point time is the 10^4 end-to-end "
              "wall time (compile included) / 10^4, i.e. the grid's mean cost; the loops are "
              "the mean over the sample (a random sample of the same grid).", "",
              "| method | time per point [ms] | vs sweep | energy rel. error median / max |",
              "|---|---:|---:|---|",
              f"| sweep (vmapped chunks, 2 processes) | {sweep_pp * 1e3:.2f} | 1 | "
              f"{pp['sweep_energy_relerr_median']:.1e} / {pp['sweep_energy_relerr_max']:.1e} |",
              f"| Python loop of single diffrax solves (jitted once, 1 process) | "
              f"{pp['diffrax_loop_s_per_point'] * 1e3:.1f} | "
              f"{pp['diffrax_loop_s_per_point'] / sweep_pp:.0f}x | same as sweep |"]
        for k, v in pp["scipy"].items():
            mark = " (best matched)" if k == pp["scipy_best"] else ""
            L.append(f"| SciPy solve_ivp {k.replace('_', ' rtol ')}{mark}, "
                     f"{v['n_points']} points | "
                     f"{v['s_per_point'] * 1e3:.0f} | {v['s_per_point'] / sweep_pp:.0f}x | "
                     f"{v['energy_relerr_median']:.1e} / {v['energy_relerr_max']:.1e} |")
        L += ["", f"Sweep at rtol 1e-4 instead: energy error median "
              f"{pp['rtol1e-4_energy_relerr_median']:.1e}, max "
              f"{pp['rtol1e-4_energy_relerr_max']:.1e}.", "",
              f"Speed-up per point over the best SciPy setting at matched accuracy "
              f"({pp['scipy_best']}{'' if pp['scipy_best_matched'] else ', not matched'}): "
              f"**{sc['s_per_point'] / sweep_pp:.0f}x** (target >= 200x).", ""]
    L += ["_The sections from \"Solver overhead ratio\" to \"Peak memory\" are issue 3's "
          "measurements with the code of then (grid metrics, direct eq 41); the end-to-end "
          "10^4 row, the per-point table and the issue-9 notes at the end are the current "
          "code._", ""]
    st = res.get("stiff")
    if st:
        L += ["## Stiff solvers on the stiffest bucket (issue 9)", "",
              "The 16 BD-10k points with the largest t_end/T, vmapped through the metrics "
              "path, rtol 1e-5 / atol 1e-7, second call (compile excluded), one process.", "",
              "| solver | wall [s] | steps max | steps mean | failures |",
              "|---|---:|---:|---:|---:|"]
        for k, v in st.items():
            L.append(f"| {k.split('_', 1)[1]} | {v['wall']:.1f} | {v['steps_max']} | "
                     f"{v['steps_mean']:.0f} | {v['failures']} |")
        L.append("")
    ov = res.get("overhead")
    if ov:
        L += ["## Solver overhead ratio", "",
              "One 128-point chunk from the middle of the cost order. Time per point-step "
              "(accepted + rejected) of the batched Tsit5 solve ÷ time of the 6 right-hand-side "
              "evaluations one Tsit5 step needs, on the same batch with per-point times.", "",
              "| input evaluation | µs per point-step | µs per 6 RHS | overhead ratio |",
              "|---|---:|---:|---:|"]
        for k, v in ov.items():
            L.append(f"| {k} | {v['us_per_point_step']:.2f} | {v['us_per_6rhs']:.2f} | "
                     f"{v['overhead_ratio']:.1f} |")
        L += ["", "`harmonic` (jaxdamper's `Harmonic`, 2N transcendentals per call) is what the "
              "sweep uses. `recurrence` computes cos/sin(nωt) by angle addition (2 "
              "transcendentals): its right-hand side alone is ~4x cheaper, yet the solve is "
              "slower (measured twice, interleaved), so it was dropped. The 10^2 and 10^3 "
              "end-to-end rows, chunk size and memory were measured while the sweep still used "
              "it; the 10^4 end-to-end row and the per-point table are the shipped code, "
              "measured in one run.", ""]
    od = res.get("order")
    if od:
        L += ["## Ordering points by predicted cost", "",
              "Chunk efficiency = useful point-steps / point-steps paid (under vmap a chunk "
              "runs until its slowest point is done), from the 10^4 grid's step counts, chunk "
              "128:", "",
              "| order | efficiency |", "|---|---:|",
              f"| predicted cost (`_sweep.predicted_cost`) | {od['eff_cost']:.2f} |",
              f"| grid order, beta outer | {od['eff_grid_beta_outer']:.2f} |",
              f"| grid order, d outer | {od['eff_grid_d_outer']:.2f} |",
              f"| random | {od['eff_random']:.2f} |",
              f"| oracle (sorted by measured steps) | {od['eff_oracle']:.2f} |", "",
              f"Spearman rank correlation of predicted cost and measured steps: "
              f"{od['spearman_cost_steps']:.2f}. Measured on the 32 x 32 grid in one process: "
              f"cost order {od['wall_cost']:.1f} s (efficiency {od['eff_measured_cost']:.2f}) "
              f"vs grid order with d outer {od['wall_grid_d_outer']:.1f} s "
              f"({od['eff_measured_grid_d_outer']:.2f}): "
              f"**{od['wall_grid_d_outer'] / od['wall_cost']:.1f}x** from ordering.", ""]
    so = res.get("solver")
    if so:
        L += ["## Solver per bucket: Tsit5 vs Kvaerno5", "",
              "32-point chunks of the 10^4 grid in cost order, one process.", "",
              "| rtol | chunk | max t_end/T | solver | wall [s] | steps max | steps mean | "
              "failures |", "|---|---|---:|---|---:|---:|---:|---:|"]
        for k, v in so.items():
            rt, label, solver = k.split("_")
            L.append(f"| {rt[4:]} | {label} | {v['t_over_T']:.2g} | {solver} | {v['wall']:.2f} "
                     f"| {v['steps_max']} | {v['steps_mean']:.0f} | {v['failures']} |")
        L.append("")
    ch = res.get("chunk")
    if ch:
        L += ["## Chunk size (32 x 32 grid, fresh process, compile included)", "",
              "| chunk | wall [s] | CPU [s] | peak RSS [MB] |", "|---:|---:|---:|---:|"]
        for k, v in ch.items():
            cpu = f"{v['cpu_s']:.0f}" if "cpu_s" in v else "–"
            L.append(f"| {k} | {v['wall']:.1f} | {cpu} | {v['peak_rss_mb']:.0f} |")
        L.append("")
    me = res.get("mem")
    if me:
        L += ["## Peak memory against grid size", "",
              "Cheap points (beta 3e-9…1e-8, one period) so that 10^5 points fit the time: "
              "peak RSS of the whole process tree (main + 2 workers), sampled every 0.1 s.", "",
              "| points | wall [s] | peak RSS [MB] |", "|---:|---:|---:|"]
        for k, v in me.items():
            L.append(f"| {int(k):,} | {v['wall']:.1f} | {v['peak_rss_mb']:.0f} |")
        L.append("")
    L += NOTES
    L += res.get("notes", [])
    with open(RESULTS_MD, "w") as fh:
        fh.write("\n".join(L) + "\n")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--parts", default=",".join(PARTS))
    ap.add_argument("--n-sample", type=int, default=50)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only-10k", action="store_true", help="e2e: only the 10^4 sweep")
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--label", default="after", help="profile: before|after (file name)")
    ap.add_argument("--repeat", type=int, default=1, help="profile/e2e: BD-10k runs")
    ap.add_argument("--no-e2e", action="store_true", help="profile: skip the end-to-end run")
    ap.add_argument("--stiff-buckets", default="", help="stiff: comma list of buckets")
    args = ap.parse_args()
    res = {}
    if os.path.exists(RESULTS_JSON):
        with open(RESULTS_JSON) as fh:
            res = json.load(fh)
    if not args.report_only:
        res["machine"] = f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.system()}"
        res["load"] = round(os.getloadavg()[0], 1)
        for name in args.parts.split(","):
            t = time.perf_counter()
            PARTS[name](res, args)
            if name == "profile" and len(args.parts.split(",")) == 1:
                with open(RESULTS_JSON, "w") as fh:
                    json.dump(res, fh)
                return
            print(f"[{name}] {time.perf_counter() - t:.0f} s", flush=True)
            with open(RESULTS_JSON, "w") as fh:
                json.dump(res, fh)
    write_md(res)


if __name__ == "__main__":
    main()
