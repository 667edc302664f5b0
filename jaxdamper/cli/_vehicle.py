"""`jaxdamper vehicle`: the damper in a quarter-car over a road (docs/cli.md `vehicle`)."""

from __future__ import annotations

import os

from jaxdamper.solve import DEFAULT_ATOL, DEFAULT_RTOL, solver_by_name
from jaxdamper.toml_io import read_toml, reject_unknown

from ._common import (
    UsageError,
    check_output_dir,
    check_output_file,
    parse_set_pairs,
    print_json,
)

CONFIG_KEYS = ("model", "damper_model", "road", "t_end", "t_start", "n_save", "rtol", "atol",
               "solver", "max_steps", "seed", "params")


def add_parser(sub):
    from jaxdamper.vehicle.quarter_car import DAMPER_MODELS

    p = sub.add_parser("vehicle", help="the damper in a quarter-car over a road")
    p.add_argument("--config", metavar="QC.toml",
                   help="TOML: damper_model, road, t_end, t_start, n_save, rtol, atol, solver, "
                        "max_steps, seed and a flat [params] table (vehicle and damper names)")
    p.add_argument("--model", choices=DAMPER_MODELS, default=None,
                   help="damper model inside the vehicle (default full)")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   help="override a vehicle (m_s, m_u, k_s, k_t, c_t, r_m) or damper parameter")
    p.add_argument("--road", metavar="SPEC", default=None,
                   help="iso8608:CLASS:SPEED_M_S[:SEED] | bump:HEIGHT_M:LENGTH_M:SPEED_M_S | "
                        "sine:AMPLITUDE_M:FREQ_HZ | csv:PATH (columns t,h); default iso8608:C:20")
    p.add_argument("--t-end", type=float, metavar="S", default=None)
    p.add_argument("--t-start", type=float, metavar="S", default=None,
                   help="start of the metrics window (default 2 s; 0 for bump and csv roads)")
    p.add_argument("--n-save", type=int, default=None, metavar="N")
    p.add_argument("--seed", type=int, default=None, help="ISO 8608 realisation (default 0)")
    p.add_argument("--rtol", type=float, default=None)
    p.add_argument("--atol", type=float, default=None)
    p.add_argument("--solver", choices=("tsit5", "kvaerno5"), default=None)
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--sensitivity", metavar="NAME,NAME,…", default=None,
                   help="also print d(metric)/d(parameter) for these vehicle/damper names "
                        "(forward mode through the solve, with a finite-difference check)")
    p.add_argument("--metric", default="rms_body_acc_wk",
                   help="metric of --sensitivity (default rms_body_acc_wk)")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    p.add_argument("--out", metavar="run.csv")
    p.add_argument("--plot", metavar="P.png")
    p.set_defaults(func=run)


def _read_config(path):
    cfg = read_toml(path)
    reject_unknown(path, cfg, CONFIG_KEYS, "key")
    params = cfg.get("params", {})
    if not isinstance(params, dict):
        raise UsageError(f"{path}: [params] must be a table of name = value")
    for k, v in params.items():
        if isinstance(v, dict):
            raise UsageError(f"{path}: params.{k} is a table: [params] must be flat")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise UsageError(f"{path}: params.{k}={v!r} is invalid: must be a number")
    if "model" in cfg and "damper_model" in cfg:
        raise UsageError(f"{path}: give model or damper_model, not both")
    kinds = dict(model=str, damper_model=str, road=str, solver=str, t_end=float,
                 t_start=float, rtol=float, atol=float, n_save=int, max_steps=int, seed=int)
    for k, want in kinds.items():  # a wrong type is one line, never a TypeError later
        if k not in cfg:
            continue
        v = cfg[k]
        ok = (isinstance(v, str) if want is str else
              not isinstance(v, bool) and isinstance(v, (int, float) if want is float else int))
        if not ok:
            what = {str: "a string", float: "a number", int: "an integer"}[want]
            hint = ' like "iso8608:C:20"' if k == "road" else ""
            raise UsageError(f"{path}: {k}={v!r} is invalid: must be {what}{hint}")
    return cfg


def run(args) -> int:
    from jaxdamper._atomic import write_csv_with_sidecar
    from jaxdamper.params import params_as_dict
    from jaxdamper.provenance import provenance
    from jaxdamper.vehicle.quarter_car import DAMPER_MODELS, VEHICLE_FIELDS
    from jaxdamper.vehicle.simulate import simulate_vehicle
    from jaxdamper.vehicle.sweep import build

    if args.out:  # checked before any solve, with its sidecar (issue 11/23)
        check_output_file(args.out, "--out", ".csv")
        check_output_file(args.out + ".meta.json", "--out (its provenance sidecar)", ".json")
    if args.plot:
        check_output_file(args.plot, "--plot", ".png")
    cfg = _read_config(args.config) if args.config else {}
    model = args.model or cfg.get("damper_model", cfg.get("model", "full"))
    if model not in DAMPER_MODELS:
        raise UsageError(f"damper model {model!r} is invalid: allowed are "
                         f"{', '.join(DAMPER_MODELS)}")
    values = {k: float(v) for k, v in cfg.get("params", {}).items()}
    values.update(parse_set_pairs(args.set))
    vehicle, params = build(values)   # unknown names / bad values: one-line ValueError

    def pick(flag, key, default):
        v = getattr(args, flag)
        return v if v is not None else cfg.get(key, default)

    road = pick("road", "road", "iso8608:C:20")
    t_end = pick("t_end", "t_end", None)
    t_start = pick("t_start", "t_start", None)
    n_save = pick("n_save", "n_save", 2001)
    seed = pick("seed", "seed", None)
    rtol = pick("rtol", "rtol", DEFAULT_RTOL)
    atol = pick("atol", "atol", DEFAULT_ATOL)
    solver_name = pick("solver", "solver", "tsit5")
    max_steps = pick("max_steps", "max_steps", 400_000)
    for name, v in (("n_save", n_save), ("max_steps", max_steps)):
        if isinstance(v, bool) or not isinstance(v, int) or v < (2 if name == "n_save" else 1):
            raise UsageError(f"{name}={v!r} is invalid: must be an integer >= "
                             f"{2 if name == 'n_save' else 1}")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise UsageError(f"seed={seed!r} is invalid: must be an integer >= 0")
    solver = solver_by_name(solver_name)
    if args.sensitivity:
        from jaxdamper.vehicle.design import SMOOTH_VEHICLE_METRICS
        from jaxdamper.vehicle.metrics import VEHICLE_THERMAL_METRICS
        from jaxdamper.vehicle.sweep import ALL_VEHICLE_NAMES

        allowed = SMOOTH_VEHICLE_METRICS + (VEHICLE_THERMAL_METRICS if params.has_heating
                                            else ())
        if args.metric not in allowed:
            raise UsageError(f"--metric {args.metric!r}: allowed are {', '.join(allowed)}"
                             + ("" if params.has_heating else
                                " (the temperature metrics need C_th)"))
        for n in args.sensitivity.split(","):
            if n.strip() and n.strip() not in ALL_VEHICLE_NAMES:
                raise UsageError(f"--sensitivity: unknown parameter {n.strip()!r}: allowed "
                                 f"names are {', '.join(ALL_VEHICLE_NAMES)}")
    run_ = simulate_vehicle(vehicle, params, road, damper_model=model, t_end=t_end,
                            t_start=t_start, n_save=n_save, solver=solver, rtol=rtol,
                            atol=atol, max_steps=max_steps, seed=seed)
    if run_.status != 0:
        raise UsageError(f"the solver failed (diffrax result code {run_.status}) after "
                         f"{run_.n_steps} steps: raise max_steps, loosen rtol/atol or try "
                         "--solver kvaerno5")
    all_params = params_as_dict(params)
    all_params.update({n: float(getattr(vehicle, n)) for n in VEHICLE_FIELDS})
    config = dict(command="vehicle", damper_model=model, road=road, road_info=run_.road_info,
                  t_end=float(run_["t"][-1]), t_start=float(run_["t"][0]), n_save=n_save,
                  rtol=rtol, atol=atol, solver=solver_name, max_steps=max_steps,
                  params=all_params)
    if args.out:  # provenance as the README's PATH.meta.json sidecar, like simulate
        write_csv_with_sidecar(run_.to_csv, args.out, provenance(config))
    if args.plot:
        from jaxdamper.vehicle.figures import run_panels

        run_panels(run_, args.plot, title=f"jaxdamper vehicle --model {model} --road {road}")
    summary = dict(run_.metrics)
    if args.sensitivity:
        from jaxdamper.vehicle.sensitivity import vehicle_sensitivity

        names = [n.strip() for n in args.sensitivity.split(",") if n.strip()]
        seeded = road
        if seed is not None and road.startswith("iso8608:") and road.count(":") == 2:
            seeded = f"{road}:{seed}"
        sens = vehicle_sensitivity(args.metric, names, values, seeded, damper_model=model,
                                   t_end=config["t_end"], t_start=config["t_start"],
                                   rtol=rtol, atol=atol, max_steps=max_steps)
        summary["sensitivity"] = sens.to_json()
    summary.update(damper_model=model, road=road, road_info=run_.road_info,
                   t_start=config["t_start"], t_end=config["t_end"], n_steps=run_.n_steps,
                   status=run_.status, params=all_params, provenance=provenance(config))
    if args.json:
        print_json(summary)
    elif not args.out:
        print(" ".join(f"{k}={summary[k]:.6g}" if isinstance(summary[k], float) else
                       f"{k}={summary[k]}" for k in run_.metrics))
        if "sensitivity" in summary:
            sj = summary["sensitivity"]
            print(f"d {sj['metric']}/d p: " + ", ".join(
                f"{n}: {g:.4g} (norm. {sj['normalised'][n]:.3g})" if sj["normalised"][n]
                is not None else f"{n}: {g:.4g}" for n, g in sj["gradient"].items()) +
                f"; consistent={sj['consistent']}")
    return 0


# ---- `jaxdamper optimize` on a config whose [design] model is a host's ----------------------
def _design_functions(model):
    """(load, optimize, check, write) of the design with host `model`: the quarter-car's
    (`jaxdamper.vehicle.design`) or a force-driven host's (`jaxdamper.hosts.design`)."""
    if model == "quarter-car":
        from jaxdamper.vehicle.design import (
            check_vehicle_design,
            load_vehicle_design,
            optimize_vehicle_design,
            write_vehicle_design,
        )

        return (load_vehicle_design, optimize_vehicle_design, check_vehicle_design,
                write_vehicle_design)
    from jaxdamper.hosts.design import (
        check_host_design,
        load_host_design,
        optimize_host_design,
        write_host_design,
    )

    return load_host_design, optimize_host_design, check_host_design, write_host_design


def run_optimize(args, cfg) -> int:
    """The host branch of `jaxdamper optimize CONFIG --out DIR [--json]` (`cfg` the parsed
    TOML; `[design] model` the quarter-car, the drop test or the storey): optimise the
    objective under the [design.constraints], check the optimum, write DIR/result.json (with
    provenance) and DIR/history.csv."""
    import json

    from jaxdamper.design.auglag import OptimizerSettings
    from jaxdamper.provenance import provenance

    load_design, optimize, check_design, write_design = _design_functions(
        cfg["design"].get("model"))
    reject_unknown(args.config, cfg, ("design", "optimizer", "check", "params"), "table")
    params = dict(cfg.get("params", {}))
    if getattr(args, "params", None):   # optimize's --params FILE: a flat table
        table = read_toml(args.params)
        bad = [k for k, v in table.items() if isinstance(v, dict)]
        if bad:
            raise UsageError(f"--params {args.params}: {bad[0]!r} is a table; the file must be "
                             "flat")
        params.update(table)
    params.update(parse_set_pairs(getattr(args, "set", []) or []))
    problem = load_design(cfg.get("design", {}), params)
    opt = dict(cfg.get("optimizer", {}))
    starts = int(opt.pop("starts", 2)) if args.starts is None else args.starts
    seed = int(opt.pop("seed", 0))
    if args.max_steps is not None:
        opt["max_steps"] = args.max_steps
    try:
        settings = OptimizerSettings(**opt)
    except TypeError as e:
        raise UsageError(f"{args.config}: [optimizer]: {e}") from None
    # writable, checked now; created only once there is a result
    check_output_dir(args.out, "--out", parent_must_exist=True)
    res = optimize(problem, settings=settings, starts=starts, seed=seed)
    check = None
    chk = dict(cfg.get("check", {}))
    if not getattr(args, "no_check", False) and chk.pop("enabled", True):
        check = check_design(problem, res, **chk)
    out = write_design(args.out, problem, res, check,
                       provenance(dict(config_file=os.path.abspath(args.config), config=cfg,
                                       starts=starts)))
    if args.json:
        print(json.dumps(out, allow_nan=False, default=float))
    else:
        print(f"optimum after {out['iterations']} iterations: " +
              ", ".join(f"{n} = {v:.6g}" for n, v in out["params"].items()) +
              f"; {problem.objective} = {out['objective_value']:.6g}" +
              ("" if check is None else f"; check {'PASSED' if check['passed'] else 'FAILED'}"))
    return 0
