"""Derivatives through the solve against central finite differences (an independent reference:
plain re-solves, no differentiation), forward against reverse, vmap against per-point."""

import json

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import make_references as mr
import numpy as np
import pytest

from jaxdamper import FullModel, Params, eq41, sine
from jaxdamper.cli import main
from jaxdamper.derivatives.sensitivity import (
    SolveOptions,
    as_arrays,
    sensitivity,
    sensitivity_batch,
)
from jaxdamper.inputs import Harmonic
from jaxdamper.metrics import period_metrics

NAMES = ("beta", "d", "delta", "k")
TIGHT = SolveOptions(rtol=1e-10, atol=1e-12)
H = 1e-4  # central-difference step in ln p

def _padded(drive, n=len(eq41().a)):
    """The same input as a Harmonic of eq 41's length (zero higher harmonics): the kernels of
    eq 41's points serve it (a 1-harmonic input is an array shape of its own, two compiles)."""
    pad = jnp.zeros(n - drive.a.shape[0])
    return Harmonic(a=jnp.concatenate([drive.a, pad]), b=jnp.concatenate([drive.b, pad]),
                    omega=drive.omega)


# (label, drive, overrides): regular blow-off (reference), just past blow-off onset (one
# opening, travel 8 µm = 1 % of the reference's), no blow-off, and a sine at higher β.
POINTS = [
    ("reference", eq41(), {}),
    ("onset", eq41(0.03), {}),
    ("closed", eq41(0.02), {}),
    ("sine", _padded(sine(4e-3, 30.0)), {"beta": 4e-9, "x_pre": 8e-4}),
]


@eqx.filter_jit
def _metrics_logp(logp, drive, base):
    p = base.replace(**{n: jnp.exp(logp[i]) for i, n in enumerate(NAMES)})
    return period_metrics(FullModel(), p, drive, rtol=1e-10, atol=1e-12)


def solves_around(label):
    """Every metric at the point `label` of POINTS and at its 2·len(NAMES) central-difference
    neighbours ln p ± H, from plain re-solves (no differentiation), one solve per point. The
    default selection reads them from tests/data/gradient_fd.json (tests/make_references.py
    runs this function; `test_stored_fd_references_are_current` recomputes them under -m slow):
    their kernel and 36 solves at rtol 1e-10 cost ~15 CPU-s."""
    _, drive, overrides = next(pt for pt in POINTS if pt[0] == label)
    base = as_arrays(Params().replace(**overrides))
    x0 = np.log([float(getattr(base, n)) for n in NAMES])
    steps = np.concatenate([H * np.eye(len(NAMES)), -H * np.eye(len(NAMES)),
                            np.zeros((1, len(NAMES)))])
    res = [_metrics_logp(jnp.asarray(x0 + s), drive, base) for s in steps]
    return {k: np.array([float(r[k]) for r in res]) for k in res[0]}


@pytest.mark.slow
@pytest.mark.parametrize("label", mr.GRADIENT_LABELS)
def test_stored_fd_references_are_current(label):
    """The stored re-solves equal a fresh computation (values to 1e-8, the central differences
    to 1e-4 of the largest; the tests allow 1e-3)."""
    assert mr.compare_gradient_fd(label, solves_around(label), mr.stored_gradient_fd(label)) \
        == []


def _central_differences(metric, label):
    f = mr.stored_gradient_fd(label)[metric]
    n = len(NAMES)
    return (f[:n] - f[n:2 * n]) / (2 * H), float(f[-1])


@pytest.mark.parametrize("label,drive,overrides", POINTS, ids=[p[0] for p in POINTS])
def test_energy_gradient_matches_central_differences(label, drive, overrides):
    res = sensitivity("energy", NAMES, Params().replace(**overrides), drive, options=TIGHT,
                      fd_check=False)
    fd_log, value = _central_differences("energy", label)
    ad_log = np.array([res.gradient[n] * res.values[n] for n in NAMES])  # ∂M/∂ln p
    # two solves at rtol 1e-10 with different step sequences (forward-mode tangents change the
    # error norm's history): their energies agree to the solve's accuracy, ~1e-8
    assert res.value == pytest.approx(value, rel=1e-7)
    err = np.abs(ad_log - fd_log) / np.max(np.abs(fd_log))
    assert np.all(err <= 1e-3), (label, ad_log, fd_log, err)
    # the normalised sensitivity is ∂ln M/∂ln p
    np.testing.assert_allclose([res.normalised[n] for n in NAMES], ad_log / res.value,
                               rtol=1e-12)
    if label == "onset":
        assert res.metrics["valve_openings"] == 1.0 and 0 < res.metrics["valve_travel_max"] < 2e-5
    if label == "closed":
        assert res.metrics["valve_openings"] == 0.0
        # a closed valve: its damping and stiffness cannot matter
        assert abs(res.gradient["delta"]) == 0.0 and abs(res.gradient["k"]) == 0.0


@pytest.mark.parametrize("metric", ["force_max", "valve_travel_max"])
def test_peak_metric_gradients_match_central_differences(metric):
    res = sensitivity(metric, NAMES, options=TIGHT, fd_check=False)
    fd_log, _ = _central_differences(metric, "reference")
    ad_log = np.array([res.gradient[n] * res.values[n] for n in NAMES])
    assert np.all(np.abs(ad_log - fd_log) / np.max(np.abs(fd_log)) <= 1e-3)


# the zero-crossing test's derivative (below): m = 1 kg, eight fields, one period from rest;
# its kernel (forward mode: every metric) also serves the rebound-valve test's symmetric valve
ZC_NAMES = ("x_pre", "gamma", "C_v", "d_v", "A_v", "m_v", "m", "k")
ZC_OPTIONS = SolveOptions(periods=1.0)


def test_forward_and_reverse_mode_agree():
    """Forward (jacfwd, ForwardMode) and reverse (grad, checkpointed adjoint) through the same
    solve, on the zero-crossing test's derivative: its forward kernel is shared, and the
    reverse kernel of one solve (one period) compiles in about half the time of two."""
    p = as_arrays(Params().replace(m=1.0))
    fwd = sensitivity("force_min", ZC_NAMES, p, fd_check=False, options=ZC_OPTIONS)
    rev = sensitivity("force_min", ZC_NAMES, p, mode="reverse", fd_check=False,
                      options=ZC_OPTIONS)
    g1 = np.array([fwd.gradient[n] for n in ZC_NAMES])
    g2 = np.array([rev.gradient[n] for n in ZC_NAMES])
    assert np.all(g1 != 0.0)
    np.testing.assert_allclose(g1, g2, rtol=1e-9)
    assert fwd.value == rev.value


def test_brief_example_value():
    # The lead's reference number: d(energy)/d(ln β) = β·∂W/∂β ≈ -25.3 J at the reference set.
    res = sensitivity("energy", NAMES, fd_check=False)  # the kernel of the tests above
    assert res.gradient["beta"] * 1.9e-9 == pytest.approx(-25.3, abs=0.05)


def test_no_nan_at_zero_crossings():
    """z = 0 and X = 0 (valve on its seat) at t = 0, and z crosses zero every half period: the
    right-hand side's Jacobian at the zero state and the gradients through the solve are
    finite, for every parameter field."""
    p = as_arrays(Params().replace(m=1.0))
    model, drive = FullModel(), eq41()
    args = model.make_args(p, drive)
    s0 = model.initial_state(args)
    # jitted: one compile each (eagerly every primitive of the Jacobian compiles on its own)
    jac_s = jax.jit(jax.jacfwd(model.rhs, argnums=1))(0.0, s0, args)
    jac_p = jax.jit(jax.jacfwd(lambda q: model.rhs(0.0, s0, model.make_args(q, drive))))(p)
    assert np.all(np.isfinite(np.asarray(jac_s)))
    leaves = jax.tree_util.tree_leaves(jac_p)
    assert len(leaves) >= 20 and all(np.all(np.isfinite(np.asarray(x))) for x in leaves)
    # forward mode through the seat projection and the zero crossings of z
    res = sensitivity("force_min", ZC_NAMES, p, fd_check=False, options=ZC_OPTIONS)
    assert all(np.isfinite(v) for v in res.gradient.values())


@pytest.mark.slow
def test_no_nan_reverse_mode_every_field():
    p = as_arrays(Params().replace(m=1.0))
    g = jax.grad(lambda q: period_metrics(FullModel(), q, eq41(), periods=1.0)["energy"])(p)
    leaves = jax.tree_util.tree_leaves(g)
    assert len(leaves) >= 20 and all(np.isfinite(np.asarray(x)) for x in leaves)


def test_vmap_of_gradient_equals_per_point():
    """One vmapped call over a grid against one call per point. Values agree to 1e-9; the
    gradients to 5e-5: under vmap XLA fuses differently, the last bits change, the adaptive
    controller accepts a slightly different step sequence, and the discrete derivative through
    the valve landings moves with it. Measured with the landings of `LandingController`: up to
    1.4e-6 with jax 0.10, 1.4e-5 with the floor set (jax 0.8.0, at β = 1e-9, d = 0.5 mm) —
    far below the grid's own variation and the gradient's accuracy against central
    differences (1e-3, `test_forward_gradient_matches_central_differences`)."""
    grid = np.array([[1.0e-9, 5e-4], [1.9e-9, 4e-4], [4.0e-9, 7e-4]])
    # with respect to all of NAMES (δ, k at the reference set): the per-point calls are the
    # kernel of the central-difference tests above (one compile shared by the module)
    ref = Params()
    full = np.column_stack([grid, np.full(3, ref.delta), np.full(3, ref.k)])
    metrics, grads = sensitivity_batch("energy", NAMES, full, options=TIGHT)
    assert np.ptp(grads[:, 0]) > 0.1 * np.max(np.abs(grads[:, 0]))
    for i, (b, d) in enumerate(grid):
        one = sensitivity("energy", NAMES, Params(beta=b, d=d), fd_check=False,
                          options=TIGHT)
        assert metrics["energy"][i] == pytest.approx(one.value, rel=1e-9)
        np.testing.assert_allclose(grads[i, :2], [one.gradient["beta"], one.gradient["d"]],
                                   rtol=5e-5)


def test_fd_check_flags_a_metric_that_jumps():
    """Across blow-off onset the energy has a kink; a check step wide enough to straddle it
    changes the opening count and the tool flags it. All of NAMES: the module's kernels (the
    check's 8 re-solves are those of the CLI test below)."""
    res = sensitivity("energy", NAMES, drive=eq41(0.03), fd_step=0.3)
    assert "openings_change" in res.flags and not res.consistent
    ok = sensitivity("energy", NAMES, drive=eq41(0.03))
    assert ok.consistent, ok.flags


def test_gradient_wrt_rebound_valve_and_unused_parameter():
    # one period from rest (the rebound valve's kernels of one solve, half those of two); the
    # symmetric valve's gradient is the zero-crossing test's kernel (traced m: here m = 0)
    res = sensitivity("energy", ("reb_k", "k", "l_b"), fd_check=True, options=ZC_OPTIONS)
    # l_b (bypass of the section 3 models) is not in M7: exactly zero
    assert res.gradient["l_b"] == 0.0
    # the compression and rebound valves share the load of the symmetric valve
    sym = sensitivity("energy", ZC_NAMES, fd_check=False, options=ZC_OPTIONS)
    assert res.gradient["reb_k"] != 0.0 and res.gradient["k"] != 0.0
    assert res.gradient["reb_k"] + res.gradient["k"] == pytest.approx(sym.gradient["k"],
                                                                      rel=2e-3)
    assert res.consistent, res.flags


@pytest.mark.parametrize("kwargs,word", [
    (dict(metric="valve_openings"), "piecewise constant"),
    (dict(metric="energie"), "unknown metric"),
    (dict(wrt=("beta", "dd")), "unknown parameter 'dd'"),
    (dict(wrt=("beta", "beta")), "given twice"),
    (dict(wrt=()), "no parameters"),
    (dict(mode="sideways"), "unknown mode"),
    (dict(model="algebraic"), "no ODE"),
])
def test_bad_input_messages(kwargs, word):
    with pytest.raises(ValueError, match=word):
        sensitivity(**kwargs)


def test_cli_sensitivity_json_and_table(capsys, tmp_path):
    # --wrt NAMES: the kernels the tests above compiled
    assert main(["sensitivity", "--metric", "energy", "--wrt", ",".join(NAMES), "--set",
                 "delta=40", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"metric", "value", "gradient", "normalised"}
    assert list(out["gradient"]) == list(NAMES) and out["values"]["d"] == 5e-4
    assert out["values"]["delta"] == 40.0
    assert out["consistent"] is True
    ref = sensitivity("energy", NAMES, Params(delta=40.0), fd_check=False)
    for n in NAMES:
        assert out["gradient"][n] == pytest.approx(ref.gradient[n], rel=1e-10), n
    png = tmp_path / "s.png"
    assert main(["sensitivity", "--wrt", ",".join(NAMES), "--plot", str(png)]) == 0
    table = capsys.readouterr().out
    assert "dlnM/dlnp" in table and png.stat().st_size > 1000


@pytest.mark.parametrize("argv,word", [(["--metric", "foo"], "unknown metric"),
                                       (["--wrt", "beta,zz"], "zz"),
                                       (["--metric", "valve_open_fraction"], "piecewise"),
                                       (["--plot", "x.pdf"], ".png"),
                                       (["--set", "beta=-1"], "beta")])
def test_cli_sensitivity_bad_input(argv, word, capsys):
    assert main(["sensitivity", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and word in err


def test_forward_mode_solver_without_lax_scan_is_adapted():
    # a user-supplied Runge–Kutta solver with the default stage scan works in forward mode
    # one period from rest: a tangent kernel of one solve (this solver's kernel is its own)
    res = sensitivity("energy", ["beta"], options=SolveOptions(solver=diffrax.Dopri5(),
                                                               periods=1.0), fd_check=False)
    assert np.isfinite(res.gradient["beta"])
