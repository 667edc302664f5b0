"""Does an implicit (stiff) solver pay anywhere on BD-10k? Tsit5 against Kvaerno3/4/5 on the
stiffest, the costliest and a cheap bucket of the grid.

    python benchmarks/bench_solvers.py [--buckets stiffest,costliest,cheap] [--n 16]

Each bucket is `--n` points of sweeps/beta_d.toml: the largest t_end/T (pressure time scales
in the run, `stiffness_ratio`), the largest predicted cost (low-β chatter), the smallest. Every
solver runs them vmapped through the sweep's metrics path (`jd.period_metrics`) at the sweep's
tolerances, second call (compile excluded, reported apart), one process: Tsit5, Kvaerno3/4/5
with a Newton root finder (Jacobian every iteration) and Kvaerno5 with diffrax's default
chord iteration. Accuracy: energy and force_max against Tsit5 at rtol 1e-9, atol 1e-10 on the
same points (a tight solve of the same model: a yardstick of the tolerance, not of the model).
"""

from __future__ import annotations

import argparse

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from _common import Result, beta_d_config, timed

import jaxdamper as jd


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--buckets", default="stiffest,costliest,cheap")
    ap.add_argument("--n", type=int, default=16)
    args = ap.parse_args()
    res = Result("solvers", "Does an implicit (stiff) solver pay anywhere on BD-10k's grid?",
                 __file__)
    from jaxdamper.sweep.cost import stiffness_ratio

    c = beta_d_config()
    cols = c.flat_columns(np.arange(c.n_points))
    ratio = stiffness_ratio(c.base_params(), cols, c.periods, c.drive().period)
    cost = c.point_costs()
    buckets = dict(stiffest=np.argsort(-ratio)[:args.n], costliest=np.argsort(-cost)[:args.n],
                   cheap=np.argsort(cost)[:args.n])
    newton = dict(root_finder=optx.Newton(rtol=1e-3, atol=1e-6))
    solvers = dict(tsit5=diffrax.Tsit5(), kvaerno3_newton=diffrax.Kvaerno3(**newton),
                   kvaerno4_newton=diffrax.Kvaerno4(**newton),
                   kvaerno5_newton=diffrax.Kvaerno5(**newton), kvaerno5_chord=diffrax.Kvaerno5())
    rows = []
    for label in args.buckets.split(","):
        idx = buckets[label]
        b, d = jnp.asarray(cols["beta"][idx]), jnp.asarray(cols["d"][idx])
        ref = None
        for name, solver in [("ref", diffrax.Tsit5())] + list(solvers.items()):
            rt, at = (1e-9, 1e-10) if name == "ref" else (c.rtol, c.atol)
            f = jax.jit(jax.vmap(lambda b, d, solver=solver, rt=rt, at=at: jd.period_metrics(
                jd.FullModel(), jd.Params(beta=b, d=d), jd.eq41(), solver=solver, rtol=rt,
                atol=at, max_steps=400_000)))
            first, _, _ = timed(lambda: jax.block_until_ready(f(b, d)))
            wall, cpu, r = timed(lambda: jax.block_until_ready(f(b, d)))
            r = {k: np.asarray(v) for k, v in r.items()}
            if ref is None:
                ref = r
                continue
            ok = r["status"] == 0
            err = np.where(ok, np.abs(r["energy"] / ref["energy"] - 1), np.nan)
            ferr = np.where(ok, np.abs(r["force_max"] / ref["force_max"] - 1), np.nan)
            rows.append([label, float(ratio[idx].max()), name, wall, cpu, first - wall,
                         int(r["n_steps"].max()), float(r["n_steps"].mean()), int((~ok).sum()),
                         float(np.nanmax(err)) if ok.any() else None,
                         float(np.nanmax(ferr)) if ok.any() else None])
            print(rows[-1], flush=True)
    res.table(f"{args.n} points per bucket, vmapped, rtol {c.rtol:g} / atol {c.atol:g}",
              ["bucket", "max t_end/T", "solver", "wall [s]", "CPU [s]", "compile [s]",
               "steps max", "steps mean", "failures", "energy error max",
               "force_max error max"], rows)
    res.save()


if __name__ == "__main__":
    main()
