"""`jaxdamper sweep CONFIG.toml --out PATH.zarr`: a batched parameter sweep (issue 3)."""

from __future__ import annotations

import functools
import os

from ._common import (
    UsageError,
    _probe_writable,
    check_output_dir,
    check_output_file,
    print_json,
)


def add_parser(sub):
    p = sub.add_parser("sweep", help="batched parameter sweep of a TOML grid into a zarr store")
    p.add_argument("config", metavar="CONFIG.toml", help="sweep definition (see sweeps/)")
    p.add_argument("--out", required=True, metavar="PATH.zarr", help="zarr store to write")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted store: compute only the missing chunks")
    p.add_argument("--plot", metavar="DIR", help="write one heatmap PNG per variable to DIR")
    p.add_argument("--netcdf", metavar="PATH.nc", help="also export the dataset to NetCDF")
    p.add_argument("--jobs", type=int, metavar="N",
                   help="local jobs: this process and N-1 worker processes (default: one per "
                        "CPU core; 1: compute in this process only)")
    p.add_argument("--chunk-size", type=int, metavar="N",
                   help="points per vmapped chunk (overrides the file's chunk_size)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="run on a local Dask cluster of N workers (needs jaxdamper[distributed])")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on the Dask scheduler at ADDRESS (needs jaxdamper[distributed])")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=run)


def _check_outputs(args) -> None:
    """Every output of the sweep checked before any chunk is computed (issue 11)."""
    out = os.path.abspath(args.out)
    if os.path.lexists(out):
        if not args.resume:
            raise UsageError(f"output {args.out!r} already exists: pass --resume to continue "
                             f"it, or choose another --out")
        if not os.path.isdir(out):
            raise UsageError(f"--out {args.out!r} is not a sweep store (not a folder)")
    else:
        check_output_dir(args.out, "--out")
    if args.plot:
        check_output_dir(args.plot, "--plot")
    if args.netcdf:
        if os.path.exists(args.netcdf) and not args.resume:
            raise UsageError(f"--netcdf {args.netcdf!r} already exists: remove it or choose "
                             f"another")
        check_output_file(args.netcdf, "--netcdf", create_parents=True)


def run(args) -> int:
    from jaxdamper._startup_signals import is_program
    from jaxdamper.sweep.config import SweepConfig, load_config

    if is_program() and args.workers is None and args.scheduler is None:
        # this process computes chunks: XLA's pool of one thread (jaxdamper/_xla_pool.py),
        # made before the config's first array creates the backend
        from jaxdamper._xla_pool import one_thread_backend

        one_thread_backend()
    config = load_config(args.config)
    if args.chunk_size is not None:
        if args.chunk_size < 1:
            raise UsageError(f"--chunk-size {args.chunk_size} is invalid: must be >= 1")
        try:  # validated (and capped at the number of points) like the file's chunk_size
            config = SweepConfig.from_dict({**config.to_dict(), "chunk_size": args.chunk_size})
        except ValueError as e:
            raise UsageError(f"--chunk-size {args.chunk_size}: {e}") from None
    if args.jobs is not None and args.jobs < 1:
        raise UsageError(f"--jobs {args.jobs} is invalid: must be >= 1")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers {args.workers} is invalid: must be >= 1")
    _check_outputs(args)
    from jaxdamper.sweep.storage import store_lock

    with store_lock(args.out):  # a second sweep on this --out is refused (exit 2)
        return _run_locked(args, config)


def _run_locked(args, config) -> int:
    from jaxdamper.sweep.pool import run_sweep, summary_line

    meta = None
    if args.resume and os.path.exists(args.out):
        from jaxdamper.sweep.storage import verify_store

        meta = verify_store(args.out, config)  # damaged or foreign: refused, left untouched
        if not meta.get("finalized"):
            _probe_writable(args.out, "--out", args.out)
    progress = not args.no_progress
    if args.workers is not None or args.scheduler is not None:
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise UsageError('--workers/--scheduler need Dask: pip install '
                             '"jaxdamper[distributed]"') from None
        from jaxdamper.sweep.distributed import run_sweep_distributed

        sweep = functools.partial(run_sweep_distributed, workers=args.workers,
                                  scheduler=args.scheduler)
    else:
        sweep = functools.partial(run_sweep, jobs=args.jobs)
    from jaxdamper._startup_signals import is_program

    if is_program():  # the program's own process only: a caller's imports are its own
        _import_ahead(bool(args.plot))
    try:
        # the store was verified above under this command's store lock: not read twice
        summary = sweep(config, args.out, resume=args.resume, progress=progress, verified=meta)
    except KeyboardInterrupt as e:  # Ctrl-C or SIGTERM: say what is kept, exit 130 / 143
        raise type(e)(_kept(args.out, config)) from None
    if summary.get("complete", True):
        if args.netcdf:
            from jaxdamper.sweep.storage import export_netcdf

            export_netcdf(args.out, args.netcdf)
        if args.plot:
            from jaxdamper.sweep.plots import heatmaps
            from jaxdamper.sweep.storage import open_dataset

            heatmaps(open_dataset(args.out), args.plot, config)
    if args.json:
        print_json({k: v for k, v in summary.items() if k != "out"})
    else:
        print(summary_line(summary))
        if "workers" in summary:  # a distributed sweep: per-worker throughput
            from jaxdamper.sweep.distributed import worker_lines

            print("\n".join(worker_lines(summary)))
    return 0


def _import_ahead(plot: bool) -> None:
    """Import what the sweep's last steps need (xarray for the labelled dataset, matplotlib for
    `--plot`) in a thread while the chunks are computed: this process mostly waits for them
    then, and after the last chunk every second is the user's (the imports were 0.8 s of
    BD-10k's end). A daemon thread: it never holds the command up, and a failed import is
    left for the step that needs it to report."""
    import threading

    def load():
        try:
            import xarray  # noqa: F401

            if plot:
                from jaxdamper._mpl import pyplot

                pyplot()
        except Exception:  # pragma: no cover - reported where the module is needed
            pass

    threading.Thread(target=load, name="jaxdamper-import-ahead", daemon=True).start()


def _kept(out, config) -> str:
    """What an interrupted sweep leaves: the chunks on disk, and how to continue."""
    try:
        from jaxdamper.sweep.storage import done_chunks

        n = len(done_chunks(out))
    except Exception:  # the store was not created yet, or cannot be read
        return "nothing was written" if not os.path.exists(out) else f"store {out!r} kept"
    return (f"{n} of {config.n_chunks} chunks are in {out!r}; run the same command with "
            f"--resume to continue")

