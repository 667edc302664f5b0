"""Sobol indices of the quarter-car metrics over vehicle and damper parameters:
`model = "quarter-car"` in a `jaxdamper sensitivity --sobol` config.

The estimator is the project's (`jaxdamper.derivatives.sobol.sobol_indices`: SALib's Saltelli
design and estimators); each design point is one coupled run, evaluated in vmapped batches by
`vehicle_batch` (the sweep's kernel). Config (docs/vehicle.md):

    [sobol]
    model = "quarter-car"
    damper_model = "full"           # any of DAMPER_MODELS
    input = "iso8608:C:20:0"        # the road, in the --road spellings
    t_end = 7.0                     # s, from rest
    t_start = 2.0                   # s, start of the metrics window
    metrics = ["rms_body_acc_wk", "rms_tyre_load_ratio"]
    n_base = 64                     # N, a power of 2: N·(D+2) runs
    seed, rtol, atol, max_steps, solver, chunk
    [sobol.ranges]                  # vehicle (m_s, k_s, …) and damper (d, k, …) names alike
    [params]                        # the base point for every other name (flat, both kinds)
"""

from __future__ import annotations

from typing import Mapping, Optional, Sequence

from jaxdamper.vehicle.metrics import DEFAULT_T_END, DEFAULT_T_START, VEHICLE_METRICS
from jaxdamper.vehicle.quarter_car import DAMPER_MODELS

__all__ = ["vehicle_sobol", "vehicle_sobol_from_config", "VEHICLE_SOBOL_KEYS"]

VEHICLE_SOBOL_KEYS = ("model", "damper_model", "input", "t_end", "t_start", "metrics", "n_base",
                      "seed", "rtol", "atol", "max_steps", "solver", "chunk", "ranges")


def vehicle_sobol(ranges: Mapping, metrics: Sequence[str] = ("rms_body_acc_wk",
                                                             "rms_tyre_load_ratio"),
                  values: Optional[Mapping[str, float]] = None, road: str = "iso8608:C:20", *,
                  damper_model: str = "full", t_end: float = DEFAULT_T_END,
                  t_start: float = DEFAULT_T_START, rtol: float = 1e-5, atol: float = 1e-7,
                  max_steps: int = 200_000, solver: str = "tsit5", n_base: int = 64,
                  seed: int = 0, chunk: int = 64) -> dict:
    """First-order and total Sobol indices of quarter-car metrics over parameter `ranges`
    (`parse_ranges` spellings; docs/models.md §1 and §8 names) at the base point `values`
    (a mapping, `Params`, `VehicleParams` or a pair; default: the default truck corner and
    the reference damper), on `road` (a road spec string).

    **Returns:** `sobol_indices`' dict plus `model`, `damper_model`, `road`, `metrics`,
    `ranges` and `n_failed` (0: a point that does not solve raises a `ValueError`).
    """
    from jaxdamper.derivatives.sobol import batch_model, parse_ranges, sobol_indices
    from jaxdamper.vehicle.sensitivity import _as_values
    from jaxdamper.vehicle.sweep import ALL_VEHICLE_NAMES, build, vehicle_batch

    names, lo, hi, logs = parse_ranges(ranges)
    for n in names:
        if n not in ALL_VEHICLE_NAMES:
            raise ValueError(f"unknown parameter {n!r} in the ranges: allowed names are "
                             f"{', '.join(ALL_VEHICLE_NAMES)}")
    metrics = tuple(metrics)
    if not metrics:
        raise ValueError(f"metrics is empty: give at least one of {', '.join(VEHICLE_METRICS)}")
    for m in metrics:
        if m not in VEHICLE_METRICS:
            raise ValueError(f"unknown quarter-car metric {m!r}: allowed are "
                             f"{', '.join(VEHICLE_METRICS)}")
    if damper_model not in DAMPER_MODELS:
        raise ValueError(f"damper_model={damper_model!r} is invalid: allowed are "
                         f"{', '.join(DAMPER_MODELS)}")
    base = {k: v for k, v in _as_values(values).items() if k not in names}
    for corner in (lo, hi):   # every range end must make a valid vehicle and damper
        build({**base, **dict(zip(names, map(float, corner)))})

    def run(values):
        return vehicle_batch(values, base, road=road, damper_model=damper_model,
                             metrics=metrics, t_end=t_end, t_start=t_start, solver=solver,
                             rtol=rtol, atol=atol, max_steps=max_steps, chunk=chunk)

    out = sobol_indices(batch_model(run, names, metrics), names, lo, hi, log=logs,
                        n_base=n_base, seed=seed)
    import dataclasses

    return dataclasses.replace(
        out, model="quarter-car", damper_model=damper_model, road=road, metrics=list(metrics),
        n_failed=0, ranges={n: [float(a), float(b), bool(g)]
                            for n, a, b, g in zip(names, lo, hi, logs)})


def vehicle_sobol_from_config(path: str, cfg: Mapping, base=None) -> dict:
    """`sobol_from_config` for `model = "quarter-car"`: `cfg` the file's tables (`[sobol]`,
    optional flat `[params]` of vehicle and damper names); `base` an optional damper `Params`
    (the command line's parameter options) under the `[params]` table."""
    from jaxdamper.derivatives.sobol import read_host_sobol

    s, values, num = read_host_sobol(path, cfg, VEHICLE_SOBOL_KEYS, base)
    road = s.get("input", "iso8608:C:20")
    if not isinstance(road, str):
        raise ValueError(f"{path}: input={road!r} in [sobol] is invalid: must be a road spec "
                         "string like iso8608:C:20")
    t_end, t_start = num("t_end", DEFAULT_T_END), num("t_start", DEFAULT_T_START)
    if not 0 <= t_start < t_end:
        raise ValueError(f"{path}: t_start={t_start!r}, t_end={t_end!r} are invalid: need "
                         "0 <= t_start < t_end (s)")
    from jaxdamper.vehicle.roads import parse_road

    try:
        parse_road(road, t_end=t_end)
        return vehicle_sobol(
            s.get("ranges", {}), s.get("metrics", ["rms_body_acc_wk", "rms_tyre_load_ratio"]),
            values, road, damper_model=s.get("damper_model", "full"), t_end=t_end,
            t_start=t_start, rtol=num("rtol", 1e-5), atol=num("atol", 1e-7),
            max_steps=num("max_steps", 200_000, int), solver=_solver(s.get("solver", "tsit5")),
            n_base=num("n_base", 64, int), seed=num("seed", 0, int),
            chunk=num("chunk", 64, int))
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None


def _solver(name):
    if name not in ("tsit5", "kvaerno5"):
        raise ValueError(f"solver={name!r} in [sobol] is invalid: allowed are tsit5, kvaerno5")
    return name

