"""Issue 23: stores that know their own damage. The input's content is part of the config
digest, every chunk carries a checksum written with it, and `--resume` verifies every chunk
before any work: damaged chunks of an unfinished store are recomputed (and said so), those of
a finished store are named (exit 2, the store left untouched). The chunk size is not part of
the digest; a changed one is named."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest
from test_hardening import _tree_bytes, check_bad, run_cli, sine_csv, sweep_toml


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A 3-point, 3-chunk sweep run to the end in one go: the values a repaired store must
    reproduce (computed independently of any resume)."""
    from jaxdamper.sweep.config import load_config
    from jaxdamper.sweep.pool import run_sweep
    from jaxdamper.sweep.storage import open_dataset

    d = tmp_path_factory.mktemp("ref")
    cfg = sweep_toml(d, chunk=1, n=3)
    out = str(d / "ref.zarr")
    assert run_sweep(load_config(cfg), out, progress=False, jobs=1)["complete"]
    return cfg, out, open_dataset(out).load()


def _partial(tmp_path, cfg_path, chunks=2):
    from jaxdamper.sweep.config import load_config
    from jaxdamper.sweep.pool import run_sweep

    out = str(tmp_path / "part.zarr")
    s = run_sweep(load_config(cfg_path), out, progress=False, jobs=1, stop_after_chunks=chunks)
    assert not s["complete"]
    return out


def _resume(cfg, out, capsys, *extra):
    return run_cli(["sweep", cfg, "--out", out, "--resume", "--jobs", "1", "--no-progress",
                    *extra], capsys)


def _truncate(path, keep=5):
    with open(path, "rb") as fh:
        data = fh.read()
    assert len(data) > keep
    with open(path, "wb") as fh:
        fh.write(data[:keep])


def test_editing_the_csv_input_then_resume_is_refused(tmp_path, capsys):
    csv = sine_csv(tmp_path / "in.csv")
    cfg = sweep_toml(tmp_path, input=f"csv:{csv}", chunk=1, n=3)
    out = _partial(tmp_path, cfg, chunks=1)
    sine_csv(tmp_path / "in.csv", amplitude=0.008)  # the file edited between the runs
    before = _tree_bytes(out)
    rc, stdout, err = _resume(cfg, out, capsys)
    check_bad(rc, stdout, err, "different sweep config", "content of its input file", "in.csv")
    assert _tree_bytes(out) == before


def test_the_chunk_size_is_not_in_the_digest_and_a_changed_one_is_named(tmp_path, capsys):
    from jaxdamper.sweep.config import load_config

    a = load_config(sweep_toml(tmp_path, chunk=1, n=3, name="a.toml"))
    b = load_config(sweep_toml(tmp_path, chunk=2, n=3, name="b.toml"))
    assert a.digest == b.digest
    c = load_config(sweep_toml(tmp_path, chunk=1, n=4, name="c.toml"))
    assert c.digest != a.digest
    cfg = sweep_toml(tmp_path, chunk=1, n=3)
    out = _partial(tmp_path, cfg, chunks=1)
    rc, stdout, err = _resume(cfg, out, capsys, "--chunk-size", "2")
    check_bad(rc, stdout, err, "chunk_size = 1", "gives 2", "--chunk-size 1")


@pytest.mark.parametrize("damage", ["delete_energy", "truncate_energy", "truncate_status"])
def test_damaged_chunk_of_a_partial_store_is_recomputed_before_any_work(damage, reference,
                                                                       tmp_path, capsys,
                                                                       monkeypatch):
    from jaxdamper.sweep.config import load_config
    from jaxdamper.sweep.storage import open_dataset

    cfg, _, ref = reference
    out = _partial(tmp_path, cfg, chunks=2)
    f = os.path.join(out, "_chunks", "status" if "status" in damage else "energy", "c", "1")
    if damage.startswith("delete"):
        os.remove(f)
    else:
        _truncate(f)
    # the damage is found before any chunk is computed: the first chunk the pool is asked for
    # must already include the damaged chunk 1
    import jaxdamper.sweep.pool as pool

    asked = []
    real = pool._compute

    def spy(config, todo, jobs):
        asked.append(list(todo))
        return real(config, todo, jobs)

    monkeypatch.setattr(pool, "_compute", spy)
    rc, stdout, err = _resume(cfg, out, capsys)
    assert rc == 0, err
    assert asked == [[1, 2]]
    assert "chunk 1 is marked done but" in err and "recomputing it" in err
    got = open_dataset(out).load()
    cfg_ = load_config(cfg)
    for var in cfg_.variables:
        np.testing.assert_array_equal(got[var].values, ref[var].values)


@pytest.mark.parametrize("damage,words", [
    ("delete_chunk_energy", ("chunk 1", "fails its checksum")),
    ("truncate_chunk_energy", ("chunk 1", "cannot be read")),
    ("truncate_dataset_energy", ("'energy'", "cannot be read")),
    ("edit_chunk_energy", ("chunk 2", "fails its checksum")),
    ("edit_dataset_force_max", ("'force_max'", "differs from the chunks")),
])
def test_damaged_finished_store_is_named_and_left_untouched(damage, words, reference,
                                                            tmp_path, capsys):
    import zarr

    cfg, ref_out, _ = reference
    out = str(tmp_path / "copy.zarr")
    shutil.copytree(ref_out, out)
    if damage == "delete_chunk_energy":
        os.remove(os.path.join(out, "_chunks", "energy", "c", "1"))
    elif damage == "truncate_chunk_energy":
        _truncate(os.path.join(out, "_chunks", "energy", "c", "1"))
    elif damage == "truncate_dataset_energy":
        files = [os.path.join(dp, f) for dp, _, fs in os.walk(os.path.join(out, "energy"))
                 for f in fs if f != "zarr.json"]
        _truncate(sorted(files)[0])
    elif damage == "edit_chunk_energy":
        g = zarr.open_group(out, mode="r+", use_consolidated=False)
        g["_chunks/energy"][2] = 1.0
    elif damage == "edit_dataset_force_max":
        g = zarr.open_group(out, mode="r+", use_consolidated=False)
        a = g["force_max"]
        a[(0,) * a.ndim] = 1.0
    before = _tree_bytes(out)
    rc, stdout, err = _resume(cfg, out, capsys)
    check_bad(rc, stdout, err, "damaged", *words)
    assert _tree_bytes(out) == before


def test_duplicate_metrics_are_refused(tmp_path, capsys):
    p = tmp_path / "dup.toml"
    p.write_text(open(sweep_toml(tmp_path)).read().replace('["energy", "force_max"]',
                                                            '["energy", "energy"]'))
    rc, stdout, err = run_cli(["sweep", str(p), "--out", str(tmp_path / "o.zarr")], capsys)
    check_bad(rc, stdout, err, "'energy' twice")
    assert not os.path.exists(tmp_path / "o.zarr")
