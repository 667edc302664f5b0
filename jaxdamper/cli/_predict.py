"""`jaxdamper predict RECORDING.csv --fit DIR/fit.json`: a fitted damper over another
recording, no refitting (docs/cli.md `predict`)."""

from __future__ import annotations

import os
import sys

from ._common import check_output_file, parse_set_pairs, print_json


def add_parser(sub):
    p = sub.add_parser("predict", help="run a fitted damper over another recording")
    p.add_argument("recording", metavar="RECORDING.csv")
    p.add_argument("--fit", required=True, metavar="FIT.json", help="output of jaxdamper fit")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   help="what differs from the fitted run, e.g. p_gas, or adjuster positions "
                        "hsc, hsr, lsc, lsr of a fitted test log (repeatable)")
    p.add_argument("--config", metavar="FIT.toml",
                   help="[recording] keys to read the recording (columns, sign, skip_cycles)")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.add_argument("--plot", metavar="P.png", help="measured against predicted force")
    p.set_defaults(func=run)


def run(args) -> int:
    from jaxdamper.calibration.adjusters import adjuster_model_from_fit, positions_from_name
    from jaxdamper.calibration.config import load_fit_config, recording_config_for
    from jaxdamper.calibration.predict import load_fit, predict
    from jaxdamper.calibration.recording import read_recording

    if args.plot:  # suffix, folder and a probe write: refused before the solve (issue 23)
        check_output_file(args.plot, "--plot", ".png")
    fit = load_fit(args.fit)
    cfg = load_fit_config(args.config)
    rec = read_recording(args.recording, recording_config_for(cfg, args.recording))
    overrides = dict(rec.overrides)
    set_pairs = parse_set_pairs(args.set)
    am = adjuster_model_from_fit(fit)
    if am is not None:  # positions from the dyno file name where --set leaves them out
        named = {k: v for k, v in positions_from_name(args.recording).items()
                 if k in am.adjusters and k not in set_pairs}
        if named:
            print("jaxdamper predict: adjuster positions from the file name: " + ", ".join(
                f"{k}={v:g}" for k, v in named.items()), file=sys.stderr)
            overrides.update(named)
    overrides.update(set_pairs)
    res, force = predict(fit, rec, overrides)
    for w in res["warnings"]:
        print(f"jaxdamper predict: warning: {w}", file=sys.stderr)
    if args.plot:
        from jaxdamper.calibration.plots import fit_figure

        fit_figure(rec, force, args.plot, title=f"jaxdamper predict: {rec.name} with "
                   f"{os.path.basename(args.fit)}, p_gas = {res['p_gas'] / 1e3:.0f} kPa")
    if args.json:
        print_json(res)
    else:
        print(" ".join(f"{k}={v:.5g}" if isinstance(v, float) else f"{k}={v}"
                       for k, v in res.items() if k not in ("warnings", "positions")))
    return 0
