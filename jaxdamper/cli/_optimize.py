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

# Memory of one start of the vmapped multi-start (its trajectory, tangents and optimizer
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
        optimize_design,
    )

    if not os.path.isfile(args.config):
        raise UsageError(f"file {args.config!r} not found")
    raw = read_toml(args.config)
    if isinstance(raw.get("design"), dict) and raw["design"].get("model") in (
            "quarter-car", "drop-test", "storey"):
        # the damper in a vehicle (docs/vehicle.md), a drop test or a storey (docs/models.md §10)
        from ._vehicle import run_optimize

        return run_optimize(args, raw)
    if isinstance(raw.get("design"), dict) and raw["design"].get("objective") == "target_curve":
        return run_target(args)
    cfg = load_config(args.config, base=params_from_args(args))
    settings = cfg["settings"]
    if args.max_steps is not None:
        if args.max_steps < 1:
            raise UsageError(f"--max-steps {args.max_steps}: must be an integer >= 1")
        settings = dataclasses.replace(settings, max_steps=args.max_steps)
    starts = cfg["starts"] if args.starts is None else args.starts
    if starts < 1:
        raise UsageError(f"--starts {starts}: must be an integer >= 1")
    # writable, checked now; created only once there is a result
    check_output_dir(args.out, "--out", parent_must_exist=True)
    check_memory(f"--starts {starts}", starts * BYTES_PER_START, "use fewer starts")
    problem = cfg["problem"]
    for n, lo, hi in zip(problem.names, problem.lower, problem.upper):  # before any solve
        for v in (lo, hi):
            try:
                cfg["params"].replace(**{n: float(v)})
            except ValueError as e:
                raise UsageError(f"{args.config}: variable {n!r} bounds [{lo:g}, {hi:g}]: "
                                 f"{e}") from None
    res = optimize_design(problem, cfg["params"], cfg["drive"], model=cfg["model"],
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


# ---- objective = "target_curve" (docs/dyno.md) ------------------------------------------------

def _target_damper(cfg, config_path):
    """(model object, base Params, param_map or None, fit dict or None) of a target run."""
    from jaxdamper.batch import model_for
    from jaxdamper.params import ALL_NAMES

    problem = cfg["problem"]
    if cfg["fit"] is None:
        name = cfg["model"]
        p = cfg["params"]
        return model_for(name, p, problem.names), p, None, None
    from ._dyno import fitted_damper

    fit_path = cfg["fit"]
    if not os.path.isabs(fit_path):
        fit_path = os.path.join(os.path.dirname(os.path.abspath(config_path)), fit_path)
    model, p, fit = fitted_damper(fit_path, {})
    names = problem.names
    if all(n in ALL_NAMES for n in names):
        return model, p, None, fit
    adj = adjuster_map(fit, names)
    return model, p, adj, fit


def adjuster_map(fit: dict, names):
    """`param_map(base, x)` of a fitted adjustable damper for the variables `names`: adjuster
    positions (hsc, hsr, lsc, lsr: the fit's adjuster model,
    `jaxdamper.calibration.adjusters.adjusted_params`, traceable in the positions) and
    parameters of docs/models.md §1 may be mixed."""
    from jaxdamper.params import ALL_NAMES

    try:
        from jaxdamper.calibration.adjusters import adjusted_params, adjuster_model_from_fit
    except ImportError:  # pragma: no cover - a tree without the adjuster model
        adjusted_params = adjuster_model_from_fit = None
    am = adjuster_model_from_fit(fit) if adjuster_model_from_fit is not None else None
    known = set(am.names) if am is not None else set()
    bad = [n for n in names if n not in ALL_NAMES and n not in known]
    if bad:
        raise UsageError(f"variable {bad[0]!r} is neither a parameter of docs/models.md §1 nor "
                         "an adjuster of the fit's adjuster model"
                         + (f" ({', '.join(sorted(known))})" if known else
                            " (the fit has none: fit a test log, jaxdamper fit --recordings)"))
    coef = [float(fit["adjusters"][n]["coefficient"]) for n in am.names]
    names = tuple(names)

    def pmap(base, x):
        p = base.replace(**{n: x[i] for i, n in enumerate(names) if n not in known})
        pos = {n: x[i] for i, n in enumerate(names) if n in known}
        return adjusted_params(am, pos, params=p, coef=coef)

    return pmap


def _history_rows(res, problem):
    names = list(problem.names)
    header = ["iteration", "start", "cost", "curve_rms_relative"] + names
    rows = []
    nt = 2 * len(problem.target.speeds)
    for rec in res["history"]:
        for s in range(rec["x"].shape[0]):
            c = float(rec["cost"][s])
            fc = rec["aux"]["force_compression"][s]
            fr = rec["aux"]["force_rebound"][s]
            t = problem.target
            e = np.concatenate([fc / np.asarray(t.force_compression) - 1,
                                fr / np.asarray(t.force_rebound) - 1])
            rows.append([rec["iteration"], s, c, float(np.sqrt(np.sum(e**2) / nt)),
                         *[float(v) for v in rec["x"][s]]])
    return header, rows


def run_target(args) -> int:
    import time

    from jaxdamper.design.clicks import grid_size, search_clicks
    from jaxdamper.design.config import load_config
    from jaxdamper.design.target import CurveEvaluator, curve_report, fit_curve

    cfg = load_config(args.config, base=params_from_args(args))
    problem = cfg["problem"]
    starts = cfg["starts"] if args.starts is None else args.starts
    if starts < 1:
        raise UsageError(f"--starts {starts}: must be an integer >= 1")
    max_iter = cfg["max_iter"] if args.max_steps is None else args.max_steps
    if max_iter < 1:
        raise UsageError(f"--max-steps {max_iter}: must be an integer >= 1")
    check_output_dir(args.out, "--out", parent_must_exist=True)
    check_memory(f"--starts {starts}", starts * BYTES_PER_START * len(problem.target.speeds),
                 "use fewer starts")
    model, base, pmap, fit = _target_damper(cfg, args.config)
    t0 = time.perf_counter()
    ev = CurveEvaluator(problem, base, model=model, param_map=pmap, options=cfg["options"])
    integer = any(v.integer for v in problem.variables)
    all_int = all(v.integer for v in problem.variables)
    small = integer and grid_size(problem) <= cfg["exhaustive_limit"]

    def progress(rec):
        if args.quiet:
            return
        b = int(np.nanargmin(rec["cost"]))
        x = ", ".join(f"{n}={v:.4g}" for n, v in zip(problem.names, rec["x"][b]))
        print(f"iter {rec['iteration']:3d}  best start {b}: J {rec['cost'][b]:.3e}  {x}",
              file=sys.stderr, flush=True)

    res = None
    if not (small and all_int):
        res = fit_curve(problem, evaluator=ev, starts=starts, seed=cfg["seed"],
                        max_iter=max_iter, tol=cfg["tol"], mu=cfg["mu"], callback=progress)
    clicks = None
    if integer:
        clicks = search_clicks(problem, ev, top=cfg["top"],
                               exhaustive_limit=cfg["exhaustive_limit"], chunk=cfg["chunk"],
                               starts=starts, seed=cfg["seed"], max_iter=max_iter,
                               continuous=res)
    if clicks is not None:
        best = clicks["top"][0]
        rep = curve_report(problem, best["x"], best["aux"])
        rep["feasible"] = bool(best["feasible"])
        rep["binding_bounds"] = [
            dict(name=v.name, bound="low" if best["x"][j] <= v.low else "high",
                 value=v.low if best["x"][j] <= v.low else v.high)
            for j, v in enumerate(problem.variables)
            if v.integer and best["x"][j] in (v.low, v.high)]
        rep["top_settings"] = [dict(curve_report(problem, t["x"], t["aux"]), cost=t["cost"],
                                    feasible=t["feasible"]) for t in clicks["top"]]
        rep["click_search"] = dict(method=clicks["method"], grid_size=clicks["grid_size"],
                                   evaluated=clicks["evaluated"])
    else:
        b = res["best"]
        rep = curve_report(problem, res["x"][b], {k: v[b] for k, v in
                                                   res["evaluation"]["aux"].items()},
                           u=res["u"][b], grad=res["grad"][b])
        rep["feasible"] = bool(res["feasible"][b])
    if res is not None:
        rep["starts"] = [dict(params={n: float(v) for n, v in zip(problem.names, res["x"][s])},
                              cost=float(res["cost"][s]), feasible=bool(res["feasible"][s]))
                         for s in range(res["x"].shape[0])]
        rep["best_start"] = int(res["best"])
        rep["iterations"] = int(res["iterations"])
        rep["converged"] = bool(res["converged"])
    rep["reachable"] = bool(rep["curve_rms_relative"] <= 1e-2)
    rep["target"] = dict(speeds=list(problem.target.speeds),
                         force_compression=list(problem.target.force_compression),
                         force_rebound=list(problem.target.force_rebound),
                         stroke=problem.target.stroke, cycles=problem.target.cycles,
                         weights=None if problem.target.weights is None
                         else list(problem.target.weights))
    rep["objective"] = "target_curve"
    rep["wall_time_s"] = time.perf_counter() - t0
    rep["n_traces"] = ev.n_traces
    rep["provenance"] = provenance(dict(
        config_file=os.path.abspath(args.config), design=read_toml(args.config),
        set=list(getattr(args, "set", []) or []), starts=starts, max_steps=max_iter))
    out = _jsonable(rep)
    os.makedirs(args.out, exist_ok=True)
    if res is not None:
        header, rows = _history_rows(res, problem)

        def write_csv(fh):
            w = csv.writer(fh)
            w.writerow(header)
            for r in rows:
                w.writerow([f"{v:.10g}" if isinstance(v, float) else int(v) for v in r])

        _atomic_write(os.path.join(args.out, "history.csv"), write_csv)
    _atomic_write(os.path.join(args.out, "result.json"),
                  lambda fh: json.dump(out, fh, indent=1, allow_nan=False))
    if not args.no_plot:
        from jaxdamper.dyno import plot_dyno

        ov = [("target", dict(out["target"]))]
        for i, t in enumerate(out.get("top_settings", [])[1:4]):
            ov.append((", ".join(f"{k}={v}" for k, v in t["params"].items()), t["curve"]))
        loops = None
        try:  # the loops of the answer's last cycles, for the picture
            from jaxdamper.batch import with_values
            from jaxdamper.dyno import dyno_loops

            xb = np.array([float(out["params"][n]) for n in problem.names])
            pb = (pmap(base, xb) if pmap is not None
                  else with_values(base, problem.names, xb))
            t = problem.target
            loops = dyno_loops(pb, model=model, stroke=t.stroke, speeds=t.speeds,
                               cycles=t.cycles, rtol=cfg["options"].rtol,
                               atol=cfg["options"].atol)
        except (ValueError, RuntimeError):  # the picture without loops rather than none
            loops = None
        plot_dyno(os.path.join(args.out, "curve.png"), curve=out["curve"], overlays=ov,
                  loops=loops, label="design",
                  title=f"target curve: RMS {100 * out['curve_rms_relative']:.2f} %  "
                  + ", ".join(f"{k}={v:.4g}" for k, v in out["params"].items()))
    if args.json:
        print_json(out)
    else:
        print(f"target curve: RMS relative error {100 * out['curve_rms_relative']:.3f} % "
              f"(largest {100 * out['max_relative_error']:.2f} %), "
              f"{'feasible' if out['feasible'] else 'INFEASIBLE'}, {out['wall_time_s']:.1f} s")
        for n, v in out["params"].items():
            print(f"  {n} = {v:.6g}" if isinstance(v, float) else f"  {n} = {v}")
        for bb in out.get("binding_bounds", []):
            print(f"  binding: {bb['name']} at its {bb['bound']} bound {bb['value']:g}")
        for t in out.get("top_settings", [])[1:]:
            print(f"  next: {t['params']}  RMS {100 * t['curve_rms_relative']:.3f} %")
        print(f"  result: {os.path.join(args.out, 'result.json')}")
    return 0
