"""The damper in a quarter-car: known answers (analytic two-mass transmissibility, energy
balance, an independent SciPy integration of the coupled model with the full M7 damper)."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxdamper  # noqa: F401  (float64)
from jaxdamper.params import Params
from jaxdamper.solve import default_solver
from jaxdamper.vehicle.quarter_car import INTEGRALS, VehicleParams, quarter_car
from jaxdamper.vehicle.roads import BumpRoad, SineRoad
from jaxdamper.vehicle.solve import solve_vehicle

VEH = VehicleParams(r_m=0.8)
# laminar orifice only (head loss 1e-6 of a sharp exit: d2·v² / d1·v < 1e-4 at 0.1 m/s),
# valve shut (preload 1 m: it would need 2.5 GPa), orifice opened so d1 ≈ 21 kN·s/m
LINEAR = Params(d=1.7e-3, c_h=1e-6, x_pre=1.0)


def two_mass_response(f, veh, damper_impedance):
    """(Z_s, Z_u)/Z_r of the linear 2-DOF quarter-car, written from its equations of motion:
    m_s z̈_s = −k_s(z_s−z_u) − c(z_s−z_u)', m_u z̈_u = k_s(..) + c(..)' + k_t(z_r−z_u) +
    c_t(z_r−z_u)', with c = r_m²·(damper force / damper velocity) at that frequency."""
    w = 2 * np.pi * f
    jw = 1j * w
    c = veh.r_m**2 * damper_impedance(w)
    K = np.array([[-w**2 * veh.m_s + jw * c + veh.k_s, -(jw * c + veh.k_s)],
                  [-(jw * c + veh.k_s), -w**2 * veh.m_u + jw * (c + veh.c_t) + veh.k_s + veh.k_t]])
    return np.linalg.solve(K, np.array([0.0, veh.k_t + jw * veh.c_t]))


def steady_response(model_name, f, p=LINEAR, veh=VEH, amp=1e-3):
    """Complex amplitudes of z_s, z_u over z_r from a simulation (least-squares fit of the
    last two periods, after ≥ 8 s of transient)."""
    m = quarter_car(model_name)
    T = (np.ceil(8.0 * f) + 4) / f
    ts = jnp.linspace(T - 2 / f, T, 401)
    args = m.make_args(veh, p, SineRoad(amplitude=amp, freq=f))
    _, out, stats = solve_vehicle(m, args, ts, default_solver(), jnp.asarray(1e-9),
                              jnp.asarray(1e-11), 400_000, None, t0=jnp.zeros(()))
    assert int(stats["result"]) == 0
    t = np.asarray(ts)
    M = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t), np.ones_like(t)])
    res = []
    for key in ("z_s", "z_u"):
        c = np.linalg.lstsq(M, np.asarray(out[key]), rcond=None)[0]
        res.append((c[0] + 1j * c[1]) / amp)
    assert float(np.min(out["tyre_force"])) > 0  # no lift-off: the linear answer applies
    return np.array(res)


@pytest.mark.parametrize("f", [0.5, 1.2, 3.0, 11.0, 25.0])
def test_full_model_valve_shut_matches_two_mass_transmissibility(f):
    # M7 with the valve shut and a laminar orifice is linear: a Maxwell element, the orifice
    # d1 = A²D1 in series with the oil spring k_oil = (1+ζ)A²/(βV) (eq 27 with Q_o = z/D1)
    d1 = float(LINEAR.d1)
    k_oil = float(LINEAR.A**2 * (1 + LINEAR.zeta) / (LINEAR.beta * LINEAR.V))
    expect = two_mass_response(f, VEH, lambda w: d1 / (1 + 1j * w * d1 / k_oil))
    got = steady_response("full", f)
    np.testing.assert_allclose(np.abs(got), np.abs(expect), rtol=1e-4)
    np.testing.assert_allclose(np.angle(got), np.angle(expect), atol=1e-3)


@pytest.mark.parametrize("f", [1.2, 11.0])
def test_algebraic_linear_damper_matches_two_mass_transmissibility(f):
    d1 = float(LINEAR.d1)
    expect = two_mass_response(f, VEH, lambda w: d1)
    got = steady_response("algebraic", f)
    np.testing.assert_allclose(np.abs(got), np.abs(expect), rtol=1e-4)
    np.testing.assert_allclose(np.angle(got), np.angle(expect), atol=1e-3)
    # the oil spring matters at wheel hop: the Maxwell answer differs from the pure dashpot
    k_oil = float(LINEAR.A**2 * (1 + LINEAR.zeta) / (LINEAR.beta * LINEAR.V))
    maxwell = two_mass_response(f, VEH, lambda w: d1 / (1 + 1j * w * d1 / k_oil))
    if f > 10:
        assert abs(abs(maxwell[0]) / abs(expect[0]) - 1) > 1e-3


# ---- energy balance -------------------------------------------------------------------------
def _run(model_name, p, road, t_end, veh=VehicleParams(), n=2001, rtol=1e-9, atol=1e-11):
    m = quarter_car(model_name)
    args = m.make_args(veh, p, road)
    ts = jnp.linspace(0.0, t_end, n)
    st, out, stats = solve_vehicle(m, args, ts, default_solver(), jnp.asarray(rtol),
                               jnp.asarray(atol), 1_000_000, None, t0=jnp.zeros(()))
    assert int(stats["result"]) == 0
    return m, np.asarray(st), {k: np.asarray(v) for k, v in out.items()}


def _integral(m, st, name):
    i = m.i_int + INTEGRALS.index(name)
    return st[-1, i] - st[0, i]


@pytest.mark.parametrize("height", [0.03, 0.12])
def test_energy_balance_closes_full_damper_over_a_bump(height):
    """Work done by the road = Δ(kinetic + suspension-spring energy) + work on the damper +
    work on the tyre; the tyre's own share = Δ(½k_t e²) + ∫c_t ė² while it stays on the road.
    Each term is integrated separately; the balance is exact in the equations, so what is left
    is integration error."""
    veh = VehicleParams()
    road = BumpRoad(height=height, length=1.0, speed=10.0, t0=0.1)
    m, st, out = _run("full", Params(), road, 2.0, veh)
    assert np.max(out["valve_lift"]) > 0  # the valve blows off
    e_mech = (0.5 * veh.m_s * st[:, 1] ** 2 + 0.5 * veh.m_u * st[:, 3] ** 2
              + 0.5 * veh.k_s * (st[:, 0] - st[:, 2]) ** 2)
    w_road = _integral(m, st, "w_road")
    w_damper = _integral(m, st, "w_damper")
    w_tyre = _integral(m, st, "w_tyre")
    lhs, rhs = w_road, e_mech[-1] - e_mech[0] + w_damper + w_tyre
    scale = abs(w_damper) + abs(w_tyre) + np.max(e_mech)
    assert abs(lhs - rhs) <= 1e-6 * scale, (lhs, rhs)
    assert w_damper > 0.05 * scale  # the damper dissipates a real share
    lifted = _integral(m, st, "lift") > 0
    assert lifted == (height > 0.1)  # the tall bump throws the wheel off the road
    if not lifted:
        e = out["road"] - out["z_u"]
        tyre = 0.5 * veh.k_t * (e[-1] ** 2 - e[0] ** 2) + _integral(m, st, "d_tyre")
        assert abs(w_tyre - tyre) <= 1e-6 * scale
    else:
        assert np.min(out["tyre_force"]) == 0.0


# ---- independent SciPy reference: the coupled model with the full M7 damper ----------------
def scipy_bump_reference(veh, p, height, length, speed, t0, t_end, t_eval):
    """The quarter-car with the full model (eq 36/37) written from the equations (not from
    jaxdamper's right-hand side), the valve seat by event location: closed phase
    [z_s, ż_s, z_u, ż_u, z] until A_v|z| reaches k·X_c; open phase with [X, Ẋ] until X = 0."""
    from scipy.integrate import solve_ivp

    g = 9.80665
    F_st = (veh.m_s + veh.m_u) * g
    D1 = 128 * p.eta * p.l / (np.pi * p.d**4)
    D2 = p.c_h * p.rho / (2 * (np.pi * p.d**2 / 4) ** 2)
    cz = (1 + p.zeta) / (p.beta * p.V)
    k_open = p.k * p.x_pre

    def road(t):
        x = speed * (t - t0)
        if 0 <= x <= length:
            k = 2 * np.pi / length
            return 0.5 * height * (1 - np.cos(k * x)), 0.5 * height * k * speed * np.sin(k * x)
        return 0.0, 0.0

    def R(X):
        X = max(X, 0.0)
        return (p.C_v * (p.gamma * X / (1 + p.gamma * X)) * X * np.pi * p.d_v
                * np.sin(p.alpha) * np.sqrt(2 / p.rho))

    def f(t, s, open_):
        zs, vs, zu, vu, z = s[:5]
        X, Xd = (s[5], s[6]) if open_ else (0.0, 0.0)
        zr, vr = road(t)
        ydot = veh.r_m * (vu - vs)          # damper compression rate
        qo = 2 * z / (D1 + np.sqrt(D1**2 + 4 * D2 * abs(z)))
        qv = np.sign(z) * R(X) * np.sqrt(abs(z))
        F = p.A * z
        Fc = max(F_st + veh.k_t * (zr - zu) + veh.c_t * (vr - vu), 0.0)
        spring = veh.k_s * (zs - zu)
        out = [vs, (-spring + veh.r_m * F) / veh.m_s, vu,
               (spring - veh.r_m * F + Fc - F_st) / veh.m_u, cz * (p.A * ydot - qo - qv)]
        if open_:
            out += [Xd, (p.A_v * abs(z) - p.delta * Xd - p.k * (X + p.x_pre)) / p.m_v]
        return out

    def opens(t, s, open_):
        return p.A_v * abs(s[4]) - k_open
    opens.terminal, opens.direction = True, 1

    def closes(t, s, open_):
        return s[5]
    closes.terminal, closes.direction = True, -1

    t, s, open_ = 0.0, np.zeros(5), False
    ts, ys = [], []
    openings = 0
    while t < t_end:
        ev = closes if open_ else opens
        te = t_eval[(t_eval >= t) & (t_eval <= t_end)]
        sol = solve_ivp(f, (t, t_end), s, method="LSODA", args=(open_,), events=ev,
                        rtol=1e-10, atol=1e-12, t_eval=te, max_step=1e-3)
        ts.append(sol.t)
        ys.append(sol.y[:5].T)
        if sol.status == 1:
            t = sol.t_events[0][0]
            se = sol.y_events[0][0]
            if open_:
                s, open_ = se[:5].copy(), False
            else:
                s, open_ = np.concatenate([se, [0.0, 0.0]]), True
                openings += 1
        else:
            break
    return np.concatenate(ts), np.concatenate(ys), openings


def test_bump_response_full_damper_against_scipy_event_located_reference():
    veh = VehicleParams(r_m=0.9)
    p = Params(d=1.2e-3)   # an orifice that lets the suspension move before blow-off
    H, L, v, t0, t_end = 0.04, 1.5, 8.0, 0.1, 1.0
    # 2001 samples, as the energy-balance runs above: their compiled solve (same shapes)
    t_eval = np.linspace(0.0, t_end, 2001)
    t_ref, y_ref, openings = scipy_bump_reference(veh, p, H, L, v, t0, t_end, t_eval)
    assert openings >= 2  # the valve blows off on the bump (and again on the rebound)
    m, st, out = _run("full", p, BumpRoad(height=H, length=L, speed=v, t0=t0), t_end, veh,
                      n=2001, rtol=1e-8, atol=1e-10)
    # t_eval points may be reported twice at an event; interpolate the reference onto the grid
    _, keep = np.unique(t_ref, return_index=True)
    ref = {k: np.interp(t_eval, t_ref[keep], y_ref[keep, i])
           for k, i in (("z_s", 0), ("z_u", 2))}
    z_ref = np.interp(t_eval, t_ref[keep], y_ref[keep, 4])
    for key in ("z_s", "z_u"):
        err = np.max(np.abs(out[key] - ref[key]))
        assert err <= 1e-6 * np.max(np.abs(ref[key])), (key, err)
    f_ref = p.A * z_ref
    err = np.max(np.abs(out["damper_force"] - f_ref))
    assert err <= 1e-6 * np.max(np.abs(f_ref)), err
    assert np.max(out["valve_lift"]) > 0
