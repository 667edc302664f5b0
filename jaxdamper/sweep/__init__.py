"""Parameter sweeps: a TOML config → vmapped chunks on a local pool or a Dask cluster → a
labelled zarr store (xarray).

One module per stage of the pipeline; each imports only the ones before it
(tests/test_architecture.py):

- `cost`: the predicted cost of a grid point (the compute order) and its stiffness (`auto`).
- `config`: `load_config`, the validated `SweepConfig` (grid, order, chunks), `HOST_MODELS`.
- `chunk`: the jitted, vmapped chunk kernel `run_chunk`; the compilation cache of a worker.
- `storage`: the zarr store (streamed chunk by chunk, resumable), NetCDF export.
- `pool`: `run_sweep`, the chunks in local worker processes (signals, watchdog), the summary.
- `distributed`: the same chunks as Dask tasks (the client is the single writer).
- `plots`: the heatmaps of a finished sweep.
"""

from jaxdamper.sweep.chunk import run_chunk
from jaxdamper.sweep.config import SweepConfig, load_config
from jaxdamper.sweep.cost import predicted_cost
from jaxdamper.sweep.distributed import run_sweep_distributed, start_local_cluster
from jaxdamper.sweep.plots import heatmaps
from jaxdamper.sweep.pool import SweepSummary, run_sweep, summary_line
from jaxdamper.sweep.storage import export_netcdf, open_dataset

__all__ = [
    "SweepConfig", "SweepSummary", "load_config", "run_chunk", "run_sweep", "summary_line",
    "heatmaps",
    "predicted_cost", "run_sweep_distributed", "start_local_cluster", "open_dataset",
    "export_netcdf",
]
