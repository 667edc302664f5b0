"""Self-heating (docs/models.md §10.3) where the last session left it out: M5 (`valve-flow`),
the quarter-car, the drop test and the storey; the temperature metrics (`temperature_max`,
`temperature_end`, `temperature_rise`) against a SciPy solution of the same equations, their
derivatives against central differences, a fade map and a design under a temperature limit.

References are independent of the code under test: the energy balance (work in = heat stored +
heat lost + the oil's elastic energy), the run without heating (C_th → ∞ at T0 = T_ref), a SciPy
`solve_ivp` of M6 with the thermal state (dense output, the maximum over a fine grid), central
differences and a grid search. The quick ones run by default; the hosts', the derivatives', the
sweep's and the design's are `slow` (10–60 s each on 2 shared cores: `-m slow`).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy_reference import REF, orifice

import jaxdamper as jd
from jaxdamper.metrics import THERMAL_METRICS, period_metrics

HEAT = dict(C_th=40.0, hA_th=5.0, T_amb=293.15, T0=311.15)


# ---- M5 -------------------------------------------------------------------------------------
def test_m5_self_heating_energy_balance():
    """M5 is incompressible: the input's work ∫F·ẏ dt is all heat, C_th(T − T0) + H, to 1e-6
    (the power ΔP·(Q_o + Q_v) of the thermal state against the work state's F·ẏ)."""
    kw = dict(model="valve-flow", t_end=0.21, n_save=5, rtol=1e-8, atol=1e-10,
              max_steps=400_000)
    tr = jd.simulate(jd.Params(**HEAT), jd.eq41(), **kw)
    assert tr.status == 0
    balance = HEAT["C_th"] * (tr["temperature"] - HEAT["T0"]) + tr["heat_lost"]
    assert tr["work"][-1] > 3000.0
    np.testing.assert_allclose(balance, tr["work"], rtol=0, atol=1e-6 * tr["work"][-1])
    assert tr["temperature"][-1] > HEAT["T0"] + 50.0        # 40 J/K heated by ~5 kJ


@pytest.mark.slow
def test_m5_metrics_only_with_heating():
    """The temperature metrics exist with C_th only; η(T) acts in M5 (a hot oil dissipates less
    than the isothermal one: the laminar D1, B1 fall with η)."""
    hot = period_metrics(jd.ValveFlowModel(), jd.Params(**HEAT), jd.eq41(), periods=1.0)
    cold = period_metrics(jd.ValveFlowModel(), jd.Params(), jd.eq41(), periods=1.0)
    assert set(THERMAL_METRICS) <= set(hot.keys())
    assert not set(THERMAL_METRICS) & set(cold.keys())
    assert float(hot["temperature_rise"]) > 50.0
    assert float(hot["energy"]) < (1 - 1e-3) * float(cold["energy"])


# ---- temperature metrics against SciPy -------------------------------------------------------
# strongly cooled (C/hA = 0.1 s, half a period) so that T oscillates within the period and its
# peak lies inside it, not at an end
OSC = dict(C_th=2.0, hA_th=20.0, T_amb=293.15, T0=293.15)
AMP, OMEGA = 0.01, 30.0


def m6_heating_reference(heat, t_end, n=40_001):
    """M6 (eq 27, 33) with C_th·Ṫ = z·Q_o − hA(T − T_amb) and D1 ∝ η(T) (Andrade, §8), solved
    by `solve_ivp` (DOP853, dense output); returns (t, z, T) on n points of the last period."""
    p = dict(REF)
    D1, D2, _ = orifice(p)
    pr = jd.Params()
    E, T_ref = float(pr.E_eta), float(pr.T_ref)
    K = (1.0 + p["zeta"]) / (p["beta"] * p["V"])
    C, hA, T_amb = heat["C_th"], heat["hA_th"], heat["T_amb"]

    def f(t, s):
        z, T = s
        d1 = D1 * np.exp(E * (1.0 / T - 1.0 / T_ref))
        a = abs(z)
        q = np.sign(z) * 2.0 * a / (d1 + np.sqrt(d1 * d1 + 4.0 * D2 * a))
        ydot = AMP * OMEGA * np.cos(OMEGA * t)
        return [K * (p["A"] * ydot - q), (z * q - hA * (T - T_amb)) / C]

    sol = solve_ivp(f, (0.0, t_end), [0.0, heat["T0"]], method="DOP853", rtol=1e-12,
                    atol=[1e-3, 1e-10], dense_output=True)
    assert sol.status == 0
    ts = np.linspace(t_end - 2 * np.pi / OMEGA, t_end, n)
    z, T = sol.sol(ts)
    return ts, z, T


@pytest.fixture(scope="module")
def osc_metrics():
    drive = jd.sine(AMP, OMEGA)
    return period_metrics(jd.CompressibleModel(), jd.Params(**OSC), drive, periods=3.0,
                          rtol=1e-10, atol=1e-12, max_steps=200_000)


def test_temperature_metrics_against_scipy(osc_metrics):
    m = osc_metrics
    assert int(m["status"]) == 0
    _, _, T = m6_heating_reference(OSC, 3.0 * 2 * np.pi / OMEGA)
    rise = T.max() - OSC["T0"]
    assert rise > 5.0
    # the peak lies inside the period (T oscillates), not at its ends
    assert T.max() > max(T[0], T[-1]) + 0.1
    assert float(m["temperature_max"]) == pytest.approx(T.max(), abs=1e-6 * rise)
    assert float(m["temperature_end"]) == pytest.approx(T[-1], abs=1e-6 * rise)
    assert float(m["temperature_rise"]) == pytest.approx(T[-1] - OSC["T0"], abs=1e-6 * rise)


def test_temperature_metric_requires_heating():
    with pytest.raises(ValueError, match="needs self-heating: give the heat capacity C_th"):
        jd.sensitivity("temperature_max", ["d"], jd.Params(), model="compressible",
                       fd_check=False)


# ---- inside the hosts --------------------------------------------------------------------
def _elastic(p, z):
    """The oil's elastic energy βV·z²/(2(1+ζ)) [J] (docs/models.md §10.3)."""
    return p.beta * p.V * z**2 / (2.0 * (1.0 + p.zeta))


ROAD_T = 2.0   # s: the ISO road fades in over its first second


@pytest.fixture(scope="module")
def rough_road():
    from jaxdamper.vehicle.roads import parse_road

    return parse_road("iso8608:C:20", t_end=ROAD_T, seed=0)[0]


@pytest.mark.slow
def test_quarter_car_energy_balance(rough_road):
    """The damper's work in the quarter-car over a rough road, ∫F·ẏ dt, is the heat stored in
    the oil, the heat given to the ambient and the oil's elastic energy, to 1e-6."""
    from jaxdamper.solve import default_solver
    from jaxdamper.vehicle.quarter_car import VehicleParams, quarter_car
    from jaxdamper.vehicle.solve import solve_vehicle

    model = quarter_car("full")
    p = jd.Params(**HEAT)
    args = model.make_args(VehicleParams(), p, rough_road, t_meas=0.5)
    states, out, stats = solve_vehicle(model, args, jnp.linspace(0.0, ROAD_T, 5),
                                       default_solver(), jnp.asarray(1e-8),
                                       jnp.asarray(1e-10), 400_000, None)
    assert int(stats["result"]) == 0
    z = np.asarray(states[:, model.N_HOST]) * float(args.dargs.xi)   # the damper's Z state
    work = np.asarray(out["int_w_damper"])       # F₀ = 0 without rig terms: ∫F·ẏ dt
    balance = (HEAT["C_th"] * (np.asarray(out["temperature"]) - HEAT["T0"])
               + np.asarray(out["heat_lost"]) + _elastic(p, z))
    assert work[-1] > 500.0
    np.testing.assert_allclose(balance, work, rtol=0, atol=1e-6 * work[-1])
    assert out["temperature"][-1] > HEAT["T0"] + 10.0


@pytest.mark.slow
def test_quarter_car_heating_limit_is_the_isothermal_run(rough_road):
    """C_th → ∞ with T0 = T_amb = T_ref: the temperature stays at T_ref, η at η, and every ride
    metric is the isothermal run's (to the solver's tolerance: the thermal states change the
    step sequence); the temperature metrics are present only with C_th."""
    from jaxdamper.vehicle.metrics import VEHICLE_METRICS, vehicle_metrics
    from jaxdamper.vehicle.quarter_car import VehicleParams, quarter_car

    model = quarter_car("full")
    kw = dict(t_end=ROAD_T, t_start=0.5, rtol=1e-8, atol=1e-10)
    iso = vehicle_metrics(model, VehicleParams(), jd.Params(), rough_road, **kw)
    T_ref = float(jd.Params().T_ref)
    big = jd.Params(C_th=1e12, hA_th=1.0, T_amb=T_ref, T0=T_ref)
    hot = vehicle_metrics(model, VehicleParams(), big, rough_road, **kw)
    assert int(iso["status"]) == 0 and int(hot["status"]) == 0
    assert "temperature_max" not in iso
    for k in VEHICLE_METRICS:
        assert float(hot[k]) == pytest.approx(float(iso[k]), rel=1e-6, abs=1e-12), k
    assert float(hot["temperature_max"]) == pytest.approx(T_ref, abs=1e-6)
    assert 0.0 <= float(hot["temperature_rise"]) < 1e-6


@pytest.mark.slow
def test_drop_test_heats_the_oil():
    """A self-heating damper in the drop test: the damper's work = heat + elastic energy to
    1e-6, the temperature peak of the monitor is the run's largest temperature (at least every
    saved one, within the rise's 1e-6 of their maximum), C_th → ∞ gives the isothermal run."""
    from jaxdamper.hosts import drop_test

    p = jd.Params(**HEAT)
    out, met, stats = drop_test(p, t_end=0.3, n_save=301, rtol=1e-9, atol=1e-11)
    assert stats["result"] == 0
    work = out["work_damper"]
    # the oil's elastic energy: z from the force, F = A·z (+ m·ÿ, 0 at the reference m = 0)
    z = out["damper_force"] / float(p.A)
    balance = HEAT["C_th"] * (out["temperature"] - HEAT["T0"]) + out["heat_lost"] + _elastic(p, z)
    assert work[-1] > 500.0
    np.testing.assert_allclose(balance, work, rtol=0, atol=1e-6 * work[-1])
    rise = out["temperature"].max() - HEAT["T0"]
    assert rise > 10.0
    # between two saved times T rises by at most the largest saved step (heating is monotone
    # over 1 ms here)
    assert met["temperature_max"] >= out["temperature"].max() - 1e-9
    assert met["temperature_max"] <= (out["temperature"].max()
                                      + np.max(np.abs(np.diff(out["temperature"]))))
    assert met["temperature_end"] == pytest.approx(out["temperature"][-1], abs=1e-12)
    T_ref = float(jd.Params().T_ref)
    _, iso, _ = drop_test(jd.Params(), t_end=0.3, n_save=31, rtol=1e-9, atol=1e-11)
    _, big, _ = drop_test(jd.Params(C_th=1e12, T0=T_ref, T_amb=T_ref), t_end=0.3, n_save=31,
                          rtol=1e-9, atol=1e-11)
    for k in ("acceleration_max_g", "stroke_max", "strut_force_max", "energy_absorbed"):
        assert big[k] == pytest.approx(iso[k], rel=1e-6), k


def test_storey_heats_the_oil():
    """The storey under a harmonic force with a self-heating damper (M6): work = heat + elastic
    energy to 1e-6; the temperature rises; the metric is the monitor's peak."""
    from jaxdamper.hosts import SineForce, storey_run

    p = jd.Params(**HEAT)
    out, met, stats = storey_run(p, force=SineForce(F0=2.0e4, omega=2.0 * np.pi),
                                 model="compressible", t_end=2.0, n_save=201, rtol=1e-9,
                                 atol=1e-11)
    assert stats["result"] == 0
    z = out["damper_force"] / float(p.A)
    work = out["work_damper"]
    balance = HEAT["C_th"] * (out["temperature"] - HEAT["T0"]) + out["heat_lost"] + _elastic(p, z)
    assert work[-1] > 50.0
    np.testing.assert_allclose(balance, work, rtol=0, atol=1e-6 * work[-1])
    assert met["temperature_max"] >= out["temperature"].max() - 1e-9
    assert met["temperature_rise"] == pytest.approx(out["temperature"][-1] - HEAT["T0"])


# ---- derivatives, fade map, design ----------------------------------------------------------
@pytest.mark.slow
def test_temperature_sensitivity_against_central_differences():
    """∂T_max/∂(hA_th, C_th, d) and ∂T_rise/∂(…) by forward-mode AD through the solve against
    central differences of the metric (a relative step 1e-3 in ln p, tight tolerances)."""
    from jaxdamper.batch import SolveOptions

    opts = SolveOptions(periods=3.0, rtol=1e-10, atol=1e-12, max_steps=200_000)
    for metric in ("temperature_max", "temperature_rise"):
        s = jd.sensitivity(metric, ["hA_th", "C_th", "d"], jd.Params(**OSC),
                           jd.sine(AMP, OMEGA), model="compressible", options=opts,
                           fd_check=True, fd_tol=1e-3)
        assert s.flags == [], (metric, s.flags, s.fd_error)
        # cooling lowers the peak temperature, a larger heat capacity too
        # (T_end, in the trough of the period's oscillation, rises with C_th, which damps it)
        if metric == "temperature_max":
            assert s.gradient["hA_th"] < 0 and s.gradient["C_th"] < 0
        assert max(s.fd_error.values()) < 1e-3, s.fd_error


@pytest.mark.slow
def test_fade_map_sweep(tmp_path):
    """A sweep over hA_th × d with the temperature metrics (a fade map) runs and its points are
    the single solves'; a temperature metric without C_th is refused before any work."""
    from jaxdamper.sweep.config import SweepConfig
    from jaxdamper.sweep.pool import run_sweep

    cfg = dict(model="compressible", periods=3, input="sine:0.01:30",
               metrics=["energy", "temperature_max", "temperature_rise"], chunk_size=4,
               base=dict(C_th=20.0, T_amb=OSC["T_amb"], T0=OSC["T0"]),
               grid=dict(hA_th=dict(linspace=[5.0, 20.0, 2]),
                         d=dict(linspace=[4e-4, 5e-4, 2])), rtol=1e-8, atol=1e-10)
    with pytest.raises(ValueError, match="needs self-heating"):
        SweepConfig.from_dict({**cfg, "base": {}, "grid": dict(d=cfg["grid"]["d"])})
    conf = SweepConfig.from_dict(cfg)
    import xarray as xr

    out = str(tmp_path / "fade.zarr")
    assert run_sweep(conf, out, progress=False, jobs=1)["complete"]
    ds = xr.open_zarr(out).load()
    assert ds["temperature_max"].attrs.get("units") == "K"
    T = np.asarray(ds["temperature_max"])
    assert T.shape == (2, 2) and np.all(np.isfinite(T))
    # more cooling, a cooler oil; the orifice moves the temperature as it moves the energy
    E = np.asarray(ds["energy"])
    assert np.all(np.diff(T, axis=0) < 0)
    assert np.all(np.sign(np.diff(T, axis=1)) == np.sign(np.diff(E, axis=1)))
    one = period_metrics(jd.CompressibleModel(),
                         jd.Params(**{**OSC, "C_th": 20.0, "hA_th": 20.0, "d": 5e-4}),
                         jd.sine(AMP, OMEGA), periods=3.0, rtol=1e-8, atol=1e-10)
    # (a vmapped batch is not bitwise the single solve)
    assert T[1, 1] == pytest.approx(float(one["temperature_max"]), rel=1e-7)
    assert np.ptp(T) > 1.0


DESIGN_HEAT = dict(C_th=40.0, hA_th=5.0, T_amb=293.15, T0=293.15)


def test_temperature_limit_is_validated(tmp_path):
    from jaxdamper.design.config import load_config
    from jaxdamper.design.energy import DesignProblem, optimize_design

    prob = DesignProblem(("d",), (3e-4,), (1e-3,), temperature_limit=350.0)
    assert prob.constraint_names == ("temperature_max",)
    with pytest.raises(ValueError, match="needs self-heating"):
        optimize_design(prob, jd.Params(), model="compressible")
    with pytest.raises(ValueError, match="must be above the oil's start temperature"):
        optimize_design(prob, jd.Params(C_th=40.0, T0=360.0), model="compressible")
    with pytest.raises(ValueError, match="temperature_limit"):
        DesignProblem(("d",), (3e-4,), (1e-3,), temperature_limit=float("nan"))
    cfg = tmp_path / "d.toml"
    cfg.write_text('[design]\nmodel = "compressible"\n[design.variables]\n'
                   'd = { low = 3e-4, high = 1e-3 }\n[design.constraints]\nT_limit = 350.0\n'
                   '[params]\nC_th = 40.0\n')
    assert load_config(str(cfg))["problem"].temperature_limit == 350.0
    cfg.write_text(cfg.read_text().replace("T_limit", "T_lim"))
    with pytest.raises(ValueError, match="T_limit"):
        load_config(str(cfg))


@pytest.mark.slow
def test_design_under_a_temperature_limit():
    """Max energy over the orifice d s.t. T_max ≤ T_limit (M6, eq 41, two periods): energy and
    peak temperature both grow with d here, so the limit binds; the optimum satisfies it, it
    is active (multiplier > 0, T_max at the limit), and no point of a grid search over d that
    keeps the limit dissipates more (to the optimizer's tolerance), while the next grid
    point above the optimum breaks the limit."""
    from jaxdamper.batch import SolveOptions, batch_metrics
    from jaxdamper.design.auglag import OptimizerSettings
    from jaxdamper.design.energy import DesignProblem, check_design, optimize_design

    base = jd.Params(**DESIGN_HEAT)
    T_lim = 350.0
    prob = DesignProblem(("d",), (3e-4,), (1e-3,), force_max_limit=1e6, temperature_limit=T_lim)
    opts = SolveOptions(periods=2.0, rtol=1e-8, atol=1e-10)
    r = optimize_design(prob, base, jd.eq41(), model="compressible", options=opts,
                        settings=OptimizerSettings(max_steps=150), starts=2)
    b = r["best"]
    allowed = T_lim - DESIGN_HEAT["T0"]
    assert r["feasible"][b]
    assert r["temperature_max"] <= T_lim + 1e-3 * allowed
    assert r["temperature_max"] >= T_lim - 5e-3 * allowed                  # active
    assert r["history"][-1]["lam"][b][prob.constraint_names.index("temperature_max")] > 0.0
    ds = np.geomspace(3e-4, 1e-3, 21)
    grid = batch_metrics(["d"], ds[:, None], base, jd.eq41(), model="compressible",
                         options=opts, chunk=21)
    ok = (grid["status"] == 0) & (grid["temperature_max"] <= T_lim)
    best = np.max(grid["energy"][ok])
    assert r["energy"] >= best * (1 - 1e-3)
    d_opt = r["params"]["d"]
    above = ds[ds > d_opt * (1 + 1e-3)][0]
    assert grid["temperature_max"][list(ds).index(above)] > T_lim
    check = check_design(prob, r, jd.eq41(), model="compressible", options=opts)
    assert check["passed"], dict(check)
    assert check["resim_temperature_max"] <= T_lim + 2e-3 * allowed


@pytest.mark.slow
def test_quarter_car_temperature_derivatives():
    """∂(T_max, T_end)/∂(hA_th, d) in the quarter-car over a bump, forward-mode AD through the
    solve, against central differences (relative step 1e-3). T_end agrees to 1e-3; T_max (the
    follower's state, a maximum) to 2e-2 for d — its central difference moves by 1.6 % between
    steps 1e-3 and 2e-4 (the maximum's step sequence), the AD value lies between them."""
    import diffrax
    import jax

    from jaxdamper.vehicle.metrics import vehicle_metrics
    from jaxdamper.vehicle.quarter_car import VehicleParams, quarter_car
    from jaxdamper.vehicle.roads import parse_road

    road = parse_road("bump:0.05:0.5:5", t_end=1.0)[0]
    model = quarter_car("full")

    @jax.jit
    def f(hA, d):
        p = jd.Params(**{**HEAT, "hA_th": hA, "d": d})
        r = vehicle_metrics(model, VehicleParams(), p, road, t_end=1.0, t_start=0.0,
                            rtol=1e-9, atol=1e-11, adjoint=diffrax.ForwardMode())
        return jnp.stack([r["temperature_max"], r["temperature_end"]])

    x = (jnp.asarray(HEAT["hA_th"]), jnp.asarray(5e-4))
    y = np.asarray(f(*x))
    assert y[0] > HEAT["T0"] + 50.0          # a 5 cm bump heats 40 J/K by ~80 K
    h = 1e-3
    for i, tol in ((0, (1e-3, 1e-3)), (1, (2e-2, 1e-3))):
        e = [jnp.asarray(0.0), jnp.asarray(0.0)]
        e[i] = jnp.asarray(1.0)
        ad = np.asarray(jax.jvp(f, x, tuple(e))[1])
        step = float(x[i]) * h
        xp = [x[0], x[1]]
        xm = [x[0], x[1]]
        xp[i], xm[i] = x[i] + step, x[i] - step
        cd = (np.asarray(f(*xp)) - np.asarray(f(*xm))) / (2 * step)
        for k in range(2):
            assert ad[k] == pytest.approx(cd[k], rel=tol[k]), (i, k, ad, cd)


@pytest.mark.slow
def test_quarter_car_fade_map_sweep(tmp_path):
    """A quarter-car sweep over hA_th with temperature_max: the points are the single runs'
    (vehicle_metrics), more cooling a cooler oil; refused without C_th."""
    import xarray as xr

    from jaxdamper.sweep.config import SweepConfig
    from jaxdamper.sweep.pool import run_sweep
    from jaxdamper.vehicle.metrics import vehicle_metrics
    from jaxdamper.vehicle.quarter_car import VehicleParams, quarter_car
    from jaxdamper.vehicle.roads import parse_road

    cfg = dict(model="quarter-car", input="bump:0.05:0.5:5", t_end=1.0, t_start=0.0,
               metrics=["temperature_max", "damper_power"], chunk_size=2,
               base=dict(C_th=40.0, T0=311.15), grid=dict(hA_th=dict(linspace=[5.0, 200.0, 2])))
    with pytest.raises(ValueError, match="needs self-heating"):
        SweepConfig.from_dict({**cfg, "base": {}, "grid": dict(d=dict(linspace=[4e-4, 5e-4, 2]))})
    out = str(tmp_path / "qc.zarr")
    assert run_sweep(SweepConfig.from_dict(cfg), out, progress=False, jobs=1)["complete"]
    ds = xr.open_zarr(out).load()
    T = np.asarray(ds["temperature_max"])
    assert ds["temperature_max"].attrs.get("units") == "K"
    assert T[1] < T[0] - 1.0
    one = vehicle_metrics(quarter_car("full"), VehicleParams(),
                          jd.Params(C_th=40.0, T0=311.15, hA_th=200.0),
                          parse_road("bump:0.05:0.5:5", t_end=1.0)[0], t_end=1.0, t_start=0.0)
    assert T[1] == pytest.approx(float(one["temperature_max"]), rel=1e-6)
