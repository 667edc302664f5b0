"""Sobol indices over the quarter-car (`model = "quarter-car"` in Sobol configs).

Known answer: a linear quarter-car (M1 with the laminar orifice only) on a sine road is in
steady state after its transient, so its RMS body acceleration and travel over whole periods
are the analytic two-mass response |H(ω)|·A/√2. SALib's estimator applied to that analytic
function on the same Saltelli design (same N, same seed) is the independent reference: the
indices agree to the simulation's accuracy (3e-5 measured, 5e-4 asserted), and a wiring
error (a range applied to the wrong name, a log range taken as linear) would move them by
far more.
"""

import math

import numpy as np
import pytest

import jaxdamper  # noqa: F401  (float64, registers the vehicle)
from jaxdamper.params import Params
from jaxdamper.vehicle.quarter_car import VehicleParams

pytest.importorskip("SALib")

AMP, FREQ = 1e-3, 1.2           # sine road: 1 mm at the body resonance
T_START, T_END = 10.0, 15.0     # 6 whole periods after a 10 s transient
RANGES = {"d": [1.4e-3, 2.0e-3], "k_s": {"low": 2e5, "high": 8e5, "log": True}}
BASE = {"c_h": 1e-6}            # laminar orifice only: F = d1·ẏ (eq 7 with d2 ≈ 0, m = 0)


def _analytic(x):
    """RMS body acceleration and travel of the linear two-mass model at points x [M, 2]."""
    veh = VehicleParams()
    w = 2 * math.pi * FREQ
    acc, trav = [], []
    for d, k_s in x:
        c = veh.r_m**2 * float(Params(d=d, c_h=1e-6).d1)
        jw = 1j * w
        K = np.array([[-w**2 * veh.m_s + jw * c + k_s, -(jw * c + k_s)],
                      [-(jw * c + k_s), -w**2 * veh.m_u + jw * (c + veh.c_t) + k_s + veh.k_t]])
        zs, zu = np.linalg.solve(K, np.array([0.0, veh.k_t + jw * veh.c_t])) * AMP
        acc.append(w**2 * abs(zs) / math.sqrt(2))
        trav.append(abs(zs - zu) / math.sqrt(2))
    return {"rms_body_acc": np.array(acc), "rms_travel": np.array(trav)}


def test_quarter_car_sobol_matches_salib_on_the_analytic_linear_response(tmp_path):
    from jaxdamper.derivatives.sobol import sobol_from_config, sobol_indices

    cfg = tmp_path / "qc_sobol.toml"
    cfg.write_text(f"""
[sobol]
model = "quarter-car"
damper_model = "algebraic"
input = "sine:{AMP}:{FREQ}"
t_start = {T_START}
t_end = {T_END}
metrics = ["rms_body_acc", "rms_travel"]
n_base = 8
rtol = 1e-8
atol = 1e-10
chunk = 32

[sobol.ranges]
d = [1.4e-3, 2.0e-3]
k_s = {{ low = 2e5, high = 8e5, log = true }}

[params]
c_h = 1e-6
""")
    got = sobol_from_config(str(cfg))
    assert got["model"] == "quarter-car" and got["n_evaluations"] == 8 * 4
    ref = sobol_indices(_analytic, ["d", "k_s"], [1.4e-3, 2e5], [2.0e-3, 8e5],
                        log=[False, True], n_base=8, seed=0)
    for m in ("rms_body_acc", "rms_travel"):
        for key in ("S1", "ST"):
            np.testing.assert_allclose(got["indices"][m][key], ref["indices"][m][key],
                                       atol=5e-4, err_msg=f"{m} {key}")
    # the check has teeth: both parameters matter, and the same design read with k_s as a
    # linear range (a wiring error) gives indices far outside the tolerance
    for m in ("rms_body_acc", "rms_travel"):
        assert min(ref["indices"][m]["ST"]) > 0.2
    with np.errstate(over="ignore"):   # (the sampler exponentiates every column first)
        wrong = sobol_indices(_analytic, ["d", "k_s"], [1.4e-3, 2e5], [2.0e-3, 8e5],
                              log=[False, False], n_base=8, seed=0)
    assert max(abs(a - b) for m in ("rms_body_acc", "rms_travel") for key in ("S1", "ST")
               for a, b in zip(wrong["indices"][m][key], ref["indices"][m][key])) > 0.02


def test_quarter_car_sobol_config_errors(tmp_path):
    from jaxdamper.derivatives.sobol import sobol_from_config

    cfg = tmp_path / "bad.toml"
    cfg.write_text('[sobol]\nmodel = "quarter-car"\nperiods = 2\n'
                   '[sobol.ranges]\nd = [1e-3, 2e-3]\n')
    with pytest.raises(ValueError, match="unknown key 'periods'"):
        sobol_from_config(str(cfg))
    cfg.write_text('[sobol]\nmodel = "quarter-car"\n[sobol.ranges]\nm_x = [1.0, 2.0]\n')
    with pytest.raises(ValueError, match="unknown parameter 'm_x'"):
        sobol_from_config(str(cfg))
    cfg.write_text('[sobol]\nmodel = "quarter-car"\nmetrics = ["energy"]\n'
                   '[sobol.ranges]\nm_s = [4000.0, 5000.0]\n')
    with pytest.raises(ValueError, match="unknown quarter-car metric 'energy'"):
        sobol_from_config(str(cfg))
