"""The adjuster laws added by issue 18's second round (calibration/adjusters.py): the "log"
preload law against its closed form, its derivative against a central difference, its floor,
its JSON round trip and its bad input. No solves: fast."""

import math

import jax
import pytest

from jaxdamper.calibration.adjusters import (
    AdjusterModel,
    adjusted_params,
    adjuster_model_from_fit,
)
from jaxdamper.params import Params, params_as_dict

AM = AdjusterModel(names=("hsc", "hsr"), targets=("x_pre", "reb_x_pre"), laws=("log", "log"),
                   reference=(2.0, 2.0), lo=(1.0, 1.0), hi=(3.0, 3.0))
BASE = Params(x_pre=2e-3).with_rebound_valve().replace(reb_x_pre=1.5e-3)


def test_log_law_matches_its_closed_form_and_the_knee_ratios():
    c = 1.0
    p1 = AM.apply(BASE, [c, c], [1.0, 3.0])
    assert float(p1.x_pre) == pytest.approx(2e-3 * (1 + c * math.log(0.5)), rel=1e-6)
    assert float(p1.rebound.x_pre) == pytest.approx(1.5e-3 * (1 + c * math.log(1.5)), rel=1e-6)
    # the measured rebound knee (docs/calibration.md §14): 0.30 : 1 : 1.40 of the middle
    assert 1 + c * math.log(0.5) == pytest.approx(0.30, abs=0.01)
    assert 1 + c * math.log(1.5) == pytest.approx(1.40, abs=0.01)
    ref = AM.apply(BASE, [0.7, 0.7], [2.0, 2.0])
    assert float(ref.x_pre) == pytest.approx(2e-3, rel=1e-9)


def test_log_law_is_concave_and_floored_positive():
    vals = [float(AM.apply(BASE, [1.0, 0.0], [p, 2.0]).x_pre) for p in (1.0, 2.0, 3.0)]
    assert vals[2] - vals[1] < vals[1] - vals[0]  # concave: less per position higher up
    low = float(AM.apply(BASE, [3.0, 0.0], [0.2, 2.0]).x_pre)  # 1 + 3 ln(0.1) < 0
    assert 0 < low <= 0.0101 * 2e-3
    assert math.isfinite(float(AM.apply(BASE, [1.0, 0.0], [0.0, 2.0]).x_pre))  # p = 0: floored


def test_log_law_gradient_matches_central_difference():
    fit = {"model": "quasi-static-valve", "params": params_as_dict(BASE),
           "separate_valves": True, "adjusters": AM.as_json([0.9, 1.1])}

    def xr(hsr):
        return adjusted_params(fit, {"hsr": hsr}).rebound.x_pre

    for p in (1.3, 2.5):
        h = 1e-5
        fd = (float(xr(p + h)) - float(xr(p - h))) / (2 * h)
        assert float(jax.grad(xr)(p)) == pytest.approx(fd, rel=1e-6)
        assert float(jax.grad(xr)(p)) == pytest.approx(1.5e-3 * 1.1 / p, rel=1e-6)


def test_log_law_round_trips_through_fit_json():
    js = AM.as_json([0.9, 1.1])
    assert js["hsc"]["law"] == "log" and "ln(hsc / 2)" in js["hsc"]["formula"]
    am = adjuster_model_from_fit({"adjusters": js})
    assert am == AM and am.coefficients_from_json(js) == [0.9, 1.1]


def test_log_law_rejects_positions_at_or_below_zero():
    with pytest.raises(ValueError, match="hsc: law \"log\" needs positions > 0"):
        AdjusterModel(names=("hsc",), targets=("x_pre",), laws=("log",), reference=(1.0,),
                      lo=(0.0,), hi=(2.0,))
