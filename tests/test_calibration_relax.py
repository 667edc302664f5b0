"""Issue 18, round 8 (docs/calibration.md §20): Dahl's seal friction with a relaxing lip,
friction = "dahl_r": dF_f/dt = k_f·(ẏ − |ẏ|·F_f/f_c) − r_f·F_f. Checked against an independent
SciPy LSODA solve of the same two ODEs written out here, against the law's closed form at a
constant velocity, and against friction = "dahl" at r_f = 0; the option's plumbing (free-name
checks, the config key, predict's required names, the default free set)."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxdamper as jd
from jaxdamper.calibration.config import FitConfig, start_params
from jaxdamper.calibration.fit import DEFAULT_BOUNDS, check_free, model_by_name
from tests.scipy_reference import QS_START, qs_valve_flow
from tests.test_calibration_seal import _solve  # the states and outputs of one solve

P = start_params(FitConfig()).replace(p_gas=0.0, A_rod=0.0, f_c=30.0, k_f=5e4, r_f=20.0)
RELAX = model_by_name("quasi-static-valve", friction="dahl_r")


def test_relaxing_seal_against_scipy():
    """The whole model (eq 36 with the static valve and the relaxing Dahl state) against
    LSODA on the same two ODEs; force A·z + F_f."""
    from scipy.integrate import solve_ivp

    amp, w = 0.0185, 2 * np.pi
    drive = jd.Harmonic(a=jnp.array([-amp]), b=jnp.zeros(1), omega=w)
    ts = np.linspace(0, 1.0, 301)
    _, out = _solve(RELAX, P, drive, ts)
    A, V, beta = QS_START.A, QS_START.V, QS_START.beta

    def f(t, s):
        z, ff = s
        v = amp * w * np.sin(w * t)
        return [2.0 / (beta * V) * (A * v - qs_valve_flow(z)),
                5e4 * (v - abs(v) * ff / 30.0) - 20.0 * ff]

    ref = solve_ivp(f, (0, 1.0), [0.0, 0.0], t_eval=ts, rtol=1e-10, atol=[1e-6, 1e-9],
                    method="LSODA")
    np.testing.assert_allclose(out["force"], A * ref.y[0] + ref.y[1], rtol=1e-5, atol=1e-3)
    # the relaxation acts: near the turn (ẏ -> 0 at t = 0.5 s) the friction has left f_c
    # before the stroke reverses, where Dahl's state stays at f_c until ẏ changes sign
    i = np.searchsorted(ts, 0.495)
    assert 0.0 < ref.y[1][i] < 0.8 * 30.0


@pytest.mark.parametrize("v", [1e-3, -2e-2])
def test_relaxing_seal_closed_form_at_constant_velocity(v):
    """ẏ = v from rest, z ≈ 0 (a wide orifice, a soft column): the law is linear in F_f,
    dF/dt = k_f·v − a·F, a = k_f|v|/f_c + r_f, so F = (k_f·v/a)(1 − e^{−a t}); its level
    k_f·v/a = f_c·sign(v)·k_f|v|/(k_f|v| + r_f·f_c) is below f_c (0.077·f_c at 1 mm/s)."""
    p = P.replace(d=1.0e-2, beta=1e-5)
    om = 1e-4  # y = (v/om)·sin(om t): ẏ = v·cos(om t), within 5e-9 of v over 1 s
    drive = jd.Harmonic(a=jnp.array([0.0]), b=jnp.array([v / om]), omega=om)
    ts = np.linspace(0, 1.0, 101)
    st, _ = _solve(RELAX, p, drive, ts, 1e-11, 1e-13)
    scale = float(RELAX.make_args(p, drive).f_scale)
    a = 5e4 * abs(v) / 30.0 + 20.0
    np.testing.assert_allclose(st[:, 1] * scale, 5e4 * v / a * (1 - np.exp(-a * ts)),
                               rtol=1e-6, atol=1e-9)


@pytest.mark.slow  # two models compiled (~40 s on the shared 2 cores)
def test_relaxing_seal_at_rate_zero_is_dahl():
    """r_f = 0: friction="dahl"'s force history to rounding (the same state and ODE)."""
    amp, w = 0.0185, 2 * np.pi
    drive = jd.Harmonic(a=jnp.array([-amp]), b=jnp.zeros(1), omega=w)
    ts = np.linspace(0, 1.0, 201)
    p = P.replace(r_f=0.0, p_gas=6.9e5, A_rod=4e-5)
    _, a = _solve(RELAX, p, drive, ts)
    _, b = _solve(model_by_name("quasi-static-valve", friction="dahl"), p, drive, ts)
    np.testing.assert_allclose(a["force"], b["force"], rtol=1e-12, atol=1e-9)


def test_relaxing_seal_options_are_checked(tmp_path):
    from jaxdamper.calibration.config import load_fit_config
    from jaxdamper.calibration.predict import required_params
    from jaxdamper.cli._fit import default_free

    check_free(("d", "k_f", "r_f"), P, DEFAULT_BOUNDS, "quasi-static-valve", friction="dahl_r")
    for fr in ("dahl", "dahl_p", "tanh"):
        with pytest.raises(ValueError, match="dahl_r"):
            check_free(("d", "r_f"), P, DEFAULT_BOUNDS, "quasi-static-valve", friction=fr)
    with pytest.raises(ValueError, match="quasi-static-valve model only"):
        model_by_name("full", friction="dahl_r")
    with pytest.raises(ValueError, match="r_f"):
        jd.Params(r_f=-1.0)
    assert RELAX.n_state == 3 and jd.Params().r_f == 0.0
    good = tmp_path / "good.toml"
    good.write_text('friction = "dahl_r"\n')
    assert load_fit_config(str(good)).friction == "dahl_r"
    need = required_params({"friction": "dahl_r"})
    assert {"k_f", "r_f"} <= set(need)
    assert "r_f" not in required_params({"friction": "dahl"})
    assert default_free("quasi-static-valve", "dahl_r")[-2:] == ("k_f", "r_f")
    assert DEFAULT_BOUNDS["r_f"] == (1e-2, 1e4)
