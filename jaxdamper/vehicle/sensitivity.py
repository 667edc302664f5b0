"""Local sensitivities of the quarter-car metrics to vehicle and damper parameters: forward
mode through the diffrax solve (`diffrax.ForwardMode`, the valve seat included), normalised
∂lnM/∂lnp, and the project's finite-difference consistency check (central differences at
p·(1 ± h); `fd_error` = |AD − FD|·p normalised by the largest |p·∂M/∂p|, flagged above
`fd_tol`). Returns the same `Sensitivity` record as `jaxdamper.derivatives.sensitivity`.
"""

from __future__ import annotations

from typing import Mapping, Optional, Sequence

import numpy as np

from jaxdamper.vehicle.metrics import DEFAULT_T_END, DEFAULT_T_START, VEHICLE_UNITS_METRICS

__all__ = ["vehicle_sensitivity"]


def _as_values(values) -> dict:
    """A flat {name: value} from None, a mapping, a damper `Params`, a `VehicleParams` or a
    (VehicleParams, Params) pair."""
    from jaxdamper.params import Params, params_as_dict
    from jaxdamper.vehicle.quarter_car import VEHICLE_FIELDS, VehicleParams

    if values is None:
        return {}
    if isinstance(values, Mapping):
        return dict(values)
    parts = values if isinstance(values, tuple) else (values,)
    out = {}
    for part in parts:
        if isinstance(part, Params):
            out.update(params_as_dict(part))
        elif isinstance(part, VehicleParams):
            out.update({n: float(getattr(part, n)) for n in VEHICLE_FIELDS})
        else:
            raise ValueError(f"values of type {type(part).__name__} are not understood: give "
                             "a mapping, Params, VehicleParams or a (VehicleParams, Params) pair")
    return out


def vehicle_sensitivity(metric: str = "rms_body_acc_wk",
                        wrt: Sequence[str] = ("d", "k", "k_s", "m_s"),
                        values: Optional[Mapping[str, float]] = None,
                        road: str = "iso8608:C:20", *, damper_model: str = "full",
                        t_end: float = DEFAULT_T_END, t_start: float = DEFAULT_T_START,
                        rtol: float = 1e-6, atol: float = 1e-8, max_steps: int = 200_000,
                        fd_check: bool = True, fd_step: float = 1e-3, fd_tol: float = 2e-2):
    """∂metric/∂p for the parameters `wrt` (vehicle or damper names) at the point `values`
    (defaults: the default truck corner and the reference damper) over `road`.

    **Returns:** a `jaxdamper.derivatives.sensitivity.Sensitivity`.
    """
    from jaxdamper.derivatives.sensitivity import batch_sensitivity
    from jaxdamper.vehicle.design import SMOOTH_VEHICLE_METRICS
    from jaxdamper.vehicle.metrics import VEHICLE_THERMAL_METRICS, check_thermal_metrics
    from jaxdamper.vehicle.sweep import _base_values, vehicle_batch

    allowed = SMOOTH_VEHICLE_METRICS + VEHICLE_THERMAL_METRICS
    if metric not in allowed:
        raise ValueError(f"metric {metric!r}: allowed are {', '.join(allowed)} "
                         "(tyre_lift_off is a 0/1 flag: no derivative)")
    names = tuple(wrt)
    if not names or len(set(names)) != len(names):
        raise ValueError("wrt must name each parameter once, at least one")
    if not (np.isfinite(fd_step) and 0 < fd_step < 0.5):
        raise ValueError(f"fd_step={fd_step!r} is invalid: must be a number in (0, 0.5)")
    base = _as_values(values)
    check_thermal_metrics((metric,), "C_th" in base or "C_th" in names, "metric")
    bv = _base_values(base, names)   # validates names, fills defaults
    x = np.array([bv[n] for n in names])
    kw = dict(road=road, damper_model=damper_model, t_end=t_end, t_start=t_start, rtol=rtol,
              atol=atol, max_steps=max_steps)
    rest = {k: v for k, v in base.items() if k not in names}
    others = tuple(m for m in SMOOTH_VEHICLE_METRICS if m != metric)

    def run(vals, sens, check):
        if check:
            return vehicle_batch(vals, rest, metrics=(metric,), chunk=2 * len(names), **kw)
        return vehicle_batch(vals, rest, sensitivities=sens, metrics=(metric,) + others,
                             chunk=1, **kw)

    return batch_sensitivity(metric, VEHICLE_UNITS_METRICS[metric], names, x, run,
                             fd_check=fd_check, fd_step=fd_step, fd_tol=fd_tol)


def sensitivity_as_damper(metric, wrt, params=None, drive=None, *, mode="forward",
                          options=None, fd_check=True, fd_step=1e-3, fd_tol=2e-2):
    """`jaxdamper.sensitivity(..., model="quarter-car")`: `params` the point (mapping, Params,
    VehicleParams or a pair), `drive` the road spec (default iso8608:C:20), `options` a
    `SolveOptions` (its rtol, atol, max_steps are used). Forward mode only."""
    if mode != "forward":
        raise ValueError(f"mode={mode!r}: the quarter-car sensitivities are forward mode only")
    kw = {}
    if options is not None:
        kw = dict(rtol=options.rtol, atol=options.atol, max_steps=options.max_steps)
    road = drive if isinstance(drive, str) else "iso8608:C:20"
    if drive is not None and not isinstance(drive, str):
        raise ValueError("model='quarter-car': give the road as a spec string (e.g. "
                         "'iso8608:C:20'), not a damper input")
    return vehicle_sensitivity(metric, wrt, params, road, fd_check=fd_check, fd_step=fd_step,
                               fd_tol=fd_tol, **kw)

