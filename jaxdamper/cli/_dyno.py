"""`jaxdamper dyno`: a virtual damper test rig (docs/dyno.md, contract in docs/cli.md).

    jaxdamper dyno [--model NAME | --fit DIR/fit.json] [--set NAME=VALUE …] [--stroke M]
                   [--speeds V1,V2,…] [--cycles N] [--protocol sine|continuous] [--json]
                   [--out DIR] [--plot P.png] [--overlay RECORDING.csv …]
    jaxdamper dyno RECORDING.csv [MORE.csv …] [--json] [--out DIR] [--plot P.png]
"""

from __future__ import annotations

import json
import math
import os

from jaxdamper.models.registry import ODE_MODELS

from ._common import (
    UsageError,
    add_param_options,
    check_output_dir,
    check_output_file,
    params_from_args,
    parse_set_pairs,
    print_json,
)

DYNO_MODELS = ODE_MODELS  # jaxdamper.models.registry


def add_parser(sub):
    from jaxdamper.dyno import DEFAULT_CYCLES, DEFAULT_SPEEDS, DEFAULT_STROKE

    p = sub.add_parser("dyno", help="virtual dyno: the damper curve (peak force vs speed)")
    p.add_argument("recordings", nargs="*", metavar="RECORDING.csv",
                   help="measured recordings: pick the curve from them instead of simulating")
    p.add_argument("--model", default=None, help=f"one of {', '.join(DYNO_MODELS)} "
                   "(default full)")
    p.add_argument("--fit", metavar="DIR/fit.json", help="a fitted damper (jaxdamper fit)")
    p.add_argument("--stroke", type=float, default=DEFAULT_STROKE,
                   help=f"peak-to-peak stroke [m] (default {DEFAULT_STROKE})")
    p.add_argument("--speeds", default=",".join(f"{v:g}" for v in DEFAULT_SPEEDS),
                   help="peak speeds [m/s], comma-separated (default "
                        f"{','.join(f'{v:g}' for v in DEFAULT_SPEEDS)})")
    p.add_argument("--cycles", type=int, default=DEFAULT_CYCLES,
                   help=f"cycles per speed, the last evaluated (default {DEFAULT_CYCLES})")
    p.add_argument("--protocol", choices=("sine", "continuous"), default="sine",
                   help="sine: one sine test per speed; continuous: one cycle at the top speed "
                        "from rest, the whole F–v trace")
    p.add_argument("--rtol", type=float, default=None, help="relative tolerance (default 1e-6)")
    p.add_argument("--atol", type=float, default=None, help="absolute tolerance (default 1e-8)")
    p.add_argument("--overlay", action="append", default=[], metavar="FILE",
                   help="draw another curve over the model's: a recording (.csv), a dyno "
                        "curve.json or an optimize result.json's target (repeatable)")
    p.add_argument("--config", metavar="FIT.toml",
                   help="[recording] keys to read recordings (columns, sign, skip_cycles)")
    p.add_argument("--json", action="store_true", help="print the curve as one JSON object")
    p.add_argument("--out", metavar="DIR", help="write DIR/curve.csv (and curve.json)")
    p.add_argument("--plot", metavar="P.png", help="peak-force curve, F–x and F–v loops")
    add_param_options(p)
    p.set_defaults(func=run)


def _speeds(text: str) -> tuple:
    try:
        vals = tuple(float(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise UsageError(f"--speeds {text!r}: give peak speeds in m/s separated by commas")
    if not vals:
        raise UsageError(f"--speeds {text!r}: give at least one peak speed (m/s)")
    for v in vals:
        if not (math.isfinite(v) and v > 0):
            raise UsageError(f"--speeds {text!r}: every speed must be a finite number > 0 (m/s)")
    return vals


def _tolerances(args):
    from jaxdamper.solve import DEFAULT_ATOL, DEFAULT_RTOL

    out = []
    for name, v, d in (("--rtol", args.rtol, DEFAULT_RTOL), ("--atol", args.atol, DEFAULT_ATOL)):
        v = d if v is None else v
        if not (math.isfinite(v) and 0 < v < 1):
            raise UsageError(f"{name} {v!r}: must be a number in (0, 1)")
        out.append(v)
    return out


def _recording_curves(paths, config_path):
    from jaxdamper.calibration.config import load_fit_config, recording_config_for
    from jaxdamper.calibration.recording import read_recording
    from jaxdamper.dyno import recording_curve

    cfg = load_fit_config(config_path)
    out = []
    for path in paths:
        rec = read_recording(path, recording_config_for(cfg, path))
        out.append(recording_curve(rec.t, rec.y_smooth, rec.velocity(), rec.force,
                                   name=os.path.basename(path)))
    return out


def _overlays(paths, config_path) -> list:
    """(label, curve JSON) per `--overlay`: a recording (.csv), or a JSON file — a dyno curve
    (`curve.json`) or an optimize `result.json` (its `target`)."""
    out, csvs = [], []
    for path in paths:
        if path.endswith(".json"):
            try:
                with open(path, encoding="utf-8") as fh:
                    obj = json.load(fh)
            except (OSError, ValueError) as e:
                raise UsageError(f"--overlay {path!r} is not a readable JSON file: {e}") from None
            label = os.path.basename(path)
            if isinstance(obj, dict) and isinstance(obj.get("target"), dict):
                obj, label = obj["target"], "target"
            if not (isinstance(obj, dict) and all(k in obj for k in (
                    "speeds", "force_compression", "force_rebound"))):
                raise UsageError(f"--overlay {path!r}: needs speeds, force_compression, "
                                 "force_rebound (a dyno curve.json or an optimize result.json)")
            out.append((label, obj))
        else:
            csvs.append(path)
    if csvs:
        out += [(c.info["recording"][0], c.to_json()) for c in _recording_curves(csvs,
                                                                                config_path)]
    return out


def fitted_damper(fit_path: str, overrides: dict):
    """(model object, Params) of a fitted damper with `overrides` (parameters, or adjuster
    positions where the fit has an adjuster model)."""
    from jaxdamper.calibration.fit import model_by_name
    from jaxdamper.calibration.predict import fitted_params, load_fit

    fit = load_fit(fit_path)
    overrides = dict(overrides)
    positions = {}
    if fit.get("adjusters"):
        try:
            from jaxdamper.calibration.adjusters import adjusted_params, split_positions
        except ImportError:  # pragma: no cover - a tree without the adjuster model
            adjusted_params = None
        if adjusted_params is not None:
            positions, overrides = split_positions(overrides, tuple(fit["adjusters"]))
    p = fitted_params(fit, overrides)
    if positions:
        import sys

        from jaxdamper.calibration.adjusters import (
            adjuster_model_from_fit,
            extrapolation_warnings,
        )

        for line in extrapolation_warnings(adjuster_model_from_fit(fit), positions):
            print(f"jaxdamper: warning: {line}", file=sys.stderr)
        p = adjusted_params(fit, positions, params=p)
    sep = bool(fit.get("separate_valves", p.rebound is not None))
    return model_by_name(fit["model"], sep), p, fit


def run(args) -> int:
    from jaxdamper.dyno import check_test

    for path in list(args.recordings) + list(args.overlay):
        if not os.path.isfile(path):
            raise UsageError(f"{'--overlay ' if path in args.overlay else 'recording '}"
                             f"{path!r} not found")
    if args.plot:
        check_output_file(args.plot, "--plot", ".png")
    if args.out:
        check_output_dir(args.out, "--out")
    if args.recordings:
        if args.model or args.fit or args.set or args.params:
            raise UsageError("a recording gives its own curve: --model, --fit, --set and "
                             "--params apply to a simulated dyno only")
        from jaxdamper.dyno import concat_curves

        curve = concat_curves(_recording_curves(args.recordings, args.config))
        return _emit(args, curve.to_json(), curve, None, None, [])
    speeds = _speeds(args.speeds)
    try:
        stroke, speeds, cycles = check_test(args.stroke, speeds, args.cycles)
    except ValueError as e:
        raise UsageError(f"--{e}") from None
    rtol, atol = _tolerances(args)
    if args.fit and args.model:
        raise UsageError("give --model or --fit, not both (a fit names its own model)")
    if args.fit:
        if args.params:
            raise UsageError("--params does not apply with --fit: use --set for what differs")
        model, p, _ = fitted_damper(args.fit, parse_set_pairs(args.set))
        label = f"fit {args.fit}"
    else:
        name = args.model or "full"
        if name not in DYNO_MODELS:
            raise UsageError(f"--model {name!r}: allowed are {', '.join(DYNO_MODELS)}")
        p = params_from_args(args)
        from jaxdamper.batch import model_for

        model = model_for(name, p)
        label = name
    overlays = _overlays(args.overlay, args.config)
    from jaxdamper.dyno import continuous_profile, dyno, dyno_loops

    kw = dict(model=model, stroke=stroke, rtol=rtol, atol=atol)
    if args.protocol == "continuous":
        prof = continuous_profile(p, speeds=speeds, **kw)
        trace = prof.pop("trace")
        if prof["status"] != 0:
            raise RuntimeError(f"the solver failed (diffrax result {prof['status']})")
        return _emit(args, prof, None, None, trace, overlays, label)
    curve = dyno(p, speeds=speeds, cycles=cycles, **kw)
    bad = [v for v, s in zip(curve.speeds, curve.extra["status"]) if s != 0]
    if bad:
        raise RuntimeError(f"the solver failed at speed(s) {', '.join(f'{v:g}' for v in bad)} "
                           "m/s: raise max_steps or change the parameters")
    loops = dyno_loops(p, speeds=speeds, cycles=cycles, **kw) if args.plot else None
    return _emit(args, curve.to_json(), curve, loops, None, overlays, label)


def _emit(args, obj, curve, loops, trace, overlays, label="recording") -> int:
    from jaxdamper.provenance import provenance

    if args.out:
        from jaxdamper._atomic import atomic_path

        os.makedirs(args.out, exist_ok=True)
        if curve is not None:
            curve.to_csv(os.path.join(args.out, "curve.csv"))
        meta = dict(obj, provenance=provenance(dict(command="dyno", args=vars(args) | {
            "func": None})))
        with atomic_path(os.path.join(args.out, "curve.json")) as tmp:
            with open(tmp, "w") as fh:
                json.dump(meta, fh, indent=1, default=str)
    if args.plot:
        from jaxdamper.dyno import plot_dyno

        is_model = label != "recording"
        plot_dyno(args.plot, curve=obj if obj.get("protocol") != "continuous" else None,
                  loops=loops, overlays=overlays, trace=trace,
                  label="model" if is_model else "measured",
                  title=f"jaxdamper dyno: {label}, stroke {obj['stroke'] * 1e3:.1f} mm"
                  + ("" if is_model else " (measured)"))
    if args.json:
        print_json(obj)
    else:
        print(f"{'speed':>8} {'F_comp':>11} {'F_reb':>11} {'energy':>10}   "
              f"(stroke {obj['stroke'] * 1e3:.4g} mm, {obj.get('protocol')})")
        for i, v in enumerate(obj["speeds"]):
            e = obj["energy"][i] if len(obj["energy"]) > i else float("nan")
            print(f"{v:8.4g} {obj['force_compression'][i]:11.6g} "
                  f"{obj['force_rebound'][i]:11.6g} {e:10.5g}")
    return 0
