"""Models against closed forms, limits, invariants and each other's independent forms.

Every expected value here is derived in the test from docs/models.md (closed forms, the reference
set's published scales), or is a physical invariant / limit; none is jaxdamper's own output
recorded earlier.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdamper as jd
from jaxdamper.inputs import Harmonic
from jaxdamper.metrics import period_metrics

P = jd.Params()


def m1_coefficients_from_dimensions(p):
    """d1 = 8πηl(A/A_o)², d2 = ½cρ(A/A_o)²A (eq 7, 16, 17), computed here from the dimensions."""
    ao = np.pi * p.d**2 / 4.0
    return 8 * np.pi * p.eta * p.l * (p.A / ao) ** 2, 0.5 * p.c_h * p.rho * (p.A / ao) ** 2 * p.A


# ---- groups -----------------------------------------------------------------------------
def test_reference_set_scales_and_groups_match_models_md():
    g = jd.groups_dict(P)
    published = dict(xi=1.393e6, f=5573.0, T=0.03285, nu=1.291e-4, h=11.88, c1=164.2,
                     c2=2.158e4, c3=1.817, c4=9.045e5, c5=4.751e8)
    for name, value in published.items():
        assert g[name] == pytest.approx(value, rel=1e-3), name
    d1, d2 = m1_coefficients_from_dimensions(P)
    assert d1 == pytest.approx(2.84e6, rel=2e-3) and d2 == pytest.approx(3.6e8, rel=5e-3)
    assert float(P.d1) == pytest.approx(d1, rel=1e-12)
    assert float(P.d2) == pytest.approx(d2, rel=1e-12)
    assert float(P.critical_force) == pytest.approx(1.01e4, rel=3e-3)  # F_crit = A·kX_c/A_v


def test_dimensional_and_dimensionless_full_model_agree():
    tr = jd.simulate(P, jd.eq41(), rtol=1e-11, atol=1e-13, n_save=2001)
    g = jd.dimensionless(P)
    td = jd.simulate_dimensionless(g, jd.eq41(), rtol=1e-11, atol=1e-13, n_save=2001)
    assert tr.status == 0 and td.status == 0
    np.testing.assert_allclose(td["tau"] * float(g.T), tr["t"], rtol=1e-12, atol=0)
    f = tr["force"]
    assert np.max(np.abs(td["G"] - f / float(g.f))) <= 1e-6 * np.max(np.abs(f / float(g.f)))
    assert np.max(np.abs(td["H"] * float(g.h) - tr["x"])) <= 1e-6 * np.max(tr["x"])


# ---- M1, M2, M3 closed forms for a sine ---------------------------------------------------
AMP, OM = 0.005, 30.0


def sine_kinematics(ts):
    return AMP * np.sin(OM * ts), AMP * OM * np.cos(OM * ts), -AMP * OM**2 * np.sin(OM * ts)


def test_m1_algebraic_closed_form_with_inertia_and_friction():
    p = P.replace(m=2.0, f_c=150.0)
    tr = jd.simulate(p, jd.sine(AMP, OM), model="algebraic", n_save=801)
    _, v, a = sine_kinematics(tr["t"])
    d1, d2 = m1_coefficients_from_dimensions(p)
    expected = 2.0 * a + d1 * v + d2 * v * np.abs(v) + 150.0 * np.sign(v)
    np.testing.assert_allclose(tr["force"], expected, rtol=1e-10, atol=1e-9 * np.max(expected))


def critical_velocity_quadratic(d1, d2, d3, f_crit):
    return (-d1 + np.sqrt(d1 * d1 + 4.0 * d2 * (f_crit - d3))) / (2.0 * d2)


@pytest.mark.parametrize("d1,d2,d3,f_crit", [(1.0, 1.0, 0.0, 0.5), (2.0, 1.0, 0.1, 0.2),
                                             (2.84e6, 3.6e8, 0.0, 1.01e4)])
def test_m2_newton_critical_velocity_equals_quadratic_formula(d1, d2, d3, f_crit):
    vc = float(jd.critical_velocity(f_crit, d1=d1, d2=d2, d3=d3))
    assert vc == pytest.approx(critical_velocity_quadratic(d1, d2, d3, f_crit), rel=1e-13)


def test_m2_constant_pressure_closed_form_and_continuity():
    p = P.replace(m=1.0)
    tr = jd.simulate(p, jd.sine(AMP, OM), model="constant-pressure", n_save=1601)
    _, v, a = sine_kinematics(tr["t"])
    d1, d2 = m1_coefficients_from_dimensions(p)
    fc = p.A * p.k * p.x_pre / p.A_v
    d1b = 8 * np.pi * p.eta * p.l_b * (p.A / (np.pi * p.d_b**2 / 4)) ** 2
    vc = critical_velocity_quadratic(d1, d2, 0.0, fc)
    above = np.abs(v) > vc
    assert above.any() and (~above).any()
    expected = np.where(above, np.sign(v) * fc + a + d1b * (v - np.sign(v) * vc),
                        a + d1 * v + d2 * v * np.abs(v))
    np.testing.assert_allclose(tr["force"], expected, rtol=1e-9, atol=1e-9 * fc)
    # continuity at the crossing (eq 9's constant is chosen for it)
    below = float(jd.algebraic_force(vc * (1 - 1e-9), d1=d1, d2=d2))
    over = float(jd.constant_pressure_force(vc * (1 + 1e-9), d1=d1, d2=d2, d1_bypass=d1b,
                                            f_crit=fc))
    assert over == pytest.approx(below, rel=1e-7)


def test_m3_equivalent_velocity_closed_form():
    p = P.replace(d_b=1.0e-3)
    tr = jd.simulate(p, jd.sine(AMP, OM), model="equivalent-velocity", n_save=1601)
    _, v, _ = sine_kinematics(tr["t"])
    d1, d2 = m1_coefficients_from_dimensions(p)
    ab = np.pi * p.d_b**2 / 4
    d1b = 8 * np.pi * p.eta * p.l_b * (p.A / ab) ** 2
    d2b = 0.5 * p.c_h * p.rho * (p.A / ab) ** 2 * p.A
    fc = p.A * p.k * p.x_pre / p.A_v
    vc = critical_velocity_quadratic(d1, d2, 0.0, fc)
    d3b = fc - d1b * vc - d2b * vc * vc  # v_e = v_crit at |ẏ| = v_crit
    rhs = d1b * np.abs(v) + d2b * v * v + d3b
    ve = np.where(np.abs(v) > vc,
                  np.sign(v) * (-d1 + np.sqrt(d1 * d1 + 4 * d2 * np.maximum(rhs, 0))) / (2 * d2), v)
    assert (np.abs(v) > vc).any()
    np.testing.assert_allclose(tr["v_e"], ve, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tr["force"], d1 * ve + d2 * ve * np.abs(ve), rtol=1e-9,
                               atol=1e-9 * fc)
    np.testing.assert_allclose(tr["q_bypass"], p.A * (v - ve), rtol=1e-9, atol=1e-15)


# ---- M4 backlash: hand-derived play operator for a sine -------------------------------------
def play_for_sine(ts, Y, om, delta):
    """Piston position and engagement for y = Y sin ωt, piston centred at t = 0 (x₀ = 0)."""
    s = np.arcsin(1.0 - 2.0 * delta / Y)
    t1 = np.arcsin(delta / Y) / om
    y = Y * np.sin(om * ts)
    x = np.empty_like(ts)
    eng = np.empty(ts.shape, dtype=bool)
    for i, t in enumerate(ts):
        if t < t1:
            x[i], eng[i] = 0.0, False
        elif om * t <= np.pi / 2:
            x[i], eng[i] = y[i] - delta, True
        else:
            phi = np.mod(om * t, 2 * np.pi)
            if np.pi / 2 <= phi < np.pi - s:
                x[i], eng[i] = Y - delta, False
            elif np.pi - s <= phi <= 1.5 * np.pi:
                x[i], eng[i] = y[i] + delta, True
            elif 1.5 * np.pi < phi < 2 * np.pi - s:
                x[i], eng[i] = -Y + delta, False
            else:
                x[i], eng[i] = y[i] - delta, True
    return x, eng


def test_m4_backlash_play_operator_for_a_sine():
    delta = 0.001
    p = P.replace(backlash=delta, m=0.5)
    tr = jd.simulate(p, jd.sine(AMP, OM), model="backlash", periods=2.0, n_save=4001)
    x, eng = play_for_sine(tr["t"], AMP, OM, delta)
    np.testing.assert_allclose(tr["x"], x, rtol=0, atol=1e-12)
    _, v, a = sine_kinematics(tr["t"])
    d1, d2 = m1_coefficients_from_dimensions(p)
    expected = 0.5 * a + np.where(eng, d1 * v + d2 * v * np.abs(v), 0.0)
    assert eng.any() and (~eng).any()
    np.testing.assert_allclose(tr["force"], expected, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(tr["xdot"], np.where(eng, v, 0.0), rtol=1e-12, atol=1e-12)


# ---- limits -------------------------------------------------------------------------------
def test_valve_that_never_opens_reproduces_m6():
    p = P.replace(x_pre=1.0e3)  # preload far beyond any pressure force
    full = jd.simulate(p, jd.eq41(), model="full", rtol=1e-10, atol=1e-12)
    m6 = jd.simulate(p, jd.eq41(), model="compressible", rtol=1e-10, atol=1e-12)
    assert np.all(full["x"] == 0.0) and np.all(full["q_valve"] == 0.0)
    peak = np.max(np.abs(m6["force"]))
    assert np.max(np.abs(full["force"] - m6["force"])) <= 1e-7 * peak
    assert full["work"][-1] == pytest.approx(m6["work"][-1], rel=1e-7)


def test_beta_to_zero_approaches_incompressible_m1_at_first_order():
    """Valve shut, β → 0: F → d1ẏ + d2ẏ|ẏ| (M1), the gap shrinking in proportion to β."""
    # the sine as a Harmonic of eq 41's length (zero higher harmonics: the same input) and the
    # default max_steps: the kernel of test_valve_that_never_opens_reproduces_m6's full run
    # (a 1-harmonic input and max_steps are compile-time shapes/constants: a kernel each)
    sine, n = jd.sine(1e-4, 30.0), len(jd.eq41().a)
    pad = jnp.zeros(n - sine.a.shape[0])
    drive = Harmonic(a=jnp.concatenate([sine.a, pad]), b=jnp.concatenate([sine.b, pad]),
                     omega=sine.omega)
    d1, d2 = m1_coefficients_from_dimensions(P)
    errs = []
    for beta in (1e-11, 1e-12):
        tr = jd.simulate(P.replace(beta=beta, x_pre=1.0e3), drive, model="full", rtol=1e-9,
                         atol=1e-11)
        assert tr.status == 0
        v = tr["ydot"]
        f1 = d1 * v + d2 * v * np.abs(v)
        late = tr["t"] > drive.period  # after the start-up transient
        errs.append(np.max(np.abs(tr["force"] - f1)[late]) / np.max(np.abs(f1)))
    assert errs[1] <= 2e-3
    assert 8.0 <= errs[0] / errs[1] <= 12.0  # first order in β


# ---- energy balance -----------------------------------------------------------------------
def test_m7_energy_balance_over_a_cycle():
    """∫F·ẏ dt = ∫z·Q_o dt + ∫z·Q_v dt + Δ[βV z²/(2(1+ζ))] over the second period (m = 0)."""
    tr = jd.simulate(P, jd.eq41(), rtol=1e-10, atol=1e-12, n_save=20001)
    t, z = tr["t"], tr["z"]
    second = t >= t[-1] / 2 - 1e-15
    ts, zs = t[second], z[second]
    w_in = tr["work"][second][-1] - tr["work"][second][0]
    lost_o = np.trapezoid(zs * tr["q_orifice"][second], ts)
    lost_v = np.trapezoid(zs * tr["q_valve"][second], ts)
    stored = P.beta * P.V / (2 * (1 + P.zeta)) * (zs[-1] ** 2 - zs[0] ** 2)
    assert lost_v > 0.05 * w_in  # the valve does carry part of the loss
    # measured residual ~1e-8, set by the trapezoid rule on the 20001 samples
    assert w_in == pytest.approx(lost_o + lost_v + stored, rel=1e-7)


# ---- jit / vmap ---------------------------------------------------------------------------
@pytest.mark.slow  # 40 CPU-s of two kernels; covered by default tests (benchmarks/results/tests.md
# round 5): test_sweep.py::test_sweep_equals_single_runs (the sweep's vmapped period_metrics
# against single runs) and test_gradients.py::test_vmap_of_gradient_equals_per_point
def test_vmapped_period_metrics_equal_per_point():
    betas = jnp.array([1.9e-9, 4e-9, 10e-9])
    model, drive = jd.FullModel(), jd.eq41()

    def one(beta):
        return period_metrics(model, P.replace(beta=beta), drive, rtol=1e-8, atol=1e-10)

    batch = jax.jit(jax.vmap(one))(betas)
    single_fn = jax.jit(one)  # one compile (eagerly each small op around the solve compiles)
    for i, b in enumerate(betas):
        single = single_fn(b)
        for key in ("energy", "force_max", "force_min", "valve_travel_max", "valve_openings"):
            # batched kernels reassociate floating-point sums, which can move a step
            # acceptance at the margin: agreement is to well below rtol, not bitwise
            assert float(batch[key][i]) == pytest.approx(float(single[key]), rel=1e-7), key
        assert int(batch["status"][i]) == 0
    assert float(batch["energy"][0]) != pytest.approx(float(batch["energy"][2]), rel=1e-3)


# ---- separate valves ----------------------------------------------------------------------
@pytest.mark.parametrize("change", [{}, pytest.param(dict(delta=20.0), marks=pytest.mark.slow)])
def test_separate_equal_valves_reproduce_symmetric_model(change):
    p = P.replace(**change)
    sym = jd.simulate(p, jd.eq41(), rtol=1e-10, atol=1e-12)
    p2 = p.replace(reb_k=p.k)  # a rebound valve with the same values
    assert p2.rebound is not None
    sep = jd.simulate(p2, jd.eq41(), rtol=1e-10, atol=1e-12)
    peak = np.max(np.abs(sym["force"]))
    assert np.max(np.abs(sep["force"] - sym["force"])) <= 1e-6 * peak
    assert np.max(np.abs(sep["x"] + sep["x_rebound"] - sym["x"])) <= 1e-6 * np.max(sym["x"])
    assert np.max(sep["x_rebound"]) > 0 and np.max(sep["x"]) > 0  # both strokes blow off


def test_stiffer_rebound_valve_changes_only_rebound_side():
    p2 = P.replace(reb_x_pre=2.0e-3)
    sep = jd.simulate(p2, jd.eq41(), rtol=1e-9, atol=1e-11)
    sym = jd.simulate(P, jd.eq41(), rtol=1e-9, atol=1e-11)
    assert np.min(sep["force"]) < np.min(sym["force"]) - 100.0  # rebound blows off later
    assert np.max(sep["force"]) == pytest.approx(np.max(sym["force"]), rel=1e-3)


# ---- inputs -------------------------------------------------------------------------------
def test_sampled_input_reproduces_a_cubic_and_its_derivatives():
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 1.0, 40))  # irregular spacing
    c = (0.3, -1.0, 0.5, 0.02)

    def cubic(tt):
        return ((c[0] * tt + c[1]) * tt + c[2]) * tt + c[3]

    drv = jd.Sampled.from_samples(t, cubic(t))
    tq = jnp.linspace(t[0], t[-1], 77)
    y, yd, ydd = jax.vmap(drv)(tq)
    tq = np.asarray(tq)
    np.testing.assert_allclose(y, cubic(tq), atol=1e-12)
    np.testing.assert_allclose(yd, (3 * c[0] * tq + 2 * c[1]) * tq + c[2], atol=1e-10)
    np.testing.assert_allclose(ydd, 6 * c[0] * tq + 2 * c[1], atol=1e-8)


def test_eq41_is_the_papers_series_in_metres():
    t = np.linspace(0, 0.3, 7)
    y = jax.vmap(jd.eq41())(jnp.asarray(t))[0]
    mm = (2.5 * np.cos(30 * t) + 4 * np.sin(30 * t) + 0.25 * np.cos(60 * t) + 5 * np.sin(60 * t)
          + 0.9 * np.cos(90 * t) - 0.3 * np.sin(90 * t) + 0.4 * np.cos(120 * t)
          + 0.2 * np.sin(120 * t) + 0.05 * np.cos(150 * t) - 0.3 * np.sin(150 * t))
    np.testing.assert_allclose(np.asarray(y), mm * 1e-3, rtol=1e-13, atol=1e-16)
