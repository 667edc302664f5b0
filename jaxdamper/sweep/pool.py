"""The local process pool: `run_sweep` runs a sweep's chunks on this machine, one job per CPU
core — a thread of this process and worker processes — and streams every finished chunk into
the zarr store.

Each chunk is `jaxdamper.sweep.chunk.run_chunk(config, i)` (looked up on that module at call
time), written by this process alone with `jaxdamper.sweep.storage.write_chunk`; the store is
finalised into a labelled xarray dataset once every chunk is in. The workers are spawn-started,
ignore Ctrl-C (the sweep handles it and stops them) and die with the sweep, SIGKILL included
(`_die_with_parent`, `_PoolGuard`). `jaxdamper.sweep.distributed` runs the same chunks on a
Dask cluster.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import json
import multiprocessing
import os
import sys
import time
from typing import Any, Optional, Sequence

import jaxdamper.sweep.chunk as _chunk
from jaxdamper._startup_signals import flush_std_streams
from jaxdamper.results import MappingResult
from jaxdamper.sweep.config import SweepConfig, config_from_json


def _die_with_parent(parent_pid: int) -> None:
    """Make this worker die when the sweep that started it dies, even by SIGKILL.

    Linux: the kernel sends SIGKILL to this process when its parent goes (prctl
    PR_SET_PDEATHSIG). Everywhere: a daemon thread polls the parent pid once a second and kills
    this process when it changes (the worker was re-parented: its sweep is gone).
    """
    import signal
    import threading

    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover - no libc: the watchdog remains
            pass
    if os.getppid() != parent_pid:  # the parent died before the line above ran
        os._exit(1)

    def watchdog():
        while True:
            time.sleep(1.0)
            if os.getppid() != parent_pid:
                os.kill(os.getpid(), signal.SIGKILL)

    threading.Thread(target=watchdog, name="jaxdamper-parent-watchdog", daemon=True).start()


def _worker_init(parent_pid: Optional[int] = None):
    import signal

    # Ctrl-C reaches every process of the terminal's group; the sweep (the parent) handles it
    # and stops the workers, so a worker never prints its own KeyboardInterrupt traceback.
    # (The workers are started with SIGINT ignored as well, which covers their start-up.)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_pid is not None:
        _die_with_parent(parent_pid)
    # One worker process per core: OMP_NUM_THREADS caps OpenMP/BLAS threads, and XLA's own
    # CPU pool gets one thread (jaxdamper/_xla_pool.py; BD-10k warm, pair ratio 0.80), before
    # anything computes.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from jaxdamper._xla_pool import one_thread_backend

    one_thread_backend()
    # JAX's persistent compilation cache, as on the Dask workers: a worker that finds the
    # kernel there skips its compile (2-9 s; benchmarks/results/sweep.md).
    _chunk.enable_compile_cache(_chunk.default_cache_dir())
    if multiprocessing.parent_process() is not None:  # a pool's worker, never a caller
        import atexit

        atexit.register(_leave_without_teardown)  # registered last: runs first at the exit


def _leave_without_teardown() -> None:
    """A worker's last act: leave without the interpreter's shutdown. By the time a worker
    exits, every result it computed was sent (the pool's result queue writes synchronously)
    and the sweep is joining it: tearing down JAX and XLA's objects would only keep the
    sweep's end waiting (0.8 s of BD-10k's pool shutdown). Exit status 0: the pool reads
    no worker's status (a worker that dies mid-task is seen by its sentinel, and that
    path never reaches the exit handlers)."""
    flush_std_streams()
    os._exit(0)


class _SigintIgnored:
    """SIGINT ignored while worker processes are spawned: a spawned interpreter keeps an
    ignored SIGINT, so a Ctrl-C while the workers import JAX cannot raise in them (the parent
    turns its own SIGINT back on at once and handles the Ctrl-C)."""

    def __enter__(self):
        import signal
        import threading

        self.old = None
        if threading.current_thread() is threading.main_thread():
            self.old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        return self

    def __exit__(self, *exc):
        import signal

        if self.old is not None:
            signal.signal(signal.SIGINT, self.old)
        return False


# The guard of a local pool: a tiny interpreter (no JAX, starts in milliseconds) that reads the
# workers' pids on its stdin. Its stdin reaches end-of-file when the sweep ends in any way,
# SIGKILL included (only the sweep holds the write end); unless the sweep said "done" first,
# it then kills the workers that are still there. This covers workers still starting up
# (importing JAX takes seconds), before their own parent-death signal is set.
_GUARD = r"""
import os, signal, sys
pids = set()
for line in sys.stdin:
    line = line.strip()
    if line == "done":
        sys.exit(0)
    if line.isdigit():
        pids.add(int(line))
for pid in pids:
    try:
        with open("/proc/%d/cmdline" % pid, "rb") as fh:
            if b"multiprocessing" not in fh.read():
                continue  # gone, and the pid reused by an unrelated process
    except OSError:
        if os.path.isdir("/proc"):
            continue
    try:
        os.kill(pid, signal.SIGKILL)
    except OSError:
        pass
"""


class _PoolGuard:
    """Kill the pool's workers if this process dies without stopping them (see `_GUARD`)."""

    def __init__(self):
        import subprocess

        self.sent = set()
        try:
            # own session: a Ctrl-C at the terminal does not reach it
            self.proc = subprocess.Popen([sys.executable, "-S", "-c", _GUARD],
                                         stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                         stderr=subprocess.DEVNULL, text=True,
                                         start_new_session=True)
        except OSError:  # pragma: no cover - the workers' own parent-death watch remains
            self.proc = None

    def register(self, pool) -> None:
        if self.proc is None:
            return
        new = set(getattr(pool, "_processes", {}) or {}) - self.sent
        if new:
            try:
                self.proc.stdin.write("".join(f"{p}\n" for p in new))
                self.proc.stdin.flush()
                self.sent |= new
            except OSError:
                pass

    def close(self) -> None:
        if self.proc is None:
            return
        try:
            self.proc.stdin.write("done\n")
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(5.0)
        except Exception:
            self.proc.kill()


def _stop_pool(pool) -> None:
    """Stop a process pool now: cancel what is queued, terminate the workers (a chunk being
    computed is lost; it was not marked done, so `--resume` recomputes it)."""
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        try:
            p.terminate()
        except (OSError, ValueError):
            pass
    deadline = time.monotonic() + 5.0
    for p in procs:
        try:
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(1.0)
        except (OSError, ValueError, AssertionError):
            pass


def _timed_chunk(config: SweepConfig, chunk_index: int):
    """(chunk_index, values, seconds) of one chunk: what every job hands back."""
    t = time.perf_counter()
    values = _chunk.run_chunk(config, chunk_index)
    return chunk_index, values, time.perf_counter() - t


def _worker_run(config_dict: dict, chunk_index: int):
    return _timed_chunk(config_from_json(json.dumps(config_dict, sort_keys=True)), chunk_index)


def default_jobs() -> int:
    """Local worker processes: one per CPU core available to this process (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


def run_sweep(config: SweepConfig, out: str, resume: bool = False, progress: bool = True,
              stop_after_chunks: Optional[int] = None, jobs: Optional[int] = None,
              verified: Optional[dict] = None) -> dict:
    """Run a sweep into the zarr store `out`, streaming every finished chunk to disk.

    **Arguments:**
    - `config`: a `SweepConfig` (`load_config(path)`).
    - `out`: zarr store path; must not exist unless `resume`.
    - `resume`: continue an interrupted store (same config), computing only missing chunks.
    - `progress`: tqdm progress bar with ETA on stderr (only when stderr is a terminal).
    - `stop_after_chunks`: stop (without finalising) after this many chunks were written in
      this call (deterministic interruption, for tests).
    - `jobs`: jobs computing chunks: this process (a thread) and `jobs − 1` worker processes
      (default: one per core; 1 = compute in this process only).
    - `verified`: `storage.verify_store`'s metadata of `out`, when the caller has just checked
      it under the store lock (it is not read again).

    **Returns:** a `SweepSummary` (the data itself: `open_dataset(out)`).
    """
    from jaxdamper.sweep import storage as _storage
    t0 = time.perf_counter()
    # before any worker starts: a sweep stopped at any moment after that can be resumed
    _storage.create_store(out, config, resume=resume, verified=verified)
    done = _storage.done_chunks(out)
    todo = [i for i in range(config.n_chunks) if i not in done]
    if stop_after_chunks is not None:
        todo = todo[:max(0, int(stop_after_chunks))]
    jobs = default_jobs() if jobs is None else max(1, int(jobs))
    jobs = min(jobs, max(1, len(todo)))
    bar = progress_bar(config, len(todo), progress)
    n_pts = 0
    # every chunk computed here and the values small: kept for the finalize (storage.KEEP_BYTES)
    kept = {} if not done and _storage.keeps_values(config) else None
    chunks = _compute(config, todo, jobs)
    try:
        for i, values in chunks:
            _storage.write_chunk(out, config, i, values)
            if kept is not None:
                kept[i] = values
            n = len(values["status"])
            n_pts += n
            if bar is not None:
                bar.update(n)
    finally:
        chunks.close()  # on an interruption: stops the workers now
        if bar is not None:
            bar.close()
    complete = len(_storage.done_chunks(out)) == config.n_chunks
    failures = None
    if complete:
        # a store finalised earlier is left exactly as it is (resume of a finished sweep)
        failures = _storage.finalize(out, config, kept=kept)
    dt = time.perf_counter() - t0
    return SweepSummary(points=config.n_points, chunks=config.n_chunks,
                        chunks_computed=len(todo), chunks_skipped=len(done),
                        points_computed=n_pts, seconds=dt,
                        points_per_s=n_pts / dt if dt > 0 else float("nan"),
                        failures=failures, complete=complete, out=out)


class _env_default:
    """Set an environment variable, unless it is set, for the duration of a `with` block."""

    def __init__(self, name: str, value: str):
        self.name, self.value, self.set = name, value, False

    def __enter__(self):
        if self.name not in os.environ:
            os.environ[self.name], self.set = self.value, True

    def __exit__(self, *exc):
        if self.set:
            os.environ.pop(self.name, None)


def _compute(config: SweepConfig, todo: Sequence[int], jobs: int):
    """Yield (chunk_index, values) as chunks finish; at most 2 chunks in flight per job.

    With `jobs` ≥ 2 this process is one of the jobs: a thread here computes chunks beside
    `jobs − 1` worker processes. This process has JAX imported and its persistent caches on
    already, so its first chunk starts while the workers are still importing JAX (3 s each),
    and one import fewer shares the cores; XLA releases the GIL while a chunk runs, so the
    main thread keeps writing the finished chunks.

    The workers die with this process (see `_die_with_parent`); on an exception here
    (Ctrl-C, SIGTERM turned into `KeyboardInterrupt` by the command line, a failed write) they
    are terminated at once instead of finishing their chunks (the chunk this process is
    computing ends with it: the command line leaves at once, `cli._exit_now`)."""
    if jobs == 1 or len(todo) <= 1:
        for i in todo:
            yield i, _chunk.run_chunk(config, i)
        return
    ctx = multiprocessing.get_context("spawn")
    cdict = config.to_dict()
    guard = _PoolGuard()
    pool = cf.ProcessPoolExecutor(max_workers=jobs - 1, mp_context=ctx,
                                  initializer=_worker_init, initargs=(os.getpid(),))
    here = cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="jaxdamper-chunks")
    finished_ok = False
    pending = {}  # future -> (chunk index, its executor)
    it = iter(todo)

    def submit(executor) -> None:  # the next chunk, if any, to `executor`
        i = next(it, None)
        if i is None:
            return
        if executor is here:
            fut = here.submit(_timed_chunk, config, i)
        else:
            fut = pool.submit(_worker_run, cdict, i)
            guard.register(pool)
        pending[fut] = (i, executor)

    try:
        # the first submissions spawn the workers; they inherit EQX_ON_ERROR=nan (unless set),
        # which makes the kernel cacheable on disk (`jaxdamper.sweep.distributed`). The
        # costliest chunks come first (the cost order): this process, ready first, takes the
        # first of them.
        with _SigintIgnored(), _env_default("EQX_ON_ERROR", "nan"):
            submit(here)
            for _ in range(2 * (jobs - 1)):
                submit(pool)
            submit(here)
        while pending:
            finished, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
            for fut in sorted(finished, key=lambda f: pending[f][0]):
                _, executor = pending.pop(fut)
                try:
                    i, values, _ = fut.result()
                except cf.process.BrokenProcessPool:
                    # a SIGTERM to the whole job (SLURM, PBS) kills the workers too: give this
                    # process's own handler the moment it needs to report the signal instead
                    time.sleep(0.3)
                    raise RuntimeError("a sweep worker process died (killed from outside, or "
                                       "out of memory): the chunks written so far are kept; "
                                       "run again with --resume") from None
                yield i, values
                submit(executor)  # the next chunk to the job that has just finished one
        finished_ok = True
    finally:
        try:
            here.shutdown(wait=finished_ok, cancel_futures=True)
            if finished_ok:
                pool.shutdown(wait=True)
            else:
                _stop_pool(pool)
        finally:
            guard.close()


def progress_bar(config, n_chunks_todo, progress):
    if not progress or not sys.stderr.isatty() or n_chunks_todo == 0:
        return None
    from tqdm import tqdm

    total = min(config.n_points, n_chunks_todo * config.chunk_size)
    return tqdm(total=total, unit="pt", desc="sweep", file=sys.stderr, smoothing=0.1)


@dataclasses.dataclass(frozen=True)
class SweepSummary(MappingResult):
    """What `run_sweep` (and `run_sweep_distributed`) did: `points`, `chunks` of the sweep,
    `chunks_computed` in this call, `chunks_skipped` (done before: resumed),
    `points_computed`, `seconds` (wall), `points_per_s` (points computed in this call / wall
    time), `failures` (points with status != 0 in the whole store, after finalising; None
    while incomplete), `complete`, `out` (the store: `open_dataset(out)` reads it). A
    distributed sweep adds `failed_chunks`, `n_workers`, `workers` (per-worker table) and
    the client's `client_fetch_s`, `client_write_s`. Mapping access as the dict it replaces
    (`s["complete"]`, `s.to_dict()`)."""

    _optional = ("failed_chunks", "n_workers", "workers", "client_fetch_s", "client_write_s")

    points: int
    chunks: int
    chunks_computed: int
    chunks_skipped: int
    points_computed: int
    seconds: float
    points_per_s: float
    failures: Optional[int]
    complete: bool
    out: str
    failed_chunks: Optional[dict] = None
    n_workers: Optional[int] = None
    workers: Optional[Any] = None
    client_fetch_s: Optional[float] = None
    client_write_s: Optional[float] = None


def summary_line(s: dict) -> str:
    """One-line summary of `run_sweep`'s result."""
    fail = "?" if s["failures"] is None else s["failures"]
    state = "complete" if s["complete"] else "incomplete (run again with --resume)"
    return (f"sweep {state}: {s['points']} points in {s['chunks']} chunks "
            f"({s['chunks_computed']} computed, {s['chunks_skipped']} resumed), "
            f"{s['seconds']:.1f} s, {s['points_per_s']:.1f} points/s, failures {fail}")

