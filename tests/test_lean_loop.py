"""The lean integration loop (`jaxdamper.solver.lean`, issue 21) against diffrax's loop.

`period_metrics` runs the lean loop for `Tsit5Unrolled(lean=True)` and, by default,
`Tsit5Unrolled()` vmapped over 4 lanes or more (tests/test_lean_lanes.py; `JAXDAMPER_LEAN=0`
turns it off) without reverse mode and diffrax's `diffeqsolve` for
`Tsit5Unrolled(lean=False)` (here with the same stages by component): the same solver, the
same seat and monitor, the same step-size control, so the two must take the same steps.
Compared here on the same points, one vmapped batch per model and path:

* over one period from rest (`periods=1`: one solve, from t = 0) the step counts are equal and
  the metrics agree to 1e-9 relative (the arithmetic is the same; XLA fuses the two loops
  differently, so they agree to rounding, not bit for bit);
* over the sweeps' two periods the measured period starts from the transient's end state;
  at a point whose valve bounces, the step sequence there is sensitive to the last bit of the
  state (diffrax against itself, vmapped or not, differs by a few steps: see the report of
  issue 21), so the two paths agree to the solver's tolerance, not to rounding: checked at that
  level (energy 1e-6 relative, steps 2 %);
* the valve-flow model (M6 without compressibility) bounces from the start: its step sequence
  follows the last bit already in the first period, checked at the tolerance level as well;
* a point that runs out of `max_steps` ends with the same status code;
* forward mode through the lean loop against central differences of the lean loop, and
  against diffrax's `ForwardMode` through its own loop (the same discretisation: 1e-8).

The default selection runs the full model's batch (two compiles, ~40 s on the shared 2-core
machine); the jvp checks, the two-period check and the other models and terms (separate
valves, restitution, self-heating, samples = 3, the models without seats, the max_steps
code) are `slow`. The sweep's own sensitivity tests (tests/test_sweep.py) run `jacfwd` through
the lean loop in the default selection.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdamper as jd
from jaxdamper.metrics import period_metrics
from jaxdamper.solve import ode_model
from jaxdamper.solver import Status, Tsit5Unrolled

# the lean path with its stages by component, and diffrax's loop with the same stages
LEAN = Tsit5Unrolled(lean=True)
DIFFRAX = Tsit5Unrolled(lean=False, by_component=True)
VALUES = ("energy", "force_max", "force_min", "valve_open_fraction", "valve_travel_max",
          "valve_impact_velocity_max")
COUNTS = ("valve_openings", "valve_impacts", "n_steps", "status")

# the full model's points: the reference set, a chatter point (the issue 5 point: 30+
# openings a period), a valve that never opens (preload far above the pressure force), a
# soft valve at a small orifice
FULL_POINTS = {
    "reference": {},
    "chatter": dict(beta=3e-10, d=4e-4),
    "closed": dict(x_pre=0.05),
    "soft": dict(beta=1e-8, d=2.5e-3),
}


def _stack(params):
    return jax.tree_util.tree_map(lambda *x: jnp.stack([jnp.asarray(v, float) for v in x]),
                                  *params)


def _batch(model, params, solver, periods=1.0, **kw):
    drive = jd.eq41()

    @jax.jit
    def run(p):
        return jax.vmap(lambda q: period_metrics(model, q, drive, periods=periods,
                                                 solver=solver, **kw).to_dict())(p)

    out = run(_stack(params))
    return {k: np.asarray(v) for k, v in out.items()}


def _assert_same(lean, ref, names, values_rtol=1e-9):
    for i, name in enumerate(names):
        for k in COUNTS:
            assert lean[k][i] == ref[k][i], (name, k, lean[k][i], ref[k][i])
        for k in set(VALUES) | {m for m in lean if m.startswith("temperature")}:
            a, b = float(lean[k][i]), float(ref[k][i])
            assert abs(a - b) <= values_rtol * max(abs(b), 1e-30), (name, k, a, b)


@pytest.fixture(scope="module")
def full_batches():
    params = [jd.Params().replace(**v) for v in FULL_POINTS.values()]
    model = ode_model("full")
    return (_batch(model, params, LEAN), _batch(model, params, DIFFRAX))


def test_full_model_same_steps_and_metrics(full_batches):
    """Exact (same steps, metrics to 1e-9) where no landing decides the step sequence (the
    closed valve); at the tolerance level where one can: the two loops' XLA fusions round
    differently, and a grazing landing then comes and goes (with the declared floors' XLA,
    jax 0.8, one of the chatter point's ~190 landings a period did: CI round 4, 187 vs 188),
    after which each loop's step sequence follows its own last bits. Measured on this
    project's machine with the newest versions, every point took the same steps
    (docs/benchmarks.md "The lean loop")."""
    lean, ref = full_batches
    names = tuple(FULL_POINTS)
    c = names.index("closed")
    _assert_same({k: v[[c]] for k, v in lean.items()}, {k: v[[c]] for k, v in ref.items()},
                 ["closed"])
    for i, name in enumerate(names):
        for k in ("energy", "force_max", "force_min"):
            assert lean[k][i] == pytest.approx(ref[k][i], rel=1e-6), (name, k)
        for k in ("valve_impacts", "valve_openings"):
            assert abs(lean[k][i] - ref[k][i]) <= 1, (name, k)
        assert lean["n_steps"][i] == pytest.approx(ref["n_steps"][i], rel=0.02), name
        assert lean["status"][i] == ref["status"][i] == 0, name
    # the points are what they claim to be (the comparison covers chatter and a closed valve)
    i = names.index("chatter")
    assert ref["valve_openings"][i] >= 10
    assert ref["valve_open_fraction"][names.index("closed")] == 0.0
    assert (ref["status"] == 0).all()


@pytest.mark.slow
def test_jvp_through_lean_loop_against_central_differences():
    """d energy / d β at the reference set: jvp through the lean loop (step sizes held, as
    diffrax holds them) against central differences of the lean loop's energy at tight
    tolerances (where the discretisation's own change with β is below the difference's
    truncation error)."""
    model, drive = ode_model("full"), jd.eq41()
    base = jd.Params()
    beta0 = float(base.beta)
    tol = dict(rtol=1e-9, atol=1e-11)

    def energy(beta):
        return period_metrics(model, base.replace(beta=beta), drive, periods=1.0, solver=LEAN,
                              **tol).energy

    f = jax.jit(energy)
    _, d_jvp = jax.jit(lambda b: jax.jvp(energy, (b,), (jnp.ones_like(b),)))(
        jnp.asarray(beta0))
    h = 1e-3 * beta0
    d_fd = (float(f(jnp.asarray(beta0 + h))) - float(f(jnp.asarray(beta0 - h)))) / (2 * h)
    assert np.isfinite(float(d_jvp)) and d_fd != 0.0
    assert abs(float(d_jvp) - d_fd) <= 2e-3 * abs(d_fd), (float(d_jvp), d_fd)


@pytest.mark.slow
def test_jvp_lean_equals_diffrax_forward_mode():
    """The same derivative through diffrax's loop (`ForwardMode`): the same discretisation, so
    the same number to rounding."""
    import diffrax

    model, drive = ode_model("full"), jd.eq41()
    base = jd.Params()

    def energy(solver, adjoint, beta):
        return period_metrics(model, base.replace(beta=beta), drive, periods=1.0,
                              solver=solver, adjoint=adjoint).energy

    b = jnp.asarray(float(base.beta))
    out = [jax.jit(lambda b, s=s, a=a: jax.jvp(lambda x: energy(s, a, x), (b,),
                                               (jnp.ones_like(b),)))(b)
           for s, a in ((LEAN, None), (DIFFRAX, diffrax.ForwardMode()))]
    (e1, d1), (e2, d2) = out
    assert abs(float(e1) - float(e2)) <= 1e-9 * abs(float(e2))
    assert abs(float(d1) - float(d2)) <= 1e-8 * abs(float(d2)), (float(d1), float(d2))


@pytest.mark.slow
def test_two_periods_agree_to_tolerance():
    """The sweeps' two periods (transient, then the measured period from its end state)."""
    params = [jd.Params().replace(**v) for v in FULL_POINTS.values()]
    model = ode_model("full")
    lean = _batch(model, params, LEAN, periods=2.0)
    ref = _batch(model, params, DIFFRAX, periods=2.0)
    assert (lean["status"] == 0).all() and (ref["status"] == 0).all()
    np.testing.assert_allclose(lean["energy"], ref["energy"], rtol=1e-6)
    np.testing.assert_allclose(lean["force_max"], ref["force_max"], rtol=1e-6)
    np.testing.assert_allclose(lean["n_steps"], ref["n_steps"], rtol=0.02)


@pytest.mark.slow
@pytest.mark.parametrize("case", ["separate", "restitution", "heating", "samples3",
                                  "compressible", "valve-flow"])
def test_other_models_and_terms(case):
    points = [{}, dict(beta=3e-10, d=4e-4)]
    kw = {}
    model = ode_model("full")
    if case == "separate":
        model = ode_model("full", separate_valves=True)
        params = [jd.Params().with_rebound_valve().replace(reb_x_pre=1.5e-3, **v)
                  for v in points]
    elif case == "restitution":
        params = [jd.Params().replace(e_seat=0.5, **v) for v in points]
    elif case == "heating":
        params = [jd.Params().replace(C_th=40.0, hA_th=5.0, **v) for v in points]
    elif case == "samples3":
        params = [jd.Params().replace(**v) for v in points]
        kw = dict(samples=3)
    else:
        model = ode_model(case)
        params = [jd.Params().replace(**v) for v in points]
    lean = _batch(model, params, LEAN, **kw)
    ref = _batch(model, params, DIFFRAX, **kw)
    if case == "valve-flow":
        # M6 without the compressible chambers: its valve bounces from the first period on and
        # the step sequence follows the last bit of the state (measured: 3,105 against 3,106
        # steps at the reference set, one bounce more or less), so the paths agree to the
        # solver's tolerance, not to rounding
        assert (lean["status"] == 0).all() and (ref["status"] == 0).all()
        np.testing.assert_allclose(lean["energy"], ref["energy"], rtol=1e-6)
        np.testing.assert_allclose(lean["force_min"], ref["force_min"], rtol=1e-6)
        np.testing.assert_allclose(lean["n_steps"], ref["n_steps"], rtol=0.02)
        return
    if case == "restitution":
        # the bouncing valve at the chatter point: each bounce train's length follows the last
        # bits of the state (measured: 5,113 against 5,117 steps), so there the paths agree
        # to the solver's tolerance (as "valve-flow"); the reference point is exact
        _assert_same({k: v[:1] for k, v in lean.items()}, {k: v[:1] for k, v in ref.items()},
                     ("reference",))
        assert (lean["status"] == 0).all() and (ref["status"] == 0).all()
        np.testing.assert_allclose(lean["energy"], ref["energy"], rtol=1e-6)
        # the peak force, parabola-refined over each path's own steps (measured 1.6e-5 apart)
        for k in ("force_max", "force_min"):
            np.testing.assert_allclose(lean[k], ref[k], rtol=1e-4, err_msg=k)
        np.testing.assert_allclose(lean["n_steps"], ref["n_steps"], rtol=0.02)
        assert ref["valve_impacts"].max() > 0
        return
    _assert_same(lean, ref, ("reference", "chatter"))
    if case == "heating":
        assert "temperature_max" in lean


@pytest.mark.slow
def test_max_steps_status():
    params = [jd.Params()]
    model = ode_model("full")
    lean = _batch(model, params, LEAN, max_steps=50)
    ref = _batch(model, params, DIFFRAX, max_steps=50)
    assert int(ref["status"][0]) == Status.MAX_STEPS_REACHED
    assert int(lean["status"][0]) == int(ref["status"][0])
    assert int(lean["n_steps"][0]) == int(ref["n_steps"][0])
