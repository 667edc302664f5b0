"""The `jaxdamper optimize` configuration file (`sweeps/design.toml`): tables [design] (model,
input, objective, variables with bounds, constraints: force_max, force_min [N], T_limit [K]),
[optimizer], [check], [params]; read by the one config reader (`jaxdamper.toml_io`), unknown
keys refused the same way as in sweeps."""

from __future__ import annotations

import dataclasses
from typing import Optional

from jaxdamper.batch import SolveOptions
from jaxdamper.design.auglag import OptimizerSettings
from jaxdamper.design.energy import DesignProblem
from jaxdamper.params import Params
from jaxdamper.solve import (
    DEFAULT_ATOL,
    DEFAULT_MAX_STEPS,
    DEFAULT_RTOL,
    DEFAULT_SOLVER,
    solver_by_name,
)

# ---- configuration files ------------------------------------------------------------------

_DESIGN_KEYS = {"model", "input", "periods", "objective", "rtol", "atol", "max_steps",
                "solver", "variables", "constraints", "target", "fit"}
_TARGET_KEYS = {"speeds", "force_compression", "force_rebound", "stroke", "weights", "cycles"}
_TARGET_OPT_KEYS = {"starts", "seed", "max_steps", "tol", "mu", "exhaustive_limit", "top",
                    "chunk"}
_OPT_KEYS = {f.name for f in dataclasses.fields(OptimizerSettings)} | {"starts", "seed"}
_CHECK_KEYS = {"steps", "tolerance", "constraint_tol", "enabled"}


def load_config(path: str, base: Optional[Params] = None) -> dict:
    """Read an optimize TOML file (see `sweeps/design.toml`) into the pieces of a run:
    `problem`, `params`, `drive`, `model`, `options`, `settings`, `starts`, `seed`, `check`."""
    from jaxdamper.inputs import parse_input
    from jaxdamper.params import params_from_mapping
    from jaxdamper.toml_io import read_toml, reject_unknown

    cfg = read_toml(path)
    reject_unknown(path, cfg, ("design", "optimizer", "check", "params"), "table")
    d = cfg.get("design")
    if not isinstance(d, dict):
        raise ValueError(f"{path}: missing [design] table")
    from jaxdamper.toml_io import drop_deprecated

    d = drop_deprecated(d, f"{path}: [design]")
    if d.get("objective") == "target_curve":
        reject_unknown(path, d, sorted(_DESIGN_KEYS - {"input", "periods"}),
                       "key", " in [design] (objective = \"target_curve\")")
        return _load_target(path, cfg, d, base)
    for tbl, keys, name in ((d, _DESIGN_KEYS, "design"), (cfg.get("optimizer", {}), _OPT_KEYS,
                                                          "optimizer"),
                            (cfg.get("check", {}), _CHECK_KEYS, "check")):
        reject_unknown(path, tbl, sorted(keys), "key", f" in [{name}]")
    if "target" in d or "fit" in d:
        bad = "target" if "target" in d else "fit"
        raise ValueError(f"{path}: [design] {bad!r} belongs to objective = \"target_curve\"")
    variables = d.get("variables")
    if not isinstance(variables, dict) or not variables:
        raise ValueError(f"{path}: [design.variables] must list at least one parameter as "
                         f"name = {{low = …, high = …}}")
    names, lower, upper = [], [], []
    for n, spec in variables.items():
        if isinstance(spec, dict) and set(spec) <= {"low", "high"} and len(spec) == 2:
            a, b = spec["low"], spec["high"]
        elif isinstance(spec, list) and len(spec) == 2:
            a, b = spec
        else:
            raise ValueError(f"{path}: variable {n!r} must be {{low = …, high = …}} or "
                             f"[low, high]")
        for v in (a, b):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"{path}: bounds of {n!r} must be numbers, got {v!r}")
        names.append(n)
        lower.append(float(a))
        upper.append(float(b))
    cons = d.get("constraints", {})
    bad = set(cons) - {"force_max", "force_min", "T_limit"}
    if bad:
        raise ValueError(f"{path}: unknown constraint {sorted(bad)[0]!r}: allowed are "
                         f"force_max (limit on the peak force, N), force_min (limit on "
                         f"|most negative force|, N) and T_limit (limit on the peak oil "
                         f"temperature, K, with self-heating)")
    problem = DesignProblem(tuple(names), tuple(lower), tuple(upper),
                            force_max_limit=_opt_float(cons.get("force_max")),
                            force_min_limit=_opt_float(cons.get("force_min")),
                            objective=d.get("objective", "energy"),
                            temperature_limit=_opt_float(cons.get("T_limit"), "K"))
    try:
        solver = solver_by_name(d.get("solver", DEFAULT_SOLVER))
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    options = SolveOptions(periods=float(d.get("periods", 2.0)),
                           solver=solver,
                           rtol=float(d.get("rtol", DEFAULT_RTOL)),
                           atol=float(d.get("atol", DEFAULT_ATOL)),
                           max_steps=int(d.get("max_steps", DEFAULT_MAX_STEPS)))
    o = dict(cfg.get("optimizer", {}))
    starts, seed = int(o.pop("starts", 4)), int(o.pop("seed", 0))
    for k in ("learning_rate", "lr_final", "mu", "mu_growth", "mu_max", "tol", "xtol",
              "constraint_tol"):
        if k in o:
            o[k] = float(o[k])
    settings = OptimizerSettings(**o)
    check = dict(cfg.get("check", {}))
    return dict(problem=problem, params=params_from_mapping(cfg.get("params", {}), base=base),
                drive=parse_input(d.get("input", "eq41")), model=d.get("model", "full"),
                options=options, settings=settings, starts=starts, seed=seed, check=check)


def _opt_float(v, unit: str = "N"):
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"constraint limit {v!r} must be a number ({unit})")
    return float(v)


def _numbers(path, where, v, n=None):
    if not isinstance(v, list) or not v:
        raise ValueError(f"{path}: {where} must be a list of numbers")
    for x in v:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise ValueError(f"{path}: {where} must be a list of numbers, got {x!r}")
    if n is not None and len(v) != n:
        raise ValueError(f"{path}: {where} has {len(v)} values for {n} speeds: give one per speed")
    return tuple(float(x) for x in v)


def _load_target(path: str, cfg: dict, d: dict, base: Optional[Params]) -> dict:
    """An optimize config with `objective = "target_curve"` (see `sweeps/target_curve.toml`):
    `[design.target]`, `[design.variables]` (`integer = true` for adjuster clicks),
    `[design.constraints]` (`force_max`, `force_min`, `valve_openings`), `[optimizer]`
    (`starts`, `seed`, `max_steps`, `tol`, `mu`, `exhaustive_limit`, `top`, `chunk`);
    `[design] fit = "DIR/fit.json"` takes the damper (model, parameters, adjusters) from a fit,
    resolved by the command line (the calibration layer comes after this one)."""
    from jaxdamper.design.target import CurveProblem, TargetCurve, Variable
    from jaxdamper.dyno import DEFAULT_CYCLES, DEFAULT_STROKE
    from jaxdamper.params import params_from_mapping
    from jaxdamper.toml_io import reject_unknown

    t = d.get("target")
    if not isinstance(t, dict):
        raise ValueError(f"{path}: objective = \"target_curve\" needs a [design.target] table "
                         "with speeds, force_compression, force_rebound")
    reject_unknown(path, t, sorted(_TARGET_KEYS), "key", " in [design.target]")
    for k in ("speeds", "force_compression", "force_rebound"):
        if k not in t:
            raise ValueError(f"{path}: [design.target] needs {k!r}")
    speeds = _numbers(path, "[design.target] speeds", t["speeds"])
    n = len(speeds)
    stroke = t.get("stroke", DEFAULT_STROKE)
    if isinstance(stroke, bool) or not isinstance(stroke, (int, float)):
        raise ValueError(f"{path}: [design.target] stroke must be a number (m), got {stroke!r}")
    cycles = t.get("cycles", DEFAULT_CYCLES)
    if isinstance(cycles, bool) or not isinstance(cycles, int):
        raise ValueError(f"{path}: [design.target] cycles must be an integer, got {cycles!r}")
    try:
        target = TargetCurve(
            speeds, _numbers(path, "[design.target] force_compression", t["force_compression"], n),
            _numbers(path, "[design.target] force_rebound", t["force_rebound"], n),
            stroke=float(stroke), cycles=cycles,
            weights=_numbers(path, "[design.target] weights", t["weights"], n)
            if "weights" in t else None)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    variables = d.get("variables")
    if not isinstance(variables, dict) or not variables:
        raise ValueError(f"{path}: [design.variables] must list at least one variable as "
                         f"name = {{low = …, high = …}} (integer = true for adjuster clicks)")
    fit = d.get("fit")
    if fit is not None and not isinstance(fit, str):
        raise ValueError(f"{path}: [design] fit must be the path of a fit.json")
    var = []
    for name, spec in variables.items():
        if isinstance(spec, list) and len(spec) == 2:
            spec = dict(low=spec[0], high=spec[1])
        if not isinstance(spec, dict) or not {"low", "high"} <= set(spec) or not set(spec) <= {
                "low", "high", "integer", "scale"}:
            raise ValueError(f"{path}: variable {name!r} must be {{low = …, high = …}} with "
                             "optional integer = true, scale = \"log\" | \"linear\"")
        for v in (spec["low"], spec["high"]):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"{path}: bounds of {name!r} must be numbers, got {v!r}")
        integer = spec.get("integer", False)
        if not isinstance(integer, bool):
            raise ValueError(f"{path}: variable {name!r}: integer must be true or false")
        scale = spec.get("scale", "linear" if integer or spec["low"] <= 0 else "log")
        try:
            var.append(Variable(name, float(spec["low"]), float(spec["high"]), integer=integer,
                                scale=scale))
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None
    if fit is None:
        from jaxdamper.batch import check_names

        try:
            check_names([v.name for v in var])
        except ValueError as e:
            raise ValueError(f"{path}: [design.variables]: {e}") from None
    cons = d.get("constraints", {})
    bad = set(cons) - {"force_max", "force_min", "valve_openings"}
    if bad:
        raise ValueError(f"{path}: unknown constraint {sorted(bad)[0]!r}: allowed are force_max "
                         "(N, on the peak compression force), force_min (N, on |peak rebound "
                         "force|), valve_openings (per cycle, at every speed)")
    try:
        problem = CurveProblem(target, tuple(var),
                               force_max_limit=_opt_float(cons.get("force_max")),
                               force_min_limit=_opt_float(cons.get("force_min")),
                               max_openings=_opt_float(cons.get("valve_openings")))
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    try:
        solver = solver_by_name(d.get("solver", DEFAULT_SOLVER))
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    options = SolveOptions(solver=solver, rtol=float(d.get("rtol", DEFAULT_RTOL)),
                           atol=float(d.get("atol", DEFAULT_ATOL)),
                           max_steps=int(d.get("max_steps", DEFAULT_MAX_STEPS)))
    o = dict(cfg.get("optimizer", {}))
    reject_unknown(path, o, sorted(_TARGET_OPT_KEYS), "key",
                   " in [optimizer] (objective = \"target_curve\")")
    for k in ("starts", "seed", "max_steps", "exhaustive_limit", "top", "chunk"):
        if k in o and (isinstance(o[k], bool) or not isinstance(o[k], int) or o[k] < (
                0 if k == "seed" else 1)):
            raise ValueError(f"{path}: [optimizer] {k} must be a positive integer, got {o[k]!r}")
    return dict(objective="target_curve", problem=problem, fit=fit,
                params=params_from_mapping(cfg.get("params", {}), base=base),
                model=d.get("model", "full"), options=options,
                starts=int(o.get("starts", 4)), seed=int(o.get("seed", 0)),
                max_iter=int(o.get("max_steps", 40)), tol=float(o.get("tol", 1e-6)),
                mu=float(o.get("mu", 1e3)), exhaustive_limit=int(o.get("exhaustive_limit", 20000)),
                top=int(o.get("top", 5)), chunk=int(o.get("chunk", 256)),
                stroke=float(stroke), cycles=cycles)
