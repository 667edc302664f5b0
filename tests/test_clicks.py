"""The click search (jaxdamper.design.clicks) against a brute force of plain dyno re-solves, on
a synthetic adjuster map (lsc moves the orifice d, hsc the valve precompression x_pre, both
linearly): the exhaustive sweep ranks as the brute force does, and rounding + local search from
a far corner reaches the brute-force optimum. The brute-force cases compile two dyno kernels
(about a minute of CPU on the shared machine): `-m slow`."""

import numpy as np
import pytest

import jaxdamper as jd
from jaxdamper.design.clicks import click_grid, grid_size, search_clicks
from jaxdamper.design.target import CurveEvaluator, CurveProblem, TargetCurve, Variable
from jaxdamper.dyno import dyno

SPEEDS = (0.05, 0.26, 1.05)
STROKE, CYCLES = 0.02, 2


def synthetic_map(base, x):
    """positions (lsc, hsc) -> Params, traceable: d and x_pre linear in the clicks."""
    return base.replace(d=1.5e-3 + 0.4e-3 * x[0], x_pre=0.6e-3 + 0.2e-3 * x[1])


def _curve(lsc, hsc):
    p = synthetic_map(jd.Params(), np.array([lsc, hsc], float))
    return dyno(p, stroke=STROKE, speeds=SPEEDS, cycles=CYCLES)


@pytest.fixture(scope="module")
def setup():
    ref = _curve(2, 1)
    bump = np.array([1.02, 0.99, 1.01])  # a target no click setting meets exactly
    target = TargetCurve(SPEEDS, tuple(ref.force_compression * bump),
                         tuple(ref.force_rebound * bump[::-1]), stroke=STROKE, cycles=CYCLES)
    problem = CurveProblem(target, (Variable("lsc", 0, 3, integer=True, scale="linear"),
                                    Variable("hsc", 0, 2, integer=True, scale="linear")))
    ev = CurveEvaluator(problem, jd.Params(), model="full", param_map=synthetic_map)
    # the brute force: every setting by a plain dyno() call, cost from its own curve
    brute = {}
    for lsc, hsc in click_grid(problem):
        c = _curve(lsc, hsc)
        e = np.concatenate([c.force_compression / np.array(target.force_compression) - 1,
                            c.force_rebound / np.array(target.force_rebound) - 1])
        brute[(lsc, hsc)] = float(np.mean(e**2))
    return problem, ev, brute


def test_grid():
    t = TargetCurve((0.1,), (1.0,), (-1.0,))
    pb = CurveProblem(t, (Variable("a", 1, 3, integer=True, scale="linear"),
                          Variable("b", 0, 1, integer=True, scale="linear")))
    assert grid_size(pb) == 6
    np.testing.assert_array_equal(click_grid(pb), [[1, 0], [1, 1], [2, 0], [2, 1], [3, 0],
                                                   [3, 1]])
    with pytest.raises(ValueError, match="integer"):
        Variable("a", 0.5, 3, integer=True, scale="linear")
    with pytest.raises(ValueError, match="no integer variable"):
        grid_size(CurveProblem(t, (Variable("d", 1e-3, 2e-3),)))


@pytest.mark.slow
def test_exhaustive_search_ranks_as_the_brute_force(setup):
    problem, ev, brute = setup
    res = search_clicks(problem, ev, top=12)
    assert res["method"] == "exhaustive" and res["evaluated"] == 12 == res["grid_size"]
    order = sorted(brute, key=brute.get)
    got = [tuple(t["x"]) for t in res["top"]]
    assert got[0] == order[0] == (2.0, 1.0)
    np.testing.assert_allclose([t["cost"] for t in res["top"]], [brute[k] for k in got],
                               rtol=1e-4)
    assert [brute[k] for k in got] == sorted(brute[k] for k in got)


@pytest.mark.slow
def test_rounding_and_local_search_reach_the_brute_force_optimum(setup):
    problem, ev, brute = setup
    far = dict(x=np.array([[3.0, 0.0], [0.2, 1.9]]), best=0)  # a relaxation's answers
    res = search_clicks(problem, ev, top=3, exhaustive_limit=0, continuous=far)
    assert res["method"] == "gradient+rounding+local-search"
    assert tuple(res["top"][0]["x"]) == min(brute, key=brute.get)
    assert res["top"][0]["cost"] == pytest.approx(min(brute.values()), rel=1e-4)


@pytest.mark.slow
def test_relaxation_then_local_search_agrees_with_brute_force(setup):
    problem, ev, brute = setup
    res = search_clicks(problem, ev, top=3, exhaustive_limit=0, starts=2, max_iter=8)
    assert res["continuous"] is not None
    assert tuple(res["top"][0]["x"]) == min(brute, key=brute.get)


def test_fit_adjuster_map_is_the_calibration_law():
    """The optimize CLI's map from a fit.json's adjuster model (issue 18's
    `calibration.adjusters`) gives the laws' parameters and traces in the positions."""
    pytest.importorskip("jaxdamper.calibration.adjusters")
    import jax

    from jaxdamper.cli._optimize import adjuster_map

    p = jd.Params().replace(d=2e-3, x_pre=1e-3)
    fit = dict(model="quasi-static-valve", params=jd.params_as_dict(p), adjusters=dict(
        lsc=dict(parameter="d", law="exp", reference=18.0, coefficient=0.05,
                 fitted_range=[18.0, 24.0]),
        hsc=dict(parameter="x_pre", law="linear", reference=1.0, coefficient=0.2,
                 fitted_range=[1.0, 3.0])))
    pmap = adjuster_map(fit, ("lsc", "hsc", "k"))
    q = pmap(p, np.array([20.0, 2.0, 1.5e5]))
    assert float(q.d) == pytest.approx(2e-3 * np.exp(0.05 * 2.0), rel=1e-12)
    assert float(q.x_pre) == pytest.approx(1e-3 * 1.2, rel=1e-6)
    assert float(q.k) == 1.5e5
    g = jax.grad(lambda x: pmap(p, x).d)(jax.numpy.array([20.0, 2.0, 1.5e5]))
    assert float(g[0]) == pytest.approx(0.05 * float(q.d), rel=1e-9)
    with pytest.raises(Exception, match="neither a parameter"):
        adjuster_map(fit, ("hsr",))
