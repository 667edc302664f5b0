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
