"""`jaxdamper optimize CONFIG.toml`: maximise energy per cycle under a peak-force limit."""

from __future__ import annotations

import csv
import json
import math
import os
import sys

import numpy as np

from jaxdamper._atomic import atomic_path
from jaxdamper._limits import check_memory
from jaxdamper.provenance import provenance

from ._common import (
    UsageError,
    add_param_options,
    check_output_dir,
    params_from_args,
    print_json,
    read_toml,
)

# Memory of one start of the vmapped multi-start (its trajectory, tangents and optimiser
# state): a generous bound, see jaxdamper._limits.
BYTES_PER_START = 8 * 2**20


def add_parser(sub):
    p = sub.add_parser("optimize", help="gradient-based design: max energy s.t. force limit")
    p.add_argument("config", metavar="CONFIG.toml", help="design file (see sweeps/design.toml)")
    p.add_argument("--out", metavar="DIR", default="out/optimize",
                   help="where history.csv, history.json, result.json and history.png go "
                        "(default out/optimize)")
    p.add_argument("--no-plot", action="store_true", help="do not draw history.png")
    p.add_argument("--no-check", action="store_true",
                   help="skip the local sweep and the re-simulation of the optimum")
    p.add_argument("--starts", type=int, help="override [optimizer] starts")
    p.add_argument("--max-steps", type=int, help="override [optimizer] max_steps")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--json", action="store_true", help="final design as one JSON object")
    add_param_options(p)
    p.set_defaults(func=run)


def _progress(problem, quiet):
    names = problem.names

    def cb(rec):
        if quiet:
            return
        e = rec["aux"]["energy"]
        g = rec["constraints"]
        viol = np.max(np.maximum(g, 0.0), axis=1) if g.size else np.zeros_like(e)
        feas = viol <= 1e-3
        b = int(np.argmax(np.where(feas, e, -np.inf))) if feas.any() else int(np.argmin(viol))
        x = ", ".join(f"{n}={v:.4g}" for n, v in zip(names, np.exp(rec["x"][b])))
        print(f"iter {rec['iteration']:4d}  best start {b}: energy {e[b]:.6g} J  force_max "
              f"{rec['aux']['force_max'][b]:.6g} N  violation {viol[b]:.2e}  {x}  "
              f"(feasible starts {int(feas.sum())}/{len(e)})", file=sys.stderr, flush=True)

    return cb


def _atomic_write(path, write):
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        write(fh)


def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(float(v)) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def run(args) -> int:
    import dataclasses

    from jaxdamper.design import (
        check_design,
        final_json,
        history_rows,
        load_config,
        optimise_design,
    )

    if not os.path.isfile(args.config):
        raise UsageError(f"file {args.config!r} not found")
    raw = read_toml(args.config)
    if isinstance(raw.get("design"), dict) and raw["design"].get("model") == "quarter-car":
        from ._vehicle import run_optimize  # the damper in a vehicle (docs/vehicle.md)

        return run_optimize(args, raw)
    cfg = load_config(args.config, base=params_from_args(args))
    settings = cfg["settings"]
    if args.max_steps is not None:
        if args.max_steps < 1:
            raise UsageError(f"--max-steps {args.max_steps}: must be an integer >= 1")
        settings = dataclasses.replace(settings, max_steps=args.max_steps)
    starts = cfg["starts"] if args.starts is None else args.starts
    if starts < 1:
        raise UsageError(f"--starts {starts}: must be an integer >= 1")
    parent = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(parent):
        raise UsageError(f"output directory {parent!r} does not exist")
    check_output_dir(args.out, "--out")  # checked now, created only once there is a result
    check_memory(f"--starts {starts}", starts * BYTES_PER_START, "use fewer starts")
    problem = cfg["problem"]
    for n, lo, hi in zip(problem.names, problem.lower, problem.upper):  # before any solve
        for v in (lo, hi):
            try:
                cfg["params"].replace(**{n: float(v)})
            except ValueError as e:
                raise UsageError(f"{args.config}: variable {n!r} bounds [{lo:g}, {hi:g}]: "
                                 f"{e}") from None
    res = optimise_design(problem, cfg["params"], cfg["drive"], model=cfg["model"],
                          options=cfg["options"], settings=settings, starts=starts,
                          seed=cfg["seed"], callback=_progress(problem, args.quiet))
    check = None
    chk = cfg["check"]
    if not args.no_check and chk.get("enabled", True):
        check = check_design(problem, res, cfg["drive"], model=cfg["model"],
                             options=cfg["options"], steps=tuple(chk.get("steps", (0.01, 0.05))),
                             tolerance=float(chk.get("tolerance", 1e-3)),
                             constraint_tol=float(chk.get("constraint_tol", 2e-3)))
    out = _jsonable(final_json(res, problem, check))
    out["n_traces"] = res["optimizer"].n_traces
    out["provenance"] = _jsonable(provenance(dict(
        config_file=os.path.abspath(args.config), design=read_toml(args.config),
        params=getattr(args, "params", None), set=list(getattr(args, "set", []) or []),
        starts=starts, max_steps=settings.max_steps)))
    header, rows = history_rows(res, problem)
    os.makedirs(args.out, exist_ok=True)
    stale = os.path.join(args.out, "history.png")  # never an old plot beside a new result
    if os.path.lexists(stale):
        os.remove(stale)

    def write_csv(fh):
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            w.writerow([f"{v:.10g}" if isinstance(v, (float, np.floating)) else int(v)
                        for v in r])

    _atomic_write(os.path.join(args.out, "history.csv"), write_csv)
    hist_json = [dict(zip(header, [_jsonable(v.item() if hasattr(v, "item") else v)
                                   for v in r])) for r in rows]
    _atomic_write(os.path.join(args.out, "history.json"),
                  lambda fh: json.dump(hist_json, fh, allow_nan=False))
    _atomic_write(os.path.join(args.out, "result.json"),
                  lambda fh: json.dump(out, fh, indent=1, allow_nan=False))
    if not args.no_plot:
        from jaxdamper.design import plot_history

        plot_history(res, problem, os.path.join(args.out, "history.png"))
    if args.json:
        print_json(out)
    else:
        print(f"optimum after {out['iterations']} iterations ({out['wall_time_s']:.1f} s, "
              f"{'converged' if out['converged'] else 'step limit reached'}):")
        for n, v in out["params"].items():
            print(f"  {n} = {v:.6g}")
        print(f"  energy = {out['energy']:.6g} J, force_max = {out['force_max']:.6g} N "
              f"(limit {problem.force_max_limit}), force_min = {out['force_min']:.6g} N")
        if check is not None:
            print(f"  check: {check['sweep_better']} of {check['sweep_feasible']} feasible "
                  f"neighbours better by > {check['tolerance']:g}; re-simulated force_max "
                  f"{check['resim_force_max']:.6g} N -> "
                  f"{'PASSED' if check['passed'] else 'FAILED'}")
        print(f"  history: {os.path.join(args.out, 'history.csv')}")
    return 0
