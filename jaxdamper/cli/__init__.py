"""The `jaxdamper` command line (contract: ../shared/spec/INTERFACE.md).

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
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse would print usage + exit 2; keep it to one line
        raise UsageError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="jaxdamper", description="Hydraulic damper with blow-off valve (JAX).")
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


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        return int(args.func(args) or 0)
    except (UsageError, ValueError) as e:
        print(f"jaxdamper: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("jaxdamper: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
