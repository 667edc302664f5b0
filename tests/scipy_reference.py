"""SciPy `solve_ivp` references for the ODE models, written from the equations of docs/models.md §2
(not from jaxdamper's right-hand sides). Shared by tests/test_references.py (force traces) and
tests/test_metrics_exact.py (period metrics).

The M7 reference is a hybrid integration with event location: closed mode integrates z only
(X = Ẋ = 0) until A_v|z| = k·X_c; open mode integrates (z, X, Ẋ) until X = 0, where Ẋ is reset
to 0 (inelastic seat) and the closed mode restarts (or the open mode again at once, when the
valve lands under a pressure above the preload). The M5 reference solves the flow split by
bracketing root-finding (brentq) on the equal-pressure condition instead of eq 19's quadratic.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

# ---- the reference set and eq 41, restated from docs/models.md §4 --------------------------------
REF = dict(eta=0.016, rho=870.0, beta=1.9e-9, zeta=1.0, c_h=0.5, A=4.0e-3, V=3.9e-4, d=5.0e-4,
           l=0.017, m_v=0.01, A_v=7.9e-5, k=2.0e5, delta=50.0, x_pre=1.0e-3, C_v=0.7,
           alpha=np.pi / 4, d_v=0.0136, gamma=4.0e7, d_b=2.0e-3, l_b=0.017)
EQ41_COS = np.array([2.5, 0.25, 0.9, 0.4, 0.05]) * 1e-3
EQ41_SIN = np.array([4.0, 5.0, -0.3, 0.2, -0.3]) * 1e-3
OMEGA = 30.0
PERIOD = 2.0 * np.pi / OMEGA

POINTS = {
    "reference": {},
    "beta=10e-9": dict(beta=10e-9),
    "beta=0.1e-9": dict(beta=0.1e-9),
    "d x0.2": dict(d=1.0e-4),
    "d x5": dict(d=2.5e-3),
    "delta -60%": dict(delta=20.0),
}


def eq41_np(t):
    """y [m], ẏ [m/s] of eq 41 (mm → m)."""
    n = np.arange(1, 6) * OMEGA
    c, s = np.cos(n * t), np.sin(n * t)
    return float(EQ41_COS @ c + EQ41_SIN @ s), float(np.sum(n * (-EQ41_COS * s + EQ41_SIN * c)))


def sine_np(amp, om):
    return lambda t: (amp * np.sin(om * t), amp * om * np.cos(om * t))


def orifice(p, d=None, l=None):
    """D1 (eq 16), D2 (eq 17) and the inverse flow law Q_o(z) (eq 29–33)."""
    d = p["d"] if d is None else d
    l = p["l"] if l is None else l
    D1 = 128.0 * p["eta"] * l / (np.pi * d**4)
    D2 = p["c_h"] * p["rho"] / (2.0 * (np.pi * d**2 / 4.0) ** 2)

    def Qo(z):
        # the root of D1 Q + D2 Q|Q| = z, by the textbook quadratic formula
        a = abs(z)
        q = (-D1 + np.sqrt(D1 * D1 + 4.0 * D2 * a)) / (2.0 * D2)
        return np.sign(z) * q

    return D1, D2, Qo


def hayashi_R(p, X):
    """R(X) of eq 14 including sqrt(2/ρ)."""
    if X <= 0.0:
        return 0.0
    gx = p["gamma"] * X
    return (p["C_v"] * gx / (1.0 + gx) * X * np.pi * p["d_v"] * np.sin(p["alpha"])
            * np.sqrt(2.0 / p["rho"]))


def sample_segments(segs, ts, n_state):
    """Evaluate piecewise dense outputs [(t_a, t_b, fill, sol)] on `ts`."""
    out = np.zeros((len(ts), n_state))
    for a, b, fill, f in segs:
        m = (ts >= a) & (ts <= b)
        if m.any():
            out[m] = fill(f(ts[m]))
    return out


def m7_modes(p, drive):
    """The two modes of eq 36/37 for an event-located SciPy solution: `f_closed` (state z, W),
    `f_open` (z, X, Ẋ, W), the terminal events `ev_open` (A_v|z| = k·X_c, rising) and
    `ev_close` (X = 0, falling), the lift-off pressure `z_open` and the scales `x_sc`, `w_sc`,
    `v_sc` of travel, work and valve speed. Shared by every M7 reference (seat variants too)."""
    D1, D2, Qo = orifice(p)
    K = (1.0 + p["zeta"]) / (p["beta"] * p["V"])
    A, Av, k, Xc, mv, dl = p["A"], p["A_v"], p["k"], p["x_pre"], p["m_v"], p["delta"]
    z_open = k * Xc / Av
    x_sc, w_sc = Av * z_open / k, A * z_open * 1e-3
    v_sc = x_sc * np.sqrt(k / mv)

    def f_closed(t, s):
        yd = drive(t)[1]
        return [K * (A * yd - Qo(s[0])), A * s[0] * yd]

    def f_open(t, s):
        yd = drive(t)[1]
        z, X, V, _ = s
        qv = np.sign(z) * hayashi_R(p, X) * np.sqrt(abs(z))
        return [K * (A * yd - Qo(z) - qv), V, (Av * abs(z) - dl * V - k * (X + Xc)) / mv,
                A * z * yd]

    def ev_open(t, s):
        return abs(s[0]) - z_open

    def ev_close(t, s):
        return s[1]

    ev_open.terminal, ev_open.direction = True, 1
    ev_close.terminal, ev_close.direction = True, -1
    return SimpleNamespace(f_closed=f_closed, f_open=f_open, ev_open=ev_open,
                           ev_close=ev_close, z_open=z_open, x_sc=x_sc, w_sc=w_sc, v_sc=v_sc)


def m7_reference(p, drive, t_end, ts, rtol=1e-10, method="DOP853", stats=None):
    """Event-located hybrid solution of eq 36/37; returns ([n, 4] = z, X, Ẋ, W), openings.

    `stats` (a dict, optional) receives the accepted steps and RHS evaluations summed over
    the segments, the instants the valve lifts off (`open_times`), whether each lift-off
    followed a rest on the seat (`after_rest`: a closed-mode segment, the pressure force at or
    below the preload; False for a bounce, a landing under a pressure above the preload that
    reopens at once) and the dense segments (`segments`, for `sample_segments`)."""
    m = m7_modes(p, drive)
    f_closed, f_open, ev_open, ev_close = m.f_closed, m.f_open, m.ev_open, m.ev_close
    z_open, x_sc, w_sc, v_sc = m.z_open, m.x_sc, m.w_sc, m.v_sc

    t, z, W = 0.0, 0.0, 0.0
    segs, openings = [], 0
    stats = {} if stats is None else stats
    stats.update(steps=0, nfev=0, open_times=[], after_rest=[], segments=segs)
    rested = True  # from rest: the first lift-off is an opening
    while t < t_end:
        if abs(z) < z_open:
            rested = True
            sol = solve_ivp(f_closed, (t, t_end), [z, W], method=method, rtol=rtol,
                            atol=[rtol * z_open, rtol * w_sc], events=ev_open, dense_output=True)
            stats["steps"] += len(sol.t) - 1
            stats["nfev"] += sol.nfev
            segs.append((sol.t[0], sol.t[-1],
                         lambda v: np.stack([v[0], 0 * v[0], 0 * v[0], v[1]], 1), sol.sol))
            t, (z, W) = sol.t[-1], sol.y[:, -1]
            assert sol.status >= 0, sol.message
            if sol.status == 0:
                break
        openings += 1
        stats["open_times"].append(t)
        stats["after_rest"].append(rested)
        rested = False
        sol = solve_ivp(f_open, (t, t_end), [z, 0.0, 0.0, W], method=method, rtol=rtol,
                        atol=[rtol * z_open, rtol * x_sc, rtol * v_sc, rtol * w_sc],
                        events=ev_close, dense_output=True)
        stats["steps"] += len(sol.t) - 1
        stats["nfev"] += sol.nfev
        segs.append((sol.t[0], sol.t[-1], lambda v: v.T, sol.sol))
        t, (z, _, _, W) = sol.t[-1], sol.y[:, -1]
        assert sol.status >= 0, sol.message
        if sol.status == 0:
            break
    return sample_segments(segs, ts, 4), openings


def m6_reference(p, drive, ts, rtol=1e-11):
    """Eq 27 + 33 with orifice coefficients chosen by the sign of z; returns z [Pa] on ts."""
    _, _, Qc = orifice(p)
    _, _, Qr = orifice(p, d=p.get("d_reb", p["d"]), l=p.get("l_reb", p["l"]))
    K = (1.0 + p["zeta"]) / (p["beta"] * p["V"])

    def f(t, s):
        z = s[0]
        return [K * (p["A"] * drive(t)[1] - (Qc(z) if z >= 0 else Qr(z)))]

    sol = solve_ivp(f, (ts[0], ts[-1]), [0.0], method="DOP853", rtol=rtol, atol=rtol * 1e6,
                    t_eval=ts)
    assert sol.status == 0
    return sol.y[0]


def m5_reference(p, drive, t_end, ts, rtol=1e-9):
    """Eq 11, 13–22 with the flow split found by brentq on the equal-pressure condition."""
    D1, D2, _ = orifice(p)
    B1, B2, _ = orifice(p, d=p["d_b"], l=p["l_b"])
    A, Av, k, Xc, mv, dl = p["A"], p["A_v"], p["k"], p["x_pre"], p["m_v"], p["delta"]

    def split(q, X):
        """(ΔP, ΔP_v, Q_v) for total flow q = Aẏ with the valve at X."""
        qa, R = abs(q), hayashi_R(p, X)
        if R == 0.0 or qa == 0.0:
            dp = D1 * qa + D2 * qa * qa
            return np.sign(q) * dp, np.sign(q) * dp, 0.0

        def g(qv):  # orifice drop minus valve-path drop; decreasing in qv
            qo = qa - qv
            return D1 * qo + D2 * qo * qo - ((qv / R) ** 2 + B1 * qv + B2 * qv * qv)

        qv = brentq(g, 0.0, qa, xtol=1e-16 * qa + 1e-300, rtol=1e-14)
        qo = qa - qv
        dp = D1 * qo + D2 * qo * qo
        return np.sign(q) * dp, np.sign(q) * (dp - B1 * qv - B2 * qv * qv), np.sign(q) * qv

    z_open = k * Xc / Av
    x_sc = Av * z_open / k
    v_sc = x_sc * np.sqrt(k / mv)

    def f_open(t, s):
        X, V = s
        _, dpv, _ = split(A * drive(t)[1], X)
        return [V, (Av * abs(dpv) - dl * V - k * (X + Xc)) / mv]

    def ev_open(t, s):  # closed valve: ΔP_v = ΔP = D1 q + D2 q²
        return abs(split(A * drive(t)[1], 0.0)[0]) - z_open

    def ev_close(t, s):
        return s[0]

    ev_open.terminal, ev_open.direction = True, 1
    ev_close.terminal, ev_close.direction = True, -1

    # closed mode has no state: locate the opening instants on a fine grid + brentq
    t = 0.0
    segs = []
    while t < t_end:
        if ev_open(t, None) < 0:
            grid = np.linspace(t, t_end, max(int((t_end - t) / PERIOD * 4000), 2))
            vals = np.array([ev_open(tt, None) for tt in grid])
            up = np.nonzero((vals[:-1] < 0) & (vals[1:] >= 0))[0]
            if len(up) == 0:
                break
            i = up[0]
            t = brentq(lambda tt: ev_open(tt, None), grid[i], grid[i + 1], xtol=1e-15)
        sol = solve_ivp(f_open, (t, t_end), [0.0, 0.0], method="DOP853", rtol=rtol,
                        atol=[rtol * x_sc, rtol * v_sc], events=ev_close, dense_output=True)
        segs.append((sol.t[0], sol.t[-1], lambda v: v.T, sol.sol))
        t = sol.t[-1]
        assert sol.status >= 0, sol.message
        if sol.status == 0:
            break
    xv = sample_segments(segs, ts, 2)
    force = np.array([A * split(A * drive(tt)[1], x)[0] for tt, x in zip(ts, xv[:, 0])])
    return force, xv


def last_period_energy(ts, work):
    return work[-1] - np.interp(ts[-1] - PERIOD, ts, work)


def m7_period_metrics(change, periods=2, rtol=1e-10, n_samples=200_001):
    """Metrics of the last of `periods` eq 41 periods of M7 at the reference set with `change`
    (SI names of docs/models.md §1), from the event-located reference: force extremes over
    `n_samples` dense samples of the period (then refined by the dense output around the
    extreme), energy from the work state, openings = lift-offs after a rest with t in
    [t_s, t_end) (`lift_offs` counts the bounces too), the share of the period with the valve
    open and the largest lift. rtol 1e-10: at 1e-9 the chatter points are not converged
    (β = 1e-10: force_min moves by 0.4 % from 1e-9 to 1e-10, not from 1e-10 to 1e-11)."""
    from scipy.optimize import minimize_scalar

    p = dict(REF, **change)
    t_end = periods * PERIOD
    t_s = t_end - PERIOD
    stats = {}
    m7_reference(p, eq41_np, t_end, np.array([t_end]), rtol=rtol, stats=stats)
    ts = np.linspace(t_s, t_end, n_samples)
    s = sample_segments(stats["segments"], ts, 4)
    f = p["A"] * s[:, 0]
    out = {}
    for name, sign in (("force_max", 1.0), ("force_min", -1.0)):
        i = int(np.argmax(sign * f))
        lo, hi = ts[max(i - 1, 0)], ts[min(i + 1, len(ts) - 1)]
        g = lambda t: -sign * p["A"] * sample_segments(stats["segments"], np.array([t]), 4)[0, 0]
        r = minimize_scalar(g, bounds=(lo, hi), method="bounded",
                            options=dict(xatol=1e-12))
        out[name] = sign * max(sign * f[i], -r.fun)
    w = sample_segments(stats["segments"], np.array([t_s, t_end]), 4)[:, 3]
    out["energy"] = float(w[1] - w[0])
    ot = np.asarray(stats["open_times"])
    in_period = (ot >= t_s) & (ot < t_end)
    out["valve_openings"] = int(np.count_nonzero(in_period & np.asarray(stats["after_rest"])))
    out["lift_offs"] = int(np.count_nonzero(in_period))
    out["valve_open_fraction"] = float(np.mean(s[:-1, 1] > 0.0))
    out["valve_travel_max"] = float(np.max(s[:, 1]))
    return out


# ---- the quasi-static-valve fit model at the fit's start point (docs/calibration.md §2) ---------
# FitConfig's start parameters restated as numbers: piston area A, half-column volume V, oil
# compressibility beta; the orifice's laminar and turbulent coefficients (eq 16, 17); the valve's
# spring k, preload X_c, area A_v, diameter d_v and opening-shape gain gamma (eq 14, 22).
QS_START = SimpleNamespace(A=4.9e-4, V=2.5e-5, beta=5e-8,
                           D1=128 * 0.016 * 0.017 / (np.pi * 0.9e-3**4),
                           D2=0.5 * 870 / (2 * (np.pi * 0.9e-3**2 / 4) ** 2),
                           k=2e4, xc=2e-3, Av=4.9e-5, dv=5e-3, g=4e3)


def qs_valve_flow(z: float) -> float:
    """Oil flow [m³/s] past the piston at the pressure difference z [Pa], the quasi-static-valve
    model at QS_START: the orifice's eq 15-17 inverted without cancellation (eq 33) plus the
    valve at its static lift (eq 22 with m_v = delta = 0) through eq 14's opening."""
    s = QS_START
    qo = np.sign(z) * 2 * abs(z) / (s.D1 + np.sqrt(s.D1**2 + 4 * s.D2 * abs(z)))
    X = max(s.Av * abs(z) - s.k * s.xc, 0.0) / s.k
    R = 0.7 * (s.g * X / (1 + s.g * X)) * X * np.pi * s.dv * np.sin(np.pi / 4) * np.sqrt(2 / 870)
    return qo + np.sign(z) * R * np.sqrt(abs(z))
