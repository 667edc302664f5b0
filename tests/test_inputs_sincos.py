"""The polynomial sin/cos behind the harmonic inputs (`jaxdamper.inputs.sincos`) against
NumPy's libm, and its derivative against the analytic one."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxdamper.inputs import sincos


def test_values_against_numpy():
    rng = np.random.default_rng(0)
    x = np.concatenate([
        np.linspace(-20.0, 20.0, 200_001),
        rng.uniform(-1e6, 1e6, 200_000),
        # around the quadrant boundaries, where the reduction switches kernels
        np.arange(-400, 400)[:, None] * (np.pi / 2) + np.array([-1e-12, 0.0, 1e-12]),
    ], axis=None)
    c, s = jax.jit(sincos)(jnp.asarray(x))
    assert np.max(np.abs(np.asarray(c) - np.cos(x))) <= 3e-16
    assert np.max(np.abs(np.asarray(s) - np.sin(x))) <= 3e-16


def test_derivative_is_cos_and_minus_sin():
    x = jnp.linspace(-30.0, 30.0, 1001)
    dc = jax.vmap(jax.grad(lambda v: sincos(v)[0]))(x)
    ds = jax.vmap(jax.grad(lambda v: sincos(v)[1]))(x)
    np.testing.assert_allclose(dc, -np.sin(np.asarray(x)), atol=1e-15)
    np.testing.assert_allclose(ds, np.cos(np.asarray(x)), atol=1e-15)
