"""`jaxdamper sensitivity`: derivatives of a period metric (local) or Sobol indices (global).

Local:  `jaxdamper sensitivity --metric energy --wrt beta,d,delta,k [--set …] [--json]`
Global: `jaxdamper sensitivity --sobol CONFIG.toml [--json] [--plot PATH.png]`
"""

from __future__ import annotations

from jaxdamper.inputs import parse_input
from jaxdamper.metrics import METRICS
from jaxdamper.solve import (
    DEFAULT_ATOL,
    DEFAULT_MAX_STEPS,
    DEFAULT_RTOL,
    DEFAULT_SOLVER,
    ODE_MODELS,
    SOLVER_NAMES,
)

from ._common import (
    UsageError,
    add_param_options,
    check_output_file,
    params_from_args,
    print_json,
)


def add_parser(sub):
    p = sub.add_parser("sensitivity",
                       help="derivatives of a metric w.r.t. parameters, or Sobol indices")
    p.add_argument("--metric", default=None,
                   help=f"one of {', '.join(METRICS)} (default energy; the counts "
                        "valve_open_fraction, valve_openings, valve_impacts are refused: "
                        "piecewise constant); with --host one of the host's metrics "
                        "(docs/models.md §10; default acceleration_max_g, drift_max)")
    p.add_argument("--wrt", default="beta,d,delta,k", metavar="NAME,NAME,…",
                   help="comma-separated parameter names (docs/models.md §1)")
    p.add_argument("--model", default="full", choices=ODE_MODELS)
    p.add_argument("--input", default="eq41", help="eq41 | sine:AMPLITUDE_M:OMEGA_RAD_S | csv:PATH")
    p.add_argument("--periods", type=float, default=2.0,
                   help="periods simulated from rest; the last is measured (default 2)")
    p.add_argument("--mode", choices=("forward", "reverse"), default="forward",
                   help="forward (jacfwd, default) or reverse (checkpointed adjoint)")
    p.add_argument("--rtol", type=float, default=DEFAULT_RTOL)
    p.add_argument("--atol", type=float, default=DEFAULT_ATOL)
    p.add_argument("--max-steps", type=int, default=DEFAULT_MAX_STEPS)
    p.add_argument("--solver", choices=SOLVER_NAMES, default=DEFAULT_SOLVER)
    p.add_argument("--no-fd-check", action="store_true",
                   help="skip the finite-difference consistency check")
    p.add_argument("--fd-step", type=float, default=1e-3, help="relative step of the check")
    p.add_argument("--host", choices=("drop-test", "storey"),
                   help="the damper in a force-driven host (docs/models.md §10): derivatives "
                        "of a host metric w.r.t. host (--set M=…, v_sink=…, m_st=…) and damper "
                        "parameters, forward mode with the finite-difference check")
    p.add_argument("--record", metavar="SPEC",
                   help="--host storey: its input, csv:PATH (columns t,a; s, m/s^2) | "
                        "kanai-tajimi[:PGA[:SEED[:DURATION]]] | force-sine:F0_N:OMEGA_RAD_S")
    p.add_argument("--t-end", type=float, metavar="S",
                   help="--host: run length (default 0.6 s for the drop test, the record's "
                        "duration for the storey)")
    p.add_argument("--sobol", metavar="CONFIG.toml",
                   help="global sensitivity: Sobol indices over the ranges in the file")
    p.add_argument("--plot", metavar="PATH.png", help="bar chart of the sensitivities")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    add_param_options(p)
    p.set_defaults(func=run)


def _check_plot(path):
    if path:
        check_output_file(path, "--plot", ".png")


def _solver(name):
    from jaxdamper.solve import solver_by_name

    # tsit5: the library's default for sensitivities (diffrax's Tsit5, both modes)
    return None if name == "tsit5" else solver_by_name(name)


def run(args) -> int:
    _check_plot(args.plot)
    if args.max_steps < 1:
        raise UsageError(f"--max-steps {args.max_steps} is invalid: max_steps must be an "
                         f"integer >= 1")
    if args.sobol:
        return _run_sobol(args)
    if args.host:
        return _run_host(args)
    if args.record is not None or args.t_end is not None:
        raise UsageError("--record and --t-end need --host")
    from jaxdamper.derivatives.sensitivity import (
        SolveOptions,
        check_metric,
        check_names,
        sensitivity,
    )

    metric = check_metric(args.metric if args.metric is not None else "energy")
    names = check_names([n.strip() for n in args.wrt.split(",") if n.strip()])
    params = params_from_args(args)
    drive = parse_input(args.input)
    opts = SolveOptions(periods=args.periods, solver=_solver(args.solver), rtol=args.rtol,
                        atol=args.atol, max_steps=args.max_steps)
    _check_options(args)
    res = sensitivity(metric, names, params, drive, model=args.model, mode=args.mode,
                      options=opts, fd_check=not args.no_fd_check, fd_step=args.fd_step)
    if res.metrics["status"] != 0:
        raise UsageError(f"the solver failed (diffrax result code {int(res.metrics['status'])}):"
                         f" raise --max-steps, loosen --rtol/--atol or try --solver kvaerno5")
    if args.plot:
        _bar_chart(args.plot, res)
    if args.json:
        print_json(res.to_json())
    else:
        _print_table(res)
    return 0


def _check_options(args):
    import math

    for name in ("rtol", "atol"):
        v = getattr(args, name)
        if not (math.isfinite(v) and 0 < v < 1):
            raise UsageError(f"--{name} {v!r} is invalid: must be a number in (0, 1)")
    if not (math.isfinite(args.periods) and args.periods >= 1):
        raise UsageError(f"--periods {args.periods!r} is invalid: must be a number >= 1")


def _fmt(v, spec=".6g"):
    return "—" if v is None else format(v, spec)


def _print_table(res):
    print(f"{res.metric} = {res.value:.6g} {res.unit}   ({res.mode} mode, "
          f"{int(res.metrics['valve_openings'])} valve openings in the last period)")
    _print_rows(res)


def _print_rows(res):
    fd = res.fd_gradient is not None
    head = f"{'parameter':>10} {'value':>12} {'dM/dp':>14} {'dlnM/dlnp':>11}"
    if fd:
        head += f" {'FD dM/dp':>14} {'FD error':>9}"
    print(head)
    for n in res.gradient:
        line = (f"{n:>10} {res.values[n]:>12.5g} {res.gradient[n]:>14.6g} "
                f"{_fmt(res.normalised[n], '.4f'):>11}")
        if fd:
            line += f" {_fmt(res.fd_gradient[n]):>14} {_fmt(res.fd_error[n], '.1e'):>9}"
        print(line)
    if res.flags:
        print("WARNING: derivative not reliable here: " + ", ".join(res.flags))
    elif fd:
        print("finite-difference check: consistent")


def _bar_chart(path, res):
    from jaxdamper._mpl import pyplot as _pyplot

    plt = _pyplot()
    names = list(res.gradient)
    vals = [res.normalised[n] if res.normalised[n] is not None else 0.0 for n in names]
    fig, ax = plt.subplots(figsize=(max(4, 1.1 * len(names) + 2), 3.8))
    ax.bar(names, vals, color=["C3" if v < 0 else "C0" for v in vals],
           label="automatic differentiation (red: < 0)")
    if res.fd_gradient is not None:
        fdn = [(res.fd_gradient[n] * res.values[n] / res.value)
               if res.fd_gradient[n] is not None and res.value else float("nan") for n in names]
        ax.plot(names, fdn, "kx", label="finite differences")
    ax.axhline(0, color="k", lw=0.6)
    ax.set(ylabel=f"∂ln {res.metric} / ∂ln p",
           title=f"{res.metric} = {res.value:.4g} {res.unit}" + (" (flags: " + ", ".join(res.flags)
                                                               + ")" if res.flags else ""))
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _run_sobol(args):
    from jaxdamper.derivatives.sobol import plot_indices, sobol_from_config

    res = sobol_from_config(args.sobol, base=params_from_args(args))
    if args.plot:
        plot_indices(res, args.plot)
    if args.json:
        print_json(res)
    else:
        print(f"Sobol indices ({res['n_evaluations']} evaluations, N = {res['n_base']}, "
              f"{res['n_failed']} failed points)")
        for metric, ind in res["indices"].items():
            print(f"{metric}:")
            print(f"{'parameter':>10} {'S1':>8} {'±conf':>7} {'ST':>8} {'±conf':>7}")
            for i, n in enumerate(res["names"]):
                print(f"{n:>10} {ind['S1'][i]:>8.3f} {ind['S1_conf'][i]:>7.3f} "
                      f"{ind['ST'][i]:>8.3f} {ind['ST_conf'][i]:>7.3f}")
    return 0


def _run_host(args) -> int:
    """`sensitivity --host drop-test|storey`: a host metric's derivatives (forward mode)."""
    from jaxdamper.hosts.engine import host_spec
    from jaxdamper.hosts.sensitivity import host_sensitivity

    from ._common import parse_set_pairs

    if args.mode != "forward":
        raise UsageError(f"--host {args.host}: --mode {args.mode} is invalid: the host "
                         "sensitivities are forward mode only")
    if args.solver != "tsit5":
        raise UsageError(f"--host {args.host}: --solver {args.solver} is invalid: tsit5 only")
    if args.host == "drop-test" and args.record is not None:
        raise UsageError("--record is for --host storey: the drop test has no input")
    _check_options(args)
    spec = host_spec(args.host)
    pairs = parse_set_pairs(args.set)
    values = {}
    if args.params:   # a flat table of host and damper names
        from ._common import read_toml

        for k, v in read_toml(args.params).items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise UsageError(f"--params {args.params}: {k}={v!r} is invalid: must be a "
                                 "number (the file must be a flat table)")
            values[k] = float(v)
    values.update(pairs)
    names = [n.strip() for n in args.wrt.split(",") if n.strip()]
    res = host_sensitivity(args.host, args.metric, names, values, args.record,
                           damper_model=args.model, t_end=args.t_end, rtol=args.rtol,
                           atol=args.atol, max_steps=args.max_steps,
                           fd_check=not args.no_fd_check, fd_step=args.fd_step)
    if res.metrics["status"] != 0:
        raise UsageError(f"the solver failed (diffrax result code {int(res.metrics['status'])}):"
                         " raise --max-steps or loosen --rtol/--atol")
    if args.plot:
        _bar_chart(args.plot, res)
    if args.json:
        out = res.to_json()
        out.update(host=args.host, metrics={m: res.metrics[m] for m in spec.metrics})
        out.pop("valve_openings", None)
        print_json(out)
    else:
        print(f"{args.host}: {res.metric} = {res.value:.6g} {res.unit}   (forward mode, "
              f"{int(res.metrics['n_steps'])} steps)")
        _print_rows(res)
    return 0
