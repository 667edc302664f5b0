"""Calibration to dyno recordings (issue 10): reader, baseline, §8 rig terms, the
quasi-static-valve model, the fit (recovery on synthetic recordings), predict, bad input."""

import json
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdamper as jd
from jaxdamper.calibration.baseline import baseline_design, fit_baseline
from jaxdamper.calibration.config import FitConfig, gas_pressure_from_name, start_params
from jaxdamper.calibration.fit import (
    FIT_MAX_STEPS,
    _compiled,
    fit_model,
    integrated_autocorrelation,
    model_by_name,
    simulate_recording,
)
from jaxdamper.calibration.predict import predict
from jaxdamper.calibration.recording import read_recording, recording_from_arrays
from jaxdamper.calibration.synthetic import synthetic_samples, write_rig_csv
from jaxdamper.cli import main
from jaxdamper.params import P_ATM
from jaxdamper.solve import padded_length

TRUTH = start_params(FitConfig()).replace(p_gas=689e3)
QS = model_by_name("quasi-static-valve")


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """Noise-free 2-cycle synthetic recording at 1 Hz, written in the rig's own layout."""
    t, y, F, Fm, ym, T = synthetic_samples(QS, TRUTH, cycles=2, temperature_c=27.0)
    path = str(tmp_path_factory.mktemp("syn") / "syn_100psi.csv")
    write_rig_csv(path, t, y, Fm, T)
    return dict(path=path, t=t, y=y, F=F, T=T)


# ---- §8 terms --------------------------------------------------------------------------------
def test_gas_force_polytropic_and_friction_formulas():
    p = jd.Params(p_gas=689e3, A_rod=5e-5, V_gas=2e-5, n_gas=1.4, f_c=12.0, v_f=4e-3)
    y = 0.01
    # independent: p V^n = const on absolute pressure, rod volume A_rod*y enters the gas
    p_abs = (689e3 + 101325.0) * (2e-5 / (2e-5 - 5e-5 * y)) ** 1.4
    expect = 5e-5 * (p_abs - 101325.0) + 12.0 * math.tanh(0.02 / 4e-3)
    assert float(p.rig_force(y, 0.02)) == pytest.approx(expect, rel=1e-13)
    assert float(p.rig_force(0.0, 0.0)) == pytest.approx(689e3 * 5e-5, rel=1e-13)
    g = jax.grad(lambda v: p.rig_force(0.0, v))(0.0)  # smoothed sign: finite slope f_c/v_f
    assert float(g) == pytest.approx(12.0 / 4e-3, rel=1e-12)
    assert P_ATM == 101325.0


def test_viscosity_law_matches_mil_h_5606_points():
    # docs/models.md §8: 16 cP at 38 °C and 5.7 cP at 93 °C (the paper's MIL-H-5606 points)
    p = jd.Params(eta_T=1.0, T_ref=311.15, E_eta=2140.0)
    assert 0.016 * float(p.viscosity_factor(366.15)) == pytest.approx(0.0057, rel=0.01)
    assert float(jd.Params().viscosity_factor(366.15)) == 1.0  # eta_T = 0: off


def test_rig_terms_off_by_default_and_gas_force_adds_exactly():
    assert not jd.Params().has_rig_terms
    p0 = jd.Params()
    pg = p0.replace(p_gas=1e6, A_rod=1e-4, V_gas=5e-5, n_gas=1.2)
    a = jd.simulate(p0, model="compressible", n_save=201, rtol=1e-10, atol=1e-12)
    b = jd.simulate(pg, model="compressible", n_save=201, rtol=1e-10, atol=1e-12)
    y = a["y"]  # the gas force does not feed back into the oil pressure
    gas = 1e-4 * ((1e6 + 101325.0) * (5e-5 / (5e-5 - 1e-4 * y)) ** 1.2 - 101325.0)
    zmax = np.max(np.abs(a["z"]))
    np.testing.assert_allclose(b["z"], a["z"], rtol=0, atol=1e-7 * zmax)
    np.testing.assert_allclose(b["force"] - a["force"], gas, rtol=0, atol=1e-7 * zmax * 4e-3)


def test_quasi_static_valve_against_scipy():
    """The quasi-static-valve model against an independent NumPy/SciPy solve of the same law."""
    from scipy.integrate import solve_ivp

    p = TRUTH.replace(f_c=0.0, A_rod=0.0)
    amp, w = 0.0185, 2 * np.pi
    drive = jd.Harmonic(a=jnp.array([-amp]), b=jnp.zeros(1), omega=w)
    out = jd.solve_ode(QS, QS.make_args(p, drive), jnp.linspace(0, 1.0, 301),
                       jd.solve.default_solver(), 1e-10, 1e-12)[1]
    A, V, beta, zeta = 4.9e-4, 2.5e-5, 5e-8, 1.0
    D1 = 128 * 0.016 * 0.017 / (np.pi * 0.9e-3**4)
    D2 = 0.5 * 870 / (2 * (np.pi * 0.9e-3**2 / 4) ** 2)
    k, xc, Av, dv, g = 2e4, 2e-3, 4.9e-5, 5e-3, 4e3

    def f(t, s):
        z = s[0]
        qo = np.sign(z) * 2 * abs(z) / (D1 + np.sqrt(D1**2 + 4 * D2 * abs(z)))
        X = max(Av * abs(z) - k * xc, 0.0) / k
        R = 0.7 * (g * X / (1 + g * X)) * X * np.pi * dv * np.sin(np.pi / 4) * np.sqrt(2 / 870)
        qv = np.sign(z) * R * np.sqrt(abs(z))
        return [(1 + zeta) / (beta * V) * (A * amp * w * np.sin(w * t) - qo - qv)]

    ref = solve_ivp(f, (0, 1.0), [0.0], t_eval=np.linspace(0, 1.0, 301), rtol=1e-10, atol=1e-6,
                    method="LSODA")
    np.testing.assert_allclose(np.asarray(out["force"]), A * ref.y[0], rtol=1e-5, atol=1e-3)


# ---- reader ----------------------------------------------------------------------------------
def test_reader_detects_units_sign_offset_and_temperature(clean):
    r = read_recording(clean["path"], {"smoothing": "none"})
    assert r.info["force_sign"] == -1.0  # write_rig_csv wrote the force with sign -1
    assert r.info["stroke_offset_m"] == pytest.approx(0.0314, abs=1e-9)
    np.testing.assert_allclose(r.y, clean["y"], atol=1e-12)
    np.testing.assert_allclose(r.force, clean["F"], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(r.temperature, clean["T"], rtol=1e-12)
    np.testing.assert_allclose(r.t, clean["t"], atol=2e-6)  # ISO stamps: microseconds
    assert r.info["n_cycles"] >= 1 and r.period == pytest.approx(1.0, rel=0.01)


def test_reader_config_names_columns_units_and_sign(tmp_path):
    t = np.arange(400) / 100.0
    y = 0.01 * np.sin(2 * np.pi * t)
    F = 300.0 * np.cos(2 * np.pi * t)  # in phase with the velocity: dissipative
    path = tmp_path / "plain.csv"
    np.savetxt(path, np.column_stack([t, y, F / 1e3]), delimiter=",",
               header="zeit,hub,kraft", comments="")
    cfg = {"time": "zeit", "displacement": "hub", "force": "kraft", "force_unit": "kN",
           "displacement_positive": "compression", "force_sign": 1}
    r = read_recording(str(path), cfg)
    np.testing.assert_allclose(r.force, F, rtol=1e-12)
    np.testing.assert_allclose(r.y, y - 0.5 * (y.max() + y.min()), atol=1e-15)
    r2 = read_recording(str(path), dict(cfg, force_sign=-1))
    np.testing.assert_allclose(r2.force, -F, rtol=1e-12)
    auto = read_recording(str(path), dict(cfg, force_sign="auto", skip_cycles=1))
    assert auto.info["force_sign"] == 1.0 and 298 <= auto.n_samples <= 300  # from t = 1 s


@pytest.mark.parametrize("content, match", [
    ("t,y\n" + "".join(f"{i / 100},{i}\n" for i in range(100)), "no force column"),
    ("t,y,force\n" + "".join(f"{i / 100},{i},1\n" for i in range(10)), "at least 50"),
    ("t,y,force\n" + "".join(f"{i / 100},{'nan' if i == 7 else i},1\n" for i in range(99)),
     "finite"),
    ("t,y,force\n" + "".join(f"{(i if i != 30 else 29) / 100},{i},1\n" for i in range(99)),
     "increase strictly"),
    ("t,y,force\n" + "".join(f"{i / 100},{i},x\n" for i in range(99)), "not a number"),
])
def test_bad_recordings_exit_2_with_one_line(tmp_path, capsys, content, match):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(ValueError, match=match):
        read_recording(str(path))
    rc = main(["fit", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and match in err
    assert not (tmp_path / "out" / "fit.json").exists()


def test_gas_pressure_from_file_name():
    assert gas_pressure_from_name("t1_1_1_18_18_s5_n10_150psi.csv") == pytest.approx(1.0342e6,
                                                                                     rel=1e-4)
    assert gas_pressure_from_name("run.csv") is None


# ---- baseline --------------------------------------------------------------------------------
def test_baseline_recovers_its_own_law():
    t = np.arange(900) / 300.0
    y = 0.018 * np.sin(2 * np.pi * t) + 0.001 * np.sin(6 * np.pi * t)
    rec = recording_from_arrays(t, -y, np.ones_like(t), config={"force_sign": 1,
                                                               "smoothing": "none"})
    coef = np.array([5.0, 800.0, 2000.0, 1500.0, 3e3, 7e3, 20.0])
    rec.force = baseline_design(rec) @ coef
    b = fit_baseline(rec)
    np.testing.assert_allclose(b.coef, coef, rtol=1e-7)
    assert b.rms < 1e-8


# ---- the fit ---------------------------------------------------------------------------------
def test_noise_free_recovery_to_1e4(clean):
    r = read_recording(clean["path"], {"smoothing": "none", "set": {"p_gas": 689e3}})
    r.overrides = {"p_gas": 689e3}
    free = ("d", "beta", "x_pre", "A_rod")
    start = TRUTH.replace(d=TRUTH.d * 1.25, beta=TRUTH.beta * 0.6, x_pre=TRUTH.x_pre * 1.3,
                          A_rod=TRUTH.A_rod * 0.8)
    fns = _compiled(QS, free, FIT_MAX_STEPS)
    before = [f._cache_size() for f in fns]
    res = fit_model([r], base=start, free=free, starts=1, refine=1, rtol=1e-10, atol=1e-12,
                    progress=False)
    # no recompilation inside the iterations: at most one new executable per function
    assert res.starts[0]["iterations"] > 3
    assert all(f._cache_size() - b <= 1 for f, b in zip(fns, before))
    for n, v in zip(res.free, res.values):
        assert v == pytest.approx(float(getattr(TRUTH, n)), rel=1e-4), n
    assert res.converged and res.rms < 0.05
    assert res.baseline_rms > 10 * res.rms


def test_load_cell_zeros_are_fitted_per_recording_and_the_damper_through_them(clean, tmp_path):
    # Two runs of one damper at 100 and 150 psi, each read by a load cell with its own zero
    # (+15 N and -8 N added to the true force): with `zeros` the fit recovers the damper as
    # the noise-free test does and each run's zero to 1e-3 N (docs/calibration.md §21). The
    # runs have the noise-free test's length, free set and model, so its kernels.
    zero = (15.0, -8.0)
    recs = []
    for i, (psi_pa, name) in enumerate(((689e3, "syn_100psi.csv"), (1034e3, "syn_150psi.csv"))):
        truth = TRUTH.replace(p_gas=psi_pa)
        t, y, F, Fm, ym, T = synthetic_samples(QS, truth, cycles=2, temperature_c=27.0)
        path = str(tmp_path / name)
        write_rig_csv(path, t, y, Fm + zero[i], T)
        r = read_recording(path, {"smoothing": "none", "set": {"p_gas": psi_pa}})
        r.overrides = {"p_gas": psi_pa}
        recs.append(r)
    free = ("d", "beta", "x_pre", "A_rod")
    start = TRUTH.replace(d=TRUTH.d * 1.25, beta=TRUTH.beta * 0.6, x_pre=TRUTH.x_pre * 1.3,
                          A_rod=TRUTH.A_rod * 0.8)
    res = fit_model(recs, base=start, free=free, starts=1, refine=1, rtol=1e-10, atol=1e-12,
                    progress=False, zeros=True)
    for n, v in zip(res.free, res.values):
        assert v == pytest.approx(float(getattr(TRUTH, n)), rel=1e-4), n
    for e, z in zip(res.per_recording, zero):
        assert e["zero"] == pytest.approx(z, abs=1e-3)
        assert e["rms"] < 0.05  # the residual with the zero: the truth's
    doc = res.as_json()
    assert doc["load_cell_zero"] == "fitted"
    assert [e["zero"] for e in doc["per_recording"]] == [e["zero"] for e in res.per_recording]
    # the same data without zeros cannot be fitted: the two zeros differ and the gas force
    # of the two pressures cannot absorb both
    plain = fit_model(recs, base=start, free=free, starts=1, refine=1, rtol=1e-10, atol=1e-12,
                      progress=False)
    assert plain.rms > 100 * res.rms and "zero" not in plain.per_recording[0]


def test_noisy_jittered_recovery_within_3_standard_errors(tmp_path):
    # 3 cycles and a logged temperature, as the noise-free test's: its kernels (the padded
    # length, `padded_length`, and the drive's pytree are theirs)
    t, y, F, Fm, ym, T = synthetic_samples(QS, TRUTH, cycles=3, jitter=2e-4, noise_force=2.0,
                                           noise_disp=0.0, seed=3, temperature_c=27.0)
    path = str(tmp_path / "noisy.csv")
    write_rig_csv(path, t, ym, Fm, T, iso=False)
    r = read_recording(path, {"smoothing": "none"})
    r.overrides = {"p_gas": 689e3}
    free = ("d", "beta", "x_pre", "A_rod")
    start = TRUTH.replace(d=TRUTH.d * 0.8, beta=TRUTH.beta * 1.5, x_pre=TRUTH.x_pre * 0.8)
    res = fit_model([r], base=start, free=free, starts=2, refine=1, rtol=1e-9, atol=1e-11,
                    progress=False)
    se = res.stats["stderr"]
    for n, v, s in zip(res.free, res.values, se):
        assert abs(v - float(getattr(TRUTH, n))) < 3 * s, (n, v, s)
    assert res.stats["sigma"] == pytest.approx(2.0, rel=0.1)
    # white noise: the residual autocorrelation time is ~1, so the correction is ~none
    assert res.stats["tau"] < 1.5
    corr = np.asarray(res.stats["correlation"])
    np.testing.assert_allclose(np.diag(corr), 1.0, atol=1e-12)


def test_padded_lengths_keep_every_sample_and_share_one_kernel(clean, tmp_path):
    """Recordings are padded to `padded_length` (issue 21) so that fits and predictions of
    similar lengths share a compiled kernel; the padding changes no sample's force."""
    from scipy.interpolate import CubicSpline

    from jaxdamper.calibration.fit import Problem

    for n in range(1, 70_000, 7):
        m = padded_length(n)
        assert n <= m <= max(256, 2 * n) and (n <= 4096 or m <= 1.125 * n), n
        assert padded_length(n + 7) >= m
    # the padded drive is the spline at every knot, the last one included (it is evaluated
    # on the first added piece there), to the bit; SciPy's spline as the reference
    r = read_recording(clean["path"], {"smoothing": "none"})
    d, dp = r.drive(), r.drive().padded(padded_length(r.t.size))
    assert dp.t.shape[0] == 1024 and dp.period == 1.0
    for k, (a, b) in enumerate(zip(d(jnp.asarray(r.t)), dp(jnp.asarray(r.t)))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        ref = CubicSpline(r.t, r.y_smooth, bc_type="not-a-knot")(r.t[-1], k)
        assert float(b[-1]) == pytest.approx(ref, rel=1e-9, abs=1e-12 * (k + 1)), k
    # (so the solve sees the unpadded input at every time it evaluates: between knots the same
    # pieces, at the last knot the bits above; the forces were checked equal to the bit against
    # the unpadded solve when this was written, benchmarks/results/tests.md round 8; that
    # solve's kernel of its own is not compiled here)
    p = TRUTH.replace(p_gas=689e3)
    out, code = simulate_recording(QS, p, r, rtol=1e-9, atol=1e-11)
    assert code == 0 and out["force"].shape == r.t.shape
    # against the synthetic recording's force (a harmonic drive, its own solve at rtol 1e-10)
    np.testing.assert_allclose(out["force"], r.force, rtol=0, atol=1e-4 * np.ptp(r.force))
    # a 601- and a 901-sample recording: one residual kernel for both
    t, y, F, Fm, ym, T = synthetic_samples(QS, TRUTH, cycles=3, temperature_c=27.0)
    path = str(tmp_path / "three.csv")
    write_rig_csv(path, t, y, Fm, T)
    r3 = read_recording(path, {"smoothing": "none"})
    free = ("d", "beta", "x_pre", "A_rod")
    res_fn = _compiled(QS, free, FIT_MAX_STEPS)[0]
    sizes = []
    for rec in (r, r3):
        prob = Problem(QS, [p], free, [rec], rtol=1e-9, atol=1e-11)
        theta = np.log([float(getattr(p, n)) for n in free])
        rr, ok = prob.residual(theta)
        assert ok and rr.size == rec.n_samples and np.max(np.abs(rr)) < 1e-4 * np.ptp(rec.force)
        sizes.append(res_fn._cache_size())
    assert sizes[1] == sizes[0]


def test_recovery_with_displacement_noise_through_the_smoothing_spline(tmp_path):
    """10 µm of displacement noise as well: the reader's smoothing spline (GCV) rebuilds the
    velocity; the estimates stay within 3 standard errors (τ-corrected: the velocity error
    makes the residuals correlated)."""
    t, y, F, Fm, ym, T = synthetic_samples(QS, TRUTH, cycles=3, jitter=2e-4, noise_force=2.0,
                                           noise_disp=1e-5, seed=3, temperature_c=27.0)
    path = str(tmp_path / "noisy_disp.csv")
    write_rig_csv(path, t, ym, Fm, T, iso=False)
    r = read_recording(path)
    assert r.info["displacement_noise_m"] == pytest.approx(1e-5, rel=0.3)
    r.overrides = {"p_gas": 689e3}
    free = ("d", "beta", "x_pre", "A_rod")
    start = TRUTH.replace(d=TRUTH.d * 0.8, beta=TRUTH.beta * 1.5, x_pre=TRUTH.x_pre * 0.8)
    res = fit_model([r], base=start, free=free, starts=2, refine=1, rtol=1e-9, atol=1e-11,
                    progress=False)
    for n, v, s in zip(res.free, res.values, res.stats["stderr_corrected"]):
        assert abs(v - float(getattr(TRUTH, n))) < 3 * s, (n, v, s)
    assert res.stats["tau"] > 1.5  # correlated residuals, and the fit says so


def test_prediction_on_synthetic_with_other_gas_pressure(clean, tmp_path):
    p150 = TRUTH.replace(p_gas=1034e3)
    # 2 cycles at 1 Hz as the `clean` recording: the kernels of its synthesis and prediction
    t, y, F, Fm, ym, T = synthetic_samples(QS, p150, cycles=2, temperature_c=27.0)
    path = str(tmp_path / "syn_150psi.csv")
    write_rig_csv(path, t, y, Fm, T, force_sign=1.0)
    rec = read_recording(path, {"smoothing": "none"})
    fit = {"model": "quasi-static-valve", "params": jd.params_as_dict(TRUTH),
           "rtol": 1e-10, "atol": 1e-12}
    wrong, _ = predict(fit, rec)  # 100 psi: off by the gas force change
    right, _ = predict(fit, rec, {"p_gas": 1034e3})
    assert right["rms"] < 1e-3 * wrong["rms"]
    assert wrong["rms"] == pytest.approx(345e3 * TRUTH.A_rod, rel=0.02)


def test_failing_start_is_reported_not_fatal_and_degenerate_pair_is_named(clean):
    r = read_recording(clean["path"], {"smoothing": "none"})
    r.overrides = {"p_gas": 689e3}
    # a start with the oil 5000x stiffer: the explicit solver runs out of steps there
    res = fit_model([r], base=TRUTH.replace(eta=0.02), free=("eta", "l", "beta"), starts=1,
                    refine=2, extra_starts=[{"beta": 1e-11}], max_iter=15, progress=False)
    assert res.starts[1]["status"].startswith("solver failed")
    assert res.starts[0]["status"] == "ok" and res.rms < 0.5
    # laminar D1 = 128·eta·l/(pi d^4): eta and l enter only as a product
    assert any("eta and l" in w for w in res.warnings)
    rho = np.asarray(res.stats["correlation"])[0, 1]
    assert abs(rho) > 0.95


def test_integrated_autocorrelation_of_ar1():
    rng = np.random.default_rng(1)
    e = np.zeros(200_000)
    w = rng.standard_normal(e.size)
    for i in range(1, e.size):
        e[i] = 0.8 * e[i - 1] + w[i]
    assert integrated_autocorrelation(e) == pytest.approx((1 + 0.8) / (1 - 0.8), rel=0.1)


def test_cli_fit_and_predict_contract(clean, tmp_path, capsys):
    out = tmp_path / "fit"
    # free d and A_rod: the kernels of the two-gas-pressure CLI fit below (one compile pair)
    rc = main(["fit", clean["path"], "--out", str(out), "--free", "d,A_rod", "--json",
               "--quiet", "--starts", "1", "--set", "d=1e-3"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0
    for k in ("model", "params", "free", "stderr", "correlation", "rms", "rms_relative", "r2",
              "baseline_rms", "n_samples", "converged", "recordings", "provenance"):
        assert k in doc
    assert doc["free"] == ["d", "A_rod"] and set(doc["stderr"]) == {"d", "A_rod"}
    assert doc["params"]["p_gas"] == pytest.approx(100 * 6894.757, rel=1e-6)  # from "100psi"
    assert json.load(open(out / "fit.json"))["rms"] == doc["rms"]
    rc = main(["predict", clean["path"], "--fit", str(out / "fit.json"), "--json"])
    pred = json.loads(capsys.readouterr().out)
    assert rc == 0 and set(pred) >= {"rms", "rms_relative", "r2", "n_samples"}
    assert pred["rms"] == pytest.approx(doc["rms"], rel=1e-4)  # same run, rtol 1e-6
    assert main(["fit", clean["path"], "--out", str(tmp_path / "x"), "--free", "nope"]) == 2
    assert "unknown" in capsys.readouterr().err


# ---- the real dyno recordings (skip when ../shared/data/dyno is absent) ----------------------
DYNO = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data", "dyno")
FILES = {"t1_3_3_24_24_s5_n10_100psi.csv": 73.0, "t1_1_1_18_18_s6_n10_100psi.csv": 7.8,
         "t1_1_1_18_18_s5_n10_150psi.csv": 7.0}
needs_dyno = pytest.mark.skipif(not os.path.isdir(DYNO), reason="../shared/data/dyno absent")


@needs_dyno
@pytest.mark.parametrize("name", sorted(FILES))
def test_dyno_files_load_without_config_and_baseline_matches_readme(name):
    r = read_recording(os.path.join(DYNO, name))
    assert r.n_samples in (2650, 3150)
    assert 0.0369 < r.info["stroke_m"] < 0.0374 and 0.030 < r.info["stroke_offset_m"] < 0.033
    assert r.temperature is not None and 295 < r.temperature.mean() < 303
    # compression positive in the model frame: the peak compression force is the larger one
    assert r.force.max() > -r.force.min()
    assert fit_baseline(r).rms == pytest.approx(FILES[name], abs=0.05)


@needs_dyno
def test_dyno_baseline_prediction_matches_readme():
    a = read_recording(os.path.join(DYNO, "t1_1_1_18_18_s6_n10_100psi.csv"))
    b = read_recording(os.path.join(DYNO, "t1_1_1_18_18_s5_n10_150psi.csv"))
    assert fit_baseline(a).rms_on(b) == pytest.approx(15.1, abs=0.05)


@needs_dyno
@pytest.mark.slow
def test_dyno_targets(tmp_path):
    """Issue 10's targets on the real recordings (about a minute)."""
    f33 = fit_model([read_recording(os.path.join(DYNO, "t1_3_3_24_24_s5_n10_100psi.csv"),
                                    {"set": {"p_gas": 689476.0}})],
                    base=start_params(FitConfig()), progress=False)
    assert f33.rms <= 0.5 * 73.0
    rec = read_recording(os.path.join(DYNO, "t1_1_1_18_18_s6_n10_100psi.csv"))
    rec.overrides = {"p_gas": 689476.0}
    f11 = fit_model([rec], base=start_params(FitConfig()), progress=False)
    assert f11.rms < 7.8
    fit = f11.as_json()
    other = read_recording(os.path.join(DYNO, "t1_1_1_18_18_s5_n10_150psi.csv"))
    pred, _ = predict(fit, other, {"p_gas": 1034e3})
    assert pred["rms"] < 15.1


def test_viscosity_follows_logged_temperature():
    """eta_T = 1 over a recording at 60 °C equals eta scaled by the Andrade factor at eta_T = 0."""
    cm = model_by_name("compressible")
    p = TRUTH.replace(eta_T=1.0, T_ref=311.15, E_eta=2140.0, A_rod=0.0, f_c=0.0)
    _, _, F_hot, _, _, _ = synthetic_samples(cm, p, cycles=1, temperature_c=60.0)
    factor = math.exp(2140.0 * (1 / 333.15 - 1 / 311.15))
    _, _, F_ref, _, _, _ = synthetic_samples(cm, p.replace(eta=0.016 * factor, eta_T=0.0),
                                             cycles=1)
    _, _, F_cold, _, _, _ = synthetic_samples(cm, p.replace(eta_T=0.0), cycles=1)
    np.testing.assert_allclose(F_hot, F_ref, rtol=1e-7, atol=1e-6 * np.ptp(F_ref))
    assert np.max(np.abs(F_hot - F_cold)) > 0.05 * np.ptp(F_cold)  # the law does act


def test_joint_fit_of_two_gas_pressures_through_the_cli(tmp_path, capsys):
    """Two runs of one damper at 100 and 150 psi (p_gas from the file names) fitted together."""
    paths = []
    for psi, sign in ((100, -1.0), (150, 1.0)):
        t, y, F, Fm, ym, T = synthetic_samples(QS, TRUTH.replace(p_gas=psi * 6894.757293168),
                                               cycles=2, temperature_c=27.0)
        paths.append(str(tmp_path / f"syn_{psi}psi.csv"))
        write_rig_csv(paths[-1], t, y, Fm, T, force_sign=sign)
    cfg = tmp_path / "fit.toml"
    cfg.write_text('starts = 1\nrefine = 1\nrtol = 1e-9\natol = 1e-11\n'
                   '[recording]\nsmoothing = "none"\n'
                   f'[params]\nA_rod = {TRUTH.A_rod * 1.3}\nd = {TRUTH.d * 0.9}\n')
    rc = main(["fit", *paths, "--config", str(cfg), "--free", "d,A_rod",
               "--out", str(tmp_path / "joint"), "--json", "--quiet"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0 and doc["n_samples"] == 2 * len(t)
    assert doc["params"]["A_rod"] == pytest.approx(TRUTH.A_rod, rel=1e-4)
    assert doc["params"]["d"] == pytest.approx(TRUTH.d, rel=1e-4)
    assert [r["overrides"]["p_gas"] for r in doc["per_recording"]] == pytest.approx(
        [100 * 6894.757293168, 150 * 6894.757293168])
