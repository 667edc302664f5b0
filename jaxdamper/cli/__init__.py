"""The `jaxdamper` command line (contract: docs/cli.md).

Each subcommand lives in its own module with `add_parser(subparsers)` and `run(args) -> int`.
Every bad-input error is a `ValueError` (or `UsageError`) turned here into exit status 2 and one
line on stderr; no traceback reaches the user.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys

from jaxdamper._startup_signals import flush_std_streams, is_startup_handler

from ._common import UsageError

# subcommand name -> module (imported lazily so `jaxdamper groups` does not pay for dask).
SUBCOMMANDS = {
    "simulate": "._simulate",
    "groups": "._groups",
    "optimum-linear": "._optimum_linear",
    "sweep": "._sweep",
    "sensitivity": "._sensitivity",
    "optimize": "._optimize",
    "figures": "._figures",
    "fit": "._fit",
    "predict": "._predict",
    "vehicle": "._vehicle",
    "dyno": "._dyno",
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse would print usage + exit 2; keep it to one line
        raise UsageError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="jaxdamper", description="Hydraulic damper with blow-off valve (JAX).")
    parser.add_argument("--version", action="store_true",
                        help="print the versions of jaxdamper, jax and diffrax, and exit")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    sub.required = True
    for name, modname in SUBCOMMANDS.items():
        try:
            mod = importlib.import_module(modname, __name__)
        except ModuleNotFoundError as e:  # a subcommand still being built
            if e.name and e.name.startswith(__name__):
                continue
            raise
        mod.add_parser(sub)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM (sent by `timeout`, SLURM, PBS, `kill`): handled like Ctrl-C, exit 143."""


_SIGNAL_SEEN = []   # set by the Python-level handlers when they run in the main thread


def _on_sigterm(signum, frame):
    _SIGNAL_SEEN.append(signum)
    raise Terminated()


def _on_sigint(signum, frame):
    _SIGNAL_SEEN.append(signum)
    raise KeyboardInterrupt


# How long the main thread may hold a signal before the watchdog acts: Python runs a signal's
# handler only between two bytecodes, and a solve is one XLA call that can last minutes.
SIGNAL_GRACE_S = 2.0


def _start_signal_watchdog() -> None:
    """SIGTERM/Ctrl-C while the main thread is inside one long XLA call (a `simulate` of many
    periods, a `vehicle` run, a `--jobs 1` sweep chunk): Python would run the handler only when
    the call returns, minutes later. The C-level handler also writes the signal's number to a
    wakeup pipe (`signal.set_wakeup_fd`); this thread reads it, and if the handler has not run
    within SIGNAL_GRACE_S while it is still ours, the main thread is in C code that writes
    nothing under an output's name (outputs are renamed into place from Python): it says so in
    one line and ends the process with 143/130. A handler that runs in time (the main thread in
    Python) unwinds as usual, and a handler replaced for a while (a Dask cluster starting,
    which defers signals) is left alone."""
    import os
    import signal
    import threading
    import time

    r, w = os.pipe()
    os.set_blocking(w, False)
    try:
        signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    except ValueError:  # not the main thread
        os.close(r)
        os.close(w)
        return
    ours = {signal.SIGTERM: _on_sigterm, signal.SIGINT: _on_sigint}

    def watch():
        while True:
            try:
                data = os.read(r, 64)
            except OSError:
                return
            if not data:
                return
            for sig in data:
                if sig not in ours or signal.getsignal(sig) is not ours[sig]:
                    continue
                deadline = time.monotonic() + SIGNAL_GRACE_S
                while time.monotonic() < deadline:
                    if _SIGNAL_SEEN or signal.getsignal(sig) is not ours[sig]:
                        return  # the main thread handles it (or defers it on purpose)
                    time.sleep(0.02)
                what = "terminated (SIGTERM)" if sig == signal.SIGTERM else "interrupted"
                line = (f"jaxdamper: {what} during a solve: what it was computing is not "
                        f"written; a sweep store keeps its finished chunks (--resume)\n")
                try:
                    os.write(2, line.encode())
                finally:
                    _release_named_semaphores()
                    os._exit(143 if sig == signal.SIGTERM else 130)

    threading.Thread(target=watch, name="jaxdamper-signal-watchdog", daemon=True).start()


# numpy scalar reprs (NumPy 2: `np.float64(0.666667)`) never reach a message (issue 23)
_NP_REPR = re.compile(r"\bnp\.(?:float|int|uint|complex)\d*\(([^()]*)\)|\bnp\.(?:bool_?|str_)"
                      r"\(([^()]*)\)")


def _one_line(e) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    text = _NP_REPR.sub(lambda m: m.group(1) if m.group(1) is not None else m.group(2), text)
    return re.sub(r"\bnp\.(True|False)_", r"\1", text)


def _os_error_line(e: OSError, out=None) -> str:
    """`strerror: 'path'`; an error without a file name (a full disk inside a library's
    write) names the output being written, `out`."""
    what = e.strerror or _one_line(e)
    name = e.filename if e.filename is not None else None
    if name is None and out:
        return f"{what} (while writing {out!r})"
    return f"{what}: {name!r}" if name is not None else what


def version_line() -> str:
    """`jaxdamper X (jax Y, jaxlib Y, diffrax Z, equinox W, numpy V, python U)`."""
    from jaxdamper.provenance import versions

    v = versions()
    rest = ", ".join(f"{k} {v[k]}" for k in v if k != "jaxdamper")
    return f"jaxdamper {v['jaxdamper']} ({rest})"


def _hold_signals() -> None:
    """From here on SIGINT/SIGTERM are ignored: the line is being written and the process is
    about to end (a second Ctrl-C must not interrupt the cleanup with a traceback)."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                signal.signal(sig, signal.SIG_IGN)
            except (OSError, ValueError):
                pass


def _exit_now(code: int) -> None:
    """End the process with `code` without the interpreter's shutdown: after a signal, JAX's
    and XLA's threads may still be running, and tearing them down at interpreter exit
    segfaulted (exit 139 in 6 of 11 signalled simulate/vehicle/sensitivity runs, issue 23).
    Every output was written atomically, so it is complete or absent; flush and go."""
    import os

    flush_std_streams()
    _release_named_semaphores()
    _stop_resource_tracker()
    os._exit(code)


def _stop_resource_tracker() -> None:
    """End multiprocessing's resource tracker (a process a local sweep starts) before this one
    ends, as the interpreter's exit would wait for it: left to notice the closed pipe on its
    own, it outlived the command by a moment."""
    tracker = sys.modules.get("multiprocessing.resource_tracker")
    try:
        if tracker is not None:
            tracker._resource_tracker._stop()
    except Exception:  # pragma: no cover - never let the cleanup stop the exit
        pass


def _release_named_semaphores() -> None:
    """Unlink the named semaphores this process still holds, as the interpreter's exit would.

    A local sweep's process pool holds POSIX named semaphores (the locks of its task and result
    queues), each registered with multiprocessing's resource tracker and unregistered by a
    finaliser when the pool is freed or at interpreter exit. `os._exit` runs no finaliser, so
    a pool still alive at that moment (a Ctrl-C while its workers start, the watchdog's exit
    while the main thread is stuck) left them registered, and the tracker printed "There appear
    to be N leaked semaphore objects" on stderr after the command's one line (a CI failure of
    `test_ctrl_c_while_workers_start_prints_no_worker_traceback`). Only those finalisers run
    here (`SemLock._cleanup`: unlink the name, unregister it); open handles stay valid, and no
    other exit handler runs, so nothing can block or segfault on the way out."""
    mp_util = sys.modules.get("multiprocessing.util")
    if mp_util is None:  # multiprocessing never used: nothing registered
        return
    try:
        from multiprocessing.synchronize import SemLock

        for fin in list(getattr(mp_util, "_finalizer_registry", {}).values()):
            if getattr(fin, "_callback", None) is SemLock._cleanup:
                fin()  # runs once; removes itself from the registry
    except Exception:  # pragma: no cover - never let the cleanup stop the exit
        pass


def _redeliver_swallowed_signals() -> None:
    """A signal's exception raised while Python runs a garbage-collector or finaliser
    callback (JAX's `_xla_gc_callback`) is swallowed ("Exception ignored in …") and the run
    went on (issue 23 probe: killed after a minute). This hook delivers that signal again,
    so the handler runs at the next safe bytecode and the run ends with 130/143."""
    import _thread
    import signal
    import threading

    previous = sys.unraisablehook

    def hook(unraisable):
        exc = unraisable.exc_type
        if exc is not None and issubclass(exc, KeyboardInterrupt):
            sig = signal.SIGTERM if issubclass(exc, Terminated) else signal.SIGINT
            # from another thread, a moment later: raised here it would be swallowed again
            threading.Timer(0.02, _thread.interrupt_main, (sig,)).start()
            return
        previous(unraisable)

    sys.unraisablehook = hook


PIPE_CLOSED = 141  # 128 + SIGPIPE: the reader of stdout left (`| head -0`), as a shell tool


def _persistent_caches() -> None:
    """Keep this command's compiled kernels on disk, as the sweep's workers do: JAX's
    persistent compilation cache and the traced kernels beside it (`jaxdamper._kernel_store`),
    in `JAXDAMPER_JAX_CACHE` (default ~/.cache/jaxdamper/jax; empty: off). A second `simulate`,
    `sensitivity`, `fit` or single-process sweep of the same setting loads what the first one
    compiled (docs/benchmarks.md, "Compiling once"). equinox's runtime checks are host
    callbacks, which no cache can keep: `EQX_ON_ERROR=nan` (unless set) turns them into NaN,
    which every command already reports as a failed solve (status), as in the sweep's workers.
    Only for the program (`as_program`), never inside a caller's process (the package sets
    `EQX_ON_ERROR` when it is imported by the program, before equinox is)."""
    from jaxdamper.sweep.chunk import default_cache_dir, enable_compile_cache

    enable_compile_cache(default_cache_dir())


def main(argv=None) -> int:
    """Run one subcommand. Exit status: 0 success, 2 bad input or an output that cannot be
    written (one line on stderr naming it), 1 a failure while computing (one line), 130 Ctrl-C,
    143 SIGTERM, 141 the reader of stdout left. Set JAXDAMPER_DEBUG=1 to see the traceback of an
    unexpected error.

    Called as the program (`argv` None: the `jaxdamper` script, `python -m jaxdamper`), every
    run leaves the process at once with its exit status (`_exit_now`): when `_main` returns,
    every output is complete (written atomically, workers joined, a Dask cluster closed), and
    the interpreter's own shutdown only collects the objects of JAX, XLA, xarray and
    matplotlib — 1.0–1.6 s of every command (perf of the README's sweep: Python's garbage
    collector and module teardown, no Python frame), and after a signal it segfaulted."""
    as_program = argv is None
    code = _main(argv, as_program)
    if as_program:
        _exit_now(code)
    return code


def _main(argv, as_program: bool) -> int:
    import os
    import signal
    import threading

    argv = sys.argv[1:] if argv is None else argv
    if sys.stdout is None:  # started with stdout closed (`>&-`): say so once, never crash
        sys.stdout = open(os.devnull, "w")
        print("jaxdamper: warning: stdout is closed: what this command prints is lost",
              file=sys.stderr)
    if list(argv[:1]) == ["--version"]:
        print(version_line())
        return 0
    old_term = None
    if threading.current_thread() is threading.main_thread():
        old_term = signal.signal(signal.SIGTERM, _on_sigterm)
        if is_startup_handler(old_term):  # start-up is over: restored to the default at the end
            old_term = signal.SIG_DFL
        if as_program:
            current = signal.getsignal(signal.SIGINT)  # (an ignored SIGINT stays ignored)
            if current is signal.default_int_handler or is_startup_handler(current):
                signal.signal(signal.SIGINT, _on_sigint)
            _redeliver_swallowed_signals()
            _start_signal_watchdog()
    args = None
    if as_program:  # before anything is imported or compiled
        _persistent_caches()
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        return int(args.func(args) or 0)
    except (UsageError, ValueError) as e:
        print(f"jaxdamper: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `jaxdamper groups | head -1`: the reader left, say nothing
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        return PIPE_CLOSED
    except OSError as e:  # full disk, read-only folder, a path that is a directory, ...
        out = next((getattr(args, k) for k in ("out", "plot", "netcdf")
                    if isinstance(getattr(args, k, None), str)), None)
        print(f"jaxdamper: error: {_os_error_line(e, out)}", file=sys.stderr)
        return 2
    except MemoryError:
        print("jaxdamper: error: out of memory: use a smaller grid, chunk_size or --n-save",
              file=sys.stderr)
        return 2
    except Terminated as e:
        if as_program:
            _hold_signals()
        print(f"jaxdamper: terminated (SIGTERM){': ' + str(e) if str(e) else ''}",
              file=sys.stderr)
        return 143
    except KeyboardInterrupt as e:
        if as_program:
            _hold_signals()
        print(f"jaxdamper: interrupted{': ' + str(e) if str(e) else ''}", file=sys.stderr)
        return 130
    except Exception as e:  # a failure while computing: one line, never a traceback
        if os.environ.get("JAXDAMPER_DEBUG"):
            raise
        print(f"jaxdamper: error: {type(e).__name__}: {_one_line(e)}"[:2000], file=sys.stderr)
        return 1
    finally:
        if old_term is not None and not (as_program and signal.getsignal(signal.SIGINT)
                                         is signal.SIG_IGN):
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":
    sys.exit(main())
