"""Sweep metrics taken by the integration itself (`jaxdamper.metrics`, `PeriodMonitor`)
against an event-located SciPy reference of M7 (tests/scipy_reference.py, written from the
equations; rtol 1e-10, 200 001 dense samples of the last period, extremes refined by its dense
output), at the sweep's default tolerances (rtol 1e-5, atol 1e-7).

Targets (issue 9): force extremes within 0.5 % of the reference's, energy within 1e-3
(relative), valve openings equal where the reference has <= 10 and within 10 % above; where the
reference itself moves with a 1e-6 relative change of β (an ill-conditioned metric), 0.5 %
beyond that spread (`reference_spread`).

The points span β ∈ [1e-10, 1e-8], d ∈ [0.1, 2.5] mm, k, δ, X_c, with chatter points, and
include the issue's table (β = 1e-10; β = 3e-10, d = 0.4 mm; β = 2e-10, d = 1.5 mm; β × k with
δ = 60, X_c = 1.1 mm). Six representative points and the issue's table run in the default
suite, the rest under `slow`. The references (and their spreads) are computed once by
tests/make_references.py and stored in tests/data/m7_period_metrics.json (issue 21); the slow
selection recomputes every one and compares (`test_stored_metric_references_are_current`).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import make_references as mr
import numpy as np
import pytest
from scipy_reference import m7_period_metrics

import jaxdamper as jd
from jaxdamper.metrics import period_metrics

RTOL, ATOL = 1e-5, 1e-7  # the sweep's defaults (jaxdamper.sweep.config.DEFAULTS)

# name -> parameter change from the reference set (SI); their references are stored
POINTS = mr.METRIC_POINTS
# Six representative points run in the default suite (one of the issue's chatter points).
DEFAULT = ("reference", "beta=3e-10,d=0.4mm (issue)", "beta=1e-8,d=2.5mm", "d=0.1mm",
           "beta=1e-9,k=8e5,delta=60,x_pre=1.1mm", "delta=20")
NAMES = ("beta", "d", "k", "delta", "x_pre")
# Conditioning: where the metric itself moves when β changes by one part in a million (a bounce
# train that amplifies perturbations: at β = 5e-10, d = 1 mm the reference's force_min moves by
# 0.38 %), a solver error below that is not meaningful; the target is then 0.5 % beyond the
# reference's own spread over β·(1 ± 1e-6), computed only where the plain target fails.
BETA_PERTURBATION = mr.BETA_PERTURBATION


def _stored(name):
    """The stored reference of `name` (tests/data/m7_period_metrics.json), None where the file
    has none (points of the slow selection may be left out: computed below)."""
    return mr.stored_metric_points().get(name)


@functools.lru_cache(maxsize=None)
def reference(name):
    """The event-located reference's period metrics at `name`."""
    st = _stored(name)
    return st["metrics"] if st is not None else m7_period_metrics(POINTS[name])


@functools.lru_cache(maxsize=None)
def reference_spread(name, metric):
    """Largest change of the reference's `metric` over β·(1 ± BETA_PERTURBATION)."""
    st = _stored(name)
    if st is not None:
        return st["spread"][metric]
    change = dict(POINTS[name])
    beta = change.get("beta", jd.Params().beta)
    r0 = reference(name)[metric]
    return max(abs(m7_period_metrics(dict(change, beta=beta * (1 + s * BETA_PERTURBATION)))
                   [metric] - r0) for s in (1.0, -1.0))


def test_the_default_selection_uses_stored_references():
    """Every point the default selection checks has its reference stored (no SciPy run of
    seconds to minutes in the default selection)."""
    assert all(_stored(n) is not None for n in DEFAULT + ISSUE_TABLE)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(mr.stored_metric_points()))
def test_stored_metric_references_are_current(name):
    """The stored reference and spread of `name` equal a fresh computation by their generator
    (tests/make_references.py: three event-located SciPy integrations) to 1e-9 relative (an
    ill-conditioned metric: within its own spread); the counts exactly."""
    fresh = mr.metric_point(name)
    assert mr.compare_metric_point(name, fresh, mr.stored_metric_point(name)) == []


@functools.lru_cache(maxsize=None)
def jax_metrics(names: tuple, rtol=RTOL, atol=ATOL):
    """period_metrics of the points `names`, one vmapped batch (compiled once per batch size)."""
    base = jd.Params()
    cols = {n: jnp.array([POINTS[k].get(n, getattr(base, n)) for k in names]) for n in NAMES}

    def one(vals):
        return period_metrics(jd.FullModel(), base.replace(**vals), jd.eq41(), rtol=rtol,
                              atol=atol, max_steps=400_000)

    out = jax.jit(jax.vmap(one))(cols)
    return {k: np.asarray(v) for k, v in out.items()}


def check(name, names, rtol=RTOL, atol=ATOL, force_tol=5e-3, energy_tol=1e-3, widen=True):
    """`name`'s metrics from the batch `names` against its reference. The default selection's
    points (DEFAULT and ISSUE_TABLE) are one batch, `DEFAULT_BATCH`: one compile, one solve."""
    if name in DEFAULT_BATCH and set(names) <= set(DEFAULT_BATCH):
        names = DEFAULT_BATCH
    got = jax_metrics(names, rtol, atol)
    i = names.index(name)
    g = {k: float(v[i]) for k, v in got.items()}
    ref = reference(name)
    assert g["status"] == 0
    for m, tol in (("force_max", force_tol), ("force_min", force_tol), ("energy", energy_tol)):
        allowed = tol * abs(ref[m])
        if widen and abs(g[m] - ref[m]) > allowed:
            allowed += reference_spread(name, m)
        assert abs(g[m] - ref[m]) <= allowed, (name, m, g[m], ref[m], allowed)
    n_ref = ref["valve_openings"]
    if n_ref <= 10:
        assert g["valve_openings"] == n_ref, (name, g["valve_openings"], n_ref)
    else:
        assert abs(g["valve_openings"] - n_ref) <= 0.1 * n_ref, (name, g["valve_openings"], n_ref)
    return g, ref


@pytest.mark.parametrize("name", DEFAULT)
def test_metrics_against_event_located_reference(name):
    check(name, DEFAULT)


SLOW = tuple(n for n in POINTS if n not in DEFAULT)
ISSUE_TABLE = tuple(n for n in POINTS if n.endswith("(issue)"))
DEFAULT_BATCH = tuple(dict.fromkeys(DEFAULT + ISSUE_TABLE))  # 8 points (one in both)


def test_issue_table_at_the_default_tolerances():
    """The issue's three chatter points (30+ openings and 130+ bounces a period), one batch at
    the sweep's defaults, against the plain targets (no widening by the reference's spread: its
    extremes do not move when β changes by 1e-6 there, docs/metrics.md). Before the seat's
    in-step check a landing under a pressure above the preload could pass through the seat
    within one step, and force_max was 0.64 % and 0.70 % off at the first two."""
    for name in ISSUE_TABLE:
        check(name, ISSUE_TABLE, widen=False)


# β = 1e-9, δ = 10 (light valve damping, ~160 bounces a period): jaxdamper sees one opening
# more than the reference at every rtol from 1e-5 to 1e-8 (8 vs 7): after the landing at phase
# 0.427 its pressure peaks at 1.0065·z_open and lifts the valve by 6 µm, where the reference's
# stays below z_open for 5 ms. Extremes and energy agree to 5e-5; the count is a known
# discrepancy, kept as a strict xfail (it fails the day the counts agree).
KNOWN = {"beta=1e-9,delta=10": "one extra 6 µm opening after a landing (docs/metrics.md)"}


@pytest.mark.slow
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.xfail(
    strict=True, reason=KNOWN[n])) if n in KNOWN else n for n in SLOW])
def test_metrics_against_event_located_reference_slow(name):
    check(name, SLOW)


def test_monitor_equals_dense_sampling_of_the_same_solve():
    """At a chatter point, the metrics taken inside the solve against 200 000 samples a period
    of the very same trajectory (`solve_ode` in the same two parts as `solve_period`, 0 → t_s
    and t_s → t_end, takes the same steps; its saves come from the same interpolant): the
    monitor misses nothing the solver resolved. Inside a step the monitor sees the ends and
    one (`samples=1`) or three interior points and a parabola through them: the peak force
    within 5e-4 (1 sample) and 5e-5 (3 samples) of the dense maximum.

    The period solves run diffrax's loop (`Tsit5Unrolled(lean=False)`), as `solve_ode` does:
    the same arithmetic, so the same steps at this chatter point, whose step sequence follows
    the last bit of the state. The lean loop's monitor is the same code on the same steps
    (tests/test_lean_loop.py: equal step counts and metrics to 1e-9)."""
    from jaxdamper.metrics import solve_period
    from jaxdamper.solve import default_solver, solve_ode
    from jaxdamper.solver import Tsit5Unrolled

    p = jd.Params(beta=3e-10, d=4e-4)
    model, drive = jd.FullModel(), jd.eq41()
    P = drive.period
    args = model.make_args(p, drive)
    # tolerances as arrays (traced, as period_metrics passes them): solve_period's kernel is
    # the one period_metrics(samples=1) below uses, and the two solve_ode calls share one (the
    # same save-grid shape, an explicit start state): three compiles instead of five
    rtol, atol = jnp.asarray(RTOL), jnp.asarray(ATOL)
    diffrax_loop = Tsit5Unrolled(lean=False)
    _, values, _ = solve_period(model, args, P, 2 * P, diffrax_loop, rtol, atol)
    ts = jnp.linspace(P, 2 * P, 200_001)
    _, out, st = solve_ode(model, args, ts, default_solver(), rtol, atol, y0=values["y_start"])
    _, _, st1 = solve_ode(model, args, ts - P, default_solver(), rtol, atol,
                          y0=model.initial_state(args))
    f, x, w = (np.asarray(out[k]) for k in ("force", "x", "work"))
    for samples, tol in ((1, 5e-4), (3, 5e-5)):
        r = {k: float(v) for k, v in period_metrics(model, p, drive, rtol=RTOL, atol=ATOL,
                                                     samples=samples,
                                                     solver=diffrax_loop).items()}
        assert int(st1["n_steps"]) + int(st["n_steps"]) == r["n_steps"]  # the same steps
        assert f.max() * (1 - tol) <= r["force_max"] <= f.max() * (1 + tol)
        assert abs(r["force_min"] / f.min() - 1) <= tol
        assert r["valve_travel_max"] == pytest.approx(x.max(), rel=tol)
        assert r["energy"] == pytest.approx(w[-1] - w[0], rel=1e-10)
        assert r["valve_open_fraction"] == pytest.approx(np.mean(x[:-1] > 0), abs=2e-3)


def test_harmonic_recurrence_equals_direct_evaluation():
    """eq 41 from one sin/cos pair (angle addition) against NumPy's cos/sin of every nωt:
    ~1e-14 of the amplitude over the two simulated periods; over long times both lose the
    argument's rounding, ε·nωt."""
    from scipy_reference import EQ41_COS, EQ41_SIN, OMEGA

    e = jd.eq41()
    w = np.arange(1, 6) * OMEGA
    for t_max, tol in ((2 * e.period, 2e-14), (50.0, 1e-15 * w[-1] * 50.0)):
        ts = np.linspace(0.0, t_max, 2001)
        y, yd, ydd = jax.vmap(e)(jnp.asarray(ts))
        c, s = np.cos(np.outer(ts, w)), np.sin(np.outer(ts, w))
        refs = (c @ EQ41_COS + s @ EQ41_SIN, (c * w) @ EQ41_SIN - (s * w) @ EQ41_COS,
                -(c * w**2) @ EQ41_COS - (s * w**2) @ EQ41_SIN)
        for got, ref in zip((y, yd, ydd), refs):
            scale = np.max(np.abs(ref))
            assert np.max(np.abs(np.asarray(got) - ref)) <= tol * scale, t_max
        # and the input's own direct evaluation (2N transcendentals) agrees as closely
        yd_direct = jax.vmap(e.direct)(jnp.asarray(ts))[1]
        assert np.max(np.abs(np.asarray(yd_direct) - np.asarray(yd))) <= tol * np.max(np.abs(yd))
