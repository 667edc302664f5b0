"""Atomic output files: write to a temporary name beside the target, then rename.

A run killed mid-write leaves no partial file that looks complete (docs/cli.md), only the
temporary, which is removed on any error.
"""

from __future__ import annotations

import contextlib
import os


@contextlib.contextmanager
def atomic_path(path: str, suffix: str = ""):
    """Yield a temporary path next to `path`; on success rename it to `path`.

    `suffix` is appended to the temporary name for writers that infer the format from it
    (e.g. matplotlib's `.png`).
    """
    parent = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(parent, f".{os.path.basename(path)}.tmp-{os.getpid()}{suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


@contextlib.contextmanager
def atomic_paths(*paths: str):
    """`atomic_path` for files that belong together (a CSV and its `.meta.json` sidecar):
    yield one temporary per path; only when every one was written are they renamed, the last
    path first, so a failure leaves none of them (issue 23: a failed sidecar left the CSV)."""
    tmps = [os.path.join(os.path.dirname(os.path.abspath(p)),
                         f".{os.path.basename(p)}.tmp-{os.getpid()}") for p in paths]
    done = []
    try:
        yield tmps
        for tmp, path in reversed(list(zip(tmps, paths))):
            os.replace(tmp, path)
            done.append(path)
    except BaseException:
        if len(done) < len(paths):  # some renamed, not all: take them back
            for path in done:
                if os.path.exists(path):
                    os.remove(path)
        raise
    finally:
        for tmp in tmps:
            if os.path.exists(tmp):
                os.remove(tmp)


def write_csv_with_sidecar(write_csv, path: str, meta) -> None:
    """`write_csv(tmp)` and `meta` (e.g. `jaxdamper.provenance.provenance(config)`) as JSON in
    `PATH.meta.json` (the README's sidecar), both or neither: a failure of either leaves no
    file under either name, and an earlier file under the name as it was."""
    import json

    with atomic_paths(path, path + ".meta.json") as (tmp_csv, tmp_meta):
        write_csv(tmp_csv)
        with open(tmp_meta, "w") as fh:
            json.dump(meta, fh, indent=1, default=str)
