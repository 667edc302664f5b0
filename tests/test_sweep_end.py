"""The end of a sweep, after its last chunk: the labelled dataset written from the values kept in
memory is the one read back from the chunks, and `--plot`'s heatmaps, which share one figure,
are pixel for pixel the ones a new figure per variable draws (the plain way, written out
below). No solve: the chunks' values are made up."""

import os

import numpy as np
import pytest
import xarray as xr

from jaxdamper.sweep.plots import _MARGINS, _maybe_log, heatmaps

PIL = pytest.importorskip("PIL.Image")

SWEEP_TOML = """
model = "full"
input = "sine:0.005:30"
chunk_size = 7
[grid]
d = {{ linspace = [1e-3, 3e-3, {n}] }}
beta = {{ logspace = [1e-10, 1e-8, 4] }}
"""


def test_dataset_from_kept_values_equals_the_one_read_back(tmp_path):
    import shutil

    from jaxdamper.sweep import storage as st
    from jaxdamper.sweep.config import load_config

    (tmp_path / "s.toml").write_text(SWEEP_TOML.format(n=6))  # 24 points, chunks 7 7 7 3
    config = load_config(str(tmp_path / "s.toml"))
    assert config.n_chunks == 4 and len(config.chunk_points(3)) == 3
    rng = np.random.default_rng(1)
    a, b = str(tmp_path / "a.zarr"), str(tmp_path / "b.zarr")
    st.create_store(a, config, resume=False)
    kept = {}
    for i in (2, 0, 3, 1):  # in the order they finish, not their own
        n = len(config.chunk_points(i))
        values = {v: (rng.integers(0, 3, n) if v in ("status", "n_steps")
                      else rng.normal(size=n).astype(np.float32))  # stored as float64
                  for v in config.variables}
        values["energy"][0] = np.nan  # a failed point
        st.write_chunk(a, config, i, values)
        kept[i] = values
    shutil.copytree(a, b)
    fa = st.finalize(a, config, kept=kept)
    fb = st.finalize(b, config)
    assert fa == fb == int(sum(np.count_nonzero(k["status"]) for k in kept.values()))
    da, db = st.open_dataset(a).load(), st.open_dataset(b).load()
    assert da.identical(db)
    for v in config.variables:
        assert da[v].dtype == db[v].dtype and da[v].values.tobytes() == db[v].values.tobytes()
    # and the values are where the grid says: point p of chunk i at its grid position
    flat = {v: np.concatenate([np.asarray(kept[i][v], dtype=da[v].dtype) for i in range(4)])
            for v in config.variables}
    order = np.asarray(config.order_index)
    for v in config.variables:
        np.testing.assert_array_equal(da[v].values.reshape(-1)[order], flat[v])
    assert st.keeps_values(config)


def one_figure_each(ds, out_dir, dims):
    """The reference: a new figure, mesh and colorbar for every variable."""
    from jaxdamper._mpl import pyplot

    plt = pyplot()
    os.makedirs(out_dir, exist_ok=True)
    extra = {d: 0 for d in dims[2:]}
    paths = []
    for var in ds.data_vars:
        da = ds[var].isel(extra) if extra else ds[var]
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
        y, x = ds[dims[0]].values, ds[dims[1]].values
        mesh = ax.pcolormesh(x, y, np.asarray(da.transpose(dims[0], dims[1]).values,
                                              dtype=float), shading="nearest")
        fig.colorbar(mesh, ax=ax, label=f"{var} [{da.attrs.get('units', '')}]")
        ax.set(xlabel=f"{dims[1]} [{ds[dims[1]].attrs.get('units', '')}]",
               ylabel=f"{dims[0]} [{ds[dims[0]].attrs.get('units', '')}]")
        _maybe_log(ax, "x", x)
        _maybe_log(ax, "y", y)
        ax.set_title(var + ("" if not extra else " at " + ", ".join(
            f"{d}={float(ds[d].values[0]):.3g}" for d in extra)))
        fig.subplots_adjust(**_MARGINS)
        path = os.path.join(out_dir, f"{var}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def sweep_like(shape, seed=0):
    """A dataset shaped like a sweep's: a geometric β grid, a linear d grid (and a third
    dimension), metrics with failed points (NaN), one metric that failed everywhere, and the
    integer status and step counts."""
    rng = np.random.default_rng(seed)
    coords = {"beta": np.geomspace(1e-10, 1e-8, shape[0]), "d": np.linspace(1e-3, 4e-3, shape[1])}
    if len(shape) == 3:
        coords["k"] = np.linspace(1e4, 3e4, shape[2])
    dims = list(coords)
    energy = rng.normal(5.0, 2.0, shape)
    energy[1:3, 2:5] = np.nan
    force = 1e4 * rng.random(shape)
    ds = xr.Dataset({
        "energy": (dims, energy, {"units": "J"}),
        "force_max": (dims, force, {"units": "N"}),
        "force_min": (dims, np.full(shape, np.nan), {"units": "N"}),  # every point failed
        "valve_openings": (dims, -force / 3e3, {"units": "1"}),
        "n_steps": (dims, rng.integers(900, 14000, shape), {"units": "1"}),
        "status": (dims, (rng.random(shape) < 0.1).astype(np.int64), {"units": "1"}),
    }, coords={k: (k, v, {"units": "Pa^-1" if k == "beta" else "m"}) for k, v in coords.items()})
    return ds, dims


@pytest.mark.parametrize("shape", [(12, 9), (7, 6, 3)], ids=["2-D", "3-D"])
def test_shared_figure_draws_the_same_pixels_as_one_figure_each(tmp_path, shape):
    ds, dims = sweep_like(shape)
    new = heatmaps(ds, str(tmp_path / "new"))
    ref = one_figure_each(ds, str(tmp_path / "ref"), dims)
    assert [os.path.basename(p) for p in new] == [os.path.basename(p) for p in ref]
    assert len(new) == len(ds.data_vars)
    for a, b in zip(new, ref):
        pa, pb = np.asarray(PIL.open(a)), np.asarray(PIL.open(b))
        assert pa.shape == pb.shape, a
        assert np.array_equal(pa, pb), (a, int((pa != pb).any(axis=-1).sum()))
    # and the figures differ from each other (a plot left over from the previous variable
    # would make two of them equal)
    imgs = [np.asarray(PIL.open(p)) for p in new]
    assert all(not np.array_equal(imgs[i], imgs[i + 1]) for i in range(len(imgs) - 1))
