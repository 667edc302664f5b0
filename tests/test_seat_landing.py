"""Landings located by `LandingController` (jaxdamper/solver/landing.py): against the closed-form
landing of a valve released on its spring, from any first step, and at the BD-10k points where
an unbounded secant once stalled the solve."""

from __future__ import annotations

import diffrax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdamper as jd
from jaxdamper.models.seat import seat_acceleration
from jaxdamper.solver import LandingController, SeatedSolver, Tsit5Unrolled

# a valve of natural frequency OMEGA on a spring with preload X_PRE, released at rest from X0
# (no pressure): X(t) = (X0 + X_PRE)·cos(ωt) − X_PRE lands at cos(ωt*) = X_PRE/(X0 + X_PRE)
# with speed (X0 + X_PRE)·ω·sin(ωt*), then rests (the spring holds it on the seat)
OMEGA, X_PRE, X0 = 2.0 * np.pi * 50.0, 0.5, 1.0
T_LAND = np.arccos(X_PRE / (X0 + X_PRE)) / OMEGA


def _rhs(t, y, args):
    x, v = y
    return jnp.stack([v, seat_acceleration(x, v, -OMEGA**2 * (x + X_PRE))])


def _solve(controller, dt0, ts, rtol=1e-6, atol=1e-8):
    # t1 and a given dt0 as arrays (a Python float is a static argument of diffeqsolve's
    # filter_jit): one compile per controller (and dt0 given or not), whatever the values
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(_rhs), SeatedSolver(Tsit5Unrolled(), seats=((0, 1),)), t0=0.0,
        t1=ts[-1], dt0=None if dt0 is None else jnp.asarray(dt0), y0=jnp.array([X0, 0.0]),
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=controller, max_steps=20_000, throw=False,
        adjoint=diffrax.ForwardMode())
    return sol


def _controllers(rtol=1e-6, atol=1e-8):
    pid = diffrax.PIDController(rtol=rtol, atol=atol)
    return {"pid": pid, "landing": LandingController(pid, ((0, 1),)),
            "landing, no prediction": LandingController(pid, ((0, 1),), predict=False)}


def _save_times(t_end):
    """301 samples of [0, t_end] and two at the closed-form landing ± 1 µs (one shape for
    every solve of this module: one compile per controller)."""
    return np.sort(np.concatenate([np.linspace(0.0, t_end, 301),
                                   T_LAND + np.array([-1e-6, 1e-6])]))


@pytest.mark.parametrize("name", ["pid", "landing", "landing, no prediction"])
@pytest.mark.parametrize("dt0", [None, 1e-6, 10.0])
def test_landing_time_is_the_closed_form_one(name, dt0):
    """The valve rests on its seat from the closed-form landing time on, to within the
    travel's tolerance over the landing speed, whatever the first step (10 s = 500 periods of
    the valve: the wild guess that once stalled the secant at zero-length steps)."""
    ts = _save_times(3 * T_LAND)
    sol = _solve(_controllers()[name], dt0, jnp.asarray(ts))
    assert int(sol.result._value) == 0
    x = np.asarray(sol.ys[:, 0])
    v_land = (X0 + X_PRE) * OMEGA * np.sin(OMEGA * T_LAND)
    slack = (1e-8 + 1e-6 * X0) / v_land + 1e-9  # atol + rtol·x on the travel, in time
    assert np.all(x[ts >= T_LAND + slack] == 0.0)
    assert np.all(x[ts <= T_LAND - slack - 1e-6] > 0.0)
    before = ts < T_LAND - 1e-6
    exact = (X0 + X_PRE) * np.cos(OMEGA * ts[before]) - X_PRE
    np.testing.assert_allclose(x[before], exact, atol=1e-5)


def test_the_secant_needs_fewer_tries_than_step_halving():
    """One fall onto the seat: the PID alone shrinks a rejected landing by at most ×0.2 per
    try and needs dozens of tries (39 measured, three of them for the first step); the secant
    retry, with or without the prediction, needs a third of that at most."""
    ts = jnp.asarray(_save_times(2 * T_LAND))  # saves do not change diffrax's steps
    rejected = {n: int(_solve(c, None, ts).stats["num_rejected_steps"])
                for n, c in _controllers().items()}
    assert rejected["pid"] >= 15, rejected
    assert 3 * rejected["landing, no prediction"] <= rejected["pid"], rejected
    assert 3 * rejected["landing"] <= rejected["pid"], rejected


@pytest.mark.parametrize("d", [5.1212e-4, 5.3636e-4])
def test_bd10k_points_whose_first_measured_step_overshot(d):
    """β = 3.678e-10: the monitored solve starts at t_s with the valve 4 µm above its seat and
    closing; diffrax's first step guess (1e-2 s) overshoots by 1e12 tolerances. An unbounded
    secant cut the retry below the resolution of t and the solve hit max_steps there."""
    m = jd.period_metrics(jd.FullModel(), jd.Params().replace(beta=3.67837977e-10, d=d),
                          jd.eq41())
    assert int(m["status"]) == 0
    assert float(m["n_steps"]) < 20_000
    assert 15 <= float(m["valve_openings"]) <= 30


def test_a_landing_below_the_resolution_of_t_is_taken():
    """At rtol 1e-9 / atol 1e-10 a closing valve within atol of its seat can be less than one
    ulp of t from it (β = 3.05e-10, d = 2.09 mm: 5e-13 of its scaled travel at t = 0.277 s):
    the secant's retry rounded to a zero-length step and the solve stalled at max_steps. A
    landing tried at ~100 ulps of t is now taken."""
    m = jd.period_metrics(jd.FullModel(), jd.Params().replace(beta=3.0539e-10, d=2.0879e-3),
                          jd.eq41(), rtol=1e-9, atol=1e-10, max_steps=200_000)
    assert int(m["status"]) == 0
    ref = jd.period_metrics(jd.FullModel(), jd.Params().replace(beta=3.0539e-10, d=2.0879e-3),
                            jd.eq41(), rtol=1e-6, atol=1e-8)
    assert abs(float(m["energy"]) / float(ref["energy"]) - 1.0) < 1e-4
