"""The terms the paper leaves for later (docs/models.md §10), each against an independent
reference: casing compliance against the effective-β identity, cavitation against a SciPy
solution written with the chambers' oil volumes as states, self-heating against its energy
balance and the closed-form cooling law, the seat's restitution against an event-located SciPy
hybrid integration (`m7_bounce_reference`); gradients through each term against central
differences. Every term off must leave today's model untouched (bit for bit)."""

from __future__ import annotations

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy_reference import REF, eq41_np, m7_modes, orifice, sample_segments

import jaxdamper as jd
from jaxdamper.inputs import Harmonic
from jaxdamper.metrics import period_metrics
from jaxdamper.params import P_ATM
from jaxdamper.solver import BOUNCE_MIN

CASING = dict(D_c=0.036, t_c=0.002, E_c=2.1e11)  # steel tube, bore 36 mm, wall 2 mm
T_END = 0.05  # a quarter of eq 41's period: past the first blow-off, cheap to compile


def _sim(model="full", drive=None, t_end=T_END, n_save=201, rtol=1e-8, **params):
    tr = jd.simulate(jd.Params(**params), drive if drive is not None else jd.eq41(),
                     model=model, t_end=t_end, n_save=n_save, rtol=rtol, atol=rtol * 1e-2,
                     max_steps=400_000)
    assert tr.status == 0
    return tr


# ---- off means off ---------------------------------------------------
def test_defaults_switch_every_term_off():
    p = jd.Params()
    assert not (p.has_bounce or p.has_casing or p.has_cavitation or p.has_heating)
    assert not jd.Params(e_seat=0.0).has_bounce
    assert p.beta_eff is p.beta
    args = jd.FullModel().make_args(p, jd.eq41())
    assert args.cav is None and args.th is None and args.e_seat is None


@pytest.mark.parametrize("bad, match", [
    (dict(D_c=0.03), "t_c is missing"),
    (dict(hA_th=1.0), "without C_th"),
    (dict(e_seat=1.0), "e_seat"),
    (dict(p_vap=2.0e5), "p_vap"),
    (dict(C_th=-1.0), "C_th"),
])
def test_inconsistent_terms_are_refused_naming_the_parameter(bad, match):
    with pytest.raises(ValueError, match=match):
        jd.Params(**bad)


# ---- casing compliance ---------------------------------------------------
def test_casing_equals_the_effective_beta_run():
    """A run with the casing is the run with β replaced by β + D_c/(t_c·E_c) (thin wall)."""
    p = jd.Params(**CASING)
    beta_eff = 1.9e-9 + CASING["D_c"] / (CASING["t_c"] * CASING["E_c"])
    assert float(p.beta_eff) == pytest.approx(beta_eff, rel=1e-15)
    a = _sim(**CASING)
    b = _sim(beta=beta_eff)
    np.testing.assert_allclose(a["force"], b["force"], rtol=0, atol=1e-9 * np.ptp(b["force"]))
    # and it is a real change: the casing adds 4.5 % to the oil's compressibility
    c = _sim()
    assert np.max(np.abs(a["force"] - c["force"])) > 1e-3 * np.ptp(c["force"])


# ---- cavitation ---------------------------------------------------
def m6_cavitation_reference(p, drive, ts, p_vap, p_gas, rtol=1e-11):
    """M6 with cavitation written with each chamber's oil volume as a state (not z): u_i, the
    volume its oil would take at the rest pressure p_gas; the chamber's volume C_i; p_i =
    p_gas + (u_i − C_i)/(β·V_i) while that is above p_vap, else p_vap with vapour filling the
    rest. u̇₁ = −Q, u̇₂ = +Q, so u₁ + u₂ is conserved by construction."""
    _, _, Qo = orifice(p)
    V1, V2, A, beta = p["V"], p["V"] / p["zeta"], p["A"], p["beta"]
    pv = p_vap - P_ATM
    y0 = drive(0.0)[0]

    def pressures(t, u):
        y = drive(t)[0] - y0
        C1, C2 = V1 - A * y, V2 + A * y
        pi1 = p_gas + (u[0] - C1) / (beta * V1)
        pi2 = p_gas + (u[1] - C2) / (beta * V2)
        return max(pi1, pv), max(pi2, pv), (pv - pi1, pv - pi2)

    def f(t, u):
        p1, p2, _ = pressures(t, u)
        q = Qo(p1 - p2)
        return [-q, q]

    sol = solve_ivp(f, (ts[0], ts[-1]), [V1, V2], method="DOP853", rtol=rtol,
                    atol=rtol * 1e-6, t_eval=ts)
    assert sol.status == 0
    out = [pressures(t, u) for t, u in zip(ts, sol.y.T)]
    z = np.array([o[0] - o[1] for o in out])
    vap = np.array([beta * V1 * max(o[2][0], 0) + beta * V2 * max(o[2][1], 0) for o in out])
    return z, vap, sol.y


CAV = dict(zeta=0.1, p_gas=1.0e6, p_vap=3.0e3)  # chamber 2 ten times larger: rebound clips


def test_cavitation_against_the_oil_volume_reference():
    ts = np.linspace(0.0, 0.2, 801)
    drive = jd.sine(0.02, 30.0)
    tr = _sim("compressible", drive, t_end=0.2, n_save=len(ts), rtol=1e-10, **CAV)
    p = dict(REF, zeta=CAV["zeta"])
    z_ref, vap_ref, u = m6_cavitation_reference(p, lambda t: (0.02 * np.sin(30 * t),),
                                                ts, CAV["p_vap"], CAV["p_gas"])
    # oil volume is conserved by the reference's construction; cavitation does occur
    assert np.ptp(u.sum(0)) < 1e-15 * u.sum(0)[0] * 10
    assert np.max(vap_ref) > 1e-7
    np.testing.assert_allclose(tr["z"], z_ref, rtol=0, atol=1e-6 * np.max(np.abs(z_ref)))
    np.testing.assert_allclose(tr["vapour_volume"], vap_ref, rtol=0,
                               atol=1e-6 * np.max(vap_ref))
    # the rebound force is clipped: chamber 1 holds p_vap, and the force grows only with the
    # pressure of the ten times larger chamber 2; until the first vapour the runs are one
    no_cav = _sim("compressible", drive, t_end=0.2, n_save=len(ts), rtol=1e-10,
                  zeta=0.1, p_gas=1.0e6)
    assert np.min(tr["force"]) > 0.8 * np.min(no_cav["force"])
    first = np.argmax(vap_ref > 0)
    np.testing.assert_array_equal(tr["force"][:first - 1], no_cav["force"][:first - 1])


def test_a_vapour_pressure_never_reached_changes_nothing():
    a = _sim(p_gas=2.0e7, p_vap=2.0e3)      # |z| stays far below 2·(p_gas + p_atm)
    b = _sim(p_gas=2.0e7)
    np.testing.assert_array_equal(a["force"], b["force"])
    assert np.all(a["vapour_volume"] == 0.0)


# ---- self-heating ---------------------------------------------------
HEAT = dict(C_th=40.0, hA_th=5.0, T_amb=293.15, T0=311.15)


def test_self_heating_energy_balance():
    """Work in = heat stored + heat lost + the oil's elastic energy βV·z²/(2(1+ζ)), to 1e-6."""
    tr = _sim(t_end=0.4, n_save=5, rtol=1e-10, **HEAT)
    p = jd.Params()
    elastic = p.beta * p.V * tr["z"] ** 2 / (2.0 * (1.0 + p.zeta))
    stored = HEAT["C_th"] * (tr["temperature"] - HEAT["T0"])
    balance = stored + tr["heat_lost"] + elastic
    assert tr["work"][-1] > 1000.0
    np.testing.assert_allclose(balance, tr["work"], rtol=0, atol=1e-6 * tr["work"][-1])
    assert tr["temperature"][-1] > HEAT["T0"] + 10.0   # 40 J/K heated by ~1.4 kJ


def test_oil_at_rest_cools_to_ambient_exponentially():
    rest = Harmonic(a=jnp.zeros(1), b=jnp.zeros(1), omega=30.0)
    tr = _sim("compressible", rest, t_end=20.0, n_save=11, **HEAT)
    ts = np.linspace(0.0, 20.0, 11)
    want = HEAT["T_amb"] + (HEAT["T0"] - HEAT["T_amb"]) * np.exp(-HEAT["hA_th"] / HEAT["C_th"]
                                                                  * ts)
    np.testing.assert_allclose(tr["temperature"], want, rtol=1e-7)


# ---- the seat's restitution ---------------------------------------------------
def m7_bounce_reference(p, drive, t_end, ts, e, v_min, rtol=1e-10, window=None):
    """Event-located hybrid solution of eq 36/37 with a seat of restitution e: closed mode until
    A_v|z| = k·X_c; open mode until X = 0, where the valve leaves again at e·|Ẋ⁻| if that is at
    least v_min, else (inelastic) it rests or, under a pressure above the preload, opens again
    at once. Returns ([n, 4] on ts, impacts in `window`, largest impact speed in `window`)."""
    m = m7_modes(p, drive)  # the same modes as the inelastic reference, scipy_reference
    f_closed, f_open, ev_open, ev_close = m.f_closed, m.f_open, m.ev_open, m.ev_close
    z_open, x_sc, w_sc, v_sc = m.z_open, m.x_sc, m.w_sc, m.v_sc
    t, z, W, v_up = 0.0, 0.0, 0.0, 0.0
    segs, impacts = [], []
    while t < t_end:
        if v_up == 0.0 and abs(z) < z_open:
            sol = solve_ivp(f_closed, (t, t_end), [z, W], method="DOP853", rtol=rtol,
                            atol=[rtol * z_open, rtol * w_sc], events=ev_open, dense_output=True)
            segs.append((sol.t[0], sol.t[-1],
                         lambda v: np.stack([v[0], 0 * v[0], 0 * v[0], v[1]], 1), sol.sol))
            t, (z, W) = sol.t[-1], sol.y[:, -1]
            if sol.status == 0:
                break
        sol = solve_ivp(f_open, (t, t_end), [z, 0.0, v_up, W], method="DOP853", rtol=rtol,
                        atol=[rtol * z_open, rtol * x_sc, rtol * v_sc, rtol * w_sc],
                        events=ev_close, dense_output=True)
        segs.append((sol.t[0], sol.t[-1], lambda v: v.T, sol.sol))
        t, (z, _, V, W) = sol.t[-1], sol.y[:, -1]
        if sol.status == 0:
            break
        impacts.append((t, abs(V)))
        v_up = e * abs(V) if e * abs(V) >= v_min else 0.0
    m7_bounce_reference.impacts = impacts
    lo, hi = window if window is not None else (0.0, t_end)
    inside = [v for ti, v in impacts if lo <= ti <= hi]
    return sample_segments(segs, ts, 4), len(inside), max(inside, default=0.0)


def _v_min():
    p = jd.Params()
    a = jd.FullModel().make_args(p, jd.eq41())
    return BOUNCE_MIN * float(a.v_ref[0])


# e = 0 → slow (benchmarks/results/tests.md round 6): Params(e_seat=0.0) has no bounce, so it
# is the inelastic seat, which test_references.py::test_m7_force_trace_against_event_located_
# reference[reference] checks against the same event-located SciPy hybrid (stored), and which
# test_e_seat_zero_is_todays_seat_bit_for_bit shows is today's seat bit for bit
@pytest.mark.parametrize("e", [pytest.param(0.0, marks=pytest.mark.slow), 0.6])
def test_bounce_against_event_located_reference(e):
    ts = np.linspace(0.0, 0.1, 1001)
    ref, n_imp, v_imp = m7_bounce_reference(REF, eq41_np, ts[-1], ts, e, _v_min(),
                                            window=(0.0, 0.1))
    tr = _sim(t_end=0.1, n_save=len(ts), rtol=1e-9, e_seat=e)
    f_ref = REF["A"] * ref[:, 0]
    assert np.max(np.abs(tr["force"] - f_ref)) < 2e-3 * np.max(np.abs(f_ref))
    np.testing.assert_allclose(tr["x"], ref[:, 1], rtol=0, atol=2e-3 * np.max(ref[:, 1]))
    if e > 0:
        assert n_imp >= 5   # a bounce train, not a single landing


def test_bounce_metrics_count_the_reference_impacts():
    period = 2 * np.pi / 30
    e = 0.5  # every rebound of the reference's train is >= 10 % away from BOUNCE_MIN
    ts = np.linspace(0.0, 2 * period, 3)
    _, n_imp, v_imp = m7_bounce_reference(REF, eq41_np, 2 * period, ts, e, _v_min(),
                                          window=(period, 2 * period))
    m = period_metrics(jd.FullModel(), jd.Params(e_seat=e), jd.eq41(), rtol=1e-9, atol=1e-11,
                       max_steps=400_000)
    assert int(m["status"]) == 0
    assert int(m["valve_impacts"]) == n_imp
    assert float(m["valve_impact_velocity_max"]) == pytest.approx(v_imp, rel=2e-3)
    m0 = period_metrics(jd.FullModel(), jd.Params(), jd.eq41(), rtol=1e-9, atol=1e-11,
                        max_steps=400_000)
    assert int(m0["valve_impacts"]) < int(m["valve_impacts"])
    assert int(m0["valve_openings"]) == int(m["valve_openings"])  # bounces are no openings


def test_e_seat_zero_is_todays_seat_bit_for_bit():
    a, b = _sim(e_seat=0.0), _sim()
    np.testing.assert_array_equal(a["force"], b["force"])
    np.testing.assert_array_equal(a["x"], b["x"])


# ---- gradients through every term ---------------------------------------------------
GRAD_BASE = dict(zeta=0.1, p_gas=1.5e6, **CASING, p_vap=3.0e3, C_th=2.0, hA_th=1.0, e_seat=0.4)
GRAD_NAMES = ("D_c", "p_vap", "C_th")


@pytest.fixture(scope="module")
def energy_fn():
    drive = jd.sine(0.01, 30.0)
    from jaxdamper.solve import as_traced

    base = as_traced(jd.Params(**GRAD_BASE))
    model = jd.FullModel()

    @jax.jit
    def f(v):
        p = base.replace(**{n: v[i] for i, n in enumerate(GRAD_NAMES)})
        r = period_metrics(model, p, drive, periods=1.0, solver=diffrax.Tsit5(), rtol=1e-10,
                           atol=1e-12, max_steps=400_000, adjoint=diffrax.ForwardMode())
        return jnp.stack([r["energy"], r["force_min"], r["status"].astype(float)])

    return f


@pytest.mark.slow
def test_gradients_through_each_term_match_central_differences(energy_fn):
    v0 = jnp.array([GRAD_BASE[n] for n in GRAD_NAMES])
    jac = jax.jacfwd(energy_fn)(v0)
    assert float(energy_fn(v0)[2]) == 0
    for i, n in enumerate(GRAD_NAMES):
        h = 1e-3 * float(v0[i])
        up = energy_fn(v0.at[i].add(h))
        dn = energy_fn(v0.at[i].add(-h))
        fd = (up - dn) / (2 * h)
        for j in (0, 1):
            assert np.isfinite(float(jac[j, i]))
            scale = abs(float(fd[j])) + 1e-6 * abs(float(energy_fn(v0)[j])) / abs(float(v0[i]))
            assert abs(float(jac[j, i]) - float(fd[j])) <= 2e-2 * scale, (n, j, jac[j, i], fd[j])


@pytest.mark.slow
def test_gradient_through_a_bounce_matches_central_differences():
    """d(valve lift)/d(e_seat) in the flight after the first bounce: the seat's reset carries
    the landing time's dependence (saltation, to first order in the step's overshoot)."""
    from jaxdamper.solve import _solve_ode, as_traced

    e = 0.5
    ts_ref = np.linspace(0.0, 0.06, 3)
    m7_bounce_reference(REF, eq41_np, 0.06, ts_ref, e, _v_min())
    (t1, _), (t2, _) = m7_bounce_reference.impacts[:2]
    t_a = 0.5 * (t1 + t2)
    model = jd.FullModel()
    base = as_traced(jd.Params(e_seat=e))
    ts = jnp.array([0.0, t_a])

    def lift(ev):
        args = model.make_args(base.replace(e_seat=ev), jd.eq41())
        _, out, st = _solve_ode(model, args, ts, diffrax.Tsit5(), 1e-10, 1e-12, 400_000,
                                diffrax.ForwardMode())
        return out["x"][-1]

    f = jax.jit(lift)
    _, d = jax.jvp(f, (jnp.asarray(e),), (jnp.asarray(1.0),))
    h = 1e-4
    fd = (f(jnp.asarray(e + h)) - f(jnp.asarray(e - h))) / (2 * h)
    assert float(f(jnp.asarray(e))) > 0.0          # mid-flight
    assert abs(float(d) - float(fd)) <= 2e-2 * abs(float(fd)), (float(d), float(fd))


@pytest.mark.slow
def test_terms_in_a_batch_and_a_sensitivity():
    """A fade map (a batch over C_th, traced) and a sensitivity w.r.t. hA_th with its own
    central-difference check (jaxdamper.sensitivity's fd_check)."""
    from jaxdamper.batch import SolveOptions, batch_metrics

    opts = SolveOptions(periods=1.0, rtol=1e-7, atol=1e-9)
    base = jd.Params(C_th=5.0, hA_th=1.0, p_vap=3.0e3, zeta=0.1, p_gas=1.5e6)
    drive = jd.sine(0.01, 30.0)
    res = batch_metrics(["C_th"], [[2.0], [5.0], [50.0]], base, drive, options=opts, chunk=3)
    assert np.all(res["status"] == 0)
    # the traced C_th is a real parameter of the batch: each point is the single solve's (to
    # 1e-4: a vmapped batch is not bitwise the single solve, and the cavitating chamber's kink
    # amplifies a moved step acceptance; measured 2e-6), and the points differ (3e-4)
    one = period_metrics(jd.FullModel(), base.replace(C_th=2.0), drive, periods=1.0, rtol=1e-7,
                         atol=1e-9)
    assert res["energy"][0] == pytest.approx(float(one["energy"]), rel=1e-4)
    assert np.ptp(res["energy"]) > 1e-4 * np.mean(res["energy"])
    # a strongly heated, strongly cooled point, tight tolerances: the central difference of a
    # 1e-3 step must stand above the solver's noise
    tight = SolveOptions(periods=1.0, rtol=1e-10, atol=1e-12, max_steps=400_000)
    hot = base.replace(C_th=2.0, hA_th=20.0)
    # (measured: 2.4 % for hA_th, whose effect on one period's energy is small, 0.3 % for
    # p_vap; the bound is 5 %)
    s = jd.sensitivity("energy", ["hA_th", "p_vap"], hot, drive, options=tight, fd_check=True,
                       fd_tol=5e-2)
    assert "fd_mismatch" not in s.flags and "nonfinite_gradient" not in s.flags, s.flags
    assert s.gradient["hA_th"] != 0.0 and s.gradient["p_vap"] != 0.0
