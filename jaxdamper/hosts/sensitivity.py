"""Sensitivities of the force-driven hosts' metrics (the drop test, the storey; docs/models.md
§10) to host and damper parameters, local and global.

- `host_sensitivity`: ∂metric/∂p by forward mode through the solve (`diffrax.ForwardMode`, the
  valve seats included), normalised ∂lnM/∂lnp, and the project's finite-difference check
  (central differences at p·(1 ± h); `fd_error` = |AD − FD|·p normalised by the largest
  |p·∂M/∂p|, flagged above `fd_tol`). Returns the `Sensitivity` record of
  `jaxdamper.derivatives.sensitivity`; `jaxdamper.sensitivity(..., model="drop-test")` reaches
  it through `host_sensitivity_as_damper` (registered by `jaxdamper.extensions`).
- `host_sobol`: first-order and total Sobol indices (the project's estimator,
  `jaxdamper.derivatives.sobol.sobol_indices`) over parameter ranges, each design point one
  host run in the vmapped batches of `engine.host_batch`; `host_sobol_from_config` reads a
  `[sobol]` table with `model = "drop-test"` or `"storey"` (`jaxdamper sensitivity --sobol`).

Every point of both is one run of the shared kernel (`engine.host_kernel`): the parameters
are traced, so the check's 2·n neighbours and the Sobol design compile once.
"""

from __future__ import annotations

import dataclasses
from typing import Mapping, Optional, Sequence

import numpy as np

from jaxdamper.hosts.engine import (
    check_damper_model,
    check_drive,
    check_host_metrics,
    host_base_values,
    host_batch,
    host_names,
    host_spec,
)

__all__ = ["host_sensitivity", "host_sensitivity_as_damper", "host_sobol",
           "host_sobol_from_config", "HOST_SOBOL_KEYS", "DEFAULT_METRIC"]

DEFAULT_METRIC = {"drop-test": "acceleration_max_g", "storey": "drift_max"}


def _as_values(values) -> dict:
    """A flat {name: value} from None, a mapping, a damper `Params` or host parameters (or a
    tuple of those)."""
    from jaxdamper.params import Params, params_as_dict

    if values is None:
        return {}
    if isinstance(values, Mapping):
        return dict(values)
    out = {}
    for part in values if isinstance(values, tuple) else (values,):
        if isinstance(part, Params):
            out.update(params_as_dict(part))
        elif any(isinstance(part, s.params_cls) for s in _specs()):
            out.update({f.name: float(getattr(part, f.name))
                        for f in dataclasses.fields(part)})
        else:
            raise ValueError(f"values of type {type(part).__name__} are not understood: give "
                             "a mapping, Params, DropParams, StoreyParams or a tuple of them")
    return out


def _specs():
    from jaxdamper.hosts.engine import HOST_SPECS

    return HOST_SPECS.values()


def host_sensitivity(host: str, metric: Optional[str] = None, wrt: Sequence[str] = ("d", "k"),
                     values=None, input: Optional[str] = None, *, damper_model: str = "full",
                     t_end: Optional[float] = None, rtol: float = 1e-7, atol: float = 1e-9,
                     max_steps: int = 200_000, fd_check: bool = True, fd_step: float = 1e-3,
                     fd_tol: float = 2e-2):
    """∂metric/∂p of host `host` for the parameters `wrt` (host or damper names) at the point
    `values` (default: the host's defaults and the reference damper), the storey under
    `input` (`engine.parse_drive`). **Returns:** a `Sensitivity`."""
    from jaxdamper.derivatives.sensitivity import batch_sensitivity

    spec = host_spec(host)
    metric = DEFAULT_METRIC[host] if metric is None else metric
    names = tuple(wrt)
    if not names or len(set(names)) != len(names):
        raise ValueError("wrt must name each parameter once, at least one")
    allowed = host_names(host)
    for n in names:
        if n not in allowed or n.startswith("reb_"):
            raise ValueError(f"unknown parameter {n!r} for the {host}: allowed names are "
                             + ", ".join(a for a in allowed if not a.startswith("reb_")))
    if not (np.isfinite(fd_step) and 0 < fd_step < 0.5):
        raise ValueError(f"fd_step={fd_step!r} is invalid: must be a number in (0, 0.5)")
    check_damper_model(host, damper_model)
    t_end = check_drive(host, input, t_end)
    base = _as_values(values)
    check_host_metrics(host, (metric,), "C_th" in base or "C_th" in names)
    bv = host_base_values(host, base, names)   # validates names, fills defaults
    x = np.array([bv[n] for n in names])
    kw = dict(input=input, damper_model=damper_model, t_end=t_end, rtol=rtol, atol=atol,
              max_steps=max_steps)
    rest = {k: v for k, v in base.items() if k not in names}

    def run(vals, sens, check):
        if check:
            return host_batch(host, vals, rest, metrics=(metric,), chunk=2 * len(names), **kw)
        return host_batch(host, vals, rest, sensitivities=sens, chunk=1, **kw,
                          metrics=tuple(dict.fromkeys(spec.metrics + (metric,))))

    return batch_sensitivity(metric, spec.metric_units[metric], names, x, run,
                             fd_check=fd_check, fd_step=fd_step, fd_tol=fd_tol)


def host_sensitivity_as_damper(host, metric, wrt, params=None, drive=None, *, mode="forward",
                               options=None, fd_check=True, fd_step=1e-3, fd_tol=2e-2):
    """`jaxdamper.sensitivity(..., model=host)`: `params` the point (a mapping, `Params`,
    host parameters or a tuple), `drive` the storey's input spec string (None for the drop
    test), `options` a `SolveOptions` (its rtol, atol, max_steps are used). Forward mode
    only."""
    if mode != "forward":
        raise ValueError(f"mode={mode!r}: the {host} sensitivities are forward mode only")
    if drive is not None and not isinstance(drive, str):
        raise ValueError(f"model={host!r}: give the input as a spec string (e.g. "
                         "'kanai-tajimi:3.0:0:10'), not a damper input")
    kw = {}
    if options is not None:
        kw = dict(rtol=options.rtol, atol=options.atol, max_steps=options.max_steps)
    return host_sensitivity(host, metric, wrt, params, drive, fd_check=fd_check,
                            fd_step=fd_step, fd_tol=fd_tol, **kw)


# ---- Sobol indices ------------------------------------------------------------------------
HOST_SOBOL_KEYS = ("model", "damper_model", "input", "t_end", "metrics", "n_base", "seed",
                   "rtol", "atol", "max_steps", "solver", "chunk", "ranges")


def host_sobol(host: str, ranges: Mapping, metrics: Optional[Sequence[str]] = None,
               values=None, input: Optional[str] = None, *, damper_model: str = "full",
               t_end: Optional[float] = None, rtol: float = 1e-6, atol: float = 1e-8,
               max_steps: int = 200_000, solver: str = "tsit5", n_base: int = 64,
               seed: int = 0, chunk: int = 64):
    """First-order and total Sobol indices of host metrics over parameter `ranges`
    (`parse_ranges` spellings; host and damper names) at the base point `values`.

    **Returns:** `sobol_indices`' result with `model` (the host), `damper_model`, `road` (the
    storey's input spec, "" for the drop test), `metrics`, `ranges`, `n_failed` (0: a point
    that does not solve raises a `ValueError`).
    """
    from jaxdamper.derivatives.sobol import batch_model, parse_ranges, sobol_indices
    from jaxdamper.hosts.engine import build_host

    spec = host_spec(host)
    names, lo, hi, logs = parse_ranges(ranges)
    allowed = host_names(host)
    for n in names:
        if n not in allowed:
            raise ValueError(f"unknown parameter {n!r} in the ranges: allowed names are "
                             f"{', '.join(allowed)}")
    metrics = tuple(spec.metrics[:2] if metrics is None else metrics)
    if not metrics:
        raise ValueError(f"metrics is empty: give at least one of {', '.join(spec.metrics)}")
    check_damper_model(host, damper_model)
    t_end = check_drive(host, input, t_end)
    base = {k: v for k, v in _as_values(values).items() if k not in names}
    check_host_metrics(host, metrics, "C_th" in base or "C_th" in names)
    for corner in (lo, hi):   # every range end must make a valid host and damper
        try:
            build_host(host, {**base, **dict(zip(names, map(float, corner)))})
        except ValueError as e:
            raise ValueError(f"ranges: {e}") from None

    def run(values):
        return host_batch(host, values, base, input=input, damper_model=damper_model,
                          metrics=metrics, t_end=t_end, solver=solver, rtol=rtol, atol=atol,
                          max_steps=max_steps, chunk=chunk)

    out = sobol_indices(batch_model(run, names, metrics), names, lo, hi, log=logs,
                        n_base=n_base, seed=seed)
    return dataclasses.replace(
        out, model=host, damper_model=damper_model, road=input or "", metrics=list(metrics),
        n_failed=0, ranges={n: [float(a), float(b), bool(g)]
                            for n, a, b, g in zip(names, lo, hi, logs)})


def host_sobol_from_config(path: str, cfg: Mapping, base=None):
    """`sobol_from_config` for `model = "drop-test"` or `"storey"`: `cfg` the file's tables
    (`[sobol]` with `HOST_SOBOL_KEYS` and `[sobol.ranges]`, an optional flat `[params]` of host
    and damper names); `base` an optional damper `Params` (the command line's options) under
    `[params]`."""
    from jaxdamper.derivatives.sobol import read_host_sobol

    s, values, num = read_host_sobol(path, cfg, HOST_SOBOL_KEYS, base)
    host = s["model"]
    solver = s.get("solver", "tsit5")
    try:
        if solver not in ("tsit5", "kvaerno5"):
            raise ValueError(f"solver={solver!r} in [sobol] is invalid: allowed are tsit5, "
                             "kvaerno5")
        return host_sobol(
            host, s.get("ranges", {}), s.get("metrics"), values, s.get("input"),
            damper_model=s.get("damper_model", "full"), t_end=num("t_end", None),
            rtol=num("rtol", 1e-6), atol=num("atol", 1e-8),
            max_steps=num("max_steps", 200_000, int), solver=solver,
            n_base=num("n_base", 64, int), seed=num("seed", 0, int), chunk=num("chunk", 64, int))
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
