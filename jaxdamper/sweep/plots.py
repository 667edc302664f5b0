"""Heatmaps of a finished sweep: one PNG per data variable (`jaxdamper sweep --plot DIR`)."""

from __future__ import annotations

import os
from typing import Optional

import numpy as np

from jaxdamper.sweep.config import SweepConfig


def heatmaps(ds, out_dir: str, config: Optional[SweepConfig] = None) -> list:
    """One PNG per data variable in `out_dir`: a heatmap over the first two grid dimensions
    (log axes for geometric grids; other dimensions at their first value), or a line plot for
    a one-dimensional grid. Failed points (NaN) are left blank. **Returns:** the paths.

    The heatmaps share one figure: its axes, ticks and colorbar are built once, and each
    variable only replaces the mesh's values, the colour limits, the colorbar's label and the
    title. Building a figure is most of matplotlib's cost here (the log axes' ticks and their
    labels: 2.3–3.0 → 1.0–1.2 CPU-s for BD-10k's eight heatmaps); the PNGs are the same, pixel for
    pixel, as one new figure per variable (tests/test_sweep_end.py)."""
    from jaxdamper._mpl import pyplot

    plt = pyplot()
    os.makedirs(out_dir, exist_ok=True)
    dims = list(ds.sizes) if config is None else list(config.dims)
    draw = _lines if len(dims) == 1 else _meshes
    return draw(plt, ds, dims, out_dir)


def _lines(plt, ds, dims, out_dir) -> list:
    """A one-dimensional grid: a line plot per variable."""
    paths = []
    x = ds[dims[0]].values
    for var in ds.data_vars:
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
        try:
            ax.plot(x, ds[var].values, ".-")
            ax.set(xlabel=f"{dims[0]} [{ds[dims[0]].attrs.get('units', '')}]",
                   ylabel=f"{var} [{ds[var].attrs.get('units', '')}]")
            _maybe_log(ax, "x", x)
            ax.set_title(var)
            paths.append(_save(fig, out_dir, var))
        finally:
            plt.close(fig)
    return paths


def _meshes(plt, ds, dims, out_dir) -> list:
    """Heatmaps over the first two dimensions (the others at their first value), one figure
    shared by the variables (`heatmaps`)."""
    from matplotlib.colors import Normalize

    extra = {d: 0 for d in dims[2:]}
    at = "" if not extra else " at " + ", ".join(
        f"{d}={float(ds[d].values[0]):.3g}" for d in extra)
    y, x = ds[dims[0]].values, ds[dims[1]].values
    paths = []
    fig = mesh = cbar = ax = None
    try:
        for var in ds.data_vars:
            da = ds[var].isel(extra) if extra else ds[var]
            data = np.ma.masked_invalid(np.asarray(da.transpose(dims[0], dims[1]).values,
                                                   dtype=float))
            if mesh is None or data.mask.all():  # (all blank: no limits to autoscale to)
                if fig is not None:
                    plt.close(fig)
                fig, ax = plt.subplots(figsize=(6.4, 4.8))
                mesh = ax.pcolormesh(x, y, data, shading="nearest")
                cbar = fig.colorbar(mesh, ax=ax)
                ax.set(xlabel=f"{dims[1]} [{ds[dims[1]].attrs.get('units', '')}]",
                       ylabel=f"{dims[0]} [{ds[dims[0]].attrs.get('units', '')}]")
                _maybe_log(ax, "x", x)
                _maybe_log(ax, "y", y)
                if data.mask.all():
                    mesh = None  # the next variable builds its own figure
            else:
                # a new norm, autoscaled as pcolormesh autoscales a new mesh: on matplotlib
                # 3.8 a norm whose limits are set again colours the mesh differently
                mesh.set_array(data)
                mesh.set_norm(Normalize())
                mesh.autoscale_None()
            cbar.set_label(f"{var} [{da.attrs.get('units', '')}]")
            ax.set_title(var + at)
            paths.append(_save(fig, out_dir, var))
    finally:
        if fig is not None:
            plt.close(fig)
    return paths


def _save(fig, out_dir, var) -> str:
    # fixed margins, not `tight_layout`: that draws every figure once more only to measure it
    # (4.9 -> 2.5 CPU-s for BD-10k's eight heatmaps)
    fig.subplots_adjust(**_MARGINS)
    path = os.path.join(out_dir, f"{var}.png")
    fig.savefig(path, dpi=110)
    return path


# room for the tick labels (10⁻¹⁰ on a log axis, −50000 on a colorbar), the axis and colorbar
# labels and the title at figsize 6.4 × 4.8
_MARGINS = dict(left=0.14, right=0.88, bottom=0.12, top=0.93)


def _maybe_log(ax, which, v):
    v = np.asarray(v, dtype=float)
    if len(v) > 2 and np.all(v > 0):
        r = v[1:] / v[:-1]
        if np.allclose(r, r[0], rtol=1e-6) and not np.isclose(r[0], 1.0):
            (ax.set_xscale if which == "x" else ax.set_yscale)("log")

