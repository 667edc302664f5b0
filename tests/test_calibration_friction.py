"""Dahl presliding seal friction in the quasi-static-valve model (issue 18, friction="dahl"):
against an independent SciPy solve of the same two-state law, and Dahl's closed form under a
constant velocity."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import jaxdamper as jd
from jaxdamper.calibration.config import FitConfig, start_params
from jaxdamper.calibration.fit import model_by_name

P = start_params(FitConfig()).replace(p_gas=0.0, A_rod=0.0, f_c=30.0, k_f=5e4)
DAHL = model_by_name("quasi-static-valve", friction="dahl")


def test_dahl_friction_against_scipy():
    from scipy.integrate import solve_ivp

    amp, w = 0.0185, 2 * np.pi
    drive = jd.Harmonic(a=jnp.array([-amp]), b=jnp.zeros(1), omega=w)
    ts = np.linspace(0, 1.0, 301)
    out = jd.solve_ode(DAHL, DAHL.make_args(P, drive), jnp.asarray(ts),
                       jd.solve.default_solver(), 1e-10, 1e-12)[1]
    A, V, beta = 4.9e-4, 2.5e-5, 5e-8
    D1 = 128 * 0.016 * 0.017 / (np.pi * 0.9e-3**4)
    D2 = 0.5 * 870 / (2 * (np.pi * 0.9e-3**2 / 4) ** 2)
    k, xc, Av, dv, g = 2e4, 2e-3, 4.9e-5, 5e-3, 4e3

    def f(t, s):
        z, ff = s
        v = amp * w * np.sin(w * t)
        qo = np.sign(z) * 2 * abs(z) / (D1 + np.sqrt(D1**2 + 4 * D2 * abs(z)))
        X = max(Av * abs(z) - k * xc, 0.0) / k
        R = 0.7 * (g * X / (1 + g * X)) * X * np.pi * dv * np.sin(np.pi / 4) * np.sqrt(2 / 870)
        qv = np.sign(z) * R * np.sqrt(abs(z))
        return [2.0 / (beta * V) * (A * v - qo - qv), 5e4 * (v - abs(v) * ff / 30.0)]

    ref = solve_ivp(f, (0, 1.0), [0.0, 0.0], t_eval=ts, rtol=1e-10, atol=[1e-6, 1e-9],
                    method="LSODA")
    expect = A * ref.y[0] + ref.y[1]
    np.testing.assert_allclose(np.asarray(out["force"]), expect, rtol=1e-5, atol=1e-3)
    # the friction reaches f_c within ~3 f_c/k_f = 1.8 mm of the reversal, whatever the speed
    assert np.max(np.abs(ref.y[1])) == pytest.approx(30.0, rel=1e-3)


def test_dahl_closed_form_at_constant_velocity():
    """ẏ = v > 0 from rest: F_f(x) = f_c (1 − exp(−k_f x / f_c)), x = v t (no oil force:
    a huge orifice and a soft column make A·z negligible next to it)."""
    v = 1e-3
    p = P.replace(d=1.0e-2, beta=1e-5)
    drive = jd.Harmonic(a=jnp.array([0.0]), b=jnp.array([v]), omega=1.0)  # y = v sin t ≈ v t
    ts = np.linspace(0, 0.05, 51)
    st, out, _ = jd.solve_ode(DAHL, DAHL.make_args(p, drive), jnp.asarray(ts),
                              jd.solve.default_solver(), 1e-11, 1e-13)
    scale = float(DAHL.make_args(p, drive).f_scale)
    ff = np.asarray(st[:, 1]) * scale
    x = v * np.sin(ts)  # the drive's exact displacement
    # dF/dt = k_f ẏ (1 − F/f_c) with ẏ > 0 ⇒ F = f_c (1 − exp(−k_f y / f_c)) exactly
    np.testing.assert_allclose(ff, 30.0 * (1 - np.exp(-5e4 * x / 30.0)), rtol=1e-7, atol=1e-9)


def test_tanh_is_the_default_and_dahl_is_refused_elsewhere():
    assert model_by_name("quasi-static-valve").friction == "tanh"
    assert model_by_name("quasi-static-valve").n_state == 2 and DAHL.n_state == 3
    with pytest.raises(ValueError, match="quasi-static-valve model only"):
        model_by_name("full", friction="dahl")
    with pytest.raises(ValueError, match="allowed are tanh, dahl"):
        model_by_name("quasi-static-valve", friction="lugre")
    assert math.isclose(float(jd.Params().k_f), 2e5)
