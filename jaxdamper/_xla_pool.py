"""One thread in XLA's CPU pool for a sweep's processes (issue 21).

A sweep computes its chunks in `jobs` processes, one core's worth of work each. XLA's CPU
client, though, sizes its own intra-op thread pool from the cores the process may run on when
the backend is created, and splits a chunk's loop body over that pool: for a 128-lane chunk of
the damper (tens of flops a lane per fused loop) the threads cost more in handing work to each
other than they save. Measured (benchmarks/results/sweep.md, round 10): half of BD-10k's chunks
in one process, 12.5–16.4 CPU-s in 8.5–11.0 s with XLA's default pool, 7.5–9.7 CPU-s in
7.5–9.7 s with one thread; the README's BD-10k end to end, A B A B, warm 16.1 s against 20.3 s
(pair ratio 0.80, CPU 0.77), cold 23.4 s against 26.2 s (0.89, CPU 0.80), the same dataset bit
for bit.

JAX has no option for the pool's size; its maintainers' advice is the process's CPU affinity
(jax-ml/jax#1539), which the pool is sized from. `one_thread_backend` narrows the affinity to
one core only while the backend is created, then gives every thread created meanwhile (the
pool's among them) and the calling thread the affinity found before, so the operating system
still places the process on any core. It does nothing when the backend exists already (its
pool is made), on a process limited to one core, outside Linux, or when
`JAXDAMPER_XLA_POOL=default`.
"""

from __future__ import annotations

import os
import threading

ENV = "JAXDAMPER_XLA_POOL"  # "one" (the default) or "default" (XLA's own pool size)


def _threads() -> set:
    try:
        return {int(t) for t in os.listdir("/proc/self/task")}
    except OSError:
        return set()


def backend_created() -> bool:
    """Whether JAX's backends exist in this process (then their pool is sized already)."""
    from jax._src import xla_bridge

    created = getattr(xla_bridge, "backends_are_initialized", None)
    return True if created is None else bool(created())


def one_thread_backend() -> bool:
    """Create JAX's CPU backend with one thread in XLA's intra-op pool, unless it exists
    already (module docstring). **Returns:** True if it created it so."""
    if os.environ.get(ENV, "one") != "one" or not hasattr(os, "sched_setaffinity"):
        return False
    if backend_created():
        return False
    mask = os.sched_getaffinity(0)
    if len(mask) <= 1:
        return False
    before = _threads()
    os.sched_setaffinity(0, {min(mask)})  # this thread only (Linux: 0 is the caller)
    try:
        import jax

        jax.devices()  # creates the backend, and its pool sized from one core
    finally:
        for tid in (_threads() - before) | {threading.get_native_id()}:
            try:
                os.sched_setaffinity(tid, mask)
            except OSError:  # a thread that ended meanwhile
                pass
    return True
