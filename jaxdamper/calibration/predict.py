"""A fitted damper run over another recording, without refitting (`jaxdamper predict`),
at the fitted adjuster positions or any other (docs/calibration.md §9)."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Optional

import numpy as np

from jaxdamper.calibration.adjusters import (
    adjusted_params,
    adjuster_model_from_fit,
    extrapolation_warnings,
)
from jaxdamper.calibration.fit import FIT_MODELS, model_by_name, simulate_recording
from jaxdamper.models.qs_valve import COMPLIANCE_LAWS, DAHL_LAWS, QS_FRICTION_LAWS, VALVE_LAWS
from jaxdamper.params import PARAM_FIELDS, VALVE_FIELDS, Params, params_from_mapping

__all__ = ["load_fit", "predict", "force_metrics", "fitted_params", "required_params"]

# k_f: read only with friction = "dahl"; p_hys only with valve = "hysteresis"
# mu_p, f_c_reb only with friction = "dahl_p"; m_air only with compliance = "air_m" (§16);
# r_f only with friction = "dahl_r" (§20)
_OPTIONAL = ("d_reb", "l_reb", "f_crit", "k_f", "p_hys", "p_knee", "mu_p", "f_c_reb", "m_air",
             "r_f")
# Terms that are off unless given (docs/models.md §10: default None): a fit.json from before
# they existed, or from a fit that left them off, need not name them.
_OFF_BY_DEFAULT = tuple(f.name for f in dataclasses.fields(Params)
                        if f.name in PARAM_FIELDS and f.default is None)


def required_params(fit: dict) -> list:
    """Names a fit.json's `"params"` must hold (all, SI: fit writes every one) for `predict`
    to run the damper that was fitted rather than fall back to the paper's reference set."""
    names = [n for n in PARAM_FIELDS if n not in _OPTIONAL + _OFF_BY_DEFAULT]
    if fit.get("friction") in DAHL_LAWS:
        names.append("k_f")
    if fit.get("friction") == "dahl_r":
        names.append("r_f")
    if fit.get("friction") == "dahl_p":
        names.append("mu_p")
    if fit.get("compliance") == "air_m":
        names.append("m_air")
    if fit.get("valve") == "hysteresis":
        names.append("p_hys")
    if fit.get("valve") == "progressive":
        names.append("p_knee")
    if fit.get("separate_valves"):
        names += ["reb_" + n for n in VALVE_FIELDS]
    return names


def load_fit(path: str) -> dict:
    """Read a `fit.json`, checking what `predict` needs (model, every parameter, adjusters)."""
    try:
        with open(path, encoding="utf-8") as fh:
            fit = json.load(fh)
    except FileNotFoundError:
        raise ValueError(f"fit file {path!r} not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"fit file {path!r} is not a readable fit.json: {e}") from None
    if not isinstance(fit, dict) or not isinstance(fit.get("params"), dict):
        raise ValueError(f"fit file {path!r} has no \"params\" table: write it with jaxdamper fit")
    if fit.get("friction", "tanh") not in QS_FRICTION_LAWS:
        raise ValueError(f"fit file {path!r}: friction {fit.get('friction')!r} is not one of "
                         + ", ".join(QS_FRICTION_LAWS))
    if fit.get("compliance", "constant") not in COMPLIANCE_LAWS:
        raise ValueError(f"fit file {path!r}: compliance {fit.get('compliance')!r} is not one "
                         "of " + ", ".join(COMPLIANCE_LAWS))
    if fit.get("valve", "static") not in VALVE_LAWS:
        raise ValueError(f"fit file {path!r}: valve {fit.get('valve')!r} is not one of "
                         + ", ".join(VALVE_LAWS))
    if fit.get("model") not in FIT_MODELS:
        raise ValueError(f"fit file {path!r}: model {fit.get('model')!r} is not one of "
                         f"{', '.join(FIT_MODELS)}")
    missing = [n for n in required_params(fit) if n not in fit["params"]]
    if missing:
        more = f" and {len(missing) - 3} more" if len(missing) > 3 else ""
        raise ValueError(f"fit file {path!r}: fit.json lacks {', '.join(missing[:3])}{more} "
                         "(a fit.json from jaxdamper fit has every parameter)")
    for n, v in fit["params"].items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"fit file {path!r}: params {n}={v!r} is not a finite number")
    adjuster_model_from_fit(fit)  # malformed "adjusters" → ValueError
    return fit


def force_metrics(measured, model) -> dict:
    r = np.asarray(model) - np.asarray(measured)
    rms = float(np.sqrt(np.mean(r**2)))
    ss = float(np.sum((measured - np.mean(measured)) ** 2))
    return dict(rms=rms, rms_relative=rms / float(np.ptp(measured)),
                r2=1.0 - float(np.sum(r**2)) / ss if ss > 0 else math.nan,
                n_samples=int(r.size))


def fitted_params(fit: dict, overrides: Optional[dict] = None) -> Params:
    """The fitted damper's `Params` with `overrides` (parameter names and, for a fit of a test
    log, adjuster positions `hsc`, `hsr`, `lsc`, `lsr`, moved by the fitted adjuster laws;
    positions left out stay at the reference). Positions may be traced JAX values."""
    am = adjuster_model_from_fit(fit)
    names = am.adjusters if am is not None else ()
    ov = dict(overrides or {})
    pos = {k: ov.pop(k) for k in list(ov) if k in names}
    from jaxdamper.calibration.adjusters import ADJUSTERS

    stray = [k for k in ov if k in ADJUSTERS]
    if stray:
        raise ValueError(f"adjuster {stray[0]!r}: this fit has no law for it (fitted adjusters: "
                         f"{', '.join(names) or 'none'}; fit a test log with jaxdamper fit "
                         "--recordings LOG.toml)")
    values = dict(fit["params"])
    values.update(ov)
    p = params_from_mapping(values)
    if am is None:
        return p
    return adjusted_params(fit, pos, params=p)


def predict(fit: dict, rec, overrides: Optional[dict] = None):
    """Simulate `rec`'s displacement with the fitted parameters (+ `overrides`, e.g. the
    recording's own `p_gas` or adjuster positions). Returns (metrics dict, model force at every
    sample); the metrics carry `"warnings"` (extrapolated positions, R² <= 0)."""
    from jaxdamper.calibration.fit import _concrete

    am = adjuster_model_from_fit(fit)
    warnings = extrapolation_warnings(am, overrides or {})
    p = _concrete(fitted_params(fit, overrides))
    sep = bool(fit.get("separate_valves", p.rebound is not None))
    model = model_by_name(fit["model"], sep or p.rebound is not None,
                          fit.get("friction", "tanh"), fit.get("compliance", "constant"),
                          fit.get("valve", "static"))
    out, code = simulate_recording(model, p, rec, rtol=float(fit.get("rtol", 1e-6)),
                                   atol=float(fit.get("atol", 1e-8)))
    if code != 0 or not np.all(np.isfinite(out["force"])):
        raise ValueError(f"the solver failed on recording {rec.name!r} (diffrax result {code}) "
                         "with the fitted parameters")
    m = rec.mask
    res = force_metrics(rec.force[m], out["force"][m])
    if not res["r2"] > 0:
        warnings.append(f"R² = {res['r2']:.3g} <= 0: the prediction explains less than the "
                        "mean force")
    res.update(model=fit["model"], recording=rec.name, p_gas=float(p.p_gas))
    if am is not None:
        res["positions"] = {n: float((overrides or {}).get(n, ref))
                            for n, ref in dict(zip(am.names, am.reference)).items()}
    res["warnings"] = warnings
    return res, out["force"]
