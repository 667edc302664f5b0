"""Issue 18, round 5 (docs/calibration.md §16): a rod seal whose lip load grows with the
pressure it holds (friction="dahl_p") and the entrained air's compressibility with a free
exponent (compliance="air_m"), each against an independent reference: a SciPy LSODA solve of
the same model written out by hand, Dahl's closed form at constant velocity, the polytropic gas
bubble's volume law (central difference), and the limits that are today's laws."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdamper as jd
from jaxdamper.calibration.config import FitConfig, start_params
from jaxdamper.calibration.fit import DEFAULT_BOUNDS, check_free, model_by_name
from tests.scipy_reference import QS_START, qs_valve_flow

P = start_params(FitConfig()).replace(p_gas=0.0, A_rod=0.0, f_c=30.0, k_f=5e4)
SEAL = model_by_name("quasi-static-valve", friction="dahl_p")
P_GAS = 6.9e5  # Pa gauge, 100 psi (A_rod = 0: no gas force, only the seal's pressure)
P_REF = 1.0e6


def _solve(mdl, p, drive, ts, rtol=1e-10, atol=1e-12):
    st, out, stats = jd.solve_ode(mdl, mdl.make_args(p, drive), jnp.asarray(ts),
                                  jd.solve.default_solver(), rtol, atol)
    assert int(stats["result"]) == 0
    return np.asarray(st), {k: np.asarray(v) for k, v in out.items()}


def test_pressure_loaded_seal_against_scipy():
    """The whole model (eq 36 with the static valve, the normalised Dahl state S) against an
    independent LSODA solve of the same two ODEs written out here; the force
    A·z + L(S)·(1 + mu_p·max(p_gas − z, −p_atm)/P_REF)·S, L = f_c (S ≥ 0) or f_c_reb."""
    from scipy.integrate import solve_ivp

    amp, w, mu, f_reb = 0.0185, 2 * np.pi, 0.8, 18.0
    drive = jd.Harmonic(a=jnp.array([-amp]), b=jnp.zeros(1), omega=w)
    ts = np.linspace(0, 1.0, 301)
    p = P.replace(p_gas=P_GAS, mu_p=mu, f_c_reb=f_reb)
    _, out = _solve(SEAL, p, drive, ts)
    A, V, beta = QS_START.A, QS_START.V, QS_START.beta

    def f(t, s):
        z, S = s
        v = amp * w * np.sin(w * t)
        return [2.0 / (beta * V) * (A * v - qs_valve_flow(z)), 5e4 / 30.0 * (v - abs(v) * S)]

    ref = solve_ivp(f, (0, 1.0), [0.0, 0.0], t_eval=ts, rtol=1e-10, atol=[1e-6, 1e-12],
                    method="LSODA")
    z, S = ref.y
    level = np.where(S >= 0, 30.0, f_reb) * (1 + mu * np.maximum(P_GAS - z, -101325.0) / P_REF)
    np.testing.assert_allclose(out["force"], A * z + level * S, rtol=1e-5, atol=1e-3)
    # the rebound stroke loads the lip (p_seal = p_gas + |z|): its friction exceeds f_reb·(1 +
    # mu·p_gas/P_REF); in compression the rod side is drawn down towards vacuum
    reb = S < -0.99
    assert np.max(np.abs(level[reb] * S[reb])) > 1.2 * f_reb * (1 + mu * P_GAS / P_REF)


@pytest.mark.parametrize("v", [1e-3, -1e-3])
def test_pressure_loaded_seal_closed_form_at_constant_velocity(v):
    """ẏ = v from rest, z ≈ 0 (a wide orifice, a soft column): Dahl's closed form
    F_f = L·(1 + mu_p·p_gas/P_REF)·sign(v)·(1 − exp(−k_f|x|/f_c)), L = f_c or f_c_reb."""
    p = P.replace(d=1.0e-2, beta=1e-5, p_gas=P_GAS, mu_p=0.5, f_c_reb=20.0)
    drive = jd.Harmonic(a=jnp.array([0.0]), b=jnp.array([v]), omega=1.0)  # y = v sin t
    ts = np.linspace(0, 0.05, 51)
    st, out = _solve(SEAL, p, drive, ts, 1e-11, 1e-13)
    x = v * np.sin(ts)
    S = np.sign(v) * (1 - np.exp(-5e4 * np.abs(x) / 30.0))
    scale = float(SEAL.make_args(p, drive).f_scale)  # the state is Dahl's F_d / f (§16)
    np.testing.assert_allclose(st[:, 1] * scale / 30.0, S, rtol=1e-7, atol=1e-10)
    L = (30.0 if v > 0 else 20.0) * (1 + 0.5 * P_GAS / P_REF)
    fric = out["force"] - p.A * out["z"]
    np.testing.assert_allclose(fric, L * S, rtol=1e-6, atol=1e-6 * L)


@pytest.mark.slow  # two models compiled (~40 s on the shared 2 cores)
def test_pressure_loaded_seal_is_dahl_in_its_limit():
    """mu_p = 0 and f_c_reb unset: the same force history as friction="dahl" (the same state
    and ODE; the force through S = F_d/f_c), and finite gradients through S = 0."""
    amp, w = 0.0185, 2 * np.pi
    drive = jd.Harmonic(a=jnp.array([-amp]), b=jnp.zeros(1), omega=w)
    ts = np.linspace(0, 1.0, 201)
    p = P.replace(p_gas=P_GAS)
    _, a = _solve(SEAL, p, drive, ts)
    _, b = _solve(model_by_name("quasi-static-valve", friction="dahl"), p, drive, ts)
    np.testing.assert_allclose(a["force"], b["force"], rtol=1e-6, atol=1e-4)
    from jaxdamper.models.qs_valve import seal_level

    g = jax.grad(lambda s: seal_level(s, 0.0, p.replace(f_c_reb=10.0)) * s)(0.0)
    assert np.isfinite(float(g))


def test_seal_and_exponent_options_are_checked():
    p = P.with_rebound_valve()
    check_free(("d", "mu_p", "f_c_reb", "k_f"), p, DEFAULT_BOUNDS, "quasi-static-valve",
               friction="dahl_p")
    for n in ("mu_p", "f_c_reb"):
        with pytest.raises(ValueError, match="dahl_p"):
            check_free(("d", n), p, DEFAULT_BOUNDS, "quasi-static-valve", friction="dahl")
    check_free(("d", "m_air"), p, DEFAULT_BOUNDS, "quasi-static-valve", compliance="air_m")
    with pytest.raises(ValueError, match="air_m"):
        check_free(("d", "m_air"), p, DEFAULT_BOUNDS, "quasi-static-valve", compliance="air")
    with pytest.raises(ValueError, match="quasi-static-valve model only"):
        model_by_name("full", friction="dahl_p")
    with pytest.raises(ValueError, match="allowed are tanh, dahl, dahl_p"):
        model_by_name("quasi-static-valve", friction="lugre")
    with pytest.raises(ValueError, match="mu_p"):
        jd.Params(mu_p=-1.0)
    assert SEAL.n_state == 3 and SEAL.friction == "dahl_p"


def test_config_keys_and_predict_needs(tmp_path):
    from jaxdamper.calibration.config import load_fit_config
    from jaxdamper.calibration.predict import load_fit, required_params
    from jaxdamper.toml_io import ConfigError

    good = tmp_path / "good.toml"
    good.write_text('friction = "dahl_p"\ncompliance = "air_m"\n')
    cfg = load_fit_config(str(good))
    assert (cfg.friction, cfg.compliance) == ("dahl_p", "air_m")
    bad = tmp_path / "bad.toml"
    bad.write_text('compliance = "air_n"\n')
    with pytest.raises(ConfigError, match="air_m"):
        load_fit_config(str(bad))
    need = required_params({"friction": "dahl_p", "compliance": "air_m"})
    assert {"k_f", "mu_p", "m_air"} <= set(need) and "f_c_reb" not in need
    assert "mu_p" not in required_params({"friction": "dahl"})
    path = tmp_path / "fit.json"
    params = jd.params_as_dict(P)
    del params["mu_p"]
    import json

    path.write_text(json.dumps({"model": "quasi-static-valve", "params": params,
                                "friction": "dahl_p"}))
    with pytest.raises(ValueError, match="lacks mu_p"):
        load_fit(str(path))


# ---- compliance = "air_m" ----------------------------------------------------------------
@pytest.mark.parametrize("n", [1.0, 1.4])
def test_air_exponent_is_the_polytropic_bubble(n):
    """A bubble compressed polytropically, p·V^n = const: volume fraction
    φ(p) = φ_r·(P_r/p)^(1/n), compressibility −dφ/dp (central difference) = β·(P_r/p)^m with
    m = 1 + 1/n, β = φ_r/(n·P_r): compliance="air_m" with m_air = 1 + 1/n."""
    from jaxdamper.models.qs_valve import compressibility

    beta = 5e-8
    phi_r = beta * n * P_REF
    p = P.replace(beta=beta, p_gas=3.4e5, m_air=1.0 + 1.0 / n)
    for z in (-8e5, 0.0, 2.5e5, 3e6):
        pa = 101_325.0 + 3.4e5 + abs(z)
        h = 1e-4 * pa

        def phi(q):
            return phi_r * (P_REF / q) ** (1.0 / n)

        fd = -(phi(pa + h) - phi(pa - h)) / (2 * h)
        assert float(compressibility(z, p, "air_m")) == pytest.approx(fd, rel=1e-7)


def test_air_exponent_limits():
    """m_air = 2 is compliance="air" (isothermal), m_air = 0 is "constant"; d β/dz finite at
    z = 0 and at m_air = 2 (the fit's starting point)."""
    from jaxdamper.models.qs_valve import compressibility

    p = P.replace(beta=5e-8, p_gas=3.4e5)
    for z in (-8e5, 0.0, 3e6):
        assert float(compressibility(z, p, "air_m")) == pytest.approx(
            float(compressibility(z, p, "air")), rel=1e-14)
        assert float(compressibility(z, p.replace(m_air=0.0), "air_m")) == pytest.approx(5e-8,
                                                                                         rel=1e-14)
    gz = jax.grad(lambda z: compressibility(z, p, "air_m"))(0.0)
    gm = jax.grad(lambda m: compressibility(1e5, p.replace(m_air=m), "air_m"))(2.0)
    pa = 101_325.0 + 3.4e5 + 1e5
    assert np.isfinite(float(gz))
    assert float(gm) == pytest.approx(5e-8 * (P_REF / pa) ** 2 * math.log(P_REF / pa), rel=1e-12)


@pytest.mark.slow  # two models compiled (~40 s on the shared 2 cores)
def test_air_exponent_in_the_model_against_air():
    """The model with compliance="air_m", m_air = 2 runs the same force history as "air"."""
    amp, w = 0.0185, 2 * np.pi
    drive = jd.Harmonic(a=jnp.array([-amp]), b=jnp.zeros(1), omega=w)
    ts = np.linspace(0, 1.0, 201)
    p = P.replace(p_gas=P_GAS)
    _, a = _solve(model_by_name("quasi-static-valve", friction="dahl", compliance="air_m"), p,
                  drive, ts)
    _, b = _solve(model_by_name("quasi-static-valve", friction="dahl", compliance="air"), p,
                  drive, ts)
    np.testing.assert_allclose(a["force"], b["force"], rtol=1e-9, atol=1e-6)
    _, c = _solve(model_by_name("quasi-static-valve", friction="dahl", compliance="air_m"),
                  p.replace(m_air=1.0), drive, ts)
    assert np.max(np.abs(c["force"] - b["force"])) > 1.0  # the exponent does something


@pytest.mark.slow
@pytest.mark.parametrize("law", ["friction", "compliance"])
def test_predict_rebuilds_the_seal_and_the_exponent(tmp_path, law):
    """A fit.json with "friction": "dahl_p" (or "compliance": "air_m") predicts with that law:
    a recording made by it is matched to the CSV's rounding; the same params under the
    round-4 law ("dahl" / "air") are not."""
    from jaxdamper.calibration.predict import predict
    from jaxdamper.calibration.recording import read_recording
    from jaxdamper.calibration.synthetic import synthetic_samples, write_rig_csv

    if law == "friction":
        new, old = dict(friction="dahl_p", compliance="constant"), dict(friction="dahl")
        p = P.replace(p_gas=P_GAS, mu_p=1.0, f_c_reb=15.0)
    else:
        new, old = dict(friction="dahl", compliance="air_m"), dict(compliance="air")
        p = P.replace(p_gas=P_GAS, m_air=1.2)
    mdl = model_by_name("quasi-static-valve", **new)
    t, y, F, Fm, ym, T = synthetic_samples(mdl, p, cycles=1, freq=1.0)
    path = str(tmp_path / "syn.csv")
    write_rig_csv(path, t, y, Fm, T, force_sign=1.0)
    rec = read_recording(path, {"smoothing": "none"})
    fit = dict({"model": "quasi-static-valve", "params": jd.params_as_dict(p), "rtol": 1e-10,
                "atol": 1e-12}, **new)
    right, _ = predict(fit, rec)
    wrong, _ = predict(dict(fit, **old), rec)
    assert right["rms"] < 0.02 * wrong["rms"] and wrong["rms"] > 1.0


def test_jacobian_outliers_are_named():
    """A Jacobian column 1e10 times the others (a tangent that blew up in the solve, §16) is
    named; an ordinary spread of column scales (1e-3 … 1e3) is not."""
    from jaxdamper.calibration.fit import jacobian_outliers

    rng = np.random.default_rng(0)
    J = rng.standard_normal((50, 5)) * np.array([1e-3, 1.0, 10.0, 1e3, 1.0])
    assert jacobian_outliers(J, list("abcde")) == []
    J[:, 2] *= 1e10
    assert jacobian_outliers(J, list("abcde")) == ["c"]
    J[0, 4] = np.nan
    assert jacobian_outliers(J, list("abcde")) == ["c", "e"]
