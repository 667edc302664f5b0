"""`jaxdamper simulate`: one run of one model (docs/cli.md)."""

from __future__ import annotations

import math

import numpy as np

from jaxdamper._limits import check_memory
from jaxdamper.extensions import HOSTS as _HOSTS
from jaxdamper.groups import DimensionlessParams, dimensionless
from jaxdamper.inputs import parse_input
from jaxdamper.solve import (
    DEFAULT_ATOL,
    DEFAULT_MAX_STEPS,
    DEFAULT_RTOL,
    DEFAULT_SOLVER,
    MODELS,
    SOLVER_NAMES,
    simulate,
    simulate_dimensionless,
    solver_by_name,
)

from ._common import (
    UsageError,
    add_param_options,
    check_output_file,
    params_from_args,
    parse_set_pairs,
    print_json,
)

HOSTS = tuple(h for h in _HOSTS if h != "quarter-car")  # the force-driven hosts
GROUP_SET_NAMES = ("c1", "c2", "c3", "c4", "c5", "T", "nu", "xi", "f", "h")


def add_parser(sub):
    p = sub.add_parser("simulate", help="simulate one damper over an input")
    p.add_argument("--model", default="full", choices=MODELS)
    p.add_argument("--input", default="eq41",
                   help="eq41 | sine:AMPLITUDE_M:OMEGA_RAD_S | csv:PATH (columns t,y; s and m)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--t-end", type=float, metavar="SECONDS")
    g.add_argument("--periods", type=float, metavar="N")
    p.add_argument("--n-save", type=int, default=2001, metavar="N")
    p.add_argument("--rtol", type=float, default=DEFAULT_RTOL)
    p.add_argument("--atol", type=float, default=DEFAULT_ATOL)
    p.add_argument("--max-steps", type=int, default=DEFAULT_MAX_STEPS)
    p.add_argument("--solver", choices=SOLVER_NAMES, default=DEFAULT_SOLVER)
    p.add_argument("--plot", metavar="PATH.png")
    p.add_argument("--out", metavar="PATH.csv")
    p.add_argument("--dimensionless", action="store_true",
                   help="run eq 39/40 on --set c1=… c5=… T=… nu=…")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.add_argument("--host", choices=HOSTS,
                   help="force-driven use (docs/models.md §10): the --model damper (full or "
                        "compressible) in a drop test or a storey on a damper brace; host "
                        "parameters by --set too")
    p.add_argument("--record", default="kanai-tajimi",
                   help="--host storey: csv:PATH (columns t,a; s, m/s^2) | "
                        "kanai-tajimi[:PGA[:SEED[:DURATION]]]")
    add_param_options(p)
    p.set_defaults(func=run)


def _groups_from_args(args) -> DimensionlessParams:
    pairs = parse_set_pairs(args.set)
    bad = [k for k in pairs if k not in GROUP_SET_NAMES]
    if bad:
        raise UsageError(f"--dimensionless: unknown group {bad[0]!r}: allowed are "
                         f"{', '.join(GROUP_SET_NAMES)}")
    base = dimensionless(params_from_args(args, use_set=False))
    values = {n: getattr(base, n) for n in GROUP_SET_NAMES}
    values.update(pairs)
    return DimensionlessParams(**values)


# Memory one saved sample costs: the states and derived columns of the trajectory, their
# host copies and the CSV text (a generous bound; see jaxdamper._limits).
BYTES_PER_SAMPLE = 8 * 48


def check_run_sizes(args) -> None:
    """One-line refusals, before any solve, of sizes and lengths that make no sense."""
    if args.max_steps < 1:
        raise UsageError(f"--max-steps {args.max_steps} is invalid: max_steps must be an "
                         f"integer >= 1")
    for opt, name, v in (("--periods", "periods", args.periods),
                         ("--t-end", "t_end", args.t_end)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise UsageError(f"{opt} {v!r} is invalid: {name} must be a finite number > 0")
    if args.n_save >= 2:
        check_memory(f"--n-save {args.n_save}", args.n_save * BYTES_PER_SAMPLE,
                     "save fewer samples")


def run(args) -> int:
    if args.out:
        check_output_file(args.out, "--out", ".csv")
        check_output_file(args.out + ".meta.json", "--out (its provenance sidecar)", ".json")
    if args.plot:
        check_output_file(args.plot, "--plot", ".png")
    check_run_sizes(args)
    if args.input.startswith("csv:"):
        from jaxdamper.toml_io import refuse_compressed

        refuse_compressed(args.input[4:], "--input")
    if args.host:
        return run_host(args)
    drive = parse_input(args.input)
    solver = solver_by_name(args.solver)
    if args.dimensionless:
        if args.model != "full":
            raise UsageError("--dimensionless runs the full model only (eq 39/40)")
        g = _groups_from_args(args)
        tau_end = None if args.t_end is None else args.t_end / float(g.T)
        traj = simulate_dimensionless(g, drive, tau_end=tau_end, periods=args.periods,
                                      n_save=args.n_save, solver=solver, rtol=args.rtol,
                                      atol=args.atol, max_steps=args.max_steps)
    else:
        params = params_from_args(args)
        traj = simulate(params, drive, model=args.model, t_end=args.t_end, periods=args.periods,
                        n_save=args.n_save, solver=solver, rtol=args.rtol, atol=args.atol,
                        max_steps=args.max_steps)
    if traj.status != 0:
        raise UsageError(f"the solver failed (diffrax result code {traj.status}) after "
                         f"{traj.n_steps} steps: raise --max-steps, loosen --rtol/--atol or try "
                         f"--solver kvaerno5")
    if args.out:
        from jaxdamper._atomic import write_csv_with_sidecar
        from jaxdamper.provenance import provenance

        config = {k: v for k, v in vars(args).items() if k != "func"}
        write_csv_with_sidecar(traj.to_csv, args.out, provenance(config))
    if args.plot:
        from jaxdamper.plots import four_panels

        four_panels(traj, args.plot, title=f"jaxdamper simulate --model {traj.model}")
    force = traj["G"] if args.dimensionless else traj["force"]
    summary = dict(model=traj.model, n_save=len(force), n_steps=traj.n_steps,
                   n_rejected=traj.n_rejected, status=traj.status,
                   force_max=float(np.max(force)), force_min=float(np.min(force)))
    if args.json:
        print_json(summary)
    elif not args.out:
        print(" ".join(f"{k}={v}" for k, v in summary.items()))
    return 0


def run_host(args) -> int:
    """`simulate --host`: the damper driven by a force (docs/models.md §10)."""

    from jaxdamper.hosts import (
        DROP_FIELDS,
        STOREY_FIELDS,
        DropParams,
        StoreyParams,
        drop_test,
        parse_record,
        storey_run,
    )
    from jaxdamper.hosts.engine import HOST_DAMPER_MODELS
    from jaxdamper.params import params_from_mapping

    if args.model not in HOST_DAMPER_MODELS:
        raise UsageError(f"--host {args.host}: --model {args.model} is invalid: allowed are "
                         f"{', '.join(HOST_DAMPER_MODELS)} (a damper with an ODE)")
    if args.dimensionless:
        raise UsageError("--host and --dimensionless exclude each other")
    fields = DROP_FIELDS if args.host == "drop-test" else STOREY_FIELDS
    pairs = parse_set_pairs(args.set)
    host_vals = {k: v for k, v in pairs.items() if k in fields}
    try:
        hp_cls = DropParams if args.host == "drop-test" else StoreyParams
        hp = hp_cls(**host_vals)
        base = params_from_args(args, use_set=False)
        params = params_from_mapping({k: v for k, v in pairs.items() if k not in fields}, base)
        record = parse_record(args.record) if args.host == "storey" else None
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    kw = dict(model=args.model, n_save=args.n_save, rtol=args.rtol, atol=args.atol,
              max_steps=args.max_steps)
    if args.periods is not None:
        raise UsageError(f"--host {args.host}: give --t-end, not --periods")
    if args.host == "drop-test":
        out, met, stats = drop_test(params, hp, t_end=args.t_end or 0.6, **kw)
        from jaxdamper.hosts.drop import DropTest as H
    else:
        out, met, stats = storey_run(params, hp, record=record, t_end=args.t_end, **kw)
        from jaxdamper.hosts.storey import Storey as H
    if stats["result"] != 0:
        raise UsageError(f"the solver failed (diffrax result code {stats['result']}) after "
                         f"{stats['n_steps']} steps: raise --max-steps or loosen --rtol/--atol")
    if args.out:
        from jaxdamper.provenance import provenance
        from jaxdamper.solve import Trajectory

        config = {k: v for k, v in vars(args).items() if k != "func"}
        Trajectory(model=args.host, data=out, columns=H.columns).to_csv(
            args.out, meta=dict(provenance(config), metrics=met))
    summary = dict(host=args.host, model=args.model, n_steps=stats["n_steps"],
                   n_rejected=stats["n_rejected"], status=stats["result"], **met)
    if args.json:
        print_json(summary)
    elif not args.out:
        print(" ".join(f"{k}={v}" for k, v in summary.items()))
    return 0
