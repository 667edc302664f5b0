"""The adjuster model (MODELS.md §9, calibration/adjusters.py): the laws against their closed
forms, purity/differentiability in the positions, fit.json round trips, extrapolation
warnings and bad input. No solves: fast."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxdamper.calibration.adjusters import (
    AdjusterModel,
    adjusted_params,
    adjuster_model_from_fit,
    extrapolation_warnings,
    positions_from_name,
)
from jaxdamper.calibration.predict import fitted_params, load_fit
from jaxdamper.params import Params, params_as_dict

AM = AdjusterModel(names=("hsc", "hsr", "lsc", "lsr"),
                   targets=("x_pre", "reb_x_pre", "d", "d_reb"),
                   laws=("linear", "linear", "exp", "exp"), reference=(2.0, 2.0, 21.0, 21.0),
                   lo=(1.0, 1.0, 18.0, 18.0), hi=(3.0, 3.0, 24.0, 24.0))
COEF = [0.3, 0.2, -0.08, -0.05]
BASE = Params(d=9e-4, d_reb=8e-4, x_pre=2e-3).with_rebound_valve().replace(reb_x_pre=1.5e-3)


def _fit_json():
    return {"model": "quasi-static-valve", "params": params_as_dict(BASE),
            "separate_valves": True, "adjusters": AM.as_json(COEF)}


def test_laws_match_their_closed_forms():
    p = AM.apply(BASE, COEF, [3.0, 1.0, 24.0, 18.0])
    assert float(p.x_pre) == pytest.approx(2e-3 * (1 + 0.3 * 1.0), rel=1e-6)
    assert float(p.rebound.x_pre) == pytest.approx(1.5e-3 * (1 - 0.2), rel=1e-6)
    assert float(p.d) == pytest.approx(9e-4 * math.exp(-0.08 * 3), rel=1e-12)
    assert float(p.d_reb) == pytest.approx(8e-4 * math.exp(0.05 * 3), rel=1e-12)
    ref = AM.apply(BASE, COEF, list(AM.reference))  # at the reference: unchanged
    for n in ("x_pre", "d", "d_reb"):
        assert float(getattr(ref, n)) == pytest.approx(float(getattr(BASE, n)), rel=1e-9)


def test_linear_law_is_floored_positive_far_outside():
    p = AM.apply(BASE, [-0.45, 0.0, 0.0, 0.0], [12.0, 2.0, 21.0, 21.0])  # 1 - 4.5 < 0
    assert 0 < float(p.x_pre) <= 0.0101 * 2e-3


def test_adjusted_params_is_differentiable_and_jittable_in_positions():
    fit = _fit_json()

    def d_of(lsc):
        return adjusted_params(fit, {"lsc": lsc}).d

    g = jax.grad(d_of)(20.0)
    expect = 9e-4 * -0.08 * math.exp(-0.08 * (20.0 - 21.0))  # d/dlsc of d_ref exp(c Δ)
    assert float(g) == pytest.approx(expect, rel=1e-10)
    # central finite difference of the linear law, and jit over all four positions
    f = jax.jit(lambda h: adjusted_params(fit, {"hsc": h, "lsc": jnp.asarray(22.0)}).x_pre)
    fd = (float(f(2.5 + 1e-4)) - float(f(2.5 - 1e-4))) / 2e-4
    assert float(jax.grad(f)(2.5)) == pytest.approx(fd, rel=1e-6)
    assert float(f(1.0)) == pytest.approx(2e-3 * 0.7, rel=1e-6)


def test_fitted_params_takes_positions_from_overrides_and_round_trips(tmp_path):
    fit = _fit_json()
    am = adjuster_model_from_fit(fit)
    assert am == AM
    p = fitted_params(fit, {"lsc": 24, "p_gas": 5e5})
    assert float(p.d) == pytest.approx(9e-4 * math.exp(-0.08 * 3), rel=1e-12)
    assert float(p.p_gas) == 5e5 and float(p.x_pre) == pytest.approx(2e-3, rel=1e-9)
    import json

    path = tmp_path / "fit.json"
    path.write_text(json.dumps(fit))
    assert load_fit(str(path))["adjusters"]["lsc"]["coefficient"] == -0.08


def test_unknown_adjuster_and_fit_without_adjusters_are_refused():
    fit = _fit_json()
    with pytest.raises(ValueError, match="'knob' is not in this fit"):
        adjusted_params(fit, {"knob": 1.0})
    plain = {"model": "quasi-static-valve", "params": params_as_dict(BASE)}
    with pytest.raises(ValueError, match="no law for it"):
        fitted_params(plain, {"lsc": 20})


def test_extrapolation_warnings_one_line_per_position_outside():
    w = extrapolation_warnings(AM, {"lsc": 26, "hsc": 2.5, "lsr": 10})
    assert len(w) == 2 and "lsc=26" in w[0] and "[18, 24]" in w[0] and "lsr=10" in w[1]
    assert extrapolation_warnings(AM, {"lsc": 18, "hsc": 3}) == []


def test_positions_from_dyno_file_names():
    assert positions_from_name("/x/t1_3_3_18_18_s5_n100_50psi.csv") == dict(
        hsc=3.0, hsr=3.0, lsc=18.0, lsr=18.0)
    assert positions_from_name("run_100psi.csv") == {}


def test_bad_adjuster_model_is_refused():
    with pytest.raises(ValueError, match="law 'cubic'"):
        AdjusterModel(names=("lsc",), targets=("d",), laws=("cubic",), reference=(1.0,),
                      lo=(0.0,), hi=(2.0,))
    with pytest.raises(ValueError, match="malformed"):
        adjuster_model_from_fit({"adjusters": {"lsc": {"law": "exp"}}})
    np.testing.assert_equal(AM.coef_bounds()[2], (-1.0, 1.0))


def test_an_adjuster_moving_two_parameters_round_trips_through_fit_json():
    am = AdjusterModel(names=("hsc", "hsc", "lsc"), targets=("x_pre", "d_v", "d"),
                       laws=("linear", "exp", "exp"), reference=(2.0, 2.0, 21.0),
                       lo=(1.0, 1.0, 18.0), hi=(3.0, 3.0, 24.0))
    coef = [0.3, -0.2, -0.08]
    fit = {"model": "quasi-static-valve", "params": params_as_dict(BASE),
           "adjusters": am.as_json(coef)}
    assert set(fit["adjusters"]) == {"hsc", "lsc"}
    assert fit["adjusters"]["hsc"]["also"][0]["parameter"] == "d_v"
    assert adjuster_model_from_fit(fit) == am and am.adjusters == ("hsc", "lsc")
    p = adjusted_params(fit, {"hsc": 3.0})
    assert float(p.x_pre) == pytest.approx(2e-3 * 1.3, rel=1e-6)
    assert float(p.d_v) == pytest.approx(float(BASE.d_v) * math.exp(-0.2), rel=1e-12)
    assert len(extrapolation_warnings(am, {"hsc": 4.0})) == 1  # one line per adjuster
    assert am.coef_names() == ("c_hsc_x_pre", "c_hsc_d_v", "c_lsc")


def test_adjuster_model_for_a_log_leaves_out_what_does_not_vary():
    from jaxdamper.calibration.adjusters import adjuster_model_for_log
    from jaxdamper.calibration.config import LogEntry

    es = [LogEntry("a", 1e5, dict(hsc=1, hsr=1, lsc=18, lsr=18), {}),
          LogEntry("b", 1e5, dict(hsc=3, hsr=1, lsc=24, lsr=18), {})]
    am, pos, notes = adjuster_model_for_log(es, {"hsc": [("x_pre", "linear"), ("d_v", "exp")]})
    assert am.names == ("hsc", "hsc", "lsc") and am.reference == (2.0, 2.0, 21.0)
    assert pos == [{"hsc": 1, "lsc": 18}, {"hsc": 3, "lsc": 24}]
    assert len(notes) == 2 and "hsr is at 1 in every run" in notes[0]
