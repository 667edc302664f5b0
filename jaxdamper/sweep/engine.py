"""Former home of the whole sweep (issue 12 split it): a compatibility alias, no code.

The sweep now reads along its pipeline, one module per stage, imports pointing backwards only:
`cost` (predicted cost, stiffness) → `config` (`SweepConfig`, `load_config`, `EXTRA_MODELS`)
→ `chunk` (the jitted chunk kernel, `run_chunk`) → `storage` (the zarr store) → `pool`
(`run_sweep`, local worker processes) → `distributed` (Dask) → `plots` (`heatmaps`).

The names below are the same objects as in those modules, for code outside the package that
still imports them from here (benchmarks/bench_sweep.py). Nothing inside `jaxdamper` imports this
module (tests/test_architecture.py), and patching a name here changes nothing: patch it where it
is looked up (`jaxdamper.sweep.chunk.run_chunk`, `jaxdamper.sweep.pool.run_sweep`).
"""

from jaxdamper.sweep.chunk import _jac_with_value, _kernel, point_outputs, run_chunk
from jaxdamper.sweep.config import (
    CONFIG_KEYS,
    DEFAULTS,
    EXTRA_MODELS,
    HOST_BYTES_PER_POINT,
    LONG_NAMES,
    ORDERS,
    PARAM_UNITS,
    SOLVERS,
    SPACINGS,
    STATUS_NONFINITE,
    SWEEP_MODELS,
    SweepConfig,
    _chunk_point_bytes,
    _err,
    _grid_axis,
    _number,
    check_sizes,
    load_config,
    sens_name,
)
from jaxdamper.sweep.config import config_from_json as _config_from_cache
from jaxdamper.sweep.cost import _with_columns, predicted_cost, stiffness_ratio
from jaxdamper.sweep.plots import _maybe_log, heatmaps
from jaxdamper.sweep.pool import (
    _compute,
    _die_with_parent,
    _PoolGuard,
    _SigintIgnored,
    _stop_pool,
    _worker_init,
    _worker_run,
    default_jobs,
    run_sweep,
    summary_line,
)
from jaxdamper.sweep.pool import progress_bar as _progress_bar

__all__ = [
    "CONFIG_KEYS", "DEFAULTS", "EXTRA_MODELS", "HOST_BYTES_PER_POINT", "LONG_NAMES", "ORDERS",
    "PARAM_UNITS", "SOLVERS", "SPACINGS", "STATUS_NONFINITE", "SWEEP_MODELS", "SweepConfig",
    "check_sizes", "load_config", "sens_name", "predicted_cost", "stiffness_ratio", "run_chunk",
    "point_outputs", "run_sweep", "default_jobs", "summary_line", "heatmaps", "_kernel",
    "_jac_with_value", "_chunk_point_bytes", "_err", "_grid_axis", "_number", "_with_columns",
    "_config_from_cache", "_progress_bar", "_compute", "_die_with_parent", "_PoolGuard",
    "_SigintIgnored", "_stop_pool", "_worker_init", "_worker_run", "_maybe_log",
]
