"""M4 (backlash, section 4.1 eq 12) inside the quarter-car: known answers.

* no play (backlash = 0) is M1 itself (`damper_model = "algebraic"`);
* a play wider than the travel never engages: zero damper force (m = 0), the undamped car;
* with a play the vehicle engages, releases and re-engages it: an independent SciPy
  integration of the coupled equations (piston position as a state, the same play law written
  in numpy, RK45 at tight tolerance with a small largest step) agrees.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from test_vehicle import _run as _run_vehicle

import jaxdamper  # noqa: F401  (float64)
from jaxdamper.params import Params
from jaxdamper.vehicle.quarter_car import GRAVITY, VehicleParams, quarter_car
from jaxdamper.vehicle.roads import SineRoad

VEH = VehicleParams(r_m=0.8)


def _run(model_name, p, road, t_end, n=801, **kw):
    """`test_vehicle._run` (the quarter-car solved tightly, states and outputs) on this file's
    vehicle (r_m = 0.8) with 801 samples by default."""
    return _run_vehicle(model_name, p, road, t_end, veh=VEH, n=n, **kw)


# The three tests below run on a sine road, 801 samples: the backlash car's kernel is one,
# shared with the SciPy comparison (a bump road is another pytree: a kernel of its own).
def test_no_play_is_m1():
    road = SineRoad(amplitude=0.01, freq=3.0)
    p = Params(d=1.5e-3)
    _, _, a = _run("algebraic", p, road, 1.5)
    _, _, b = _run("backlash", Params(d=1.5e-3, backlash=0.0), road, 1.5)
    for key in ("z_s", "z_u", "damper_force", "body_acc"):
        scale = np.max(np.abs(a[key]))
        np.testing.assert_allclose(b[key], a[key], atol=1e-6 * scale, err_msg=key)


def test_play_wider_than_the_travel_gives_no_damper_force():
    road = SineRoad(amplitude=0.02, freq=3.0)
    m, st, out = _run("backlash", Params(backlash=0.5), road, 1.5)
    assert np.max(np.abs(out["travel"])) > 1e-3          # the suspension moves ...
    assert np.all(out["damper_force"] == 0.0)            # ... and the damper never engages
    assert np.all(st[:, 4] == 0.0)                       # the piston never moves


def _scipy_reference(veh, p, amp, freq, t_end, t_eval):
    d1, d2, d3, delta = float(p.d1), float(p.d2), float(p.d3), float(p.backlash)
    F_st = (veh.m_s + veh.m_u) * GRAVITY
    w = 2 * np.pi * freq

    def rhs(t, s):
        zs, vs, zu, vu, x = s
        zr, vr = amp * np.sin(w * t), amp * w * np.cos(w * t)
        y, yd = -veh.r_m * (zs - zu), -veh.r_m * (vs - vu)
        gap = y - x
        engaged = (gap >= delta and yd > 0) or (gap <= -delta and yd < 0)
        xd = yd if engaged else 0.0
        F = d1 * xd + d2 * xd * abs(xd) + d3 * np.sign(xd)
        Fc = max(F_st + veh.k_t * (zr - zu) + veh.c_t * (vr - vu), 0.0)
        spring = veh.k_s * (zs - zu)
        a_s = (-spring + veh.r_m * F) / veh.m_s
        a_u = (spring - veh.r_m * F + Fc - F_st) / veh.m_u
        return [vs, a_s, vu, a_u, xd]

    sol = solve_ivp(rhs, (0.0, t_end), [0.0] * 5, method="RK45", t_eval=t_eval, rtol=1e-10,
                    atol=1e-13, max_step=2e-4)
    assert sol.success
    return sol.y


def test_play_engages_and_releases_against_scipy():
    amp, freq, t_end = 0.01, 3.0, 2.0
    p = Params(d=3e-3, backlash=2e-3)
    t_eval = np.linspace(0.0, t_end, 801)
    ref = _scipy_reference(VEH, p, amp, freq, t_end, t_eval)
    m, st, out = _run("backlash", p, SineRoad(amplitude=amp, freq=freq), t_end, n=801,
                      rtol=1e-10, atol=1e-12)
    gap = -VEH.r_m * (ref[0] - ref[2]) - ref[4]
    # the play is taken up in both directions and let go in between
    assert np.any(gap > 0.99 * 2e-3) and np.any(gap < -0.99 * 2e-3)
    assert np.mean(np.abs(gap) < 0.9 * 2e-3) > 0.05
    for key, row in (("z_s", 0), ("z_u", 2)):
        err = np.max(np.abs(out[key] - ref[row]))
        assert err <= 1e-6 * np.max(np.abs(ref[row])), (key, err)
    err = np.max(np.abs(st[:, 4] - ref[4]))
    assert err <= 1e-6 * np.max(np.abs(ref[4])), ("piston", err)


@pytest.mark.parametrize("bad", ["backlashh"])
def test_unknown_damper_model_names_the_allowed_ones(bad):
    with pytest.raises(ValueError, match="backlash"):
        quarter_car(bad)
