"""Quarter-car metrics: integrals against sampled signals and an independent Wk filter
(scipy.signal from the standard's formulas), derivatives against finite differences."""

import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import signal

import jaxdamper  # noqa: F401  (float64)
from jaxdamper.params import Params
from jaxdamper.vehicle import simulate_vehicle
from jaxdamper.vehicle.metrics import vehicle_metrics
from jaxdamper.vehicle.quarter_car import VehicleParams, quarter_car
from jaxdamper.vehicle.roads import parse_road


def wk_scipy():
    """Wk (ISO 2631-1 Annex A) as one analogue transfer function, polynomials built here from
    the standard's four factors (not from jaxdamper's sections)."""
    w = {i: 2 * math.pi * f for i, f in ((1, 0.4), (2, 100.0), (3, 12.5), (4, 12.5),
                                         (5, 2.37), (6, 3.35))}
    q1, q4, q5, q6 = 1 / math.sqrt(2), 0.63, 0.91, 0.91
    num = np.polymul([1, 0, 0], [w[2] ** 2])                              # high × low pass
    den = np.polymul([1, w[1] / q1, w[1] ** 2], [1, w[2] / q1, w[2] ** 2])
    num = np.polymul(num, [1 / w[3], 1])                                  # a-v transition
    den = np.polymul(den, [1 / w[4] ** 2, 1 / (w[4] * q4), 1])
    num = np.polymul(num, np.array([1 / w[5] ** 2, 1 / (w[5] * q5), 1]) * (w[5] / w[6]) ** 2)
    den = np.polymul(den, [1 / w[6] ** 2, 1 / (w[6] * q6), 1])             # upward step
    return num, den


@pytest.fixture(scope="module")
def road_run():
    return simulate_vehicle(VehicleParams(), Params(d=1.2e-3), "iso8608:C:20:2", t_end=4.0,
                            t_start=0.0, n_save=16001, rtol=1e-8, atol=1e-10)


def test_integral_metrics_match_sampled_signals(road_run):
    r = road_run
    t = r["t"]
    win = t >= 2.0   # any window works: compare integrals over [2, 4] from samples
    from scipy.integrate import trapezoid

    def rms(x):
        return math.sqrt(trapezoid(x[win] ** 2, t[win]) / (t[win][-1] - t[win][0]))

    # the run's own metrics are over [0, 4]: recompute over the whole run
    def rms_all(x):
        return math.sqrt(trapezoid(x**2, t) / (t[-1] - t[0]))

    m = r.metrics
    assert m["rms_body_acc"] == pytest.approx(rms_all(r["body_acc"]), rel=1e-4)
    assert m["rms_travel"] == pytest.approx(rms_all(r["travel"]), rel=1e-4)
    F_st = (4500 + 500) * 9.80665
    assert m["rms_tyre_load_ratio"] == pytest.approx(rms_all(r["tyre_force"] / F_st - 1),
                                                     rel=1e-4)
    power = trapezoid(r["damper_force"] * r["damper_velocity"], t) / t[-1]
    assert m["damper_power"] == pytest.approx(power, rel=1e-4)
    # the running-maximum follower against the dense samples (16001 over 4 s: 0.25 ms apart)
    assert m["max_travel"] == pytest.approx(np.max(np.abs(r["travel"])), rel=2e-3)
    assert rms(r["body_acc"]) > 0.1   # a real signal


def test_wk_weighted_rms_against_scipy_filter_of_the_body_acceleration(road_run):
    r = road_run
    num, den = wk_scipy()
    _, y, _ = signal.lsim((num, den), r["body_acc"], r["t"])
    np.testing.assert_allclose(r["body_acc_wk"], y, atol=2e-3 * np.max(np.abs(y)))
    from scipy.integrate import trapezoid

    rms_ref = math.sqrt(trapezoid(y**2, r["t"]) / r["t"][-1])
    assert r.metrics["rms_body_acc_wk"] == pytest.approx(rms_ref, rel=2e-3)
    # Wk attenuates the wheel-hop band: the weighted RMS is below the unweighted one
    assert r.metrics["rms_body_acc_wk"] < r.metrics["rms_body_acc"]


def test_lift_off_reported():
    small = simulate_vehicle(road="bump:0.02:1.0:10", t_end=1.5, n_save=301)
    big = simulate_vehicle(road="bump:0.15:1.0:10", t_end=1.5, n_save=301)
    assert small.metrics["tyre_lift_off"] is False and small.metrics["lift_off_impulse"] == 0
    assert big.metrics["tyre_lift_off"] is True and big.metrics["lift_off_impulse"] > 0
    assert np.min(big["tyre_force"]) == 0.0 and np.min(small["tyre_force"]) > 0


@pytest.mark.parametrize("damper, p", [
    pytest.param("full", Params(d=1.7e-3, c_h=1e-6, x_pre=1.0),   # valve shut: smooth
                 marks=pytest.mark.slow),
    pytest.param("full", Params(d=1.2e-3), marks=pytest.mark.slow),  # blowing off
])
def test_forward_derivatives_match_central_differences(damper, p):
    m = quarter_car(damper)
    road, _ = parse_road("iso8608:C:20:1", t_end=2.0)
    names = ("d", "k_s", "m_s", "c_t")
    x0 = jnp.array([float(p.d), 4.0e5, 4500.0, 2.0e3])

    def f(x):
        v = VehicleParams(k_s=x[1], m_s=x[2], c_t=x[3])
        r = vehicle_metrics(m, v, p.replace(d=x[0]), road, t_end=2.0, t_start=1.0,
                            n_save=101, rtol=1e-9, atol=1e-11, adjoint=diffrax.ForwardMode())
        return jnp.stack([r["rms_body_acc_wk"], r["rms_tyre_load_ratio"], r["damper_power"]])

    J = np.asarray(jax.jacfwd(f)(x0))
    assert np.all(np.isfinite(J))
    # error of x·∂f/∂x relative to the metric's largest such sensitivity (as derivatives/)
    scale = np.max(np.abs(J * np.asarray(x0)[None, :]), axis=1)
    for i, n in enumerate(names):
        h = 1e-5 * float(x0[i])
        e = jnp.zeros(4).at[i].set(h)
        fd = (np.asarray(f(x0 + e)) - np.asarray(f(x0 - e))) / (2 * h)
        err = np.abs(J[:, i] - fd) * float(x0[i]) / scale
        assert np.all(err < 1e-3), (n, J[:, i], fd)


def test_one_direction_derivative_through_the_blowing_off_damper():
    """Fast default check: d(rms_body_acc_wk)/d(d) by one jvp against a central difference."""
    m = quarter_car("full")
    road, _ = parse_road("iso8608:C:20:1", t_end=1.5)

    def f(d):
        r = vehicle_metrics(m, VehicleParams(), Params(d=d), road, t_end=1.5, t_start=0.5,
                            n_save=51, rtol=1e-9, atol=1e-11, adjoint=diffrax.ForwardMode())
        return r["rms_body_acc_wk"]

    # one kernel, jitted, for the derivative and for the central difference's two values (its
    # primal output: the same solve as `f`'s, no derivative in it): the quarter car's primal
    # kernel of the blowing-off damper is ~10 CPU-s of compile that no other default test needs
    value_and_jvp = jax.jit(lambda d: jax.jvp(f, (d,), (jnp.ones_like(d),)))
    d0 = 1.2e-3
    val, der = value_and_jvp(jnp.asarray(d0))
    h = 1e-5 * d0
    fd = (float(value_and_jvp(jnp.asarray(d0 + h))[0])
          - float(value_and_jvp(jnp.asarray(d0 - h))[0])) / (2 * h)
    assert np.isfinite(float(der)) and abs(float(der)) > 0
    assert abs(float(der) - fd) <= 1e-3 * abs(fd)


@pytest.mark.slow
def test_project_sensitivity_for_the_quarter_car():
    """`jaxdamper.sensitivity(model="quarter-car")`: forward mode, consistent with its own
    finite-difference check, over vehicle and damper names."""
    import jaxdamper as jd

    r = jd.sensitivity("rms_body_acc_wk", ["d", "k_s", "m_s"], {"d": 2e-3, "k": 7e4},
                       "iso8608:C:20:1", model="quarter-car",
                       options=jd.SolveOptions(rtol=1e-8, atol=1e-10), fd_step=1e-3)
    assert set(r.gradient) == {"d", "k_s", "m_s"} and r.consistent, r.to_json()
    assert r.unit == "m/s^2" and r.value > 0
