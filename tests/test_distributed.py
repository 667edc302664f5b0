"""Distributed sweeps (issue 5): a sweep on a local dask cluster gives exactly the dataset of the
single-process sweep computed here, also when a worker process is killed part-way and when the
client is killed and the sweep resumed."""

import gc
import json
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import xarray as xr

distributed = pytest.importorskip("distributed")

from jaxdamper.cli import main  # noqa: E402
from jaxdamper.sweep import storage as _storage  # noqa: E402
from jaxdamper.sweep.config import SweepConfig  # noqa: E402
from jaxdamper.sweep.distributed import run_sweep_distributed, start_local_cluster  # noqa: E402
from jaxdamper.sweep.pool import run_sweep  # noqa: E402

# 16 points in 4 chunks, costs spread over two decades of beta (cheap points and slow ones). The
# settings of test_sweep.py's BASE (chunk size, metrics, base, periods; tolerances are traced):
# one compiled kernel for both modules' sweep workers, shared through the persistent cache.
TINY = dict(model="full", periods=2, input="eq41", chunk_size=4,
            metrics=["energy", "force_max", "force_min", "valve_open_fraction",
                     "valve_openings"],
            base=dict(delta=60.0),
            grid=dict(beta={"logspace": [1e-10, 1e-8, 8]}, d={"linspace": [5e-4, 1e-3, 2]}))

TINY_TOML = textwrap.dedent("""\
    model = "full"
    periods = 2
    input = "eq41"
    chunk_size = 4
    metrics = ["energy", "force_max", "force_min", "valve_open_fraction", "valve_openings"]
    [base]
    delta = 60.0
    [grid]
    beta = { logspace = [1e-10, 1e-8, 8] }
    d = { linspace = [5e-4, 1e-3, 2] }
    """)


@pytest.fixture(scope="module")
def config():
    return SweepConfig.from_dict(TINY)


@pytest.fixture(scope="module")
def reference(config, tmp_path_factory):
    """The single-process dataset, computed in this process."""
    path = str(tmp_path_factory.mktemp("single") / "single.zarr")
    summary = run_sweep(config, path, progress=False, jobs=1)
    assert summary["complete"]
    return _storage.open_dataset(path).load()


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    """The suite's persistent compilation cache (tests/conftest.py), so the workers load the
    kernels another process of this or an earlier run compiled; a fresh folder without it."""
    return os.environ.get("JAXDAMPER_JAX_CACHE") or str(tmp_path_factory.mktemp("jax-cache"))


@pytest.fixture(scope="module")
def cluster():
    cl = start_local_cluster(2)
    yield cl
    cl.close()


@pytest.fixture
def client(cluster):
    with distributed.Client(cluster) as c:
        c.wait_for_workers(2, timeout=60)
        yield c


def _spy_writes(monkeypatch):
    """Record every chunk index the client writes to a store."""
    written = []
    real = _storage.write_chunk

    def spy(path, config, index, values):
        written.append(index)
        return real(path, config, index, values)

    monkeypatch.setattr(_storage, "write_chunk", spy)
    return written


def test_two_workers_give_the_single_process_dataset(config, reference, client, cache_dir,
                                                     tmp_path, monkeypatch):
    written = _spy_writes(monkeypatch)
    out = str(tmp_path / "dist.zarr")
    s = run_sweep_distributed(config, out, client=client, progress=False, cache_dir=cache_dir)
    assert s["complete"] and s["chunks_computed"] == config.n_chunks
    assert sorted(written) == list(range(config.n_chunks))  # each chunk written exactly once
    xr.testing.assert_identical(_storage.open_dataset(out).load(), reference)
    # both worker processes did chunks, and the per-worker table accounts for every point
    assert s["n_workers"] == 2
    assert sum(r["points"] for r in s["workers"].values()) == config.n_points
    assert all(r["points_per_s"] > 0 for r in s["workers"].values())
    assert s["failures"] == int(np.count_nonzero(reference["status"].values))


# For the kill: more chunks (32 points in 8 chunks), so that work is still in flight when the
# first chunks are in the store (Dask has all 8 assigned to the workers from the start). The
# same compiled kernel as TINY's (same settings and chunk size): no compile of its own here,
# nor in the workers.
KILL = dict(TINY, grid=dict(beta={"logspace": [1e-10, 1e-8, 16]},
                            d={"linspace": [5e-4, 1e-3, 2]}))


def test_killing_a_worker_midway_loses_nothing(client, cache_dir, tmp_path, monkeypatch):
    config = SweepConfig.from_dict(KILL)
    ref_path = str(tmp_path / "single.zarr")
    assert run_sweep(config, ref_path, progress=False, jobs=1)["complete"]
    reference = _storage.open_dataset(ref_path).load()
    written = _spy_writes(monkeypatch)
    pids = client.run(os.getpid)  # worker address -> pid of its worker process
    killed = []

    def chunks_take_at_least(seconds):
        # in each worker process: every chunk sleeps `seconds` first (0: as it was), so that
        # chunks are still in progress when the first one is written. With the kernels in the
        # compilation cache a chunk of 4 points takes tens of ms, and on an idle machine all 8
        # could end before the client wrote the first (a CI run saw that: nothing to kill)
        import time as _time

        import jaxdamper.sweep.chunk as _chunk

        real = getattr(_chunk, "_run_chunk_unslowed", _chunk.run_chunk)
        _chunk._run_chunk_unslowed = real

        def slowed(*a, **k):
            _time.sleep(seconds)
            return real(*a, **k)

        _chunk.run_chunk = slowed if seconds else real

    def kill_a_busy_worker(index, info):
        if killed:
            return
        # a chunk is in the store: kill a worker with chunks in progress (at the next written
        # chunk if none has any at this moment)
        processing = client.processing()
        busy = [addr for addr, keys in processing.items() if keys]
        if not busy:
            return
        addr = next((a for a in busy if pids[a] != info["pid"]), busy[0])
        os.kill(pids[addr], signal.SIGKILL)
        killed.append((pids[addr], processing[addr]))

    out = str(tmp_path / "dist.zarr")
    client.run(chunks_take_at_least, 0.5)
    try:
        s = run_sweep_distributed(config, out, client=client, progress=False,
                                  cache_dir=cache_dir, on_chunk_written=kill_a_busy_worker)
    finally:  # the worker that replaced the killed one is a fresh process, not slowed
        client.run(chunks_take_at_least, 0)
    assert killed, "no worker had chunks in progress when a chunk was written"
    victim, in_progress = killed[0]
    assert in_progress  # it was killed with chunks assigned to it ...
    assert victim not in client.run(os.getpid).values()  # ... and is gone
    assert s["complete"] and not s["failed_chunks"]
    assert sorted(written) == list(range(config.n_chunks))
    xr.testing.assert_identical(_storage.open_dataset(out).load(), reference)


def test_stop_then_resume_on_the_cluster(config, reference, client, cache_dir, tmp_path):
    out = str(tmp_path / "dist.zarr")
    s1 = run_sweep_distributed(config, out, client=client, progress=False, cache_dir=cache_dir,
                               stop_after_chunks=3)
    assert not s1["complete"] and s1["chunks_computed"] == 3
    assert len(_storage.done_chunks(out)) == 3
    with pytest.raises(ValueError, match="already exists"):  # never overwritten silently
        run_sweep_distributed(config, out, client=client, progress=False)
    s2 = run_sweep_distributed(config, out, client=client, progress=False, cache_dir=cache_dir,
                               resume=True)
    assert s2["complete"] and s2["chunks_skipped"] == 3
    assert s2["chunks_computed"] == config.n_chunks - 3
    xr.testing.assert_identical(_storage.open_dataset(out).load(), reference)


_KILLED_CLIENT = """
import os, signal, sys
from jaxdamper.sweep.distributed import run_sweep_distributed
from jaxdamper.sweep.config import load_config

def die_after_two(index, info, n=[0]):
    n[0] += 1
    if n[0] == 2:  # two chunks are in the store: the client dies without any cleanup
        os.kill(os.getpid(), signal.SIGKILL)

if __name__ == "__main__":
    run_sweep_distributed(load_config(sys.argv[1]), sys.argv[2], scheduler=sys.argv[4],
                          progress=False, cache_dir=sys.argv[3], on_chunk_written=die_after_two)
"""


def test_resume_after_the_client_is_killed(config, reference, cluster, cache_dir, tmp_path,
                                           capsys, monkeypatch):
    monkeypatch.setenv("JAXDAMPER_JAX_CACHE", cache_dir)  # the CLI's default cache directory
    cfg_path = tmp_path / "tiny.toml"
    cfg_path.write_text(TINY_TOML)
    script = tmp_path / "client.py"
    script.write_text(_KILLED_CLIENT)
    out = str(tmp_path / "dist.zarr")
    # the client runs on the module's cluster (no worker processes of its own to spawn), in
    # its own session, so that anything it started can be ended afterwards
    proc = subprocess.Popen([sys.executable, str(script), str(cfg_path), out, cache_dir,
                             cluster.scheduler_address],
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        _, err = proc.communicate(timeout=240)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert proc.returncode == -signal.SIGKILL, err.decode()[-2000:]
    assert len(_storage.done_chunks(out)) == 2
    with pytest.raises(ValueError, match="not finalised"):
        _storage.open_dataset(out)

    # resume from the command line, on the module's cluster
    rc = main(["sweep", str(cfg_path), "--out", out, "--resume", "--scheduler",
               cluster.scheduler_address, "--no-progress", "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["complete"] and summary["chunks_skipped"] == 2
    assert summary["chunks_computed"] == config.n_chunks - 2
    xr.testing.assert_identical(_storage.open_dataset(out).load(), reference)


def test_without_dask_workers_says_how_to_install(config, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(ValueError, match=r"pip install 'jaxdamper\[distributed\]'"):
        run_sweep_distributed(config, str(tmp_path / "x.zarr"), workers=2)
    assert not os.path.exists(tmp_path / "x.zarr")
    cfg_path = tmp_path / "tiny.toml"
    cfg_path.write_text(TINY_TOML)
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    rc = main(["sweep", str(cfg_path), "--out", str(tmp_path / "y.zarr"), "--workers", "2"])
    err = capsys.readouterr().err
    assert rc == 2 and "jaxdamper[distributed]" in err and len(err.strip().splitlines()) == 1
    assert not os.path.exists(tmp_path / "y.zarr")


def test_bad_worker_count_and_scheduler_address(config, tmp_path):
    import dask
    from distributed.client import _get_global_client

    with pytest.raises(ValueError, match="--workers 0 is invalid"):
        start_local_cluster(0)
    gc.disable()  # the half-made client of a failed connection must not wait for a collection
    try:
        with pytest.raises(ValueError, match="nonsense"):
            run_sweep_distributed(config, str(tmp_path / "x.zarr"),
                                  scheduler="nonsense://nowhere")
        # nothing of it is left as the process's default: a later dask compute (xarray's
        # .load()) would go to that client and wait for ever (seen in a README test run)
        assert _get_global_client() is None
        assert dask.config.get("scheduler", None) is None
    finally:
        gc.enable()
    with pytest.raises(ValueError, match="not several"):
        run_sweep_distributed(config, str(tmp_path / "x.zarr"), workers=2,
                              scheduler="tcp://127.0.0.1:8786")
    assert not os.path.exists(tmp_path / "x.zarr")  # a failed connection leaves no store


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killing_a_distributed_sweep_leaves_no_worker(sig, tmp_path):
    """Issue 11: the local Dask cluster's worker processes die with the sweep (Dask's own
    parent-alive pipe), SIGTERM ends with exit 143 and one line."""
    import time

    sys.path.insert(0, os.path.dirname(__file__))
    from test_hardening_signals import CONFIG, assert_none_survive, descendants

    cfg = tmp_path / "long.toml"
    cfg.write_text(CONFIG)
    proc = subprocess.Popen([sys.executable, "-m", "jaxdamper", "sweep", str(cfg), "--out",
                             str(tmp_path / "d.zarr"), "--workers", "2", "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    seen, t0 = set(), time.monotonic()
    while time.monotonic() - t0 < 90 and len(seen) < 3:  # two workers + resource tracker
        seen |= descendants(proc.pid)
        time.sleep(0.1)
    time.sleep(2.0)
    seen |= descendants(proc.pid)
    assert len(seen) >= 3
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    if sig == signal.SIGTERM:
        assert proc.returncode == 143, err
        assert "Traceback" not in err and err.strip().startswith("jaxdamper: terminated")
    assert_none_survive(seen)
