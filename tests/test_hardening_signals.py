"""Issue 11: a sweep never outlives its caller. SIGKILL or SIGTERM of the main process (what
`kill -9`, `timeout`, SLURM and PBS send) and Ctrl-C while the workers start leave no worker
and no resource tracker running 5 s later; SIGTERM and Ctrl-C end with one line (exit 143,
130) and a store that `--resume` accepts.

Processes are found by scanning /proc (no psutil): every descendant of the sweep is recorded
while it runs, and each recorded pid is checked again after the kill.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="reads /proc to find the sweep's processes")

# 12 points, one per chunk, two worker processes beside the sweep's own: with a fresh
# compilation cache it runs for tens of seconds, long past the kill.
CONFIG = textwrap.dedent("""\
    model = "full"
    periods = 3
    input = "eq41"
    chunk_size = 1
    metrics = ["energy", "force_max"]
    [grid]
    beta = { logspace = [1e-11, 1e-8, 12] }
    """)


def _ppid_and_state(pid: int):
    try:
        with open(f"/proc/{pid}/stat") as fh:
            text = fh.read()
    except OSError:
        return None
    rest = text[text.rindex(")") + 2:].split()
    return int(rest[1]), rest[0]  # (ppid, state)


def descendants(root: int) -> set:
    """Pids of every live process below `root` (children, their children, ...)."""
    children = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            info = _ppid_and_state(int(name))
            if info is not None:
                children.setdefault(info[0], []).append(int(name))
    out, todo = set(), [root]
    while todo:
        for c in children.get(todo.pop(), []):
            if c not in out:
                out.add(c)
                todo.append(c)
    return out


def alive(pids) -> list:
    """The pids among `pids` that still run (zombies, already dead, are not counted)."""
    out = []
    for pid in pids:
        info = _ppid_and_state(pid)
        if info is not None and info[1] not in ("Z", "X"):
            out.append(pid)
    return out


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            return fh.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def start_sweep(tmp_path, jobs=3):
    """The long sweep as a program; 3 jobs: the sweep's own process and 2 worker processes."""
    cfg = tmp_path / "long.toml"
    cfg.write_text(CONFIG)
    out = tmp_path / "long.zarr"
    proc = subprocess.Popen([sys.executable, "-m", "jaxdamper", "sweep", str(cfg), "--out",
                             str(out), "--jobs", str(jobs), "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_as_from_a_terminal)
    return proc, out


def _as_from_a_terminal():
    """Ctrl-C at its default in the child, as from a terminal: a test run started as a
    background shell job would otherwise hand the sweep SIGINT ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_for_workers(proc, n, timeout=90.0) -> set:
    """Wait until `n` spawned workers run under `proc`; return every descendant seen."""
    seen = set()
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if proc.poll() is not None:
            raise AssertionError(f"the sweep ended early: {proc.communicate()}")
        d = descendants(proc.pid)
        seen |= d
        workers = [p for p in d if "spawn_main" in _cmdline(p)]
        if len(workers) >= n:
            return seen
        time.sleep(0.05)
    raise AssertionError("the workers did not start")


def assert_none_survive(pids, seconds=5.0):
    time.sleep(seconds)
    left = alive(pids)
    assert not left, [(p, _cmdline(p)) for p in left]


def _finish(proc, timeout=60):
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        return proc.communicate()


def test_sigkill_of_the_sweep_leaves_no_worker_running(tmp_path):
    proc, out = start_sweep(tmp_path)
    seen = wait_for_workers(proc, 2)
    time.sleep(1.0)  # workers importing JAX / compiling: the expensive part
    seen |= descendants(proc.pid)
    assert len(seen) >= 3  # two workers and the resource tracker
    proc.kill()
    proc.wait(timeout=10)
    assert_none_survive(seen)


def test_sigterm_ends_cleanly_resumable_and_leaves_nothing(tmp_path):
    from jaxdamper.sweep.config import load_config
    from jaxdamper.sweep.storage import verify_store

    proc, out = start_sweep(tmp_path)
    seen = wait_for_workers(proc, 2)
    time.sleep(1.0)
    seen |= descendants(proc.pid)
    proc.send_signal(signal.SIGTERM)
    _, err = _finish(proc)
    assert proc.returncode == 143, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxdamper: terminated"), err
    assert "--resume" in lines[0] and "Traceback" not in err
    assert_none_survive(seen)
    verify_store(str(out), load_config(str(tmp_path / "long.toml")))  # resumable as it is


def test_a_finished_sweep_leaves_no_process_behind(tmp_path):
    """When a sweep's command has ended, so have its worker, the pool's guard and
    multiprocessing's resource tracker: checked the moment the command's exit is seen, not
    after a grace period. (Before `cli._stop_resource_tracker` the tracker outlived the
    command by the moment it took to notice the closed pipe — seen by a parent that checks
    the process group right after its wait returns — which this check, a few milliseconds
    later, does not reliably catch.) Three points of the module's sweep (its kernel: the
    grid's values are traced), two jobs: this process and one worker."""
    cfg = tmp_path / "short.toml"
    cfg.write_text(CONFIG.replace("[1e-11, 1e-8, 12]", "[1e-10, 1e-8, 3]"))
    proc = subprocess.Popen([sys.executable, "-m", "jaxdamper", "sweep", str(cfg), "--out",
                             str(tmp_path / "short.zarr"), "--jobs", "2", "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    import threading

    seen = {}  # pid -> its command line, while the sweep runs

    def watch():
        while proc.poll() is None:
            for p in descendants(proc.pid) - set(seen):
                seen[p] = _cmdline(p)
            time.sleep(0.05)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    proc.wait(timeout=300)  # returns the moment the command has ended
    left = alive(list(seen))
    watcher.join()
    out, err = proc.communicate()
    assert proc.returncode == 0, err
    assert "3 computed" in out
    # the processes were seen: the worker and the resource tracker
    assert any("spawn_main" in c for c in seen.values()), seen
    assert any("resource_tracker" in c for c in seen.values()), seen
    assert not left, [(p, _cmdline(p)) for p in left]


def test_ctrl_c_while_workers_start_prints_no_worker_traceback(tmp_path):
    """Row 8: Ctrl-C goes to the whole foreground process group, workers included."""
    proc, out = start_sweep(tmp_path)
    seen = wait_for_workers(proc, 2)  # the workers exist and are still importing JAX
    time.sleep(0.5)
    seen |= descendants(proc.pid)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = _finish(proc)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxdamper: interrupted"), err
    assert_none_survive(seen)


# ---- issue 23: one signal path for every command ------------------------------------------
# Long runs of the one-process commands (minutes): the signal lands while JAX computes.
LONG = {
    "simulate": ["simulate", "--periods", "3000", "--max-steps", "100000000", "--n-save",
                 "3000", "--out", "{tmp}/sim.csv"],
    "vehicle": ["vehicle", "--t-end", "2000", "--max-steps", "100000000", "--out",
                "{tmp}/veh.csv"],
    "sensitivity": ["sensitivity", "--wrt", "beta", "--periods", "3000", "--max-steps",
                    "100000000"],
}


def _threads(pid: int) -> int:
    try:
        return len(os.listdir(f"/proc/{pid}/task"))
    except OSError:
        return 0


@pytest.mark.parametrize("command,sig", [
    ("vehicle", signal.SIGTERM),   # before issue 23: swallowed in a gc callback, ran on
    pytest.param("simulate", signal.SIGTERM, marks=pytest.mark.slow),
    pytest.param("vehicle", signal.SIGINT, marks=pytest.mark.slow),
    pytest.param("sensitivity", signal.SIGTERM, marks=pytest.mark.slow),
    pytest.param("simulate", signal.SIGINT, marks=pytest.mark.slow),
])
def test_signal_during_a_solve_ends_with_its_code_and_no_output(command, sig, tmp_path):
    """SIGTERM/SIGINT while XLA computes: exit 143/130 within seconds with one line, never 139
    (a segfault of JAX's threads at interpreter shutdown, 6 of 11 runs in the issue's probe),
    never a signal swallowed by a gc callback (the run went on: measured with the code before
    issue 23, `vehicle` SIGTERM after 8 s still running 60 s later), and no output file,
    neither the CSV nor its sidecar (outputs are complete or absent)."""
    argv = [a.format(tmp=tmp_path) for a in LONG[command]]
    proc = subprocess.Popen([sys.executable, "-m", "jaxdamper", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    t0 = time.monotonic()
    while _threads(proc.pid) < 8 and time.monotonic() - t0 < 90:  # XLA's pools are up
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    time.sleep(8.0)  # compiling or solving
    proc.send_signal(sig)
    _, err = _finish(proc, timeout=30)  # killed (-9, the test fails) if it runs on
    want = 143 if sig == signal.SIGTERM else 130
    assert proc.returncode == want, (proc.returncode, err)
    lines = err.strip().splitlines()
    word = "terminated" if sig == signal.SIGTERM else "interrupted"
    assert len(lines) == 1 and lines[0].startswith(f"jaxdamper: {word}"), err
    assert "Traceback" not in err
    assert [f for f in os.listdir(tmp_path)] == []


# A process pool still alive when the program leaves through `os._exit` (every exit after a
# signal does): its task and result queues (a Queue and a SimpleQueue, as concurrent.futures
# makes them: 5 named semaphores) are still registered with multiprocessing's resource tracker,
# which then printed "There appear to be 5 leaked semaphore objects" on stderr after the
# command's line. Deterministic here; in the Ctrl-C test above a race decides whether the pool
# is freed before the exit (its CI failure of 2026-12-24: 4 leaked).
QUEUES_ALIVE_AT_EXIT = textwrap.dedent("""\
    import multiprocessing
    from jaxdamper.cli import _exit_now
    ctx = multiprocessing.get_context("spawn")
    tasks, results = ctx.Queue(), ctx.SimpleQueue()
    _exit_now(130)
    """)


def test_exit_after_a_signal_leaves_no_semaphore_to_the_resource_tracker():
    proc = subprocess.run([sys.executable, "-c", QUEUES_ALIVE_AT_EXIT], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.strip() == "", proc.stderr  # no "leaked semaphore objects" warning
