"""The input evaluated once per solver step for every stage and the monitor
(`jaxdamper.inputs.values_at`, `Tsit5Unrolled.step_sharing`, issue 21): the values against a
direct NumPy evaluation of eq 41, and the sweep's path (the lean loop, 4 lanes) with the input
shared against the same input evaluated at every call site (a `Harmonic` subclass, which
`shares_values` refuses): the same metrics bit for bit on jax >= 0.10; on the declared floor's
jax 0.8.0 the two programs round differently and agree to the solver's tolerance."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

import jaxdamper as jd
from jaxdamper.inputs import (
    EQ41_COS_MM,
    EQ41_OMEGA,
    EQ41_SIN_MM,
    Fixed,
    Harmonic,
    eq41,
    shares_values,
    values_at,
)
from jaxdamper.metrics import period_metrics
from jaxdamper.params import replace_params
from jaxdamper.solver.tsit5 import _stage_inputs


class _OwnHarmonic(Harmonic):
    """eq 41 as a subclass: evaluated at every call site (not shared)."""


def _own(drive):
    return _OwnHarmonic(a=drive.a, b=drive.b, omega=drive.omega)


def test_values_at_against_numpy_and_the_drive_itself():
    drive = eq41()
    t = np.linspace(0.0, 0.5, 7)
    got = jax.jit(lambda ts: [(v.y, v.ydot, v.yddot) for v in values_at(drive, list(ts))])(
        jnp.asarray(t))
    n = np.arange(1, 6)
    a, b = np.array(EQ41_COS_MM) * 1e-3, np.array(EQ41_SIN_MM) * 1e-3
    w = n * EQ41_OMEGA
    for ti, (y, yd, ydd) in zip(t, got):
        c, s = np.cos(w * ti), np.sin(w * ti)
        ref = (np.sum(a * c + b * s), np.sum(w * (b * c - a * s)),
               np.sum(-(w**2) * (a * c + b * s)))
        scale = (np.sum(np.hypot(a, b)), np.sum(w * np.hypot(a, b)),
                 np.sum(w**2 * np.hypot(a, b)))
        for x, r, sc in zip((y, yd, ydd), ref, scale):
            assert abs(float(x) - r) <= 1e-14 * sc
        # the division by an exact one leaves the drive's own values unchanged, bit for bit
        own = jax.jit(lambda x: drive(x))(jnp.asarray(ti))
        assert all(np.asarray(x).tobytes() == np.asarray(o).tobytes()
                   for x, o in zip((y, yd, ydd), own))


def test_fixed_returns_its_values_at_any_time():
    f = Fixed(jnp.asarray(1.0), jnp.asarray(2.0), jnp.asarray(3.0))
    assert [float(x) for x in f(123.0)] == [1.0, 2.0, 3.0]


def test_which_drives_are_shared():
    drive = eq41()
    assert shares_values(drive)
    assert not shares_values(_own(drive))  # a subclass may carry more (a temperature)
    model = jd.FullModel()
    args = model.make_args(jd.Params(), drive)
    term = diffrax.ODETerm(model.rhs)
    t = [jnp.asarray(0.1), jnp.asarray(0.2)]
    assert _stage_inputs(term, args, t, ()) is not None
    assert _stage_inputs(term, model.make_args(jd.Params(), _own(drive)), t, ()) is None


def test_lean_loop_shared_input_gives_the_same_metrics_bit_for_bit():
    # one period from rest (one solve: no transient) on 4 lanes, the lean loop's width, with
    # valve chatter at the low-beta point
    model = jd.FullModel()
    base = jd.Params()
    betas = jnp.asarray([1e-10, 3e-10, 1e-9, 1e-8])

    def metrics(drive):
        def one(beta):
            return period_metrics(model, replace_params(base, {"beta": beta}), drive,
                                  periods=1.0)
        return jax.jit(jax.vmap(one))(betas)

    shared = metrics(eq41())
    own = metrics(_own(eq41()))
    assert int(np.max(np.asarray(shared.n_steps))) > 100
    if tuple(int(v) for v in jax.__version__.split(".")[:2]) >= (0, 10):
        for k in shared.keys():
            assert np.asarray(shared[k]).tobytes() == np.asarray(own[k]).tobytes(), k
    else:
        # the declared floor's XLA (jax 0.8.0) rounds the two programs differently, and the
        # chattering lanes amplify it (measured in CI's floors environment: energy 5e-7,
        # valve_open_fraction 1.6e-4 relative, n_steps 9,602 against 9,604, valve impacts
        # 200 against 202): there the same solution to the solver's tolerance
        for k, rtol in (("energy", 1e-5), ("force_max", 1e-5), ("force_min", 1e-4),
                        ("valve_travel_max", 1e-5), ("valve_open_fraction", 1e-3)):
            np.testing.assert_allclose(np.asarray(shared[k]), np.asarray(own[k]), rtol=rtol,
                                       err_msg=k)
        np.testing.assert_allclose(np.asarray(shared.n_steps), np.asarray(own.n_steps),
                                   rtol=0.01)


def test_harmonic_concrete_and_traced_coefficients_agree_bit_for_bit():
    # concrete amplitudes enter as Python floats, traced ones (a fit's, a design's) are
    # indexed: the same float64 arithmetic either way
    drive = eq41()
    t = jnp.linspace(0.0, 0.4, 33)
    concrete = jax.jit(lambda x: drive(x))(t)
    traced = jax.jit(lambda a, b, x: Harmonic(a=a, b=b, omega=drive.omega)(x))(drive.a, drive.b,
                                                                               t)
    for c, tr in zip(concrete, traced):
        assert np.asarray(c).tobytes() == np.asarray(tr).tobytes()
    # and its derivative in an amplitude is the harmonic itself: d y / d a_1 = cos(ωt)
    dy = jax.vmap(jax.grad(lambda a0, x: Harmonic(a=drive.a.at[0].set(a0), b=drive.b,
                                                  omega=drive.omega)(x)[0]), (None, 0))(
        drive.a[0], t)
    np.testing.assert_allclose(dy, np.cos(EQ41_OMEGA * np.asarray(t)), atol=1e-15)
