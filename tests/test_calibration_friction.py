"""Dahl presliding seal friction in the quasi-static-valve model (issue 18, friction="dahl"):
against an independent SciPy solve of the same two-state law, and Dahl's closed form under a
constant velocity. The same SciPy solve checks the entrained-air compressibility
(compliance="air", β ∝ 1/p_abs²), whose law is checked against the isothermal gas volume."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import jaxdamper as jd
from jaxdamper.calibration.config import FitConfig, start_params
from jaxdamper.calibration.fit import model_by_name
from tests.scipy_reference import QS_START, qs_valve_flow

P = start_params(FitConfig()).replace(p_gas=0.0, A_rod=0.0, f_c=30.0, k_f=5e4)
DAHL = model_by_name("quasi-static-valve", friction="dahl")


P_GAS_AIR = 5e5  # Pa gauge: read by compliance="air" only (A_rod = 0: no gas force)


@pytest.mark.parametrize("compliance", ["constant", "air"])
def test_dahl_friction_against_scipy(compliance):
    from scipy.integrate import solve_ivp

    amp, w = 0.0185, 2 * np.pi
    drive = jd.Harmonic(a=jnp.array([-amp]), b=jnp.zeros(1), omega=w)
    ts = np.linspace(0, 1.0, 301)
    mdl = model_by_name("quasi-static-valve", friction="dahl", compliance=compliance)
    p = P.replace(p_gas=P_GAS_AIR) if compliance == "air" else P
    out = jd.solve_ode(mdl, mdl.make_args(p, drive), jnp.asarray(ts),
                       jd.solve.default_solver(), 1e-10, 1e-12)[1]
    A, V, beta = QS_START.A, QS_START.V, QS_START.beta

    def f(t, s):
        z, ff = s
        v = amp * w * np.sin(w * t)
        b = beta if compliance == "constant" else beta * (1e6 / (101325 + P_GAS_AIR + abs(z)))**2
        return [2.0 / (b * V) * (A * v - qs_valve_flow(z)), 5e4 * (v - abs(v) * ff / 30.0)]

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


def test_air_compressibility_is_the_isothermal_gas_law():
    """β of compliance="air" against the derivative of an ideal gas bubble's volume: a volume
    fraction φ(p) = φ_r·P_r/p (isothermal, Boyle) has compressibility −dφ/dp = φ_r·P_r/p²
    (central difference here), so β(P_r) = φ_r/P_r sets φ_r; p = p_atm + p_gas + |z|."""
    from jaxdamper.models.qs_valve import P_REF, compressibility

    beta = 5e-8
    phi_r = beta * P_REF
    p = P.replace(beta=beta, p_gas=3.4e5)
    for z in (-8e5, 0.0, 2.5e5, 3e6):
        pa = 101_325.0 + 3.4e5 + abs(z)
        h = 1e-4 * pa
        fd = -(phi_r * P_REF / (pa + h) - phi_r * P_REF / (pa - h)) / (2 * h)
        assert float(compressibility(z, p, "air")) == pytest.approx(fd, rel=1e-7)
        assert float(compressibility(z, p)) == beta
    # the gradient at z = 0 (velocity reversal) is finite
    import jax

    g = jax.grad(lambda z: compressibility(z, p, "air"))(0.0)
    assert np.isfinite(float(g))
    with pytest.raises(ValueError, match="compliance"):
        model_by_name("full", compliance="air")
    with pytest.raises(ValueError, match="compliance"):
        model_by_name("quasi-static-valve", compliance="foam")


def test_fit_bounds_keep_orifices_and_valves_inside_the_piston():
    from jaxdamper.calibration.fit import DEFAULT_BOUNDS, inside_piston_bounds

    b = inside_piston_bounds(DEFAULT_BOUNDS, P, ("d", "reb_d_v"))
    piston = math.sqrt(4 * float(P.A) / math.pi)  # 25 mm
    for n in ("d_v", "reb_d_v", "d_b"):  # 0.2, 0.2, 0.05 m in the table: cut
        assert b[n][1] == pytest.approx(0.99 * piston) and b[n][0] == DEFAULT_BOUNDS[n][0]
    assert b["d"] == DEFAULT_BOUNDS["d"] == (5e-5, 1e-2)  # already inside: kept
    P.replace(d_v=b["d_v"][1] * 0.9999)  # accepted by Params
    with pytest.raises(ValueError, match="narrower than the piston"):
        P.replace(d_v=piston)
    assert inside_piston_bounds(DEFAULT_BOUNDS, P, ("A", "d")) == DEFAULT_BOUNDS
    assert DEFAULT_BOUNDS["d_v"][1] == 0.2  # the table itself is not changed


def test_compliance_config_key(tmp_path):
    from jaxdamper.calibration.config import load_fit_config
    from jaxdamper.toml_io import ConfigError

    good = tmp_path / "good.toml"
    good.write_text('compliance = "air"\n')
    assert load_fit_config(str(good)).compliance == "air"
    assert load_fit_config(None).compliance is None
    bad = tmp_path / "bad.toml"
    bad.write_text('compliance = "foam"\n')
    with pytest.raises(ConfigError, match="compliance='foam': allowed are"):
        load_fit_config(str(bad))


def test_tanh_is_the_default_and_dahl_is_refused_elsewhere():
    assert model_by_name("quasi-static-valve").friction == "tanh"
    assert model_by_name("quasi-static-valve").n_state == 2 and DAHL.n_state == 3
    with pytest.raises(ValueError, match="quasi-static-valve model only"):
        model_by_name("full", friction="dahl")
    with pytest.raises(ValueError, match="allowed are tanh, dahl"):
        model_by_name("quasi-static-valve", friction="lugre")
    assert math.isclose(float(jd.Params().k_f), 2e5)


def test_valve_lag_against_scipy():
    """valve="lag" (docs/calibration.md §14): the lift follows its static value with
    τ = δ/k, dX/dt = (k/δ)(X_s(z) − X), against an independent SciPy solve of the same
    two-state law; the lag must change the force (a blunt check that it acts)."""
    from scipy.integrate import solve_ivp

    amp, w, tau = 0.0185, 2 * np.pi, 5e-3
    k = 2e4
    p = P.replace(f_c=0.0, delta=k * tau, x_pre=5e-4)
    drive = jd.Harmonic(a=jnp.array([-amp]), b=jnp.zeros(1), omega=w)
    ts = np.linspace(0, 1.0, 301)
    lag = model_by_name("quasi-static-valve", valve="lag")
    assert lag.n_state == model_by_name("quasi-static-valve").n_state + 1
    out = jd.solve_ode(lag, lag.make_args(p, drive), jnp.asarray(ts),
                       jd.solve.default_solver(), 1e-10, 1e-12)[1]
    A, V, beta = 4.9e-4, 2.5e-5, 5e-8
    D1 = 128 * 0.016 * 0.017 / (np.pi * 0.9e-3**4)
    D2 = 0.5 * 870 / (2 * (np.pi * 0.9e-3**2 / 4) ** 2)
    xc, Av, dv, g = 5e-4, 4.9e-5, 5e-3, 4e3

    def f(t, s, static=False):
        z, X = s
        v = amp * w * np.sin(w * t)
        qo = np.sign(z) * 2 * abs(z) / (D1 + np.sqrt(D1**2 + 4 * D2 * abs(z)))
        Xs = max(Av * abs(z) - k * xc, 0.0) / k
        Xe = Xs if static else max(X, 0.0)
        R = 0.7 * (g * Xe / (1 + g * Xe)) * Xe * np.pi * dv * np.sin(np.pi / 4) * np.sqrt(2 / 870)
        qv = np.sign(z) * R * np.sqrt(abs(z))
        return [2.0 / (beta * V) * (A * v - qo - qv), (Xs - X) / tau]

    ref = solve_ivp(f, (0, 1.0), [0.0, 0.0], t_eval=ts, rtol=1e-10, atol=[1e-6, 1e-12],
                    method="LSODA")
    assert np.max(ref.y[1]) > 1e-4  # the valve opens in this run
    np.testing.assert_allclose(np.asarray(out["force"]), A * ref.y[0], rtol=1e-5, atol=1e-2)
    np.testing.assert_allclose(np.asarray(out["x"]), ref.y[1], rtol=1e-4, atol=1e-8)
    # the static valve (SciPy, X = X_s) differs: the lag acts
    st = solve_ivp(lambda t, s: f(t, s, True), (0, 1.0), [0.0, 0.0], t_eval=ts, rtol=1e-10,
                   atol=[1e-6, 1e-12], method="LSODA")
    assert np.max(np.abs(np.asarray(out["force"]) - A * st.y[0])) > 5.0


def test_valve_lag_frees_delta_only_when_lagged():
    from jaxdamper.calibration.fit import DEFAULT_BOUNDS, check_free

    check_free(("d", "delta"), P, DEFAULT_BOUNDS, "quasi-static-valve", valve="lag")
    with pytest.raises(ValueError, match="delta does not affect this model"):
        check_free(("d", "delta"), P, DEFAULT_BOUNDS, "quasi-static-valve")
    with pytest.raises(ValueError, match="valve 'lag' is available for the quasi-static"):
        model_by_name("full", valve="lag")


def test_valve_config_key(tmp_path):
    from jaxdamper.calibration.config import load_fit_config
    from jaxdamper.toml_io import ConfigError

    good = tmp_path / "good.toml"
    good.write_text('valve = "lag"\n')
    assert load_fit_config(str(good)).valve == "lag"
    assert load_fit_config(None).valve == "static"
    bad = tmp_path / "bad.toml"
    bad.write_text('valve = "slow"\n')
    with pytest.raises(ConfigError, match="valve='slow': allowed are"):
        load_fit_config(str(bad))
    assert model_by_name("quasi-static-valve", friction="dahl", valve="lag").n_state == 4


@pytest.mark.slow
def test_predict_rebuilds_the_lagged_valve(tmp_path):
    """A fit.json with "valve": "lag" predicts with the lagged model (a recording made by it
    is matched to the solver's tolerance; the same params without the lag are not)."""
    from jaxdamper.calibration.predict import predict
    from jaxdamper.calibration.recording import read_recording
    from jaxdamper.calibration.synthetic import synthetic_samples, write_rig_csv

    lag = model_by_name("quasi-static-valve", friction="dahl", valve="lag")
    p = P.replace(delta=2e4 * 5e-3, x_pre=5e-4)
    t, y, F, Fm, ym, T = synthetic_samples(lag, p, cycles=1, freq=1.0)
    path = str(tmp_path / "syn_lag.csv")
    write_rig_csv(path, t, y, Fm, T, force_sign=1.0)
    rec = read_recording(path, {"smoothing": "none"})
    fit = {"model": "quasi-static-valve", "params": jd.params_as_dict(p), "friction": "dahl",
           "rtol": 1e-10, "atol": 1e-12}
    right, _ = predict(dict(fit, valve="lag"), rec)
    wrong, _ = predict(fit, rec)
    # the CSV's rounded columns leave ~0.01 N; the lag itself is worth > 1 N here
    assert right["rms"] < 0.02 * wrong["rms"] and wrong["rms"] > 1.0


def test_measured_config_key(tmp_path):
    """`measured = ["A_rod"]`: the rod's section as measured, held at its [params] value."""
    from jaxdamper.calibration.config import load_fit_config
    from jaxdamper.toml_io import ConfigError

    good = tmp_path / "good.toml"
    good.write_text('measured = ["A_rod"]\n[params]\nA_rod = 4.08e-5\n')
    assert load_fit_config(str(good)).measured == ("A_rod",)
    for text, msg in (('measured = ["A_rod"]\n', "measured parameter 'A_rod' has no value"),
                      ('measured = ["A_rod"]\nfree = ["d", "A_rod"]\n[params]\nA_rod = 4e-5\n',
                       "'A_rod' is both measured and free")):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(ConfigError, match=msg):
            load_fit_config(str(bad))


@pytest.mark.slow
def test_cli_fit_with_lagged_valve_and_measured_rod(tmp_path):
    """`fit` with `valve = "lag"` and `measured = ["A_rod"]`: fit.json says "valve": "lag",
    A_rod is not fitted and keeps its value, `predict` rebuilds the same model (its RMS is the
    fit's); `--free` naming the measured A_rod exits 2 before any work."""
    import json
    import subprocess
    import sys

    from jaxdamper.calibration.synthetic import synthetic_samples, write_rig_csv

    t, y, F, Fm, ym, T = synthetic_samples(model_by_name("quasi-static-valve"), P, cycles=1.5)
    csv = str(tmp_path / "syn.csv")
    write_rig_csv(csv, t, y, Fm, T)
    cfg = tmp_path / "cfg.toml"
    cfg.write_text('valve = "lag"\nmeasured = ["A_rod"]\nstarts = 1\nrefine = 1\nmax_iter = 2\n'
                   'free = ["d", "delta"]\n[params]\nA_rod = 3e-5\ndelta = 40.0\n')
    out = tmp_path / "out"
    run = [sys.executable, "-m", "jaxdamper"]
    cp = subprocess.run(run + ["fit", csv, "--config", str(cfg), "--out", str(out), "--quiet"],
                        capture_output=True, text=True)
    assert cp.returncode == 0, cp.stderr
    fit = json.loads((out / "fit.json").read_text())
    assert fit["valve"] == "lag" and fit["free"] == ["d", "delta"]
    assert fit["params"]["A_rod"] == 3e-5
    cp = subprocess.run(run + ["predict", csv, "--fit", str(out / "fit.json"), "--json"],
                        capture_output=True, text=True)
    assert cp.returncode == 0, cp.stderr
    assert json.loads(cp.stdout)["rms"] == pytest.approx(fit["rms"], rel=1e-6)
    cp = subprocess.run(run + ["fit", csv, "--config", str(cfg), "--free", "d,A_rod", "--out",
                               str(tmp_path / "o2")], capture_output=True, text=True)
    assert cp.returncode == 2 and "A_rod as measured" in cp.stderr
