"""The `jaxdamper` command line (contract: docs/cli.md).

Each subcommand lives in its own module with `add_parser(subparsers)` and `run(args) -> int`.
Every bad-input error is a `ValueError` (or `UsageError`) turned here into exit status 2 and one
line on stderr; no traceback reaches the user.
"""

from __future__ import annotations

import argparse
import importlib
import sys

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


def _on_sigterm(signum, frame):
    raise Terminated()


def _one_line(e) -> str:
    return " ".join(str(e).split()) or type(e).__name__


def _os_error_line(e: OSError) -> str:
    what = e.strerror or _one_line(e)
    name = e.filename if e.filename is not None else None
    return f"{what}: {name!r}" if name is not None else what


def version_line() -> str:
    """`jaxdamper X (jax Y, jaxlib Y, diffrax Z, equinox W, numpy V, python U)`."""
    from jaxdamper.provenance import versions

    v = versions()
    rest = ", ".join(f"{k} {v[k]}" for k in v if k != "jaxdamper")
    return f"jaxdamper {v['jaxdamper']} ({rest})"


def main(argv=None) -> int:
    """Run one subcommand. Exit status: 0 success, 2 bad input or an output that cannot be
    written (one line on stderr naming it), 1 a failure while computing (one line), 130 Ctrl-C,
    143 SIGTERM. Set JAXDAMPER_DEBUG=1 to see the traceback of an unexpected error."""
    import os
    import signal
    import threading

    argv = sys.argv[1:] if argv is None else argv
    if list(argv[:1]) == ["--version"]:
        print(version_line())
        return 0
    old_term = None
    if threading.current_thread() is threading.main_thread():
        old_term = signal.signal(signal.SIGTERM, _on_sigterm)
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
        except (OSError, ValueError):
            pass
        return 1
    except OSError as e:  # full disk, read-only folder, a path that is a directory, ...
        print(f"jaxdamper: error: {_os_error_line(e)}", file=sys.stderr)
        return 2
    except MemoryError:
        print("jaxdamper: error: out of memory: use a smaller grid, chunk_size or --n-save",
              file=sys.stderr)
        return 2
    except Terminated as e:
        print(f"jaxdamper: terminated (SIGTERM){': ' + str(e) if str(e) else ''}",
              file=sys.stderr)
        return 143
    except KeyboardInterrupt as e:
        print(f"jaxdamper: interrupted{': ' + str(e) if str(e) else ''}", file=sys.stderr)
        return 130
    except Exception as e:  # a failure while computing: one line, never a traceback
        if os.environ.get("JAXDAMPER_DEBUG"):
            raise
        print(f"jaxdamper: error: {type(e).__name__}: {_one_line(e)}"[:2000], file=sys.stderr)
        return 1
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":
    sys.exit(main())
