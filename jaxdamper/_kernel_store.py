"""Traced kernels kept on disk: a sweep worker that finds its kernel here skips the tracing.

A worker's start on a sweep kernel is, in order, Python tracing of the vmapped solve (6–8 CPU-s
for BD-10k's: JAX batches the two while loops' bodies three and four times over), lowering
(0.6 s) and XLA's compile (5.5 s). JAX's persistent compilation cache removes only the last of
the three for the second and later workers, so every worker, restarted worker and later sweep
paid the tracing again (benchmarks/results/compile.md). This module keeps the *traced and
lowered* kernel — `jax.export`'s serialised StableHLO, JAX's supported, versioned format — next
to the persistent cache, and a process that finds it deserialises it (milliseconds), hands the
StableHLO to XLA, and XLA's executable comes from the persistent cache as before. The compiled
executable itself is never serialised (that path, `serialize_executable`, failed at run time on
one kernel and was reverted: docs/benchmarks.md); what runs is what XLA compiles from the same
StableHLO, so the values are those of the traced kernel bit for bit
(tests/test_kernel_store.py).

**The key** of a stored kernel holds everything its StableHLO depends on: the caller's static
settings (model, input spec with the digest of a CSV's contents, metrics, solver, the fixed
parameters' bytes, …), the arguments' tree structure, shapes and dtypes, the versions of jax,
jaxlib, diffrax and equinox, a digest of the jaxdamper package's source files, the float64 flag
and `EQX_ON_ERROR`. A changed line of the library is a new key, never a stale kernel.

**Concurrency.** The first process to need a kernel takes a file lock (`fcntl.flock`, released
by the OS if the process dies), traces, exports, writes the file atomically and compiles it (so
the persistent cache holds the executable) before it lets go; a second worker waiting on the
lock then loads both instead of tracing and compiling the same kernel beside it.

**Where.** Beside JAX's persistent compilation cache (`jax_compilation_cache_dir`, set by the
sweep's workers and by the tests), in its `jaxdamper-kernels/` folder; without a persistent
cache the store is off and kernels are traced as before. A kernel JAX cannot export (a host
callback, e.g. equinox's runtime errors in `EQX_ON_ERROR=raise` mode) or a file that does not
load falls back to the traced kernel, silently and correctly.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import pathlib
from typing import Any, Callable, Optional

__all__ = ["StoredKernel", "stored_kernel", "store_dir", "source_digest", "spec_digest"]

_SUBDIR = "jaxdamper-kernels"


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
    """SHA-256 over the jaxdamper package's Python sources (paths and contents)."""
    root = pathlib.Path(__file__).parent
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def spec_digest(spec: str) -> str:
    """An input or road spelling as a key: a `csv:PATH` spec carries the file's contents'
    digest (the kernel closes over the samples, not the path)."""
    if isinstance(spec, str) and spec.startswith("csv:"):
        path = spec[4:].split(":")[0]
        try:
            data = pathlib.Path(path).read_bytes()
        except OSError:
            return spec
        return f"{spec}#{hashlib.sha256(data).hexdigest()}"
    return spec


@functools.lru_cache(maxsize=1)
def _environment() -> str:
    import diffrax
    import equinox
    import jax
    import jaxlib

    return repr((jax.__version__, jaxlib.__version__, diffrax.__version__, equinox.__version__,
                 bool(jax.config.jax_enable_x64), os.environ.get("EQX_ON_ERROR", ""),
                 # which integration loop a period solve traces (jaxdamper.solver.lean)
                 os.environ.get("JAXDAMPER_LEAN", ""),
                 jax.default_backend(), source_digest()))


def store_dir() -> Optional[pathlib.Path]:
    """The folder of stored kernels (None: no persistent compilation cache, store off)."""
    import importlib.util

    import jax

    cache = jax.config.jax_compilation_cache_dir
    if not cache or os.environ.get("JAXDAMPER_KERNEL_STORE", "1") == "0":
        return None
    if importlib.util.find_spec("flatbuffers") is None:  # jax.export cannot serialise
        return None
    return pathlib.Path(cache) / _SUBDIR


def _signature(args) -> str:
    import jax
    import numpy as np

    leaves, treedef = jax.tree_util.tree_flatten(args)
    return repr((treedef, [(np.shape(x), str(getattr(x, "dtype", type(x).__name__)))
                           for x in leaves]))


@contextlib.contextmanager
def _locked(path: pathlib.Path):
    import fcntl

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _load(path: pathlib.Path):
    import jax

    try:
        exp = jax.export.deserialize(bytearray(path.read_bytes()))
    except Exception:  # damaged or foreign file: trace instead (and rewrite it)
        return None
    return jax.jit(exp.call)


class StoredKernel:
    """A jitted kernel `fn` whose traced form is kept on disk under `key` (module docstring);
    called like `fn`. Falls back to `fn` where the store is off or the kernel cannot be
    exported."""

    def __init__(self, fn: Callable, key: Any):
        self.fn = fn
        self.key = repr(key)
        self._calls: dict = {}

    def __call__(self, *args):
        sig = _signature(args)
        call = self._calls.get(sig)
        if call is None:
            call = self._calls[sig] = self._prepare(args, sig)
        return call(*args)

    def _prepare(self, args, sig: str) -> Callable:
        folder = store_dir()
        if folder is None:
            return self.fn
        name = hashlib.sha256(f"{self.key}|{sig}|{_environment()}".encode()).hexdigest()[:40]
        path = folder / f"{name}.jaxexport"
        if path.exists():
            call = _load(path)
            if call is not None:
                return call
        with _locked(folder / f"{name}.lock"):
            if path.exists():  # made by another process while this one waited
                call = _load(path)
                if call is not None:
                    return call
            try:
                import jax

                blob = jax.export.export(self.fn)(*args).serialize()
            except Exception:  # not exportable (host callbacks, …): the traced kernel
                return self.fn
            tmp = path.with_suffix(f".tmp{os.getpid()}")
            tmp.write_bytes(blob)
            os.replace(tmp, path)
            call = _load(path)
            if call is None:
                return self.fn
            # compile while holding the lock: the waiting workers then load the executable
            # from the persistent cache instead of compiling the same one beside this one;
            # this process runs that executable (its signature is the one of `sig`)
            return call.lower(*args).compile()


def stored_kernel(fn: Callable, key: Any) -> StoredKernel:
    """`fn` (a jitted kernel fully determined by the hashable `key` and its arguments'
    shapes) with its traced form kept on disk (module docstring)."""
    return StoredKernel(fn, key)
