"""Helpers shared by the subcommands: parameters from `--params`/`--set`, JSON output."""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile

from jaxdamper.params import Params, params_from_mapping
from jaxdamper.toml_io import read_toml, reject_unknown  # noqa: F401  (re-exported for the subcommands)


class UsageError(Exception):
    """Bad command-line input; reported as one line, exit status 2."""


def add_param_options(p) -> None:
    p.add_argument("--params", metavar="FILE.toml", help="flat TOML table name = value (SI)")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   help="override one parameter (repeatable)")


def parse_set_pairs(pairs) -> dict:
    out = {}
    for item in pairs:
        if "=" not in item:
            raise UsageError(f"--set {item!r} is malformed: use NAME=VALUE")
        name, _, text = item.partition("=")
        name = name.strip()
        try:
            value = float(text)
        except ValueError:
            raise UsageError(f"--set {name}={text!r}: value must be a number") from None
        if math.isnan(value):
            raise UsageError(f"--set {name}=nan: value must be a finite number")
        out[name] = value
    return out


def params_from_args(args, extra=None, use_set: bool = True) -> Params:
    """Reference set, then `--params FILE`, then `--set` pairs (unless `use_set` is False,
    when they name something else, e.g. dimensionless groups), then `extra`."""
    values = {}
    if getattr(args, "params", None):
        table = read_toml(args.params)
        for k, v in table.items():
            if isinstance(v, dict):
                raise UsageError(f"--params {args.params}: {k!r} is a table; the file must be flat")
        values.update(table)
    if use_set:
        values.update(parse_set_pairs(getattr(args, "set", []) or []))
    if extra:
        values.update(extra)
    return params_from_mapping(values)


def print_json(obj) -> None:
    """One JSON object on stdout, or nothing: the text is built first, so a value that cannot be
    written (NaN, inf) raises before half an object is printed."""
    if hasattr(obj, "to_dict"):  # a typed result (`jaxdamper.results.MappingResult`)
        obj = obj.to_dict()
    try:
        text = json.dumps(obj, allow_nan=False)
    except ValueError:
        bad = [k for k, v in obj.items() if isinstance(v, float) and not math.isfinite(v)] \
            if isinstance(obj, dict) else []
        raise UsageError("the result is not finite" + (f" ({', '.join(bad)})" if bad else "")
                         + ": the parameters are outside the range this model can represent"
                         ) from None
    sys.stdout.write(text + "\n")


# ---- output paths, checked before any work (issue 11) ------------------------------------
def _probe_writable(folder: str, option: str, path: str) -> None:
    """Create and remove a file in `folder` (os.access is blind to read-only mounts and root)."""
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".jaxdamper-probe-")
    except OSError as e:
        raise UsageError(f"{option} {path!r}: cannot write in {folder!r} "
                         f"({e.strerror or e})") from None
    os.close(fd)
    os.remove(probe)


def _existing_ancestor(folder: str) -> str:
    while not os.path.exists(folder):
        up = os.path.dirname(folder)
        if up == folder:
            break
        folder = up
    return folder


def check_output_file(path: str, option: str, suffix: str = "", may_exist: bool = True,
                      create_parents: bool = False) -> None:
    """Refuse, before any solve, an output file that could not be written: wrong suffix, a
    directory, under a file, in a missing or read-only folder, or (unless `may_exist`) already
    there. `create_parents`: missing folders above it will be created (then the nearest
    existing one must be writable)."""
    if not path:
        raise UsageError(f"{option}: the path is empty")
    if suffix and not path.endswith(suffix):
        raise UsageError(f"{option} {path!r}: must be a {suffix} path")
    ap = os.path.abspath(path)
    if os.path.isdir(ap):
        raise UsageError(f"{option} {path!r} is a directory: give a file path")
    if os.path.lexists(ap) and not may_exist:
        raise UsageError(f"{option} {path!r} already exists: remove it or choose another")
    parent = os.path.dirname(ap)
    if not os.path.isdir(parent):
        top = _existing_ancestor(parent)
        if not os.path.isdir(top):
            raise UsageError(f"{option} {path!r}: {top!r} is a file, not a folder")
        if not create_parents:
            raise UsageError(f"output directory {parent!r} does not exist")
        parent = top
    _probe_writable(parent, option, path)
    if os.path.exists(ap) and not os.access(ap, os.W_OK):
        raise UsageError(f"{option} {path!r} exists and is not writable")


def check_output_dir(path: str, option: str, parent_must_exist: bool = False) -> None:
    """Refuse, before any work, an output folder that could not be made or written: a file, a
    folder under a file, or a missing/read-only nearest existing folder; with
    `parent_must_exist`, also a folder whose parent is missing (it is made alone, not with
    its parents)."""
    if not path:
        raise UsageError(f"{option}: the path is empty")
    ap = os.path.abspath(path)
    if parent_must_exist and not os.path.isdir(os.path.dirname(ap)):
        raise UsageError(f"output directory {os.path.dirname(ap)!r} does not exist")
    if os.path.exists(ap) and not os.path.isdir(ap):
        raise UsageError(f"{option} {path!r} exists and is not a folder")
    top = _existing_ancestor(ap)
    if not os.path.isdir(top):
        raise UsageError(f"{option} {path!r}: {top!r} is a file, not a folder")
    _probe_writable(top, option, path)
