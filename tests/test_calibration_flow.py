"""The orifice's laminar + turbulent law (eq 15–17, 29–33) as the fit model uses it
(docs/calibration.md §15): the closed form against an independent numeric root of the
quadratic, its two limits, finite gradients at ΔP = 0, the rebound length, and a synthetic
fit that recovers a known effective length L_eff (`l`)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

from jaxdamper.calibration.config import FitConfig, start_params
from jaxdamper.calibration.fit import fit_model, model_by_name
from jaxdamper.calibration.predict import predict
from jaxdamper.calibration.recording import read_recording
from jaxdamper.calibration.synthetic import synthetic_samples, write_rig_csv
from jaxdamper.models.flow import orifice_flow
from jaxdamper.models.terms import orifice_flow_by_sign
from jaxdamper.params import Params, head_loss_D2, laminar_D1

ETA, RHO, C_H = 0.016, 870.0, 0.5


def _coefs(l, d):
    return float(laminar_D1(ETA, l, d)), float(head_loss_D2(C_H, RHO, d))


@pytest.mark.parametrize("l, d", [(0.017, 0.9e-3), (1e-4, 0.6e-3), (0.2, 1.2e-3)])
def test_closed_form_is_the_root_of_the_quadratic(l, d):
    """Q(ΔP) = 2ΔP / (D1 + sqrt(D1² + 4·D2·|ΔP|)) solves ΔP = D1·Q + D2·Q·|Q| (brentq)."""
    D1, D2 = _coefs(l, d)
    for z in (-3e6, -2e4, -1.0, 1e-3, 5.0, 4e4, 2e6, 8e6):
        q_ref = brentq(lambda q: D1 * q + D2 * q * abs(q) - z, -1.0, 1.0, xtol=1e-300,
                       rtol=1e-15)
        q = float(orifice_flow(jnp.asarray(z), D1, D2))
        assert q == pytest.approx(q_ref, rel=1e-12), z


def test_limits_turbulent_and_laminar():
    """R_lam → 0: Q → sign(ΔP)·sqrt(|ΔP|/D2) (purely turbulent, eq 33 without D1);
    D2 → 0: Q → ΔP/D1 (Hagen–Poiseuille)."""
    _, D2 = _coefs(0.017, 0.9e-3)
    for z in (-2e6, -3e3, 7e2, 1e6):
        turb = math.copysign(math.sqrt(abs(z) / D2), z)
        assert float(orifice_flow(jnp.asarray(z), 1e-6 * math.sqrt(D2 * abs(z)), D2)) == \
            pytest.approx(turb, rel=1e-6)
    D1, _ = _coefs(0.017, 0.9e-3)
    for z in (-2e6, -3e3, 7e2, 1e6):
        assert float(orifice_flow(jnp.asarray(z), D1, 1e-12 * D1**2 / abs(z))) == \
            pytest.approx(z / D1, rel=1e-9)


def test_gradients_finite_at_zero_and_match_central_differences():
    """dQ/dΔP at ΔP = 0 is 1/D1 (the laminar conductance), never NaN; dQ/dl (the effective
    length, what the fit frees) by forward mode equals central differences, also at 0."""
    d = 0.9e-3

    def q(z, l):
        D1, D2 = laminar_D1(ETA, l, d), head_loss_D2(C_H, RHO, d)
        return orifice_flow(z, D1, D2)

    l0 = 0.017
    D1, _ = _coefs(l0, d)
    g = jax.grad(q, argnums=0)(jnp.asarray(0.0), jnp.asarray(l0))
    assert float(g) == pytest.approx(1.0 / D1, rel=1e-12)
    for z in (0.0, -1e-9, 3e4, -1e6):
        zz, ll = jnp.asarray(z), jnp.asarray(l0)
        gl = float(jax.jacfwd(q, argnums=1)(zz, ll))
        gr = float(jax.grad(q, argnums=1)(zz, ll))
        h = 1e-6 * l0
        fd = (float(q(zz, ll + h)) - float(q(zz, ll - h))) / (2 * h)
        assert np.isfinite(gl) and np.isfinite(gr)
        assert gl == pytest.approx(fd, rel=1e-6, abs=1e-30)
        assert gr == pytest.approx(gl, rel=1e-12, abs=1e-30)


def test_rebound_length_is_used_below_zero_only():
    """`l_reb` sets D1 of the rebound direction (z < 0), `l` compression's; η(T) scales both
    (they are the laminar coefficients the model's `at_oil_temperature` rescales)."""
    p = Params(l=0.017, l_reb=0.05, d=0.9e-3, d_reb=0.8e-3)
    mdl = model_by_name("quasi-static-valve", True)
    args = mdl.make_args(p, None)
    D1c, D2c = _coefs(0.017, 0.9e-3)
    D1r, D2r = _coefs(0.05, 0.8e-3)
    for z, (a, b) in ((2e5, (D1c, D2c)), (-2e5, (D1r, D2r))):
        assert float(orifice_flow_by_sign(jnp.asarray(z), args)) == pytest.approx(
            float(orifice_flow(jnp.asarray(z), a, b)), rel=1e-12)


TRUTH = start_params(FitConfig()).replace(p_gas=689e3, l=0.04)
QS = model_by_name("quasi-static-valve")


@pytest.mark.slow  # ~35 CPU-s: a compilation of its own free set
def test_synthetic_fit_recovers_a_known_effective_length(tmp_path):
    """A recording made with L_eff = 40 mm (the crossover laminar → turbulent at
    ẏ* = 16πηL/(c_h·ρ·A) ≈ 0.15 m/s, inside the run's ±0.12 m/s), fitted from 17 mm: l and d
    come back to 1e-4, and `predict` from fit.json rebuilds the same force."""
    t, y, F, Fm, ym, T = synthetic_samples(QS, TRUTH, cycles=2)
    path = str(tmp_path / "syn_lam_100psi.csv")
    write_rig_csv(path, t, y, Fm, None)
    rec = read_recording(path, {"smoothing": "none", "set": {"p_gas": 689e3}})
    rec.overrides = {"p_gas": 689e3}
    free = ("d", "l", "beta", "x_pre")
    start = TRUTH.replace(l=0.017, d=TRUTH.d * 1.15, beta=TRUTH.beta * 0.7)
    res = fit_model([rec], base=start, free=free, starts=1, refine=1, rtol=1e-10,
                    atol=1e-12, progress=False)
    for n, v in zip(res.free, res.values):
        assert v == pytest.approx(float(getattr(TRUTH, n)), rel=1e-4), n
    assert res.rms < 0.05
    fit = res.as_json()
    assert fit["params"]["l"] == pytest.approx(0.04, rel=1e-4)
    pr, f = predict(fit, rec)
    assert pr["rms"] == pytest.approx(res.rms, rel=1e-3, abs=1e-3)


# ---- valve = "hysteresis" (docs/calibration.md §15) -------------------------------------------
def test_valve_hysteresis_against_scipy():
    """valve="hysteresis": the static lift taken at z − P_h, dP_h/dt = ż − |ż|·P_h/p_hys,
    against an independent SciPy LSODA solve of the same two-state law (separate valves);
    the compression valve must open above and reclose below its static crack pressure."""
    from scipy.integrate import solve_ivp

    import jaxdamper as jd

    amp, w, ph = 0.0185, 2 * np.pi, 1.5e5
    p = start_params(FitConfig()).replace(p_gas=0.0, A_rod=0.0, f_c=0.0, x_pre=5e-4,
                                          p_hys=ph).with_rebound_valve()
    drive = jd.Harmonic(a=jnp.array([-amp]), b=jnp.zeros(1), omega=w)
    ts = np.linspace(0, 1.5, 451)
    hys = model_by_name("quasi-static-valve", True, valve="hysteresis")
    assert hys.n_state == model_by_name("quasi-static-valve", True).n_state + 1
    _, out, st = jd.solve_ode(hys, hys.make_args(p, drive), jnp.asarray(ts),
                              jd.solve.default_solver(), 1e-10, 1e-12)
    assert int(st["result"]) == 0
    A, V, beta, k, xc, Av, dv, g = 4.9e-4, 2.5e-5, 5e-8, 2e4, 5e-4, 4.9e-5, 5e-3, 4e3
    D1, D2 = _coefs(0.017, 0.9e-3)

    def R(X):
        return 0.7 * (g * X / (1 + g * X)) * X * np.pi * dv * np.sin(np.pi / 4) * np.sqrt(2 / RHO)

    def f(t, s):
        z, P = s
        v = amp * w * np.sin(w * t)
        qo = 2 * z / (D1 + np.sqrt(D1**2 + 4 * D2 * abs(z)))
        Xc = max(Av * (z - P) - k * xc, 0.0) / k
        Xr = max(-Av * (z - P) - k * xc, 0.0) / k
        qv = np.sign(z) * (R(Xc) + R(Xr)) * np.sqrt(abs(z))
        dz = 2.0 / (beta * V) * (A * v - qo - qv)
        return [dz, dz - abs(dz) * P / ph]

    ref = solve_ivp(f, (0, 1.5), [0.0, 0.0], t_eval=ts, rtol=1e-10, atol=[1e-4, 1e-4],
                    method="LSODA")
    np.testing.assert_allclose(np.asarray(out["force"]), A * ref.y[0], rtol=1e-5, atol=1e-2)
    # opening vs reclosing of the compression valve: z at the first and last open sample
    z, x = np.asarray(out["z"]), np.asarray(out["x"])
    half = (ts > 1.0) & (ts < 1.5)  # the second compression half-cycle (ẏ > 0)
    iz = np.flatnonzero(half & (x > 0) & (z > 0))
    z_crack = k * xc / Av
    assert z[iz[0]] > z_crack + 0.8 * ph and z[iz[-1]] < z_crack - 0.8 * ph


def test_hysteresis_limits_and_checks():
    """p_hys → 0 is the static valve (100 Pa: the state's rate |ż|/p_hys stays explicit);
    p_hys is refused as a free parameter unless valve = "hysteresis"."""
    import jaxdamper as jd
    from jaxdamper.calibration.fit import DEFAULT_BOUNDS, check_free

    p = start_params(FitConfig()).replace(p_gas=0.0, A_rod=0.0, f_c=0.0,
                                          x_pre=5e-4).with_rebound_valve()
    drive = jd.Harmonic(a=jnp.array([-0.0185]), b=jnp.zeros(1), omega=2 * np.pi)
    ts = jnp.asarray(np.linspace(0, 1.5, 451))  # the SciPy test's: its kernel is reused
    forces = []
    for valve, q in (("static", p), ("hysteresis", p.replace(p_hys=100.0))):
        m = model_by_name("quasi-static-valve", True, valve=valve)
        forces.append(np.asarray(jd.solve_ode(m, m.make_args(q, drive), ts,
                                              jd.solve.default_solver(), 1e-10, 1e-12)[1]["force"]))
    # 100 Pa of a ~1 MPa crack pressure: the force within A·2·p_hys ≈ 0.1 N, and it moves
    np.testing.assert_allclose(forces[1], forces[0], rtol=0, atol=0.1)
    assert np.max(np.abs(forces[1] - forces[0])) > 1e-4
    check_free(("d", "p_hys"), p, DEFAULT_BOUNDS, "quasi-static-valve", valve="hysteresis")
    with pytest.raises(ValueError, match="p_hys does not affect this model"):
        check_free(("d", "p_hys"), p, DEFAULT_BOUNDS, "quasi-static-valve")


def test_hysteresis_config_key_and_predict_needs_p_hys(tmp_path):
    from jaxdamper.calibration.config import load_fit_config
    from jaxdamper.calibration.predict import required_params

    good = tmp_path / "good.toml"
    good.write_text('valve = "hysteresis"\n')
    assert load_fit_config(str(good)).valve == "hysteresis"
    assert "p_hys" in required_params({"valve": "hysteresis"})
    assert "p_hys" not in required_params({"valve": "static"})
    assert model_by_name("quasi-static-valve", True, friction="dahl",
                         valve="hysteresis").n_state == 4


# ---- valve = "progressive" (docs/calibration.md §15) ------------------------------------------
def test_progressive_crack_is_the_c1_ramp():
    """valve="progressive": k·X = r(u), u = A_v·z − k·X_c, r = 0 below −w, (u + w)²/(4w)
    inside, u above (w = A_v·p_knee), written out by hand here; continuous with a continuous
    slope at ±w (central differences), the rebound valve driven by −z, p_knee → 0 static."""
    p = start_params(FitConfig()).replace(x_pre=5e-4, p_knee=1e5).with_rebound_valve().replace(
        reb_x_pre=3e-4)
    prog = model_by_name("quasi-static-valve", True, valve="progressive")
    stat = model_by_name("quasi-static-valve", True)
    vc, vr = p.valve, p.rebound_valve
    w = vc.A_v * 1e5

    def ramp(u, w):
        return 0.0 if u <= -w else (u + w) ** 2 / (4 * w) if u < w else u

    zc = vc.k * vc.x_pre / vc.A_v
    for z in np.linspace(zc - 3e5, zc + 3e5, 13):
        xc = float(prog.lifts(jnp.asarray(z), p)[0][1])
        assert xc == pytest.approx(ramp(vc.A_v * z - vc.k * vc.x_pre, w) / vc.k, rel=1e-12,
                                   abs=1e-18)
    zr = -vr.k * vr.x_pre / vr.A_v
    xr = float(prog.lifts(jnp.asarray(zr), p)[1][1])  # at the rebound crack: r(0) = w/4
    assert xr == pytest.approx(vr.A_v * 1e5 / 4 / vr.k, rel=1e-12)

    def lift(z):
        return float(prog.lifts(jnp.asarray(z), p)[0][1])

    h = 1.0
    for edge in (zc - 1e5, zc + 1e5):  # C¹: one slope from both sides
        left = (lift(edge - h) - lift(edge - 2 * h)) / h
        right = (lift(edge + 2 * h) - lift(edge + h)) / h
        assert left == pytest.approx(right, rel=0, abs=1e-4 * vc.A_v / vc.k)  # of full slope
    g = jax.grad(lambda z: prog.lifts(z, p)[0][1])(jnp.asarray(zc))
    assert float(g) == pytest.approx(vc.A_v / vc.k / 2, rel=1e-12)  # half the full rate
    tiny = p.replace(p_knee=1e-3)
    for z in (zc - 1e4, zc + 1e4, -3e5):
        for a, b in zip(prog.lifts(jnp.asarray(z), tiny), stat.lifts(jnp.asarray(z), tiny)):
            assert float(a[1]) == pytest.approx(float(b[1]), rel=1e-6, abs=1e-12)


def test_p_knee_free_only_when_progressive(tmp_path):
    from jaxdamper.calibration.config import load_fit_config
    from jaxdamper.calibration.fit import DEFAULT_BOUNDS, check_free
    from jaxdamper.calibration.predict import required_params

    p = start_params(FitConfig())
    check_free(("d", "p_knee"), p, DEFAULT_BOUNDS, "quasi-static-valve", valve="progressive")
    with pytest.raises(ValueError, match="p_knee does not affect this model"):
        check_free(("d", "p_knee"), p, DEFAULT_BOUNDS, "quasi-static-valve", valve="hysteresis")
    cfg = tmp_path / "k.toml"
    cfg.write_text('valve = "progressive"\n')
    assert load_fit_config(str(cfg)).valve == "progressive"
    assert "p_knee" in required_params({"valve": "progressive"})
