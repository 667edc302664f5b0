"""Which integration loop a default `period_metrics` traces: by the lanes it is vmapped over
(and the lean loop's clip floor against diffrax's).

A single point runs diffrax's loop (the lean loop is ~2x slower at one lane), a vmapped batch
of `LEAN_MIN_LANES` or more the lean loop (`jaxdamper.solver.lean.batch_lanes`,
`jaxdamper.metrics.period.lean_by_default`; docs/benchmarks.md "The lean loop"). These tests
only trace (`jax.make_jaxpr`, `jax.eval_shape`): they check the decision, not the numbers
(tests/test_lean_loop.py compares the two loops' steps and metrics).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import pytest

import jaxdamper as jd
from jaxdamper.metrics import period as period_mod
from jaxdamper.solver import Tsit5Unrolled
from jaxdamper.solver.lean import LEAN_MIN_LANES, batch_lanes


def _lanes_under(transform, shape):
    seen = []

    def f(x):
        seen.append(batch_lanes({"a": x, "n": 3}))  # an int leaf is not an array: skipped
        return x

    jax.eval_shape(transform(f), jnp.zeros(shape))
    return seen[-1]


def test_batch_lanes_counts_every_vmap_around_the_leaves():
    assert _lanes_under(lambda f: f, ()) == 1
    assert _lanes_under(jax.jit, ()) == 1
    assert _lanes_under(jax.vmap, (5,)) == 5
    assert _lanes_under(lambda f: jax.jit(jax.vmap(f)), (7,)) == 7
    assert _lanes_under(lambda f: jax.vmap(jax.vmap(f)), (3, 4)) == 12
    # a jit inside the vmap is traced at one lane's shapes: the lanes are not visible there
    assert _lanes_under(lambda f: jax.vmap(jax.jit(f)), (6,)) == 1


def test_batch_lanes_ignores_tangent_lanes_and_gradients():
    seen = []

    def f(x):
        seen.append(batch_lanes(x))
        return jnp.sin(x) * x

    x = jnp.asarray([0.3, 0.7])
    # jacfwd of one (2-vector) point: a vmap over tangents only
    jac = jax.jacfwd(f)(x)
    assert seen[-1] == 1
    assert jnp.allclose(jac, jnp.diag(jnp.cos(x) * x + jnp.sin(x)))
    # reverse mode passes the probe (stop_gradient): the gradient is f's own
    g = jax.grad(lambda y: f(y).sum())(x)
    assert jnp.allclose(g, jnp.cos(x) * x + jnp.sin(x))
    # a batch of points under jacfwd: the points' lanes are counted
    jax.vmap(jax.jacfwd(f))(jnp.ones((5, 2)))
    assert seen[-1] == 5


@pytest.fixture
def loops(monkeypatch):
    """Record, while `period_metrics` is traced, whether the lean loop is used."""
    used = []
    real = period_mod.lean_solve

    def spy(*a, **k):
        used.append("lean")
        return real(*a, **k)

    monkeypatch.setattr(period_mod, "lean_solve", spy)
    monkeypatch.delenv("JAXDAMPER_LEAN", raising=False)
    return used


_CASES = iter(range(1000))


def _trace(lanes, solver=None):
    # `_solve_period` is a jit: a trace cached by an earlier case (or module) would hide the
    # decision, so every case has a `max_steps` (a static argument) of its own
    max_steps = 54_321 + next(_CASES)

    def one(beta):
        return jd.period_metrics(jd.CompressibleModel(), jd.Params(beta=beta), jd.eq41(),
                                 periods=1.0, solver=solver, max_steps=max_steps)["energy"]

    if lanes is None:
        jax.make_jaxpr(one)(jnp.asarray(1e-9))
    else:
        jax.make_jaxpr(jax.vmap(one))(jnp.full((lanes,), 1e-9))


def test_default_loop_by_lane_count(loops):
    _trace(None)
    assert loops == []  # one point: diffrax's loop
    _trace(LEAN_MIN_LANES - 1)
    assert loops == []
    _trace(LEAN_MIN_LANES)
    assert loops == ["lean"]
    # an explicit choice wins over the lane count
    _trace(LEAN_MIN_LANES, solver=Tsit5Unrolled(lean=False))
    assert loops == ["lean"]


def test_environment_wins_over_the_lane_count(monkeypatch):
    monkeypatch.delenv("JAXDAMPER_LEAN", raising=False)
    assert not period_mod.lean_by_default(lambda: 1)
    assert period_mod.lean_by_default(lambda: LEAN_MIN_LANES)
    monkeypatch.setenv("JAXDAMPER_LEAN", "0")
    assert not period_mod.lean_by_default(lambda: 1000)
    monkeypatch.setenv("JAXDAMPER_LEAN", "1")
    assert period_mod.lean_by_default(lambda: 1)


def test_clip_floor_is_prevbefore_applied_100_times():
    # diffrax's clip floor of a solve's end time (`eqxi.prevbefore` 100 times), which the lean
    # loop forms in one step from the bit pattern: equal bit for bit, binade boundaries included
    import equinox.internal as eqxi
    import numpy as np

    from jaxdamper.solver.lean import _floats_before

    rng = np.random.default_rng(3)
    edges = [0.2, 0.4, 1.0, 2.0, 4.0, 0.41887902047863906, np.nextafter(2.0, 3.0), 2.0 ** -1000]
    xs = np.concatenate([10 ** rng.uniform(-6, 4, 50), edges])
    for x in xs:
        ref = jnp.asarray(x)
        for _ in range(100):
            ref = eqxi.prevbefore(ref)
        got = _floats_before(jnp.asarray(x), 100)
        assert float(got) == float(ref), x


def test_dyno_speeds_pick_the_loop_by_their_lanes(loops):
    # the dyno's sine tests call `_solve_period` themselves (not `solve_period`): the lanes
    # of their vmap over speeds choose the loop as well (`metrics.period.with_loop`)
    from jaxdamper.dyno import curve_metrics

    def trace(n_speeds):
        max_steps = 54_321 + next(_CASES)  # a trace of its own (see `_trace`)
        jax.make_jaxpr(lambda v: curve_metrics(jd.CompressibleModel(), jd.Params(), 0.05, v, 1,
                                               max_steps=max_steps)["energy"])(
            jnp.linspace(0.1, 0.4, n_speeds))

    trace(LEAN_MIN_LANES - 1)
    assert loops == []
    trace(LEAN_MIN_LANES)
    assert loops == ["lean"]
