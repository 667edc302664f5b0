"""XLA's CPU pool of one thread for a sweep's processes (jaxdamper/_xla_pool.py, issue 21).

The pool is sized from the CPU affinity the process has when JAX's backend is created; the
helper narrows the affinity to one core for that moment only. What must hold afterwards, each
in a fresh interpreter (the backend of this test process exists already):
* every thread of the process — the ones created meanwhile, XLA's pool among them, and the
  caller — has the affinity found before: a thread left on one core would put two sweep
  processes on the same core (measured while building it: 22.6 s against 8–10 s);
* it does nothing where the backend exists already, where the process may use one core only,
  or with `JAXDAMPER_XLA_POOL=default`.
That the sweep's values are the same with it is test_sweep.py's two-process test (its worker
runs with the one-thread pool, this process's thread with XLA's default, bit for bit equal).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setaffinity")
                                or len(os.sched_getaffinity(0)) < 2,
                                reason="needs Linux CPU affinity and two cores")

_PROBE = r"""
import json, os, sys
from jaxdamper._xla_pool import one_thread_backend, backend_created
mask = sorted(os.sched_getaffinity(0))
if sys.argv[1] == "one-core":
    os.sched_setaffinity(0, {mask[0]})
    mask = [mask[0]]
created_before = backend_created()
made = one_thread_backend()
again = one_thread_backend()
import jax.numpy as jnp
float(jnp.arange(1000.0).sum())  # the pool at work
masks = {}
for tid in os.listdir("/proc/self/task"):
    try:
        masks[tid] = sorted(os.sched_getaffinity(int(tid)))
    except OSError:
        pass
print(json.dumps(dict(mask=mask, created_before=created_before, made=made, again=again,
                      masks=masks)))
"""


def _probe(mode, **env):
    out = subprocess.run([sys.executable, "-c", _PROBE, mode], capture_output=True, text=True,
                         timeout=120, env={**os.environ, **env})
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_pool_is_made_once_and_no_thread_stays_on_one_core():
    r = _probe("all")
    assert not r["created_before"] and r["made"] and not r["again"]
    assert len(r["mask"]) >= 2 and len(r["masks"]) > 1
    for tid, mask in r["masks"].items():
        assert mask == r["mask"], (tid, mask, r["mask"])


@pytest.mark.parametrize("mode, env", [("one-core", {}),
                                       ("all", {"JAXDAMPER_XLA_POOL": "default"})])
def test_nothing_is_done_on_one_core_or_when_switched_off(mode, env):
    r = _probe(mode, **env)
    assert not r["made"]
    if mode == "all":  # (on one core the probe narrowed its own thread only)
        for mask in r["masks"].values():
            assert mask == r["mask"]
