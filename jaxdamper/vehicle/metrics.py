"""Ride and road-holding metrics of the damper in a quarter-car (docs/cli.md `vehicle`).

`vehicle_metrics` integrates the coupled model from rest to `t_end` and measures the window
[t_start, t_end] (after the start-up transient; roads fade in over their first second). The
RMS values and the mean power come from the integrals the state carries (`INTEGRALS` of
`quarter_car.py`, integrated by the solver to its tolerance), differenced between t_start and
t_end; `max_travel` is the state of a running-maximum follower started at t_start (it
lags a sinusoidal peak by ≈ A·ω²/(2K²), K = 2000 1/s: 0.12 % at the 11 Hz wheel hop), so no
metric depends on a sample grid and two saved times (t_start, t_end) suffice.

* `rms_body_acc` [m/s²]: sqrt(⟨z̈_s²⟩).
* `rms_body_acc_wk` [m/s²]: ISO 2631-1 Wk-weighted RMS (the comfort measure).
* `rms_tyre_load_ratio` [–]: RMS of (F_c − F_st)/F_st, dynamic over static tyre load (road
  holding; ≥ 1/3 means the tyre is often near lift-off — a common design limit is 0.3).
* `rms_travel`, `max_travel` [m]: suspension travel z_s − z_u (the damper's stroke is r_m× it).
* `damper_power` [W]: mean power into the damper ⟨F·ẏ⟩ (dissipated, up to the change of the
  oil's and valve spring's stored energy over the window).
* `tyre_power` [W]: mean power into the tyre ⟨(F_c − F_st)(ż_r − ż_u)⟩.
* `tyre_lift_off` [bool, 0/1]: the tyre lost contact (F_raw < 0) somewhere in the window;
  `lift_off_impulse` [s]: ∫max(−F_raw, 0)/F_st dt, how deep (a continuous measure).
* `temperature_max`, `temperature_end` [K], `temperature_rise` [K]: with a self-heating
  damper only (`C_th`, docs/models.md §10; absent otherwise): the peak oil temperature in the
  window (the larger of the window's end values and the state of a running-maximum follower
  started at t_start, `T_PEAK_RATE`, which lags a rising temperature by Ṫ/K), the oil
  temperature at t_end, and T(t_end) − T0, the rise since the start of the run.
* `n_steps`, `status`: accepted solver steps; 0 = success, else diffrax's result code.

Pure and traceable (vmap over parameters, jvp/grad through road, vehicle and damper); solver
failure is reported in `status`, never raised.
"""

from __future__ import annotations

from typing import Optional

import diffrax
import jax.numpy as jnp

from jaxdamper.metrics import THERMAL_METRICS, check_heated
from jaxdamper.solve import DEFAULT_ATOL, DEFAULT_MAX_STEPS, DEFAULT_RTOL, default_solver
from jaxdamper.vehicle.quarter_car import INTEGRALS
from jaxdamper.vehicle.solve import DEFAULT_DTMAX, solve_vehicle

__all__ = ["VEHICLE_METRICS", "VEHICLE_UNITS_METRICS", "vehicle_metrics", "metrics_from_run",
           "VEHICLE_THERMAL_METRICS", "check_thermal_metrics",
           "DEFAULT_T_END", "DEFAULT_T_START"]

VEHICLE_METRICS = ("rms_body_acc", "rms_body_acc_wk", "rms_tyre_load_ratio", "rms_travel",
                   "max_travel", "damper_power", "tyre_power", "tyre_lift_off",
                   "lift_off_impulse")
# metrics of a self-heating damper (`C_th`): present only then (docs/models.md §10)
VEHICLE_THERMAL_METRICS = THERMAL_METRICS
VEHICLE_UNITS_METRICS = dict(rms_body_acc="m/s^2", rms_body_acc_wk="m/s^2",
                             rms_tyre_load_ratio="1", rms_travel="m", max_travel="m",
                             damper_power="W", tyre_power="W", tyre_lift_off="1",
                             lift_off_impulse="s", temperature_max="K", temperature_end="K",
                             temperature_rise="K", n_steps="1", status="1")
DEFAULT_T_END = 12.0
DEFAULT_T_START = 2.0


def check_thermal_metrics(metrics, heated: bool, what: str = "quarter-car metric") -> None:
    """`jaxdamper.metrics.check_heated` for the quarter-car (`heated`: C_th given with the
    parameters or among the variables)."""
    check_heated(metrics, heated, what)


def _safe_sqrt(x):
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def metrics_from_run(model, states, out) -> dict:
    """Metrics from the states and outputs saved on the measurement window (first and last
    samples bound it)."""
    heated = "temperature" in out
    _, i0, _ = model.layout(states.shape[1], heated)
    d = {n: states[-1, i0 + k] - states[0, i0 + k] for k, n in enumerate(INTEGRALS)}
    T = out["t"][-1] - out["t"][0]
    lift = d["lift"]
    travel_max = states[-1, i0 + INTEGRALS.index("travel_max")]
    res = dict(
        rms_body_acc=_safe_sqrt(d["acc2"] / T),
        rms_body_acc_wk=_safe_sqrt(d["acc_wk2"] / T),
        rms_tyre_load_ratio=_safe_sqrt(d["tyre2"] / T),
        rms_travel=_safe_sqrt(d["travel2"] / T),
        max_travel=travel_max,
        damper_power=d["w_damper"] / T,
        tyre_power=d["w_tyre"] / T,
        tyre_lift_off=(lift > 0.0).astype(lift.dtype),
        lift_off_impulse=lift,
    )
    if heated:
        # the follower lags a rising temperature by Ṫ/K; the window's end points are exact
        # samples of the maximum's candidates
        res.update(temperature_max=jnp.maximum(out["temperature_peak"][-1], jnp.maximum(
                       out["temperature"][0], out["temperature"][-1])),
                   temperature_end=out["temperature"][-1],
                   temperature_rise=out["temperature"][-1] - out["temperature_initial"][-1])
    return res


def vehicle_metrics(model, vehicle, params, road, *, t_end=DEFAULT_T_END,
                    t_start=DEFAULT_T_START, n_save: int = 2,
                    solver: Optional[diffrax.AbstractSolver] = None, rtol=DEFAULT_RTOL,
                    atol=DEFAULT_ATOL, max_steps: int = DEFAULT_MAX_STEPS,
                    adjoint: Optional[diffrax.AbstractAdjoint] = None,
                    dtmax=DEFAULT_DTMAX) -> dict:
    """Solve the quarter-car `model` (`QuarterCar`) for `vehicle` (`VehicleParams`), damper
    `params` (`Params`) and `road`, and return the metrics of the window [t_start, t_end] as a
    dict of scalars (module docstring). `t_end`, `t_start` may be traced.
    """
    args = model.make_args(vehicle, params, road, t_meas=t_start)
    ts = jnp.linspace(t_start, t_end, n_save)
    solver = solver if solver is not None else default_solver()
    states, out, stats = solve_vehicle(model, args, ts, solver, jnp.asarray(rtol),
                                       jnp.asarray(atol), max_steps, adjoint, t0=jnp.zeros(()),
                                       dtmax=dtmax)
    res = metrics_from_run(model, states, out)
    res["n_steps"] = stats["n_steps"]
    res["status"] = stats["result"]
    return res
