"""`jaxdamper sweep --plot`: the heatmaps share one figure, and each PNG is, pixel for pixel, the
one a new figure per variable draws (the plain way, written out below)."""

import os

import numpy as np
import pytest
import xarray as xr

from jaxdamper.sweep.plots import _MARGINS, _maybe_log, heatmaps

PIL = pytest.importorskip("PIL.Image")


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
