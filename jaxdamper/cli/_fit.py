"""`jaxdamper fit RECORDING.csv […] --out DIR` or `jaxdamper fit --recordings LOG.toml --out
DIR`: calibrate a damper model to dyno recordings or to a whole test log with its adjusters
(docs/cli.md `fit`; docs/calibration.md)."""

from __future__ import annotations

import json
import os
import sys

from ._common import UsageError, check_output_dir, parse_set_pairs, print_json


def add_parser(sub):
    p = sub.add_parser("fit", help="fit a damper model to test-rig (dyno) recordings")
    p.add_argument("recordings", nargs="*", metavar="RECORDING.csv")
    p.add_argument("--recordings", dest="log", metavar="LOG.toml",
                   help="a test log: fit one damper to every [[recording]] of it, with its "
                        "adjuster positions (docs/calibration.md §9)")
    p.add_argument("--config", metavar="FIT.toml", help="fit configuration (docs/calibration.md)")
    p.add_argument("--model", default=None,
                   help="quasi-static-valve (default), full, compressible or valve-flow")
    p.add_argument("--free", metavar="a,b,…", help="free parameters (default: per model)")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   help="start value of a free / value of a fixed parameter (repeatable)")
    p.add_argument("--starts", type=int, default=None, help="start points screened (default 4)")
    p.add_argument("--sample-every", type=int, default=None, metavar="K",
                   help="fit every K-th sample (the RMS is reported over all of them)")
    p.add_argument("--max-cycles", type=float, default=None, metavar="N",
                   help="fit at most the first N cycles of each recording (RMS over all)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder for fit.json")
    p.add_argument("--json", action="store_true", help="print fit.json on stdout")
    p.add_argument("--plot", action="store_true",
                   help="write fit_<recording>.png into DIR (and, for a test log, the one-page "
                        "report fit_report.png)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)


def _say(msg: str) -> None:
    print(f"jaxdamper fit: {msg}", file=sys.stderr, flush=True)


def run(args) -> int:
    from jaxdamper._atomic import atomic_path
    from jaxdamper.calibration.adjusters import adjuster_model_for_log
    from jaxdamper.calibration.config import (
        LOG_ROD,
        load_fit_config,
        load_test_log,
        recording_config_for,
        start_params,
    )
    from jaxdamper.calibration.fit import (
        DEFAULT_BOUNDS,
        FIT_MODELS,
        check_fit_options,
        check_free,
        fit_model,
    )
    from jaxdamper.calibration.recording import read_recording
    from jaxdamper.provenance import provenance

    if bool(args.recordings) == bool(args.log):
        raise UsageError("give recordings (RECORDING.csv …) or a test log (--recordings "
                         "LOG.toml), not both" if args.recordings else
                         "no recordings: give RECORDING.csv … or --recordings LOG.toml")
    check_output_dir(args.out, "--out")
    out_dir = os.path.abspath(args.out)
    cfg = load_fit_config(args.config)
    model = args.model or cfg.model
    if model not in FIT_MODELS:
        raise UsageError(f"--model {model!r}: allowed are {', '.join(FIT_MODELS)}")
    if cfg.friction not in (None, "tanh") and model != "quasi-static-valve":
        raise UsageError(f"friction = {cfg.friction!r} is available for the quasi-static-valve "
                         f"model only, not {model}")
    if cfg.valve != "static" and model != "quasi-static-valve":
        raise UsageError(f"valve = {cfg.valve!r} is available for the quasi-static-valve model "
                         f"only, not {model}")
    if cfg.compliance not in (None, "constant") and model != "quasi-static-valve":
        raise UsageError(f"compliance = {cfg.compliance!r} is available for the "
                         f"quasi-static-valve model only, not {model}")
    # a test log fits seal friction with presliding by default (docs/calibration.md §10; since
    # round 7 Dahl's plain law with the rod held, the gas volume and l_reb free, §18-§19: the
    # pressure-loaded seal of §16, "dahl_p", traded with a free rod and does not extrapolate,
    # §17)
    log_default = bool(args.log) and model == "quasi-static-valve"
    friction = cfg.friction or ("dahl" if log_default else "tanh")
    # ... and an oil column with entrained air (β ∝ 1/p², docs/calibration.md §13)
    compliance = cfg.compliance or ("air" if args.log and model == "quasi-static-valve"
                                    else "constant")
    free = tuple(s.strip() for s in args.free.split(",") if s.strip()) if args.free else (
        cfg.free or default_free(model, friction, log=log_default))
    # the log default holds the rod's section (geometry, §17) when the config names neither
    # free nor measured parameters: at [params] A_rod / --set A_rod, else LOG_ROD
    log_rod = (log_default and not args.free and cfg.free is None and not cfg.measured)
    measured = ("A_rod",) if log_rod else cfg.measured
    both = [n for n in free if n in measured]
    if both and args.free:
        raise UsageError(f"--free {both[0]}: the config gives {both[0]} as measured; leave it "
                         "out of --free")
    free = tuple(n for n in free if n not in measured)  # measured: never fitted (§14)
    starts = args.starts if args.starts is not None else cfg.starts
    every = args.sample_every if args.sample_every is not None else cfg.sample_every
    max_cycles = args.max_cycles if args.max_cycles is not None else cfg.max_cycles
    try:
        check_fit_options(starts, every, max_cycles)
    except ValueError as e:
        opt = {"starts": "--starts", "sample_every": "--sample-every",
               "max_cycles": "--max-cycles"}
        msg = str(e)
        for k, v in opt.items():
            if msg.startswith(k + "="):
                msg = v + " " + msg[len(k) + 1:]
        raise UsageError(msg) from None
    set_pairs = parse_set_pairs(args.set)
    base = start_params(cfg, set_pairs)
    if log_rod and "A_rod" not in cfg.params and "A_rod" not in set_pairs:
        base = base.replace(A_rod=LOG_ROD)
    sep = cfg.separate_valves
    entries = None
    if args.log:
        entries = load_test_log(args.log, tuple(cfg.adjusters))
        paths = [e.file for e in entries]
    else:
        paths = list(args.recordings)
    given = {os.path.basename(p) for p in paths} | set(paths) | {os.path.abspath(p)
                                                                 for p in paths}
    for name in cfg.recordings:
        if name not in given:
            raise UsageError(f"{args.config}: [recordings.{name!r}] names a recording that is "
                             f"not given (given: {', '.join(os.path.basename(p) for p in paths)})")
    adjusters, positions = None, None
    if entries is not None:
        try:
            adjusters, positions, notes = adjuster_model_for_log(entries, cfg.adjusters)
        except ValueError as e:
            raise UsageError(str(e)) from None
        _check_adjuster_starts(args.config, cfg, adjusters)
        for n in notes:
            _say(n)
        if sep is None and adjusters is not None:
            sep = any(t.startswith("reb_") for t in adjusters.targets) or None
    if entries is None:
        _check_adjuster_starts(args.config, cfg, None)
    if sep is None:
        sep = any(n.startswith("reb_") for n in free)
    check_free(free, base.with_rebound_valve() if sep else base,
               dict(DEFAULT_BOUNDS, **cfg.bounds), model, friction, cfg.valve)
    recs = []
    for i, path in enumerate(paths):
        if not args.quiet and entries is not None:
            _say(f"reading {os.path.basename(path)} ({i + 1}/{len(paths)})")
        rc = recording_config_for(cfg, path, "p_gas" not in set_pairs and (
            entries is None or entries[i].p_gas is None))
        if entries is not None and entries[i].p_gas is not None and "p_gas" not in set_pairs:
            rc["set"] = dict(rc.get("set", {}), p_gas=entries[i].p_gas)
        recs.append(read_recording(path, rc))
    for rec in recs:  # per-recording settings checked before any solve
        if rec.overrides:
            base.replace(**rec.overrides)
    common = dict(model=model, free=free, bounds=cfg.bounds, seed=cfg.seed,
                  max_iter=cfg.max_iter, separate_valves=sep, rtol=cfg.rtol, atol=cfg.atol,
                  progress=not args.quiet, adjusters=adjusters, positions=positions,
                  sample_every=every, friction=friction,
                  weighting=cfg.weighting or ("recordings" if entries else "samples"),
                  ftol=cfg.ftol or (1e-6 if entries else 1e-9),
                  compliance=compliance, valve=cfg.valve,
                  zeros=(cfg.load_cell_zero or "none") == "fitted")
    stage = cfg.stage_cycles if cfg.stage_cycles is not None else (3.0 if entries else 0.0)
    stage_1 = None
    if stage > 0 and (max_cycles is None or max_cycles > stage) and any(
            rec.t[-1] - rec.t[0] > stage * rec.period for rec in recs):
        # two stages (docs/calibration.md §18): the first `stage` cycles of every recording
        # from the default starts, then every sample from that optimum (one start)
        if not args.quiet:
            _say(f"stage 1 of 2: the first {stage:g} cycles of each recording")
        # stage 1 iterates the best start only unless the config says `refine`: on the shared
        # log the second best (weighted 7.7 against 1.0) took > 5 min to crawl downhill
        first = fit_model(recs, base=base, starts=starts, refine=cfg.refine or 1,
                          max_cycles=stage,
                          coef_start=cfg.adjuster_starts, **common)
        base, coef = stage_start(first, base, free, recs[0])
        stage_1 = dict(max_cycles=stage, rms=first.rms, converged=first.converged,
                       seconds=first.seconds, n_fitted=first.n_fitted,
                       values={n: float(v) for n, v in zip(first.free, first.values)})
        if not args.quiet:
            _say(f"stage 2 of 2: every sample, from stage 1's optimum (rms {first.rms:.4g} N "
                 "over all samples)")
        res = fit_model(recs, base=base, starts=1, refine=1, max_cycles=max_cycles,
                        coef_start=coef, **common)
    else:
        res = fit_model(recs, base=base, starts=starts, refine=cfg.refine or 2,
                        max_cycles=max_cycles, coef_start=cfg.adjuster_starts, **common)
    if args.quiet:  # warnings are not progress: always on stderr
        for w in res.warnings:
            _say("warning: " + w)
    config = dict(cfg.as_dict(), model=model, free=list(free), set=set_pairs,
                  measured=list(measured), friction=friction, compliance=compliance,
                  stage_cycles=stage,
                  recordings=[os.path.abspath(p) for p in paths],
                  log=os.path.abspath(args.log) if args.log else None)
    doc = res.as_json(provenance(config))
    if stage_1 is not None:
        doc["stage_1"] = stage_1
    os.makedirs(out_dir, exist_ok=True)
    with atomic_path(os.path.join(out_dir, "fit.json")) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(doc, fh, indent=1, allow_nan=False)
    if args.plot:
        _plots(res, recs, positions, model, out_dir, log=entries is not None,
               quiet=args.quiet)
    if args.json:
        print_json(doc)
    else:
        print(f"rms={res.rms:.4g} N rms_relative={res.rms_relative:.4g} r2={res.r2:.5f} "
              f"baseline_rms={res.baseline_rms:.4g} N converged={res.converged} "
              f"out={os.path.join(out_dir, 'fit.json')}")
    return 0


def _plots(res, recs, positions, model, out_dir, log: bool, quiet: bool):
    from jaxdamper.calibration.baseline import fit_baseline
    from jaxdamper.calibration.fit import model_by_name, simulate_recording
    from jaxdamper.calibration.plots import fit_figure

    mdl = model_by_name(model, res.separate_valves, res.friction, res.compliance, res.valve)
    forces = []
    for i, rec in enumerate(recs):
        p = res.params_for_recording(i, rec, positions[i] if positions else None)
        o, _ = simulate_recording(mdl, p, rec, res.rtol, res.atol)
        o["force"] = o["force"] + res.per_recording[i].get("zero", 0.0)  # its load-cell zero
        forces.append(o["force"])
        stem = os.path.splitext(rec.name)[0]
        fit_figure(rec, o["force"], os.path.join(out_dir, f"fit_{stem}.png"),
                   title=f"jaxdamper fit --model {model}: {rec.name}",
                   baseline_force=fit_baseline(rec).predict(rec))
    if log:
        from jaxdamper.calibration.report import report_figure

        path = os.path.join(out_dir, "fit_report.png")
        report_figure(recs, forces, path, res)
        if not quiet:
            _say(f"report: {path}")


def _check_adjuster_starts(config, cfg, adjusters) -> None:
    """The config's `[adjuster_starts]` against the fit's adjuster model: exit 2, one line,
    before any recording is read (docs/calibration.md §18)."""
    from jaxdamper.calibration.fit import check_coef_start

    try:
        check_coef_start(cfg.adjuster_starts, adjusters)
    except ValueError as e:
        raise UsageError(f"{config}: [adjuster_starts] {e}") from None


def stage_start(first, base, free, rec0):
    """The start of a second stage: `base` with the first stage's free values (the damper at
    the adjusters' reference positions, without the first recording's own settings such as
    its p_gas) and its adjuster coefficients by name (`fit_model(coef_start=…)`)."""
    from jaxdamper.calibration.fit import _value

    p = first.params
    own = {k: _value(base.with_rebound_valve() if first.separate_valves else base, k)
           for k in rec0.overrides}
    nf = len(free)  # first.free: the free parameters, then the adjuster coefficients
    coef = {n: float(v) for n, v in zip(first.free[nf:], first.values[nf:])}
    return (p.replace(**own) if own else p), coef


def default_free(model: str, friction: str, log: bool = False) -> tuple:
    """The parameters `fit` frees when neither `--free` nor the config's `free` names them:
    the model's DEFAULT_FREE and the friction law's own (Dahl's k_f; the pressure-loaded
    seal's mu_p, f_c_reb, §16; the relaxing lip's r_f, §20); for a test log (`log`) also the
    reservoir's gas volume V_gas (its three gas pressures fix the gas spring's slope, §17;
    the log default holds A_rod, §18) and the rebound orifice's laminar length l_reb (§15:
    its laminar share; with it the joint fit meets every run's target and 5 of 6 runs hold
    out within 5 %, §19). One recording has one gas pressure: there V_gas stays at its
    start."""
    from jaxdamper.calibration.fit import DEFAULT_FREE

    return DEFAULT_FREE[model] + {"dahl": ("k_f",), "dahl_p": ("k_f", "mu_p", "f_c_reb"),
                                 "dahl_r": ("k_f", "r_f")}.get(
        friction, ()) + (("V_gas", "l_reb") if log else ())
