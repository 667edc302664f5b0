"""`Tsit5Unrolled` is diffrax's Tsit5 with the stage loop written out: same method, same
results to rounding (diffrax's own Tsit5 is the independent reference here)."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

import jaxdamper as jd
from jaxdamper.solver import Tsit5Unrolled


def _vdp(t, y, args):
    return jnp.stack([y[1], args * (1 - y[0] ** 2) * y[1] - y[0] + jnp.sin(3.0 * t)])


def test_one_step_matches_diffrax():
    term = diffrax.ODETerm(_vdp)
    y0 = jnp.array([1.3, -0.4])
    for solver_state_first in (True, False):
        ref, new = diffrax.Tsit5(), Tsit5Unrolled()
        st = ref.init(term, 0.0, 0.1, y0, 2.0)
        if not solver_state_first:  # a stored FSAL derivative is used as the first stage
            st = (jnp.array(False), _vdp(0.0, y0, 2.0))
        a = ref.step(term, 0.0, 0.1, y0, 2.0, st, False)
        b = new.step(term, 0.0, 0.1, y0, 2.0, st, False)
        np.testing.assert_allclose(b[0], a[0], rtol=1e-14)          # y1
        np.testing.assert_allclose(b[1], a[1], rtol=1e-10, atol=1e-16)  # error estimate
        np.testing.assert_allclose(b[2]["k"], a[2]["k"], rtol=1e-14)  # dense output stages
        np.testing.assert_allclose(b[3][1], a[3][1], rtol=1e-14)    # FSAL derivative
        assert not bool(b[3][0])


def test_full_model_solve_matches_diffrax():
    """The full model (M7, seat wrapper, eq 41) solved with both: same end state to the
    solver's accuracy and nearly the same number of steps."""
    model = jd.FullModel()
    args = model.make_args(jd.Params(), jd.eq41())
    ts = jnp.array([0.0, 0.2])
    out = {}
    for name, s in (("ref", diffrax.Tsit5()), ("new", Tsit5Unrolled())):
        y, _, st = jd.solve.solve_ode(model, args, ts, s, 1e-8, 1e-10)
        out[name] = (np.asarray(y[-1]), int(st["n_steps"]))
    np.testing.assert_allclose(out["new"][0], out["ref"][0], rtol=1e-6, atol=1e-8)
    assert abs(out["new"][1] - out["ref"][1]) <= 0.01 * out["ref"][1]


def test_forward_and_reverse_derivatives_match_diffrax():
    term = diffrax.ODETerm(_vdp)

    def final(mu, solver, adjoint=diffrax.RecursiveCheckpointAdjoint()):
        sol = diffrax.diffeqsolve(term, solver, 0.0, 2.0, None, jnp.array([1.0, 0.0]), mu,
                                  stepsize_controller=diffrax.PIDController(rtol=1e-9,
                                                                            atol=1e-12),
                                  adjoint=adjoint)
        return sol.ys[-1, 0]

    g_ref = jax.grad(final)(1.5, diffrax.Tsit5())
    g_new = jax.grad(final)(1.5, Tsit5Unrolled())
    _, t_new = jax.jvp(lambda m: final(m, Tsit5Unrolled(), diffrax.ForwardMode()), (1.5,), (1.0,))
    # the central difference's two re-solves: the primal values of the reference's reverse-mode
    # kernel (`value_and_grad`: its forward pass is the plain solve; μ traced, no new compile)
    vg = jax.value_and_grad(final)
    fd = (vg(1.5 + 1e-5, diffrax.Tsit5())[0] - vg(1.5 - 1e-5, diffrax.Tsit5())[0]) / 2e-5
    np.testing.assert_allclose(g_new, g_ref, rtol=1e-6)
    np.testing.assert_allclose(t_new, g_ref, rtol=1e-6)
    np.testing.assert_allclose(g_new, fd, rtol=1e-5)
