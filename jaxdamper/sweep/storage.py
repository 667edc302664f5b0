"""Sweep storage: a zarr store written chunk by chunk, resumable, finalised into a labelled
xarray dataset.

Layout of `PATH.zarr` (zarr v3):

* root attribute `jaxdamper_sweep`: the config (as `SweepConfig.to_dict`), its digest, the
  chunk layout and whether the store is finalised;
* `_chunks/<variable>`: one flat array per variable, points in compute order
  (`config.order_index`), zarr chunk = sweep chunk, so every sweep chunk owns its own files
  and chunks can be written by independent processes without locking;
* `_chunks/done`: uint8 `[n_chunks]`, one zarr chunk per sweep chunk, set to 1 only after the
  chunk's data is on disk. zarr's local store writes each file atomically (temp file +
  rename), so a kill at any moment leaves a chunk either done or missing, never half-marked;
* after `finalize`: the dataset variables at the root, one dimension per grid parameter
  (coordinates = the grid values, `units` attributes), readable with `xarray.open_zarr(PATH)`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import sys
import warnings
from typing import Optional

import numpy as np

from jaxdamper._atomic import atomic_path

ATTR = "jaxdamper_sweep"
PROVENANCE_ATTR = "provenance"  # jaxdamper.provenance.provenance(config): versions + config
FORMAT = 1
_INT_VARS = ("n_steps", "status")


def _zarr():
    import zarr

    return zarr


def _fill(var):
    return -1 if var in _INT_VARS else np.nan


def _dtype(var):
    return "int64" if var in _INT_VARS else "float64"


def create_store(path: str, config, resume: bool, verified: Optional[dict] = None) -> None:
    """Create the store for `config` at `path`, or check an existing one when `resume`.

    A new store is built under a temporary name and renamed into place, so a store that
    exists is always complete in its layout. Without `resume` an existing path is an error
    (nothing already computed is overwritten); with `resume` the store must pass
    `verify_store` (same format and config, every array it needs intact), else `ValueError`
    says what is wrong and nothing is written. `verified`: the metadata `verify_store` has
    just returned for this store and config, under the same store lock (the CLI checks a store
    before any work starts): it is not verified a second time.
    """
    zarr = _zarr()
    if os.path.lexists(path):
        if not resume:
            raise ValueError(f"output {path!r} already exists: pass --resume to continue it, or "
                             f"choose another --out")
        meta = verified if verified is not None else verify_store(path, config)
        if not meta.get("finalized"):
            repair_damaged(path, config, meta["damaged_chunks"])
        return
    from jaxdamper.provenance import provenance

    _WRITING.clear()  # a new store at this path: no array opened before is its own
    parent = os.path.dirname(os.path.abspath(path))
    os.makedirs(parent, exist_ok=True)
    tmp = os.path.join(parent, f".{os.path.basename(path)}.creating-{os.getpid()}")
    _remove_stale_temporaries(parent, os.path.basename(path))
    try:
        root = zarr.open_group(tmp, mode="w")
        g = root.create_group("_chunks")
        n, cs = config.n_points, config.chunk_size
        for var in config.variables:
            g.create_array(var, shape=(n,), chunks=(cs,), dtype=_dtype(var),
                           fill_value=_fill(var))
        g.create_array("done", shape=(config.n_chunks,), chunks=(1,), dtype="uint8",
                       fill_value=0)
        g.create_array("checksum", shape=(config.n_chunks,), chunks=(1,), dtype="uint64",
                       fill_value=0)
        g.create_array("order", shape=(n,), chunks=(max(cs, min(n, 1 << 16)),), dtype="int64")
        g["order"][:] = config.order_index
        root.attrs[ATTR] = dict(format=FORMAT, digest=config.digest, config=config.to_dict(),
                                n_points=n, n_chunks=config.n_chunks, chunk_size=cs,
                                finalized=False)
        root.attrs[PROVENANCE_ATTR] = provenance(config.to_dict())
        os.rename(tmp, path)
    finally:
        if os.path.exists(tmp):
            shutil.rmtree(tmp)


def _remove_stale_temporaries(parent: str, name: str) -> None:
    """Remove `.NAME.creating-PID` folders left by a creation that was killed (SIGKILL): the
    store never appeared under its name, so nothing in them was ever reported as written."""
    prefix = f".{name}.creating-"
    for entry in os.listdir(parent):
        if not entry.startswith(prefix) or not entry[len(prefix):].isdigit():
            continue
        pid = int(entry[len(prefix):])
        if pid != os.getpid():
            try:
                os.kill(pid, 0)
                continue  # a live process is creating it
            except ProcessLookupError:
                pass
            except PermissionError:
                continue
        shutil.rmtree(os.path.join(parent, entry), ignore_errors=True)


def _damaged(path: str, what: str) -> ValueError:
    return ValueError(f"store {path!r} is damaged: {what}; it is left untouched (run the sweep "
                      f"into a new --out)")


def _array_meta(path: str, name: str):
    """The zarr.json of array `name` (relative to the store root), read from disk (not from
    consolidated metadata, which would hide a deleted array), or None."""
    file = os.path.join(path, *name.split("/"), "zarr.json")
    try:
        with open(file) as fh:
            meta = json.load(fh)
    except (OSError, ValueError):
        return None
    return meta if meta.get("node_type") == "array" else None


def verify_store(path: str, config) -> dict:
    """Check that the store at `path` can be resumed (or is finished) for `config`: format,
    config digest, chunk layout, every array it needs (on disk, with its shape and type), the
    compute order, and the data of every chunk marked done. **Returns:** the store's metadata;
    raises `ValueError` naming what is wrong (a damaged store is never overwritten)."""
    if not os.path.isdir(path):
        raise ValueError(f"{path!r} is not a jaxdamper sweep store (not a folder)")
    meta = read_meta(path)
    if meta.get("format") != FORMAT:
        raise ValueError(f"store {path!r} has format {meta.get('format')!r}; this version of "
                         f"jaxdamper reads format {FORMAT}: use another --out")
    if meta.get("digest") not in _digests(config, meta):
        raise ValueError(f"output {path!r} was made by a different sweep config"
                         f"{_config_difference(meta.get('config'), config)} (digest "
                         f"{meta.get('digest')} != {config.digest}): use another --out")
    if meta.get("chunk_size") != config.chunk_size and isinstance(meta.get("chunk_size"), int):
        raise ValueError(f"output {path!r} was written with chunk_size = {meta['chunk_size']}, "
                         f"the config (or --chunk-size) gives {config.chunk_size}: resume it "
                         f"with --chunk-size {meta['chunk_size']} (the chunk size does not "
                         f"change the results, only the store's layout)")
    for key, want in (("n_points", config.n_points), ("n_chunks", config.n_chunks),
                      ("chunk_size", config.chunk_size)):
        if meta.get(key) != want:
            raise _damaged(path, f"its {key} is {meta.get(key)!r}, the config gives {want}")
    n = config.n_points
    wanted = [(v, (n,), _dtype(v)) for v in config.variables]
    wanted += [("done", (config.n_chunks,), "uint8"), ("order", (n,), "int64")]
    for name, shape, dtype in wanted:
        m = _array_meta(path, f"_chunks/{name}")
        if m is None:
            raise _damaged(path, f"array _chunks/{name} is missing")
        if tuple(m.get("shape", ())) != shape or m.get("data_type") != dtype:
            raise _damaged(path, f"array _chunks/{name} has shape {tuple(m.get('shape', ()))} "
                                 f"and type {m.get('data_type')}, expected {shape} {dtype}")
    zarr = _zarr()
    g = zarr.open_group(path, mode="r", use_consolidated=False)["_chunks"]
    if not np.array_equal(g["order"][:], config.order_index):
        raise _damaged(path, "its compute order (_chunks/order) differs from the config's")
    try:
        done = np.flatnonzero(g["done"][:])
    except Exception as e:  # a truncated or garbled done-marker file
        raise _damaged(path, f"its done markers (_chunks/done) cannot be read "
                             f"({type(e).__name__})") from None
    sums = _checksums(path, g)
    bad = damaged_chunks(path, config, done, g, sums)
    if meta.get("finalized"):
        if bad:
            raise _damaged(path, _bad_line(bad))
        for name in tuple(config.dims) + tuple(config.variables):
            m = _array_meta(path, name)
            want = (len(config.coords[config.dims.index(name)]),) if name in config.dims \
                else tuple(config.shape)
            if m is None or tuple(m.get("shape", ())) != want:
                raise _damaged(path, f"the finished dataset's array {name!r} is missing or has "
                                     f"the wrong shape")
        _check_finished_data(path, config, g, sums)
    meta = dict(meta, damaged_chunks=bad)
    return meta


# keys a store written by an older version has in its config and digest, which change no
# value (`jaxdamper.toml_io.DEPRECATED_KEYS`): such a store resumes under the config without
# them
LEGACY_DIGEST_KEYS = ("n_per_period",)


def _digests(config, meta) -> tuple:
    """The digests a store made for `config` may carry: the current one, and the one an older
    version wrote with the legacy keys its stored config records."""
    stored = meta.get("config") if isinstance(meta.get("config"), dict) else {}
    legacy = {k: stored[k] for k in LEGACY_DIGEST_KEYS if k in stored}
    return (config.digest, config.digest_with(**legacy)) if legacy else (config.digest,)


def _config_difference(stored, config) -> str:
    """`: its input differs` / `: key periods differs (2.0 → 3.0)`: the first key in which a
    store's config differs from `config` (empty when it cannot be told)."""
    if not isinstance(stored, dict):
        return ""
    now = config.to_dict()
    for k in sorted(set(stored) | set(now)):
        if k in ("title", "chunk_size") + LEGACY_DIGEST_KEYS:
            continue
        if stored.get(k) != now.get(k):
            if k == "grid" or k == "base" or isinstance(now.get(k), (list, dict)):
                return f": its {k} differs"
            return f": its {k} is {stored.get(k)!r}, the config gives {now.get(k)!r}"
    if str(now.get("input", "")).startswith("csv:"):
        return f": the content of its input file {str(now.get('input'))[4:]!r} differs"
    return ""


def damaged_chunks(path: str, config, done, g=None, sums="read") -> dict:
    """{chunk index: what is wrong} for the chunks marked done whose data is missing, cannot
    be read (a truncated or garbled file) or fails its checksum (`chunk_checksum`)."""
    zarr = _zarr()
    if g is None:
        g = zarr.open_group(path, mode="r", use_consolidated=False)["_chunks"]
    bad = {}
    for var in _INT_VARS:  # never equal to the fill value once written, so always on disk
        for i in done:
            if not os.path.exists(os.path.join(path, "_chunks", var, "c", str(int(i)))):
                bad.setdefault(int(i), f"its {var} data is missing")
    has_sums = _array_meta(path, "_chunks/checksum") is not None
    if isinstance(sums, str):  # not given: read them (`_checksums`)
        sums = _checksums(path, g)
    todo = [int(i) for i in done if int(i) not in bad]
    for i, arrays in _chunk_arrays(g, config, todo, bad):
        if has_sums:
            want = None if sums is None else int(sums[i])
            if not want or chunk_checksum(config, arrays) != want:
                bad[i] = "its data fails its checksum"
    return bad


# points read at once when the done chunks are verified: each variable is read in runs of
# consecutive chunks of about this many points (one zarr call a run, not one a chunk: the
# finished 10^6-point store's 7,813 chunks took 333 s chunk by chunk), so memory stays bounded
VERIFY_POINTS = 1 << 20


def _chunk_arrays(g, config, chunks, bad):
    """Yield `(chunk index, {variable: its values})` for the sorted `chunks`, reading runs of
    consecutive chunks together; a run that cannot be read is read again chunk by chunk, so
    the damaged chunk is the one named in `bad`."""
    cs = config.chunk_size
    per_run = max(1, VERIFY_POINTS // cs)
    runs, run = [], []
    for i in sorted(chunks):
        if run and (i != run[-1] + 1 or len(run) >= per_run):
            runs.append(run)
            run = []
        run.append(i)
    if run:
        runs.append(run)
    for run in runs:
        lo = run[0] * cs
        hi = run[-1] * cs + len(config.chunk_points(run[-1]))
        try:
            block = {v: g[v][lo:hi] for v in config.variables}
        except Exception:
            block = None
        for i in run:
            a = i * cs - lo
            b = a + len(config.chunk_points(i))
            if block is not None:
                yield i, {v: block[v][a:b] for v in config.variables}
                continue
            try:
                arrays = {v: g[v][i * cs:i * cs + b - a] for v in config.variables}
            except Exception as e:
                bad[i] = f"its data cannot be read ({type(e).__name__})"
                continue
            yield i, arrays


def _checksums(path: str, g):
    """The chunks' checksums, or None (a store made before them, or an unreadable array)."""
    if _array_meta(path, "_chunks/checksum") is None:
        return None
    try:
        return g["checksum"][:]
    except Exception:
        return None


def _bad_line(bad: dict) -> str:
    first = min(bad)
    more = f" ({len(bad)} such chunks: {', '.join(map(str, sorted(bad)[:10]))}" \
           f"{', …' if len(bad) > 10 else ''})" if len(bad) > 1 else ""
    return f"chunk {first} is marked done but {bad[first]}{more}"


def _check_finished_data(path: str, config, g, sums=None) -> None:
    """A finished store: every array of the dataset readable and equal to the verified chunk
    data it was made from (a truncated or edited file of the dataset is named).

    With the chunks' checksums (`sums`, already checked against the chunk data by
    `damaged_chunks`), each chunk's values are gathered from the dataset and hashed: equal
    checksums are equal values, and the chunk data is not read a second time (that re-read was
    most of a finished 10⁶-point store's resume). Without them, or where the whole dataset
    would not fit in `FINISHED_CHECK_BYTES`, variable by variable against the chunk data."""
    zarr = _zarr()
    root = zarr.open_group(path, mode="r", use_consolidated=False)
    order = g["order"][:]

    def dataset(var):
        try:
            return np.asarray(root[var][...]).reshape(-1)
        except Exception as e:
            raise _damaged(path, f"the finished dataset's array {var!r} cannot be read "
                                 f"({type(e).__name__})") from None

    def differs(var):
        return _damaged(path, f"the finished dataset's array {var!r} differs from the chunks "
                              f"it was made from")

    if sums is not None and len(config.variables) * config.n_points * 8 <= FINISHED_CHECK_BYTES:
        data = {v: dataset(v) for v in config.variables}
        cs = config.chunk_size
        for i in range(config.n_chunks):
            idx = order[i * cs:i * cs + len(config.chunk_points(i))]
            arrays = {v: data[v][idx] for v in config.variables}
            if chunk_checksum(config, arrays) != int(sums[i]):
                # name the variable: compare this chunk's values one by one (a small read)
                for v in config.variables:
                    kept = g[v][i * cs:i * cs + len(idx)]
                    if not np.array_equal(arrays[v], kept, equal_nan=kept.dtype.kind == "f"):
                        raise differs(v)
                raise differs(config.variables[0])
        return
    for var in config.variables:
        data = dataset(var)
        flat = np.empty(config.n_points, dtype=_dtype(var))
        flat[order] = g[var][:]
        if not np.array_equal(data, flat, equal_nan=flat.dtype.kind == "f"):
            raise differs(var)


# the largest dataset (all variables, 8 bytes a value) a finished store's check holds at once
# to compare it with the chunks' checksums (10⁶ points of 11 variables: 88 MB)
FINISHED_CHECK_BYTES = 1 << 30


def repair_damaged(path: str, config, bad: dict) -> None:
    """Unmark the damaged chunks of an unfinished store (they are then recomputed), saying so
    in one line on stderr."""
    if not bad:
        return
    zarr = _zarr()
    g = zarr.open_group(path, mode="r+")["_chunks"]
    for i in bad:
        g["done"][int(i)] = 0
    print(f"jaxdamper: store {path!r}: {_bad_line(bad)}: recomputing "
          f"{'it' if len(bad) == 1 else 'them'}", file=sys.stderr)


def read_meta(path: str) -> dict:
    """The store's `jaxdamper_sweep` attribute (ValueError if `path` is not a sweep store)."""
    zarr = _zarr()
    try:
        root = zarr.open_group(path, mode="r", use_consolidated=False)
        meta = dict(root.attrs[ATTR])
    except Exception:
        raise ValueError(f"{path!r} is not a jaxdamper sweep store") from None
    return meta


# The arrays of the store written last, opened once for all its chunks: (absolute path, config
# digest) -> {name: zarr.Array}. Opening the group and its arrays read their metadata from disk
# each time: 0.7 of the 3.0 CPU-s that BD-10k's 79 chunk writes took, on the process that the
# workers' cores are shared with. A store is only ever re-created with a new digest or through
# `create_store`, which forgets them.
_WRITING: dict = {}


def _arrays_for_writing(path: str, config) -> dict:
    key = (os.path.abspath(path), config.digest)
    arrays = _WRITING.get(key)
    if arrays is None or not os.path.isdir(os.path.join(path, "_chunks")):
        g = _zarr().open_group(path, mode="r+")["_chunks"]
        names = (*config.variables, "done") + (("checksum",) if "checksum" in g else ())
        arrays = {name: g[name] for name in names}
        _WRITING.clear()
        _WRITING[key] = arrays
    return arrays


def write_chunk(path: str, config, chunk_index: int, values: dict) -> None:
    """Write one chunk's values (as `run_chunk` returns them), then its done marker."""
    pts = config.chunk_points(chunk_index)
    n = len(pts)
    missing = [v for v in config.variables if v not in values]
    if missing:
        raise ValueError(f"chunk {chunk_index} values lack variable {missing[0]!r}")
    g = _arrays_for_writing(path, config)
    start = chunk_index * config.chunk_size
    arrays = {}
    for var in config.variables:
        arr = np.asarray(values[var])
        if arr.shape != (n,):
            raise ValueError(f"chunk {chunk_index} variable {var!r} has shape {arr.shape}: "
                             f"expected ({n},)")
        arrays[var] = arr.astype(_dtype(var))
    for var, arr in arrays.items():
        g[var][start:start + n] = arr
    if "checksum" in g:  # stores made before per-chunk checksums have none
        g["checksum"][chunk_index] = chunk_checksum(config, arrays)
    g["done"][chunk_index] = 1


def chunk_checksum(config, arrays: dict) -> int:
    """64-bit BLAKE2b of a chunk's values as stored (every variable, in dataset order, in its
    stored type): written beside the chunk, checked by `verify_store` on `--resume`. Never 0
    (the fill value of a chunk that has none)."""
    h = hashlib.blake2b(digest_size=8)
    for var in config.variables:
        h.update(var.encode())
        h.update(np.ascontiguousarray(arrays[var], dtype=_dtype(var)).tobytes())
    return int.from_bytes(h.digest(), "little") or 1


def done_chunks(path: str) -> set:
    """Indices of the chunks whose values are complete on disk."""
    zarr = _zarr()
    if not os.path.exists(path):
        return set()
    done = zarr.open_group(path, mode="r", use_consolidated=False)["_chunks"]["done"][:]
    return set(int(i) for i in np.flatnonzero(done))


# A sweep whose values (every variable of every point) take at most this many bytes keeps
# them in its process as the chunks arrive, and `finalize` writes the labelled dataset from
# them instead of reading back every chunk it has just written (0.55 of the 0.93 CPU-s of
# BD-10k's finalize: 790 small files); a larger one is read back one variable at a time, so
# memory stays flat at any size.
KEEP_BYTES = 1 << 26


def keeps_values(config) -> bool:
    """Whether a sweep of `config` keeps its values for `finalize` (`KEEP_BYTES`)."""
    return config.n_points * len(config.variables) * 8 <= KEEP_BYTES


def finalize(path: str, config, kept: Optional[dict] = None) -> int:
    """Write the labelled dataset (one dimension per grid parameter) at the store's root.

    Reads one variable at a time (memory: a few arrays of the grid's size, 8 bytes a point).
    `kept`: {chunk index: the values given to `write_chunk`} for every chunk of the sweep,
    kept in memory by a sweep that computed them all (`keeps_values`): the dataset is then
    written from them, the same values as read back (`write_chunk` stores them in the same
    types), without reading the chunks again.
    **Returns:** the number of failed points (status != 0).
    """
    import xarray as xr

    from jaxdamper.metrics import UNITS
    from jaxdamper.sweep.config import LONG_NAMES, PARAM_UNITS

    # a host's sweep config may name the units of its own parameters and metrics
    param_units = {**PARAM_UNITS, **getattr(config, "param_units", {})}
    units = {**UNITS, **getattr(config, "metric_units", {})}
    zarr = _zarr()
    meta = read_meta(path)
    if meta.get("finalized"):  # finished earlier: leave every byte as it is
        return int(meta.get("failures", 0))
    done = done_chunks(path)
    if len(done) != config.n_chunks:
        raise ValueError(f"{path!r} is incomplete ({len(done)} of {config.n_chunks} chunks "
                         f"done): run the sweep again with --resume")
    g = zarr.open_group(path, mode="r")["_chunks"]
    order = g["order"][:]
    coords = {}
    for name, c in zip(config.dims, config.coords):
        coords[name] = xr.Variable((name,), np.asarray(c),
                                   attrs=dict(units=param_units.get(name, "1")))
    failures = 0
    first = True
    from_memory = kept is not None and len(kept) == config.n_chunks
    for var in config.variables:
        flat = np.empty(config.n_points, dtype=_dtype(var))
        if from_memory:  # the chunks in store order, cast to the stored type by `flat`
            flat[order] = np.concatenate([np.asarray(kept[i][var])
                                          for i in range(config.n_chunks)])
        else:
            flat[order] = g[var][:]
        data = flat.reshape(config.shape)
        if var == "status":
            failures = int(np.count_nonzero(data))
        ds = xr.Dataset({var: (config.dims, data, _var_attrs(var, units, param_units,
                                                              LONG_NAMES))}, coords=coords)
        if first:
            ds.attrs.update(title=config.title or "jaxdamper sweep", model=config.model,
                            input=config.input, periods=config.periods,
                            config_digest=config.digest,
                            base=json.dumps(dict(config.base)),
                            solver=config.solver, rtol=config.rtol, atol=config.atol,
                            status_codes="0 success, 1 max steps, 2-13 other diffrax result "
                                         "codes, 100 non-finite metric")
        ds.to_zarr(path, mode="a", consolidated=False, zarr_format=3)
        first = False
    root = zarr.open_group(path, mode="r+")
    meta["finalized"] = True
    meta["failures"] = failures
    root.attrs[ATTR] = meta
    if PROVENANCE_ATTR not in root.attrs:  # a store made before provenance was recorded
        from jaxdamper.provenance import provenance

        root.attrs[PROVENANCE_ATTR] = provenance(config.to_dict())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "consolidated metadata is not part of zarr v3 spec"
        zarr.consolidate_metadata(path)
    return failures


def _var_attrs(var, units, param_units, long_names):
    if var.startswith("d_") and "_d_" in var[2:]:
        metric, param = var[2:].split("_d_", 1)
        return dict(units=f"({units.get(metric, '1')})/({param_units.get(param, '1')})",
                    long_name=f"d {metric} / d {param} (forward mode, absolute, SI)",
                    note="not meaningful where the valve chatters irregularly (valve_openings "
                         "changes with the parameter): there the metric is not smooth")
    return dict(units=units.get(var, "1"), long_name=long_names.get(var, var))


def open_dataset(path: str):
    """The finalised sweep as an xarray Dataset (lazy)."""
    import xarray as xr

    meta = read_meta(path)
    if not meta.get("finalized"):
        raise ValueError(f"{path!r} is not finalised yet: run the sweep again with --resume")
    return xr.open_zarr(path)


def export_netcdf(path: str, nc_path: str) -> None:
    """Write the finalised sweep to NetCDF (temp file + rename, so no partial file remains)."""
    ds = open_dataset(path).load()
    # NetCDF attributes must be scalars, strings or lists: store mappings as JSON text
    ds.attrs = {k: (json.dumps(v) if isinstance(v, dict) else v) for k, v in ds.attrs.items()}
    parent = os.path.dirname(os.path.abspath(nc_path))
    os.makedirs(parent, exist_ok=True)
    with atomic_path(nc_path) as tmp:
        ds.to_netcdf(tmp)


class StoreBusy(ValueError):
    """Another process holds the store's lock (two sweeps on one --out)."""


@contextlib.contextmanager
def store_lock(path: str):
    """Hold `.NAME.lock` beside the store `path` (an exclusive `flock`, released by the kernel
    when the process ends, however it ends) for the whole run: a second sweep on the same
    --out is refused at once, before it reads, creates or cleans up anything (issue 23: the
    loser removed the winner's temporary folder)."""
    import fcntl

    parent = os.path.dirname(os.path.abspath(path))
    lock = os.path.join(parent, f".{os.path.basename(os.path.abspath(path))}.lock")
    os.makedirs(parent, exist_ok=True)
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError:  # a read-only folder: no sweep can write there either
            yield
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                other = os.read(fd, 32).decode(errors="replace").strip() or "?"
            finally:
                os.close(fd)
            raise StoreBusy(f"another jaxdamper sweep (pid {other}) is writing {path!r}: wait "
                            f"for it to end, or choose another --out") from None
        # the file may have been removed by its last holder between our open and flock
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(lock))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        yield
    finally:
        try:
            os.remove(lock)
        except OSError:
            pass
        os.close(fd)
