"""Which integration loop is faster at how many lanes: diffrax's `diffeqsolve` loop or
`jaxdamper.solver.lean`'s, for `period_metrics` of the full model (issue 21 item 2; the
threshold `LEAN_MIN_LANES` of `jaxdamper.solver.lean` comes from this table).

    python benchmarks/bench_loop_lanes.py [--lanes 1,2,3,4,8,16,64,128] [--repeats 5]

1. Lanes: `jit(vmap(period_metrics))` over L points of BD-10k's grid (β log-uniform in
   1e-10…1e-8, d uniform 0.5…1.5 mm, seed 0; eq 41, rtol 1e-5, atol 1e-7, two periods) with
   `Tsit5Unrolled(lean=False)` and `Tsit5Unrolled(lean=True)`, timed interleaved (A B A B),
   compile excluded; CPU per lane-step (lanes × the slowest lane's accepted steps).
2. One point, as a user's Python loop calls it: `jit(period_metrics)` of single points (the
   20 points of (1)), the default `Tsit5Unrolled()` (which now picks its loop by lanes) against
   `lean=False` and `lean=True`, interleaved: ms per point.
One process; medians of `--repeats` interleaved rounds.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np
from _common import Result, interleaved, med

import jaxdamper as jd
from jaxdamper.solver import Tsit5Unrolled
from jaxdamper.solver.lean import LEAN_MIN_LANES

RTOL, ATOL = 1e-5, 1e-7


def points(n, seed=0):
    rng = np.random.default_rng(seed)
    return (jnp.asarray(10 ** rng.uniform(-10, -8, n)), jnp.asarray(rng.uniform(5e-4, 1.5e-3, n)))


def one(solver):
    return lambda b, d: jd.period_metrics(jd.FullModel(), jd.Params(beta=b, d=d), jd.eq41(),
                                          rtol=RTOL, atol=ATOL, solver=solver)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--lanes", default="1,2,3,4,8,16,64,128")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    res = Result("loop_lanes", "At how many lanes is the lean loop faster than diffrax's, and "
                 "what does a single point cost with the default solver?", __file__)
    loops = {"diffrax": Tsit5Unrolled(lean=False), "lean": Tsit5Unrolled(lean=True)}
    rows, raw = [], {}
    for lanes in (int(x) for x in args.lanes.split(",")):
        b, d = points(lanes)
        fns, steps = {}, None
        for name, s in loops.items():
            f = jax.jit(jax.vmap(one(s)))
            m = jax.block_until_ready(f(b, d))
            steps = int(np.max(np.asarray(m["n_steps"])))
            fns[name] = (lambda f=f: jax.block_until_ready(f(b, d)))
        t = interleaved(fns, args.repeats)
        cpu = {k: med(v["cpu"]) for k, v in t.items()}
        raw[str(lanes)] = dict(t, slowest_lane_steps=steps)
        per = {k: c / (steps * lanes) * 1e6 for k, c in cpu.items()}
        rows.append([lanes, steps, per["diffrax"], per["lean"], cpu["lean"] / cpu["diffrax"]])
        print(rows[-1], flush=True)
    res.table("jit(vmap(period_metrics)) over L points: µs CPU per lane-step",
              ["lanes", "slowest lane's steps", "diffrax's loop [µs]", "lean loop [µs]",
               "lean / diffrax (CPU)"], rows, formats=["d", "d", ".3f", ".3f", ".2f"],
              note="Median CPU of interleaved calls, compile excluded; lane-steps = lanes × "
              "the slowest lane's accepted steps (a vmapped loop runs until its slowest lane "
              f"is done). The default solver takes the lean loop from {LEAN_MIN_LANES} lanes.")
    b, d = points(20)
    fns = {}
    single = {"default Tsit5Unrolled()": Tsit5Unrolled(), "lean=False": loops["diffrax"],
              "lean=True": loops["lean"]}
    for name, s in single.items():
        f = jax.jit(one(s))
        jax.block_until_ready(f(b[0], d[0]))
        fns[name] = (lambda f=f: [jax.block_until_ready(f(bi, di)) for bi, di in zip(b, d)])
    t = interleaved(fns, args.repeats)
    rows = [[k, med(v["wall"]) / 20 * 1e3, med(v["cpu"]) / 20 * 1e3] for k, v in t.items()]
    raw["single"] = t
    res.table("A Python loop of single jit(period_metrics) calls (20 points): ms per point",
              ["solver", "wall [ms]", "CPU [ms]"], rows, formats=["", ".2f", ".2f"],
              note="Medians of interleaved rounds of the 20 points, compile excluded.")
    by = {r[0]: r for r in rows}
    res.value("single_default_ms", by["default Tsit5Unrolled()"][1],
              f"One point with the default solver: {by['default Tsit5Unrolled()'][1]:.1f} ms "
              f"(diffrax's loop {by['lean=False'][1]:.1f} ms, the lean loop "
              f"{by['lean=True'][1]:.1f} ms).")
    res.raw.update(raw, rtol=RTOL, atol=ATOL, repeats=args.repeats)
    res.save()


if __name__ == "__main__":
    main()
