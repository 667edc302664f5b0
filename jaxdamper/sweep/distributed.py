"""Sweeps on a `dask.distributed` cluster (issue 5): the chunks of `jaxdamper.sweep.chunk` run as
dask tasks.

A chunk is already an independent unit of work: `chunk.run_chunk(config, index)` is a pure
function of the sweep configuration and the chunk index. This module submits one task per
chunk that the store does not yet hold and writes each result as it arrives.

Design choices:

* **The client is the only writer.** A worker returns the chunk's values (one float64 or
  int64 per point and variable, 64 bytes a point for the 8 variables of `beta_d.toml`, 64 MB
  for 10⁶ points); the client writes them with `_storage.write_chunk` (data first, then the
  done-marker), exactly as the single-process sweep does. A chunk can be computed twice: dask
  reruns it when the worker running it or holding its result dies, and a worker cut off by the
  network may still finish a chunk that was rerun elsewhere. With one writer every chunk is
  written once, by one process, in the done-marker order; and workers need no access to the
  store at all (on a cluster it may live on the client's disk only).
* **Losing a worker loses nothing.** The scheduler reschedules the chunks that were running or
  queued on it (the nanny restarts the process); chunks already written are in the store.
  Because `run_chunk` is deterministic, a rerun chunk has the same values bit for bit.
* **Killing the client loses only chunks in flight.** Every chunk whose done-marker was written
  survives; `resume=True` submits only the missing ones (`_storage.done_chunks`).
* **Compile once per worker.** `chunk` caches compiled functions per process, and each worker
  also points JAX's persistent compilation cache at a shared directory (default
  `$XDG_CACHE_HOME/jaxdamper/jax`, override with `JAXDAMPER_JAX_CACHE`, empty to disable),
  so a restarted worker, a second sweep or another node with the same directory loads the
  compiled executable instead of compiling again. JAX never caches an executable with host
  callbacks, and equinox's runtime checks (`eqx.error_if` inside diffrax) are host callbacks
  unless `EQX_ON_ERROR=nan`; local workers therefore start with `EQX_ON_ERROR=nan` (unless the
  variable is set). The values of a sweep are unchanged (the tests compare them bit for bit
  with the single process); only a runtime check that fires behaves differently: it turns its
  chunk's metrics to NaN (status 100, the sweep goes on) instead of failing the chunk's task.
* **Spawned workers.** A local cluster starts `N` worker processes with one thread each, by the
  spawn method (`distributed.worker.multiprocessing-method: spawn`): JAX's runtime threads do
  not survive a fork.
"""

from __future__ import annotations

import json
import math
import os
import time
import uuid
from typing import Optional

import numpy as np

from jaxdamper.sweep.chunk import default_cache_dir, enable_compile_cache

INSTALL_HINT = "pip install 'jaxdamper[distributed]'"

# Per-process state of a worker: set once, by the first chunk that process runs.
_WORKER = {"chunks": 0}


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise ValueError(
            f"--workers/--scheduler need dask.distributed, which is not installed: {INSTALL_HINT}"
        ) from None
    return distributed


def _setup_worker_process(cache_dir: Optional[str]) -> None:
    """Enable JAX's persistent compilation cache in this process, before its first compile."""
    if _WORKER["chunks"] or cache_dir is None:
        return
    enable_compile_cache(cache_dir)


def run_chunk_task(config_text: str, index: int, cache_dir: Optional[str] = None):
    """The dask task: compute chunk `index` of the sweep whose config is `config_text` (JSON of
    `SweepConfig.to_dict`, parsed once per process) in this worker process.

    **Returns:** `(index, values, info)`: `values` as `chunk.run_chunk` gives them; `info`
    says where and how long (`worker`, `pid`, `seconds`, `first` = first chunk of this process,
    which pays for compilation).
    """
    from jaxdamper.sweep.chunk import run_chunk
    from jaxdamper.sweep.config import config_from_json

    _setup_worker_process(cache_dir)
    first = _WORKER["chunks"] == 0
    t0 = time.perf_counter()
    values = run_chunk(config_from_json(config_text), int(index))
    seconds = time.perf_counter() - t0
    _WORKER["chunks"] += 1
    try:
        from distributed import get_worker

        worker = get_worker().address
    except (ImportError, ValueError):  # called outside a dask worker (tests, debugging)
        worker = f"pid:{os.getpid()}"
    return int(index), values, dict(worker=worker, pid=os.getpid(), seconds=seconds, first=first)


def start_local_cluster(workers: int, **kwargs):
    """A `LocalCluster` of `workers` spawned worker processes, one thread each, on loopback."""
    distributed = _import_distributed()
    import logging

    import dask

    if int(workers) != workers or workers < 1:
        raise ValueError(f"--workers {workers!r} is invalid: must be an integer >= 1")
    # EQX_ON_ERROR=nan: see the module docstring (the kernel becomes cacheable on disk).
    env = {"EQX_ON_ERROR": os.environ.get("EQX_ON_ERROR", "nan")}
    opts = dict(n_workers=int(workers), threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=None, silence_logs=logging.ERROR, env=env)
    opts.update(kwargs)
    with dask.config.set({"distributed.worker.multiprocessing-method": "spawn"}):
        return distributed.LocalCluster(**opts)


class _SignalsDeferred:
    """Ctrl-C and SIGTERM held back while a cluster starts or closes: an exception raised
    half-way would leave a half-built cluster for Dask's exit hook to trip over (a traceback).
    The signal is delivered as soon as the block ends."""

    SIGNALS = ("SIGINT", "SIGTERM")

    def __enter__(self):
        import signal
        import threading

        self.old, self.got = {}, []
        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                num = getattr(signal, name)
                self.old[num] = signal.signal(num, lambda n, f: self.got.append(n))
        return self

    def __exit__(self, *exc):
        import signal

        for num, handler in self.old.items():
            signal.signal(num, handler)
        if self.got and exc[0] is None:
            handler = self.old.get(self.got[0])
            if callable(handler):
                handler(self.got[0], None)
            elif self.got[0] == signal.SIGINT:
                raise KeyboardInterrupt
        return False


def _connect(scheduler: Optional[str], workers: Optional[int]):
    """(client, cluster or None) for a scheduler address, else a local cluster (default 1).

    The client is not made the process's default (`set_as_default=False`): the sweep hands it
    to every call that needs it. A default client would outlive a failed connection — Dask
    registers it, and sets `scheduler = "dask.distributed"`, before it connects, and undoes
    both only when the half-made client is garbage-collected — and every later dask compute of
    the caller's (`xarray`'s `.load()`) would wait for ever on it."""
    distributed = _import_distributed()
    if scheduler:
        try:
            client = distributed.Client(scheduler, timeout="20s", set_as_default=False)
        except (OSError, TimeoutError) as e:
            raise ValueError(f"--scheduler {scheduler!r}: cannot connect ({e})") from None
        return client, None
    cluster = start_local_cluster(1 if workers is None else workers)
    return distributed.Client(cluster, set_as_default=False), cluster


def _worker_table(infos: list, wall: float) -> dict:
    """Per-worker throughput from the tasks' `info` records."""
    table = {}
    for info in infos:
        row = table.setdefault(info["worker"], dict(pid=info["pid"], chunks=0, points=0,
                                                    busy_s=0.0, first_chunk_s=None))
        row["chunks"] += 1
        row["points"] += info["points"]
        row["busy_s"] += info["seconds"]
        if info["first"]:
            row["first_chunk_s"] = info["seconds"]
    for row in table.values():
        row["points_per_s"] = row["points"] / row["busy_s"] if row["busy_s"] > 0 else math.nan
        row["points_per_s_wall"] = row["points"] / wall if wall > 0 else math.nan
    return table


def run_sweep_distributed(config, out: str, *, resume: bool = False,
                          workers: Optional[int] = None, scheduler: Optional[str] = None,
                          progress: bool = True, stop_after_chunks: Optional[int] = None,
                          cache_dir="default", client=None, on_chunk_written=None,
                          verified: Optional[dict] = None) -> dict:
    """Run the sweep `config` on a dask cluster and stream it into the zarr store `out`: the
    same store, resume and dataset as `pool.run_sweep`.

    **Arguments:**
    - `config`: a `SweepConfig` (see `config.load_config`).
    - `out`: path of the zarr store; must not exist unless `resume`.
    - `resume`: continue an interrupted store (same config), computing only missing chunks.
    - `workers`: start a local cluster of this many worker processes (default 1), or
    - `scheduler`: connect to the scheduler at this address (`tcp://host:8786`), or
    - `client`: use this `distributed.Client` (left open).
    - `progress`: progress bar with ETA on stderr (on a terminal).
    - `stop_after_chunks`: stop (cancelling the rest, not finalising) once this many chunks
      were written in this call; the store then resumes like an interrupted sweep.
    - `cache_dir`: JAX persistent compilation cache for the workers (`"default"`: see
      `default_cache_dir`; None: off).
    - `on_chunk_written`: called as `f(index, info)` after each chunk is in the store.
    - `verified`: `storage.verify_store`'s metadata of `out`, when the caller has just checked
      it under the store lock (it is not read again).

    **Returns:** a `SweepSummary` (`points`, `chunks`, `chunks_computed`,
    `chunks_skipped`, `points_computed`, `seconds`, `points_per_s`, `failures`, `complete`,
    `out`) plus `failed_chunks` (chunk index -> error, for tasks that raised or killed their
    workers too often; every other chunk is written and `resume` retries these),
    `n_workers` and `workers`: per worker address its `pid`, `chunks`, `points`, `busy_s`,
    `points_per_s` (over its busy time), `points_per_s_wall` and `first_chunk_s` (the chunk
    that paid for compilation, or loaded it from the persistent cache); `client_fetch_s` and
    `client_write_s`, the client's time fetching results and writing the store, which bounds
    the rate any number of workers can reach.
    """
    from jaxdamper.sweep import storage as _storage
    from jaxdamper.sweep.pool import progress_bar

    distributed = _import_distributed()
    if stop_after_chunks is not None and stop_after_chunks < 1:
        raise ValueError(f"stop_after_chunks={stop_after_chunks!r} is invalid: must be >= 1")
    if sum(x is not None for x in (workers, scheduler, client)) > 1:
        raise ValueError("give one of --workers N, --scheduler ADDRESS (or client=), not several")
    cache = default_cache_dir() if cache_dir == "default" else cache_dir
    t_start = time.perf_counter()
    existed = os.path.exists(out)
    if existed:  # check it before starting a cluster: raises unless `resume` and same config
        _storage.create_store(out, config, resume=resume, verified=verified)
    done = _storage.done_chunks(out)
    todo = [i for i in range(config.n_chunks) if i not in done]

    own_client = client is None
    cluster = None
    if own_client and todo:
        with _SignalsDeferred():
            client, cluster = _connect(scheduler, workers)
    infos, failed = [], {}
    client_s = dict(fetch=0.0, write=0.0)  # the client's own serial work, summed over chunks
    bar = None
    futures = {}
    try:
        if not existed:  # only once the cluster is there: a failed start leaves no store
            _storage.create_store(out, config, resume=resume)
        bar = progress_bar(config, len(todo), progress)
        # Workers parse the config once per process (cached by its text); the text is a few
        # bytes per grid value, small next to a chunk's values.
        text = json.dumps(config.to_dict(), sort_keys=True)
        token = uuid.uuid4().hex[:8]
        for i in todo:
            # The key names the chunk; lower index first keeps the store filling in order.
            fut = client.submit(run_chunk_task, text, i, cache,
                                key=f"jaxdamper-chunk-{i}-{token}", priority=-i)
            futures[fut.key] = (i, fut)
        # nothing to do (a finished store resumed): no cluster was started, and as_completed
        # would look for one ("No clients found", issue 23)
        for fut in (distributed.as_completed([f for _, f in futures.values()],
                                             loop=client.loop) if futures else ()):
            index, _ = futures.pop(fut.key)
            t0 = time.perf_counter()
            try:
                _, values, info = fut.result()
            except Exception as e:  # the task raised, or killed its workers too often
                failed[index] = f"{type(e).__name__}: {e}"
                continue
            finally:
                fut.release()
                client_s["fetch"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            _storage.write_chunk(out, config, index, values)
            client_s["write"] += time.perf_counter() - t0
            info["points"] = int(np.size(values["status"]))
            infos.append(info)
            if bar is not None:
                bar.update(info["points"])
            if on_chunk_written is not None:
                on_chunk_written(index, info)
            if stop_after_chunks is not None and len(infos) >= stop_after_chunks:
                break
    finally:
        if bar is not None:
            bar.close()
        with _SignalsDeferred():
            if futures and client is not None:
                client.cancel([f for _, f in futures.values()])
            if own_client and client is not None:
                client.close()
                if cluster is not None:
                    cluster.close()

    complete = len(_storage.done_chunks(out)) == config.n_chunks
    failures = _storage.finalize(out, config) if complete else None
    wall = time.perf_counter() - t_start
    n_pts = sum(info["points"] for info in infos)
    table = _worker_table(infos, wall)
    from jaxdamper.sweep.pool import SweepSummary

    return SweepSummary(points=config.n_points, chunks=config.n_chunks,
                        chunks_computed=len(infos), chunks_skipped=len(done),
                        points_computed=n_pts, seconds=wall,
                        points_per_s=n_pts / wall if wall > 0 else math.nan,
                        failures=failures, complete=complete, out=out, failed_chunks=failed,
                        n_workers=len(table), workers=table, client_fetch_s=client_s["fetch"],
                        client_write_s=client_s["write"])


def worker_lines(summary: dict) -> list:
    """One line per worker of a distributed sweep's summary (throughput while busy)."""
    lines = []
    for addr, row in sorted(summary.get("workers", {}).items()):
        first = row["first_chunk_s"]
        lines.append(f"  worker {addr} (pid {row['pid']}): {row['chunks']} chunks, "
                     f"{row['points']} points, {row['points_per_s']:.1f} points/s busy"
                     + ("" if first is None else f", first chunk {first:.1f} s"))
    for index, err in sorted(summary.get("failed_chunks", {}).items()):
        lines.append(f"  chunk {index} failed: {err}")
    return lines
