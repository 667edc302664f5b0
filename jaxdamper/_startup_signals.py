"""Signals while the `jaxdamper` program starts (issue 23: "one signal path for every command").

Importing jaxdamper imports JAX, which takes seconds; a Ctrl-C or `timeout`'s SIGTERM in that
window used to get Python's default behaviour: a KeyboardInterrupt traceback, or death by
SIGTERM with no line on stderr. When this process *is* the program (the `jaxdamper` script or
`python -m jaxdamper`), the package installs these handlers before anything heavy: nothing has
been computed yet, so they say so in one line and leave at once with 130 / 143. The command line
(`jaxdamper.cli`) replaces them with its own safe-point handlers as soon as it runs. A library
import (`import jaxdamper` in a user's script, pytest) is left untouched, and so is a signal the
parent ignores (`nohup`, a background shell job).
"""

from __future__ import annotations

import os
import signal
import sys


def is_program() -> bool:
    """True when this process is the `jaxdamper` program (its script or `python -m`)."""
    argv0 = os.path.basename(sys.argv[0]) if sys.argv else ""
    if argv0 in ("jaxdamper", "jaxdamper.exe"):
        return True
    orig = list(getattr(sys, "orig_argv", ()))
    return any(a == "-m" and b.split(".")[0] == "jaxdamper" for a, b in zip(orig, orig[1:]))


def flush_std_streams() -> None:
    """Flush stdout and stderr before an `os._exit`, which skips the interpreter's own flush; a
    closed or missing stream is passed over."""
    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError):
            pass


def _leave(signum, frame):  # pragma: no cover - runs in a child process (tests spawn one)
    code, what = ((143, "terminated (SIGTERM)") if signum == signal.SIGTERM else
                  (130, "interrupted"))
    try:
        os.write(2, f"jaxdamper: {what} while starting: nothing was computed\n".encode())
    finally:
        os._exit(code)


def install() -> None:
    """Install `_leave` for SIGINT and SIGTERM if this process is the program and the signal is
    at its default (not ignored)."""
    if not is_program():
        return
    try:
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, _leave)
        if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
            signal.signal(signal.SIGTERM, _leave)
    except ValueError:  # not the main thread (an embedding host): keep its handlers
        pass


def is_startup_handler(handler) -> bool:
    return handler is _leave
