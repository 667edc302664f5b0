"""`model = "quarter-car"` for sweeps (and the batch evaluator sensitivities, design and
figures use): the damper in the quarter-car over a grid of vehicle *and* damper parameters.

The sweep engine (`jaxdamper.sweep`) hands a config whose `model` is `"quarter-car"` to
`VehicleSweepConfig.from_dict`, and a chunk of such a config to `run_vehicle_chunk`; everything
else (chunking, cost order, worker processes, zarr store, resume, Dask) is the engine's. Config
keys beyond the damper sweep's: `damper_model` (default `full`, any of `DAMPER_MODELS`),
`t_end`, `t_start` [s] (the metrics window), and `input` is the road in the `--road` spellings
(`iso8608:C:20[:SEED]`, `bump:…`, `sine:…`, `csv:PATH`). `periods` and `stiff_threshold` do
not apply and are ignored (`n_per_period`, deprecated everywhere, is ignored with a warning).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Mapping, Sequence

import numpy as np

from jaxdamper.metrics import check_heated
from jaxdamper.sweep.config import SweepConfig
from jaxdamper.vehicle.metrics import (
    DEFAULT_T_END,
    DEFAULT_T_START,
    VEHICLE_METRICS,
    VEHICLE_THERMAL_METRICS,
    check_thermal_metrics,
)
from jaxdamper.vehicle.quarter_car import DAMPER_MODELS, VEHICLE_FIELDS, VEHICLE_UNITS

__all__ = ["VehicleSweepConfig", "run_vehicle_chunk", "vehicle_kernel", "vehicle_batch",
           "split_values", "VEHICLE_CONFIG_KEYS", "ALL_VEHICLE_NAMES"]

VEHICLE_CONFIG_KEYS = ("model", "damper_model", "input", "t_end", "t_start", "metrics", "base",
                       "grid", "sensitivities", "rtol", "atol", "max_steps", "chunk_size",
                       "solver", "order", "title", "periods", "stiff_threshold")
VEHICLE_DEFAULTS = dict(damper_model="full", input="iso8608:C:20", t_end=DEFAULT_T_END,
                        t_start=DEFAULT_T_START, metrics=list(VEHICLE_METRICS), rtol=1e-5,
                        atol=1e-7, max_steps=200_000, chunk_size=64, solver="tsit5",
                        order="cost", sensitivities=[], title="", periods=1.0,
                        stiff_threshold=1e6)


def _all_names():
    from jaxdamper.params import ALL_NAMES

    return tuple(ALL_NAMES) + VEHICLE_FIELDS


ALL_VEHICLE_NAMES = _all_names()


def split_values(values: Mapping[str, Any]):
    """(vehicle {name: v}, damper {name: v}) of a flat mapping of docs/models.md §1 and §8 names."""
    veh = {k: v for k, v in values.items() if k in VEHICLE_FIELDS}
    dmp = {k: v for k, v in values.items() if k not in VEHICLE_FIELDS}
    return veh, dmp


def build(values: Mapping[str, Any], vehicle=None, params=None):
    """(VehicleParams, Params) from a flat mapping applied to the given (default) bases."""
    from jaxdamper.params import Params, replace_params
    from jaxdamper.vehicle.quarter_car import VehicleParams, replace_vehicle

    bad = [k for k in values if k not in ALL_VEHICLE_NAMES]
    if bad:
        raise _err(f"unknown parameter {bad[0]!r}: allowed names are "
                   f"{', '.join(ALL_VEHICLE_NAMES)}")
    veh, dmp = split_values(values)
    v = replace_vehicle(vehicle if vehicle is not None else VehicleParams(), veh)
    p = replace_params(params if params is not None else Params(), dmp)
    return v, p


def _err(msg):
    return ValueError(msg)


@dataclasses.dataclass(frozen=True)
class VehicleSweepConfig(SweepConfig):
    """A validated quarter-car sweep (module docstring). Inherits the engine's fields; adds
    `damper_model`, `t_end`, `t_start`."""

    damper_model: str = "full"
    t_end: float = DEFAULT_T_END
    t_start: float = DEFAULT_T_START

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> "VehicleSweepConfig":
        from jaxdamper.sweep.config import (
            _number,
            check_base,
            check_metrics,
            check_run_settings,
            parse_grid,
        )
        from jaxdamper.vehicle.roads import parse_road

        if not isinstance(d, Mapping):
            raise _err("sweep config must be a TOML table")
        from jaxdamper.toml_io import drop_deprecated

        d = drop_deprecated(d, "quarter-car sweep config")
        unknown = [k for k in d if k not in VEHICLE_CONFIG_KEYS]
        if unknown:
            raise _err(f"unknown quarter-car sweep key {unknown[0]!r}: allowed keys are "
                       f"{', '.join(VEHICLE_CONFIG_KEYS)}")
        cfg = {**VEHICLE_DEFAULTS, **d}
        if cfg.get("model") != "quarter-car":
            raise _err(f"model={cfg.get('model')!r}: this reader is for model = "
                       "\"quarter-car\"")
        dm = cfg["damper_model"]
        if dm not in DAMPER_MODELS:
            raise _err(f"damper_model={dm!r} is invalid: allowed are {', '.join(DAMPER_MODELS)}")
        t_end, t_start = _number("t_end", cfg["t_end"]), _number("t_start", cfg["t_start"])
        if t_end <= 0:
            raise _err(f"t_end={t_end!r} is invalid: must be > 0 s")
        if not 0 <= t_start < t_end:
            raise _err(f"t_start={t_start!r} is invalid: must be in [0, t_end={t_end}) s")
        if not isinstance(cfg["input"], str):
            raise _err(f"input={cfg['input']!r} is invalid: must be a road spec string like "
                       "iso8608:C:20")
        parse_road(cfg["input"], t_end=t_end)   # one-line ValueError if malformed
        metrics = cfg["metrics"]
        check_metrics(metrics, VEHICLE_METRICS + VEHICLE_THERMAL_METRICS, "quarter-car metric")
        base = cfg.get("base", {})

        def check_key(k, v):
            if k not in ALL_VEHICLE_NAMES:
                raise _err(f"unknown parameter {k!r} in [base]: allowed names are "
                           f"{', '.join(ALL_VEHICLE_NAMES)}")
            _number(f"base.{k}", v)

        check_base(base, check_key)
        veh0, p0 = build({k: float(v) for k, v in base.items()})
        dims, coords = parse_grid(cfg.get("grid"), ALL_VEHICLE_NAMES, base,
                                  lambda n, v: build({n: v}, veh0, p0),
                                  "d = { linspace = [6e-4, 2e-3, 10] }")
        check_heated(metrics, p0.has_heating or "C_th" in dims, give="in [base] or [grid]")
        sens = cfg["sensitivities"]
        if not isinstance(sens, list):
            raise _err(f"sensitivities={sens!r} is invalid: must be a list of parameter names")
        for s in sens:
            if s not in ALL_VEHICLE_NAMES or s.startswith("reb_"):
                raise _err(f"sensitivity to {s!r} is not supported: allowed are "
                           f"{', '.join(n for n in ALL_VEHICLE_NAMES if not n.startswith('reb_'))}")
            if s not in VEHICLE_FIELDS and getattr(p0, s, 0) is None and s not in dims:
                raise _err(f"sensitivity to {s!r} is not supported: it has no value in the "
                           "reference set; set it in [base] or [grid]")
            if s in ("tyre_lift_off",):
                raise _err("tyre_lift_off is a 0/1 flag: no derivative")
        if len(set(sens)) != len(sens):
            raise _err("sensitivities lists a parameter twice")
        rtol, atol, ints = check_run_settings(cfg)
        return VehicleSweepConfig(
            model="quarter-car", periods=1.0, input=cfg["input"], metrics=tuple(metrics),
            base=tuple((k, float(v)) for k, v in base.items()), dims=tuple(dims),
            coords=tuple(coords), sensitivities=tuple(sens), rtol=rtol, atol=atol,
            solver=cfg["solver"], order=cfg["order"], stiff_threshold=1e6,
            title=str(cfg["title"]), damper_model=dm, t_end=t_end, t_start=t_start, **ints)

    def to_dict(self) -> dict:
        grid = {n: {"values": [float(v) for v in c]} for n, c in zip(self.dims, self.coords)}
        return dict(model=self.model, damper_model=self.damper_model, input=self.input,
                    t_end=self.t_end, t_start=self.t_start, metrics=list(self.metrics),
                    base=dict(self.base), grid=grid, sensitivities=list(self.sensitivities),
                    rtol=self.rtol, atol=self.atol, max_steps=self.max_steps,
                    chunk_size=self.chunk_size, solver=self.solver, order=self.order,
                    title=self.title)

    # the damper's Params (vehicle names removed) and the vehicle's, for code that asks
    def base_params(self):
        return build(dict(self.base))[1]

    def vehicle_params(self):
        return build(dict(self.base))[0]

    def drive(self):
        from jaxdamper.vehicle.roads import parse_road

        return parse_road(self.input, t_end=self.t_end)[0]

    def point_costs(self) -> np.ndarray:
        """Sort key ~ explicit-solver work: a valve that opens for most of the run is stepped
        at its own (stiff, δ/m_v) rate, so the cost falls with the blow-off force
        A·k·X_c/A_v relative to the body's dynamic load m_s·g (measured on a d × k map:
        5.9k steps at k = 8e5 N/m, 14k at 5e4)."""
        cols = self.flat_columns(np.arange(self.n_points))
        vals = dict(self.base)
        n = self.n_points
        full = {k: np.broadcast_to(np.asarray(vals[k], float), (n,)) for k in vals}
        full.update({k: np.asarray(v, float) for k, v in cols.items()})
        from jaxdamper.params import Params

        p0 = Params()
        get = lambda k, default: full.get(k, default)  # noqa: E731
        A = get("A", p0.A)
        f_crit = A * get("k", p0.k) * get("x_pre", p0.x_pre) / get("A_v", p0.A_v)
        m_s = get("m_s", 4500.0)
        cost = self.t_end * (1.0 + m_s * 9.81 / np.asarray(f_crit, float))
        return np.broadcast_to(np.asarray(cost, float), (n,)).copy()

    def chunk_solver(self, chunk_index: int) -> str:
        return "tsit5" if self.solver == "auto" else self.solver


# ---- the jitted batch kernel ----------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def vehicle_kernel(damper_model: str, separate: bool, road_spec: str, metrics: tuple,
                   sens: tuple, solver: str, t_end: float, t_start: float, max_steps: int,
                   n_save: int = 2):
    """One jitted, vmapped function per static setting: `fn(base_values, grid_values, rtol,
    atol)` with `base_values` a dict {name: scalar} and `grid_values` {name: [n]} (vehicle and
    damper names alike, traced); returns {metric: [n], d_<metric>_d_<param>: [n], n_steps,
    status} with NaN metrics where the solve failed (status != 0) or a value is not finite."""
    import diffrax

    from jaxdamper._kernel_store import spec_digest, stored_kernel
    from jaxdamper.batch import named_point, vmap_points
    from jaxdamper.solve import solver_by_name
    from jaxdamper.vehicle.metrics import vehicle_metrics
    from jaxdamper.vehicle.quarter_car import quarter_car
    from jaxdamper.vehicle.roads import parse_road

    model = quarter_car(damper_model, separate_valves=separate)
    solver_obj = solver_by_name(solver)
    road, _ = parse_road(road_spec, t_end=t_end)
    adjoint = diffrax.ForwardMode() if sens else None

    def run(vals, rtol, atol):
        v, p = build(vals)
        return vehicle_metrics(model, v, p, road, t_end=t_end, t_start=t_start, n_save=n_save,
                               solver=solver_obj, rtol=rtol, atol=atol, max_steps=max_steps,
                               adjoint=adjoint)

    point = named_point(run, metrics, sens)

    # the traced kernel kept on disk for the next worker and sweep (jaxdamper._kernel_store)
    return stored_kernel(vmap_points(point), ("vehicle.sweep", damper_model, separate,
                                              spec_digest(road_spec), metrics, sens, solver,
                                              t_end, t_start, max_steps, n_save))


def _base_values(base: Mapping[str, float], names: Sequence[str]) -> dict:
    """Concrete values of every name the kernel may trace (base overrides on the defaults)."""
    from jaxdamper.params import PARAM_FIELDS

    v, p = build(dict(base))
    out = {n: float(getattr(v, n)) for n in VEHICLE_FIELDS}
    for n in PARAM_FIELDS:
        val = getattr(p, n)
        if val is not None:
            out[n] = float(val)
    out.update({k: float(x) for k, x in base.items()})
    missing = [n for n in names if n not in out]
    if missing:
        raise _err(f"parameter {missing[0]!r} has no value in the reference set: give it in "
                   "the base")
    return out


def run_vehicle_chunk(config: VehicleSweepConfig, chunk_index: int) -> dict:
    """Compute chunk `chunk_index` of a quarter-car sweep (the engine's `run_chunk` contract:
    padded to `chunk_size`, {variable: np.ndarray of the chunk's point count})."""
    import jax.numpy as jnp

    from jaxdamper.batch import pad_rows, stored

    flat = config.chunk_points(chunk_index)
    n = len(flat)
    padded = pad_rows(flat, config.chunk_size)
    cols = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in config.flat_columns(padded).items()}
    separate = any(d.startswith("reb_") for d in config.dims) or any(
        k.startswith("reb_") for k, _ in config.base)
    base_vals = _base_values(dict(config.base), config.sensitivities)
    base_vals = {k: v for k, v in base_vals.items() if k not in cols}
    if not separate:
        base_vals = {k: v for k, v in base_vals.items() if not k.startswith("reb_")}
    fn = vehicle_kernel(config.damper_model, separate, config.input, config.metrics,
                        config.sensitivities, config.chunk_solver(chunk_index), config.t_end,
                        config.t_start, config.max_steps)
    out = fn({k: jnp.asarray(v) for k, v in base_vals.items()}, cols, jnp.asarray(config.rtol),
             jnp.asarray(config.atol))
    return stored(out, n, config.variables)


def vehicle_batch(values: Mapping[str, Sequence[float]], base: Mapping[str, float] = None, *,
                  road: str = "iso8608:C:20", damper_model: str = "full",
                  metrics: Sequence[str] = VEHICLE_METRICS, t_end: float = DEFAULT_T_END,
                  t_start: float = DEFAULT_T_START, solver: str = "tsit5", rtol: float = 1e-5,
                  atol: float = 1e-7, max_steps: int = 200_000, chunk: int = 64,
                  sensitivities: Sequence[str] = ()) -> dict:
    """Quarter-car metrics at a batch of points: `values` {name: [n]} over `base` {name: v}.

    The batch is cut into vmapped chunks of `chunk` points (the last padded); one compile per
    setting. **Returns:** {metric: np.ndarray [n], …, n_steps, status}.
    """
    import jax.numpy as jnp

    base = dict(base or {})
    cols = {k: np.asarray(v, dtype=float) for k, v in values.items()}
    for k in list(cols) + list(base):
        if k not in ALL_VEHICLE_NAMES:
            raise _err(f"unknown parameter {k!r}: allowed names are {', '.join(ALL_VEHICLE_NAMES)}")
    for m in metrics:
        if m not in VEHICLE_METRICS + VEHICLE_THERMAL_METRICS:
            raise _err(f"unknown quarter-car metric {m!r}: allowed are "
                       f"{', '.join(VEHICLE_METRICS + VEHICLE_THERMAL_METRICS)}")
    check_thermal_metrics(metrics, "C_th" in cols or "C_th" in base)
    build({k: float(v[0]) for k, v in cols.items()} | base)   # validate values
    separate = any(k.startswith("reb_") for k in list(cols) + list(base))
    # a parameter of the sensitivities that is a column takes its value from there
    bv = _base_values(base, tuple(s for s in sensitivities if s not in cols))
    bv = {k: jnp.asarray(v) for k, v in bv.items() if k not in cols and
          (separate or not k.startswith("reb_"))}
    fn = vehicle_kernel(damper_model, separate, road, tuple(metrics), tuple(sensitivities),
                        solver, float(t_end), float(t_start), int(max_steps))
    from jaxdamper.batch import run_chunked

    rt, at = jnp.asarray(rtol), jnp.asarray(atol)
    return run_chunked(lambda part: fn(bv, part, rt, at), cols, chunk)


UNITS = dict(VEHICLE_UNITS)
