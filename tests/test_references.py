"""The ODE models (M5, M6, M7) against SciPy `solve_ivp` references written here from the
equations of docs/models.md §2 (not from jaxdamper's right-hand sides).

The M7 reference is a hybrid integration with event location: closed mode integrates z only
(X = Ẋ = 0) until A_v|z| = k·X_c; open mode integrates (z, X, Ẋ) until X = 0, where Ẋ is reset
to 0 (inelastic seat) and the closed mode restarts (or the open mode again at once, when the
valve lands under a pressure above the preload). The M5 reference solves the flow split by
bracketing root-finding (brentq) on the equal-pressure condition instead of eq 19's quadratic.

The references of the default-selection cases are computed once by tests/make_references.py and
stored in tests/data/ (issue 21; the slow selection recomputes them all and compares,
`test_stored_references_are_current`); the slow cases compute theirs here.

Points (docs/models.md §4 and the issue): the reference set, β = 0.1e-9 and 10e-9, d ×0.2 and ×5,
δ −60 %. Regular points: force traces agree to <= 0.5 % of the peak force. Irregular chatter
(β = 0.1e-9): peak force and energy of the last period to <= 1 %.
"""

from __future__ import annotations

import make_references as mr
import numpy as np
import pytest
from scipy_reference import (  # noqa: F401  (the references live in one helper module)
    EQ41_COS,
    EQ41_SIN,
    OMEGA,
    PERIOD,
    POINTS,
    REF,
    eq41_np,
    hayashi_R,
    last_period_energy,
    m5_reference,
    m6_reference,
    m7_reference,
    orifice,
    sample_segments,
    sine_np,
)

import jaxdamper as jd


# ---- M7 -------------------------------------------------------------------------------------
def m7_trace(name):
    """(z, X) on 4001 samples of two periods, the last period's energy and the openings: the
    stored reference for the default cases, computed here for the others."""
    if name in mr.M7_TRACES:
        return mr.stored_trace("m7", name)
    return mr.m7_trace(name)


def _m7_compare(name, rtol_jax=1e-9, solver=None):
    change = POINTS[name]
    p = dict(REF, **change)
    ts = np.linspace(0.0, 2.0 * PERIOD, mr.M7_SAMPLES)
    ref = m7_trace(name)
    tr = jd.simulate(jd.Params(**change), jd.eq41(), model="full", n_save=len(ts),
                     rtol=rtol_jax, atol=rtol_jax * 1e-2, max_steps=1_000_000, solver=solver)
    assert tr.status == 0
    f_ref = p["A"] * ref["z"]
    peak = np.max(np.abs(f_ref))
    trace = np.max(np.abs(tr["force"] - f_ref)) / peak
    peak_err = abs(np.max(tr["force"]) - np.max(f_ref)) / np.max(f_ref)
    e_ref = ref["energy"]
    e_err = abs(last_period_energy(ts, tr["work"]) - e_ref) / abs(e_ref)
    return dict(trace=trace, peak=peak_err, energy=e_err, openings=ref["openings"], ref=ref,
                tr=tr)


@pytest.mark.parametrize("name", [
    "reference",
    "delta -60%",
    pytest.param("beta=10e-9", marks=pytest.mark.slow),
    pytest.param("d x0.2", marks=pytest.mark.slow),
    pytest.param("d x5", marks=pytest.mark.slow),
])
def test_m7_force_trace_against_event_located_reference(name):
    r = _m7_compare(name)
    assert r["openings"] >= 1  # the valve does blow off at every point
    assert r["trace"] <= 5e-3, r["trace"]
    # valve travel follows the reference too (seat landings located correctly)
    x_ref = r["ref"]["x"]
    assert np.max(np.abs(r["tr"]["x"] - x_ref)) <= 5e-3 * np.max(x_ref)


@pytest.mark.slow
def test_m7_chatter_peak_and_energy_against_event_located_reference():
    r = _m7_compare("beta=0.1e-9")
    assert r["openings"] > 100  # irregular chatter: hundreds of openings in two periods
    assert r["peak"] <= 1e-2 and r["energy"] <= 1e-2, (r["peak"], r["energy"])


def test_m7_default_tolerance_against_reference():
    """At the default rtol 1e-6 the reference-set trace is within 0.5 % too."""
    r = _m7_compare("reference", rtol_jax=1e-6)
    assert r["trace"] <= 5e-3 and r["energy"] <= 1e-3


def test_m7_implicit_solver_through_the_seat_against_reference():
    """Kvaerno5 (the stiff path) inside `SeatedSolver` lands the valve correctly too."""
    import diffrax

    r = _m7_compare("reference", rtol_jax=1e-6, solver=diffrax.Kvaerno5())
    assert r["trace"] <= 5e-3 and r["energy"] <= 1e-3, (r["trace"], r["energy"])


# ---- M6 -------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["reference", "sine-asymmetric"] + [
    pytest.param(n, marks=pytest.mark.slow)
    for n in ("beta=10e-9", "beta=0.1e-9", "d x0.2", "d x5")])
def test_m6_against_solve_ivp(case):
    if case in mr.M6_CASES:  # stored (tests/make_references.py)
        change, inp = mr.M6_CASES[case]
        drive = jd.eq41() if inp == "eq41" else jd.sine(*inp)
        z = mr.stored_trace("m6", case)["z"]
    else:
        change, drive = POINTS[case], jd.eq41()
        z = m6_reference(dict(REF, **change), eq41_np,
                         np.linspace(0.0, 2 * PERIOD, mr.M6_SAMPLES))
    p = dict(REF, **change)
    ts = np.linspace(0.0, 2 * PERIOD, mr.M6_SAMPLES)
    assert len(z) == len(ts)
    tr = jd.simulate(jd.Params(**change), drive, model="compressible", n_save=len(ts),
                     rtol=1e-10, atol=1e-12)
    f_ref = p["A"] * z
    assert tr.status == 0
    assert np.max(np.abs(tr["force"] - f_ref)) <= 5e-3 * np.max(np.abs(f_ref))
    # and much better than that at this tolerance
    assert np.max(np.abs(tr["force"] - f_ref)) <= 1e-6 * np.max(np.abs(f_ref))


# ---- M5 -------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["reference"] + [
    pytest.param(n, marks=pytest.mark.slow) for n in ("d x0.2", "d x5", "delta -60%")])
def test_m5_against_solve_ivp(name):
    change = POINTS[name]  # M5 is incompressible: the β points do not apply
    ts = np.linspace(0.0, 2 * PERIOD, mr.M5_SAMPLES)
    ref = mr.stored_trace("m5", name) if name in mr.M5_TRACES else mr.m5_trace(name)
    f_ref, x_ref = ref["force"], ref["x"]
    tr = jd.simulate(jd.Params(**change), jd.eq41(), model="valve-flow", n_save=len(ts),
                     rtol=1e-9, atol=1e-11)
    assert tr.status == 0
    assert np.max(x_ref) > 0  # the valve opens
    peak = np.max(np.abs(f_ref))
    assert np.max(np.abs(tr["force"] - f_ref)) <= 5e-3 * peak
    assert np.max(np.abs(tr["x"] - x_ref)) <= 5e-3 * np.max(x_ref)


# ---- the stored references (tests/data/) ----------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("kind,name", [(k, n) for k, (names, _) in mr.TRACES.items()
                                       for n in names])
def test_stored_references_are_current(kind, name):
    """Each stored trace equals a fresh computation by its generator (tests/make_references.py)
    to 1e-9 of its peak (the quantisation is 5e-11); the stored period metrics are checked in
    tests/test_metrics_exact.py."""
    fresh = mr.TRACES[kind][1](name)
    assert mr.compare_trace(kind, name, fresh, mr.stored_trace(kind, name)) == []


def test_stored_references_decode_within_their_quantum():
    """The encoding round-trips a column to within half a quantum of its peak (what makes the
    stored traces as good as the computed ones for every tolerance above ~1e-9)."""
    col = np.sin(np.linspace(0.0, 20.0, 4001)) * 3.7e6 + 1e-3
    back = mr.decode(mr.encode(col))
    assert np.max(np.abs(back - col)) <= 0.5 * mr.QUANTUM * np.max(np.abs(col)) * (1 + 1e-9)
    assert np.array_equal(mr.decode(mr.encode(np.zeros(5))), np.zeros(5))
