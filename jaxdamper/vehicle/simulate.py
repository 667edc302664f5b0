"""One quarter-car run for users and the CLI: check the inputs, solve, return columns and
metrics together (`VehicleRun`)."""

from __future__ import annotations

import dataclasses
from typing import Optional

import jax.numpy as jnp
import numpy as np

from jaxdamper._atomic import atomic_path
from jaxdamper.params import Params
from jaxdamper.solve import (
    DEFAULT_ATOL,
    DEFAULT_MAX_STEPS,
    DEFAULT_RTOL,
    _check_tolerances,
    default_solver,
)
from jaxdamper.vehicle.metrics import DEFAULT_T_END, DEFAULT_T_START, metrics_from_run
from jaxdamper.vehicle.quarter_car import VehicleParams, quarter_car
from jaxdamper.vehicle.roads import parse_road
from jaxdamper.vehicle.solve import solve_vehicle
from jaxdamper.vehicle.step_budget import check_step_budget

__all__ = ["VehicleRun", "simulate_vehicle"]


@dataclasses.dataclass
class VehicleRun:
    """A quarter-car run: output columns (SI), metrics of the window, the road's provenance.

    **Attributes:** `data` dict of 1-D numpy arrays (the `QuarterCar.columns` and more),
    `metrics` dict of floats, `road_info` dict, `damper_model`, `n_steps`, `status`.
    """

    data: dict
    columns: tuple
    metrics: dict
    road_info: dict
    damper_model: str
    n_steps: int = 0
    status: int = 0

    def __getitem__(self, key):
        return self.data[key]

    def to_csv(self, path: str, comment: Optional[str] = None) -> None:
        """Write the columns (header row; an optional `# …` provenance line first), atomically."""
        arr = np.column_stack([np.asarray(self.data[c], dtype=float) for c in self.columns])
        with atomic_path(path) as tmp:
            np.savetxt(tmp, arr, delimiter=",", header=",".join(self.columns), comments="",
                       fmt="%.10g")
            if comment:
                with open(tmp) as fh:
                    text = fh.read()
                with open(tmp, "w") as fh:
                    fh.write(comment + "\n" + text)


def simulate_vehicle(vehicle: Optional[VehicleParams] = None, params: Optional[Params] = None,
                     road="iso8608:C:20", *, damper_model: str = "full",
                     t_end: Optional[float] = None, t_start: Optional[float] = None,
                     n_save: int = 2001, solver=None, rtol: float = DEFAULT_RTOL,
                     atol: float = DEFAULT_ATOL, max_steps: int = DEFAULT_MAX_STEPS,
                     seed: Optional[int] = None, separate_valves: Optional[bool] = None
                     ) -> VehicleRun:
    """Simulate the damper (`params`, model `damper_model`) in the quarter-car `vehicle` over
    `road` (a spec string of docs/cli.md or a road module) from rest to `t_end` [s]; metrics
    over [t_start, t_end] (defaults 12 s and 2 s; for a bump 0 s).
    """
    vehicle = vehicle if vehicle is not None else VehicleParams()
    params = params if params is not None else Params()
    t_end = DEFAULT_T_END if t_end is None else float(t_end)
    if not (np.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_end={t_end!r} is invalid: must be a finite time > 0 s")
    if isinstance(road, str):
        road_mod, info = parse_road(road, t_end=t_end, seed=seed)
    else:
        road_mod, info = road, dict(kind=type(road).__name__)
    if t_start is None:
        t_start = 0.0 if info.get("kind") in ("bump", "csv") else min(DEFAULT_T_START,
                                                                        t_end / 2)
        if info.get("kind") == "csv":
            t_start = max(t_start, float(info["t_start"]))
    t_start = float(t_start)
    if not (0 <= t_start < t_end):
        raise ValueError(f"t_start={t_start!r} is invalid: must be in [0, t_end={t_end}) s")
    if info.get("kind") == "csv" and t_end > info["t_stop"]:
        raise ValueError(f"t_end={t_end} is beyond the road CSV's last time "
                         f"{info['t_stop']} s")
    if int(n_save) != n_save or n_save < 2:
        raise ValueError(f"n_save={n_save!r} is invalid: must be an integer >= 2")
    _check_tolerances(rtol, atol)
    solver = solver if solver is not None else default_solver()
    check_step_budget(vehicle, t_end, int(max_steps), solver)   # before any work (issue 23)
    sep = (params.rebound is not None) if separate_valves is None else bool(separate_valves)
    model = quarter_car(damper_model, separate_valves=sep)
    args = model.make_args(vehicle, params, road_mod, t_meas=t_start)
    ts = jnp.linspace(t_start, t_end, int(n_save))
    states, out, stats = solve_vehicle(model, args, ts, solver, jnp.asarray(rtol),
                                   jnp.asarray(atol), int(max_steps), None, t0=jnp.zeros(()))
    metrics = {k: float(v) for k, v in metrics_from_run(model, states, out).items()}
    metrics["tyre_lift_off"] = bool(metrics["tyre_lift_off"] > 0)
    data = {k: np.asarray(v) for k, v in out.items()}
    cols = model.columns + (("valve_lift",) if "valve_lift" in data else ()) + (
        ("temperature", "heat_lost") if "temperature" in data else ())
    return VehicleRun(data=data, columns=cols, metrics=metrics, road_info=info,
                      damper_model=damper_model, n_steps=int(stats["n_steps"]),
                      status=int(stats["result"]))
