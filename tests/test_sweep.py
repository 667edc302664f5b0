"""Sweep engine, storage and `jaxdamper sweep` (issue 3; sensitivity maps of issue 4).

References are independent of the sweep engine: single `simulate` runs of the same points
(another code path: full save grid from t = 0, no vmap, no chunking), tight-tolerance runs,
and central finite differences for the forward-mode derivatives.
"""

import copy
import json

import make_references as mr
import numpy as np
import pytest
import xarray as xr

import jaxdamper as jd
from jaxdamper.cli import main
from jaxdamper.sweep import storage as _storage
from jaxdamper.sweep.chunk import run_chunk
from jaxdamper.sweep.config import SweepConfig, load_config
from jaxdamper.sweep.pool import run_sweep

BASE = dict(
    model="full", periods=2, input="eq41",
    metrics=["energy", "force_max", "force_min", "valve_open_fraction", "valve_openings"],
    base={"delta": 60.0}, rtol=1e-8, atol=1e-10, chunk_size=4,
    grid={"beta": {"logspace": [1e-9, 1e-8, 3]}, "d": {"linspace": [4e-4, 1.2e-3, 3]}},
)


def cfg(**changes):
    d = copy.deepcopy(BASE)
    d.update(changes)
    return SweepConfig.from_dict(d)


def test_n_per_period_is_deprecated_and_old_stores_resume(tmp_path):
    """`n_per_period` (the old metrics' sample count) is accepted with a warning and hashed no
    more; a store written before (its digest included the key) still resumes."""
    import pathlib

    import zarr

    c = cfg()
    with pytest.warns(FutureWarning, match="n_per_period is deprecated"):
        old = cfg(n_per_period=7)
    assert old.variables == c.variables and old.digest == c.digest
    assert "n_per_period" not in c.to_dict()
    # the digest the version before the deprecation wrote for sweeps/quick.toml (default
    # n_per_period = 200), read off a store that version made
    quick = load_config(str(pathlib.Path(__file__).parents[1] / "sweeps" / "quick.toml"))
    assert quick.digest_with(n_per_period=200) == "4666a22aaee6c319" != quick.digest
    # a store as that version left it (its config and digest with the key) resumes; one whose
    # digest matches neither reading does not
    path = str(tmp_path / "old.zarr")
    _storage.create_store(path, c, resume=False)
    root = zarr.open_group(path, mode="r+")
    meta = dict(root.attrs[_storage.ATTR])
    meta["config"] = dict(meta["config"], n_per_period=200)
    meta["digest"] = c.digest_with(n_per_period=200)
    root.attrs[_storage.ATTR] = meta
    _storage.verify_store(path, c)
    meta["digest"] = c.digest_with(n_per_period=100)
    root.attrs[_storage.ATTR] = meta
    with pytest.raises(ValueError, match="different sweep config"):
        _storage.verify_store(path, c)


def single_run(beta, d, rtol, atol, n_per=20_000, max_steps=200_000):
    """Metrics of one point from a plain `simulate` run saved densely from t = 0 (independent
    path: the sweep takes its metrics inside the integration, this samples a trajectory;
    20 000 samples a period resolve the force peak to ~1e-6)."""
    drive = jd.eq41()
    p = jd.Params(delta=60.0, beta=beta, d=d)
    tr = jd.simulate(p, drive, periods=2, n_save=2 * n_per + 1, rtol=rtol, atol=atol,
                     max_steps=max_steps)
    last = slice(n_per, None)
    f, x = tr["force"][last], tr["x"][last]
    opened = x[:-1] > 0
    return dict(energy=float(tr["work"][-1] - tr["work"][n_per]), force_max=float(f.max()),
                force_min=float(f.min()), valve_open_fraction=float(opened.mean()),
                valve_openings=int(np.sum(opened[1:] & ~opened[:-1])), status=int(tr.status),
                n_steps=int(tr.n_steps))


def period_energy(beta, d):
    """One period's energy from rest at rtol 1e-10 (`period_metrics`, no derivative): the
    central differences of the sensitivity-map test."""
    from jaxdamper.metrics import period_metrics

    p = jd.Params(delta=60.0, beta=beta, d=d)
    return dict(energy=float(period_metrics(jd.FullModel(), p, jd.eq41(), periods=1,
                                            rtol=1e-10, atol=1e-12)["energy"]))


# The references of the default tests below, computed once by tests/make_references.py into
# tests/data/sweep_refs.json (their two kernels, a 40 001-sample `simulate` and a one-period
# `period_metrics` at rtol 1e-10, and ten solves cost the default selection ~15 CPU-s);
# `test_stored_references_are_current` recomputes them under -m slow.
_B, _D = (tuple(float(v) for v in c) for c in cfg().coords)  # BASE's grid
_HB, _HD = 1e-3 * 1.9e-9, 1e-3 * 6e-4
_RUNS = ([(single_run, (_B[bi], _D[di], 1e-8, 1e-10)) for bi, di in [(0, 0), (1, 2), (2, 1)]]
         + [(single_run, (_B[1], _D[1], 1e-10, 1e-12))]
         + [(single_run, (1e-8, d, 1e-8, 1e-10)) for d in (5e-4, 1e-3)]
         + [(period_energy, pt) for pt in [(1.9e-9 + _HB, 6e-4), (1.9e-9 - _HB, 6e-4),
                                           (1.9e-9, 6e-4 + _HD), (1.9e-9, 6e-4 - _HD)]])
REFERENCES = {mr.sweep_key(fn.__name__, *args): (fn, args) for fn, args in _RUNS}


def stored(kind, *args):
    """A stored reference (tests/data/sweep_refs.json)."""
    return mr.stored_sweep_reference(mr.sweep_key(kind, *args))


def _all_references():
    return mr.sweep_references()  # this module's and tests/test_vehicle_sweep.py's


@pytest.mark.slow
@pytest.mark.parametrize("key", list(_all_references()))
def test_stored_references_are_current(key):
    """Each stored reference (this module's and tests/test_vehicle_sweep.py's) equals a fresh
    computation (floats to 1e-8: the solves' accuracy, which moves with XLA's fusion between
    versions; the counts exactly, n_steps to 1 %)."""
    fn, args = _all_references()[key]
    assert mr.compare_sweep_reference(key, fn(*args), mr.stored_sweep_reference(key)) == []


@pytest.fixture(scope="module")
def full_store(tmp_path_factory):
    """An uninterrupted run of the 3 x 3 config (3 chunks, the last one padded)."""
    out = str(tmp_path_factory.mktemp("sw") / "full.zarr")
    s = run_sweep(cfg(), out, progress=False, jobs=1)
    return out, s


def test_config_shape_and_order():
    c = cfg()
    assert c.dims == ("beta", "d") and c.shape == (3, 3) and c.n_points == 9 and c.n_chunks == 3
    np.testing.assert_allclose(c.coords[0], [1e-9, np.sqrt(1e-17), 1e-8], rtol=1e-12)
    # the compute order is a permutation, costliest predicted points first (low beta)
    assert sorted(c.order_index.tolist()) == list(range(9))
    cost = c.point_costs()
    assert np.all(np.diff(cost[c.order_index]) <= 0)
    assert c.order_index[0] // 3 == 0 and c.order_index[-1] // 3 == 2
    assert np.concatenate([c.chunk_points(i) for i in range(3)]).tolist() == c.order_index.tolist()
    # to_dict round-trips (what the workers receive)
    assert SweepConfig.from_dict(c.to_dict()).digest == c.digest


def test_sweep_equals_single_runs(full_store):
    out, s = full_store
    assert s["complete"] and s["failures"] == 0 and s["chunks_computed"] == 3
    ds = xr.open_zarr(out)
    assert ds.energy.dims == ("beta", "d") and ds.energy.attrs["units"] == "J"
    assert ds.beta.attrs["units"] == "1/Pa" and ds.d.attrs["units"] == "m"
    for bi, di in [(0, 0), (1, 2), (2, 1)]:
        b, d = float(ds.beta[bi]), float(ds.d[di])
        ref = stored("single_run", b, d, 1e-8, 1e-10)
        pt = ds.isel(beta=bi, d=di)
        # same tolerances, different code path (vmap, padding, metrics inside the solve vs a
        # dense save grid): energy to a few times the solver tolerance 1e-8, the extremes to
        # the dense grid's resolution (the sweep's may only lie beyond the sampled ones)
        np.testing.assert_allclose(float(pt.energy), ref["energy"], rtol=1e-7)
        for m in ("force_max", "force_min"):
            np.testing.assert_allclose(float(pt[m]), ref[m], rtol=2e-6, err_msg=m)
        assert float(pt.force_max) >= ref["force_max"] * (1 - 1e-9)
        assert float(pt.force_min) <= ref["force_min"] * (1 - 1e-9)
        assert float(pt.valve_open_fraction) == pytest.approx(ref["valve_open_fraction"],
                                                              abs=1e-4)
        assert float(pt.valve_openings) == ref["valve_openings"]
        assert int(pt.status) == 0
        assert int(pt.n_steps) == pytest.approx(ref["n_steps"], rel=0.01)


def test_sweep_accuracy_against_tight_run(full_store):
    """The sweep's tolerance, checked against an independent rtol = 1e-9 run."""
    ds = xr.open_zarr(full_store[0])
    b, d = float(ds.beta[1]), float(ds.d[1])
    ref = stored("single_run", b, d, 1e-10, 1e-12)
    pt = ds.sel(beta=b, d=d)
    assert float(pt.energy) == pytest.approx(ref["energy"], rel=1e-6)
    assert float(pt.force_max) == pytest.approx(ref["force_max"], rel=1e-5)


def test_resume_gives_identical_values(tmp_path, full_store):
    c = cfg()
    out = str(tmp_path / "part.zarr")
    s1 = run_sweep(c, out, progress=False, stop_after_chunks=1, jobs=1)
    assert not s1["complete"] and s1["chunks_computed"] == 1
    assert _storage.done_chunks(out) == {0}
    with pytest.raises(ValueError, match="not finalised"):
        _storage.open_dataset(out)
    # a kill in the middle of writing chunk 1: data partly on disk, no done marker
    bogus = {v: np.full(len(c.chunk_points(1)), 7) for v in c.variables}
    g = __import__("zarr").open_group(out, mode="r+")["_chunks"]
    g["energy"][4:8] = bogus["energy"]
    assert _storage.done_chunks(out) == {0}
    s2 = run_sweep(c, out, resume=True, progress=False, jobs=1)
    assert s2["complete"] and s2["chunks_computed"] == 2 and s2["chunks_skipped"] == 1
    a, b = xr.open_zarr(full_store[0]).load(), xr.open_zarr(out).load()
    for v in c.variables:
        assert np.array_equal(a[v].values, b[v].values, equal_nan=True), v
    # resuming a finished store computes nothing and keeps the values
    s3 = run_sweep(c, out, resume=True, progress=False, jobs=1)
    assert s3["chunks_computed"] == 0 and s3["complete"]


def test_worker_processes_give_identical_values(tmp_path):
    """Two jobs — this process's thread and a spawn-started worker process — compute the same
    values as the in-process run (with 2 jobs the worker is handed 2 of the 3 chunks at the
    start, `pool._compute`, this process the first). The module's 3 x 3 config at a loose
    tolerance: the kernel that
    `full_store` compiled in this process (tolerances are traced), and the kernel of
    test_distributed.py's Dask workers (the persistent cache shares it)."""
    c = cfg(rtol=1e-5, atol=1e-7)
    one, two = str(tmp_path / "one.zarr"), str(tmp_path / "two.zarr")
    assert run_sweep(c, one, progress=False, jobs=1)["complete"]
    assert run_sweep(c, two, progress=False, jobs=2)["complete"]
    # read without dask (chunks=None): the comparison needs no scheduler of this process
    a, b = xr.open_zarr(one, chunks=None).load(), xr.open_zarr(two, chunks=None).load()
    for v in c.variables:
        assert np.array_equal(a[v].values, b[v].values, equal_nan=True), v


def test_failing_point_is_flagged_and_neighbours_intact():
    """A point that runs out of steps is flagged (status 1, NaN metrics) and the other points
    of its chunk are those of single runs. The module's config (2 x 2 = one chunk of 4, its
    max_steps 200 000): the kernel `full_store` compiled; at rtol 1e-8 beta = 1e-14 runs out
    of steps (1e-12 takes ~100 000 in all, 1e-13 fails too), beta = 1e-8 takes ~3000."""
    c = cfg(grid={"beta": {"values": [1e-14, 1e-8]}, "d": {"values": [5e-4, 1e-3]}})
    assert c.chunk_size == BASE["chunk_size"] and c.max_steps == 200_000
    vals = {}
    for i in range(c.n_chunks):
        r = run_chunk(c, i)
        for j, flat in enumerate(c.chunk_points(i)):
            vals[int(flat)] = {k: v[j] for k, v in r.items()}
    for flat, (b, d) in enumerate([(1e-14, 5e-4), (1e-14, 1e-3), (1e-8, 5e-4), (1e-8, 1e-3)]):
        v = vals[flat]
        if b == 1e-14:
            assert v["status"] == 1  # diffrax: max steps reached
            assert np.isnan(v["energy"]) and np.isnan(v["force_max"])
        else:
            ref = stored("single_run", b, d, 1e-8, 1e-10)
            assert v["status"] == 0 and ref["status"] == 0
            np.testing.assert_allclose(v["energy"], ref["energy"], rtol=1e-7)
            np.testing.assert_allclose(v["force_max"], ref["force_max"], rtol=1e-7)


def test_sensitivity_map_matches_finite_differences():
    c = cfg(grid={"d": {"values": [6e-4]}}, metrics=["energy", "force_max"],
            sensitivities=["beta", "d"], rtol=1e-8, atol=1e-10, base={"delta": 60.0},
            periods=1)
    assert c.variables == ("energy", "force_max", "d_energy_d_beta", "d_force_max_d_beta",
                           "d_energy_d_d", "d_force_max_d_d", "n_steps", "status")
    r = run_chunk(c, 0)

    def energy(beta, d):  # stored: `period_energy`
        return stored("period_energy", beta, d)["energy"]

    b, d = 1.9e-9, 6e-4
    hb, hd = 1e-3 * b, 1e-3 * d
    fd_b = (energy(b + hb, d) - energy(b - hb, d)) / (2 * hb)
    fd_d = (energy(b, d + hd) - energy(b, d - hd)) / (2 * hd)
    assert r["status"][0] == 0
    assert r["d_energy_d_beta"][0] == pytest.approx(fd_b, rel=2e-3)
    assert r["d_energy_d_d"][0] == pytest.approx(fd_d, rel=2e-3)
    # the values of a sensitivity sweep are those of a plain sweep of the same point
    plain = run_chunk(cfg(grid={"d": {"values": [6e-4]}}, metrics=["energy"], rtol=1e-8,
                          atol=1e-10, periods=1), 0)
    np.testing.assert_allclose(r["energy"], plain["energy"], rtol=1e-8)


def _write(tmp_path, text, name="c.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


GOOD = """model = "full"
metrics = ["energy"]
[grid]
beta = { logspace = [1e-9, 1e-8, 2] }
"""


@pytest.mark.parametrize("text, needle", [
    (GOOD.replace("beta =", "bogus ="), "unknown parameter 'bogus'"),
    (GOOD.replace("1e-8, 2]", "1e-8, 0]"), "grid.beta.logspace count n=0"),
    (GOOD.replace("{ logspace = [1e-9, 1e-8, 2] }", "{ values = [] }"),
     "grid.beta.values is empty"),
    (GOOD.replace("[1e-9", "[-1e-9"), "grid.beta.logspace bounds"),
    (GOOD.replace("[1e-9", "[0.0"), "grid.beta.logspace bounds"),
    (GOOD.replace('["energy"]', '["energy", "power"]'), "unknown metric 'power'"),
    (GOOD.replace("[grid]\nbeta = { logspace = [1e-9, 1e-8, 2] }\n", "[grid]\n"),
     "[grid] is missing"),
    (GOOD.replace('model = "full"', 'model = "full"\nchunks = 3'), "unknown sweep key 'chunks'"),
    (GOOD.replace('"full"', '"algebraic"'), "model='algebraic' is invalid"),
    (GOOD.replace("{ logspace", "{ geomspace"), "grid.beta is invalid"),
    (GOOD.replace("[1e-9, 1e-8, 2]", "[-1e-9, -1e-8, 2]").replace("logspace", "linspace"),
     "grid.beta: parameter beta=-1e-08 is invalid"),
    (GOOD + "[base]\nk = -3.0\n", "parameter k=-3.0 is invalid"),
    (GOOD.replace('metrics = ["energy"]', 'metrics = ["energy"]\nsensitivities = ["x"]'),
     "unknown parameter 'x' in sensitivities"),
    (GOOD.replace("[grid]", "rtol = 2.0\n[grid]"), "rtol=2.0 is invalid"),
    ("model = \n", "not valid TOML"),
])
def test_config_errors_exit_2_with_one_line(tmp_path, capsys, text, needle):
    path = _write(tmp_path, text)
    rc = main(["sweep", path, "--out", str(tmp_path / "o.zarr")])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and needle in err, err
    assert not (tmp_path / "o.zarr").exists()


def test_cli_sweep_plot_netcdf_and_existing_out(tmp_path, capsys):
    # the module's settings (BASE: metrics, base, chunk size): the kernel compiled once
    metrics = BASE["metrics"]
    text = GOOD.replace('metrics = ["energy"]', f'metrics = {json.dumps(metrics)}\n'
                        'chunk_size = 4')
    text += 'd = { values = [5e-4, 1e-3] }\n[base]\ndelta = 60.0\n'
    path = _write(tmp_path, text)
    out, nc, plots = tmp_path / "o.zarr", tmp_path / "o.nc", tmp_path / "plots"
    rc = main(["sweep", path, "--out", str(out), "--plot", str(plots), "--netcdf", str(nc),
               "--jobs", "1", "--json"])
    res = json.loads(capsys.readouterr().out)
    assert rc == 0 and res["points"] == 4 and res["failures"] == 0 and res["complete"]
    assert sorted(p.name for p in plots.iterdir()) == sorted(
        f"{v}.png" for v in (*metrics, "n_steps", "status"))
    a, b = xr.open_zarr(str(out)).load(), xr.open_dataset(str(nc)).load()
    np.testing.assert_array_equal(a.energy.values, b.energy.values)
    assert b.energy.attrs["units"] == "J"
    # an existing store is never overwritten without --resume
    rc = main(["sweep", path, "--out", str(out), "--jobs", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "already exists" in err and err.count("\n") == 1
    # --resume with a different config is refused
    path2 = _write(tmp_path, text.replace("5e-4", "6e-4"), "c2.toml")
    rc = main(["sweep", path2, "--out", str(out), "--resume", "--jobs", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "different sweep config" in err


def test_shipped_sweep_files_load():
    for name, n in (("beta_d", 10_000), ("delta_k", 2000), ("quick", 12)):
        c = load_config(f"sweeps/{name}.toml")
        assert c.n_points == n
    c = load_config("sweeps/beta_d.toml")
    assert c.dims == ("beta", "d")
    np.testing.assert_allclose([c.coords[0][0], c.coords[0][-1]], [1e-10, 1e-8])
    np.testing.assert_allclose([c.coords[1][0], c.coords[1][-1]], [1e-4, 2.5e-3])


def test_a_point_does_not_depend_on_the_points_in_its_chunk():
    """A chunk's first 8 points computed beside their 8 chunk-mates and beside 8 copies of
    the grid's cheapest point: the same values, bit for bit. The stored first-same-as-last
    derivative is evaluated again for the whole chunk when one point's seat projection or
    first step makes it stale, as diffrax does; it differs from the stored one by rounding, and
    before each point took the new value only where it needed it, a point's metrics moved with
    its chunk-mates (BD-10k at 128 against 256 points a chunk: its valve openings at 421 of
    10,000 points, and the other metrics at the solver's tolerance; benchmarks/results/sweep.md
    round 10). Two chunks of BD-10k's grid (the median cost and the costliest), one 16-lane
    kernel."""
    from jaxdamper.sweep.chunk import solve_rows

    c = load_config("sweeps/beta_d.toml")
    c = SweepConfig.from_dict({**c.to_dict(), "chunk_size": 16})
    run = lambda points: solve_rows(c, points, c.chunk_solver(0))  # noqa: E731

    cheapest = np.asarray(c.chunk_points(0))[:1]
    for k in (c.n_chunks // 2, c.n_chunks - 2):
        points = np.asarray(c.chunk_points(k))
        assert len(points) == 16
        beside_mates = run(points)
        beside_cheap = run(np.concatenate([points[:8]] + [cheapest] * 8))
        for v in c.variables:
            assert np.array_equal(beside_mates[v][:8], beside_cheap[v][:8], equal_nan=True), \
                (k, v)
