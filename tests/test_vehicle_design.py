"""Gradient design through the quarter-car: the optimizer's answer against a brute-force scan,
constraint activity, one trace; config validation."""

import numpy as np
import pytest

import jaxdamper  # noqa: F401
from jaxdamper.design.auglag import OptimizerSettings
from jaxdamper.vehicle.design import (
    VehicleDesignProblem,
    check_vehicle_design,
    load_vehicle_design,
    optimize_vehicle_design,
)
from jaxdamper.vehicle.sweep import vehicle_batch

SETTING = dict(road="iso8608:C:20:0", t_end=3.0, t_start=1.0, rtol=1e-6, atol=1e-8)


@pytest.mark.slow
def test_travel_limited_comfort_optimum_matches_a_scan():
    """Minimise Wk-weighted acceleration over the valve spring k with travel <= 18 mm: softer
    is more comfortable but travels further, so the optimum sits on the travel limit."""
    prob = VehicleDesignProblem(names=("k",), lower=(2e4,), upper=(1e6,),
                                limits=(("rms_tyre_load_ratio", 0.3), ("max_travel", 0.018)),
                                base=(("d", 2e-3),), **SETTING)
    res = optimize_vehicle_design(prob, settings=OptimizerSettings(
        max_steps=80, inner_steps=10, learning_rate=0.05, mu=100.0), starts=1)
    assert res["optimizer"].n_traces == 1
    k_opt = res["params"]["k"]
    ks = np.geomspace(2e4, 1e6, 41)
    scan = vehicle_batch({"k": ks}, {"d": 2e-3}, **SETTING, chunk=41)
    feas = (scan["max_travel"] <= 0.018) & (scan["rms_tyre_load_ratio"] <= 0.3)
    best = np.min(scan["rms_body_acc_wk"][feas])
    assert feas.any() and not feas.all()        # the travel limit does bind
    assert res["objective_value"] <= best * 1.01
    assert res["metrics"]["max_travel"] == pytest.approx(0.018, rel=5e-3)
    chk = check_vehicle_design(prob, res)
    assert chk["passed"], chk
    assert 2e4 < k_opt < 1e6


def test_design_config_validation():
    ok = load_vehicle_design({"variables": {"d": {"low": 1e-3, "high": 3e-3}},
                              "constraints": {"max_travel": 0.02}, "input": "iso8608:C:20"})
    assert ok.names == ("d",) and ok.limits == (("max_travel", 0.02),)
    bad = [
        ({"variables": {}}, "missing or empty"),
        ({"variables": {"wheel": {"low": 1, "high": 2}}}, "unknown design variable 'wheel'"),
        ({"variables": {"d": {"low": 3e-3, "high": 1e-3}}}, "0 < low < high"),
        ({"variables": {"d": {"low": 1e-3, "high": 3e-3}}, "constraints": {"comfort": 1.0}},
         "constraint on 'comfort'"),
        ({"variables": {"d": {"low": 1e-3, "high": 3e-3}}, "objective": "tyre_lift_off"},
         "objective 'tyre_lift_off'"),
        ({"variables": {"d": {"low": 1e-3, "high": 3e-3}}, "input": "iso8608:Z:20"},
         "class 'Z'"),
        ({"variables": {"d": {"low": 1e-3, "high": 3e-3}}, "speed": 3}, "unknown key 'speed'"),
    ]
    for cfg, frag in bad:
        with pytest.raises(ValueError, match=None) as e:
            load_vehicle_design(cfg)
        assert frag in str(e.value) and "\n" not in str(e.value), (frag, str(e.value))
