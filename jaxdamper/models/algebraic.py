"""The algebraic models: M1 (section 2), M2 and M3 (section 3), M4 backlash (section 4.1).

Each model has a coefficient-level function (the paper's figures 8 and 10 are drawn from
coefficients, not dimensions) and a `Params`-level wrapper evaluated on an input. All are pure,
jit-able and vectorised over time.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxdamper.models.base import AbstractDamperModel
from jaxdamper.params import Params


def algebraic_force(v, a=0.0, *, d1, d2, d3=0.0, m=0.0):
    """M1, eq 7/8: F = m·ÿ + d1·ẏ + d2·ẏ|ẏ| + d3·sign(ẏ) [N] for velocity `v`, acceleration `a`."""
    return m * a + d1 * v + d2 * v * jnp.abs(v) + d3 * jnp.sign(v)


def critical_velocity(f_crit, *, d1, d2, d3=0.0, iterations: int = 30):
    """Speed v_crit > 0 at which M1 without inertia reaches F_crit (section 3.1).

    Found by Newton–Raphson on d1·v + d2·v² + d3 − F_crit = 0, as the paper finds its
    continuity constant, started from the laminar estimate (F_crit − d3)/d1 (which is above
    the root, so the iteration decreases monotonically onto it: the function is convex).
    """
    target = f_crit - d3

    def body(_, v):
        g = d1 * v + d2 * v * v - target
        return v - g / (d1 + 2.0 * d2 * v)

    v0 = target / d1
    return jax.lax.fori_loop(0, iterations, body, v0)


def constant_pressure_force(v, a=0.0, *, d1, d2, d3=0.0, m=0.0, d1_bypass, f_crit):
    """M2, eq 9/10: below v_crit M1; above, F = sign(ẏ)·d3⁽²⁾ + m·ÿ + d1_b·ẏ.

    d3⁽²⁾ = F_crit − d1_b·v_crit is the continuity constant of eq 9 (equivalently eq 10:
    F = sign(ẏ)F_crit + m·ÿ + d1_b(ẏ − sign(ẏ)v_crit)).
    """
    vc = critical_velocity(f_crit, d1=d1, d2=d2, d3=d3)
    d3_2 = f_crit - d1_bypass * vc
    below = algebraic_force(v, a, d1=d1, d2=d2, d3=d3, m=m)
    above = jnp.sign(v) * d3_2 + m * a + d1_bypass * v
    return jnp.where(jnp.abs(v) > vc, above, below)


def equivalent_velocity(v, *, d1, d2, d3=0.0, d1_bypass, d2_bypass=0.0, f_crit):
    """M3 (section 3.2): the orifice's effective velocity v_e [m/s] with the bypass open.

    Equal pressure drop: d1·v_e + d2·v_e² + d3 = d1_b|ẏ| + d2_b·ẏ² + d3_b + d3, with d3_b
    chosen so that v_e = v_crit at |ẏ| = v_crit; cancellation-free root, sign of ẏ. Below
    v_crit, v_e = ẏ.
    """
    vc = critical_velocity(f_crit, d1=d1, d2=d2, d3=d3)
    d3_b = f_crit - d3 - d1_bypass * vc - d2_bypass * vc * vc
    s = d1_bypass * jnp.abs(v) + d2_bypass * v * v + d3_b
    s = jnp.maximum(s, 0.0)
    ve = 2.0 * s / (d1 + jnp.sqrt(d1 * d1 + 4.0 * d2 * s))
    return jnp.where(jnp.abs(v) > vc, jnp.sign(v) * ve, v)


def equivalent_velocity_force(v, a=0.0, *, d1, d2, d3=0.0, m=0.0, d1_bypass, d2_bypass=0.0,
                              f_crit):
    """M3 force: F = m·ÿ + d1·v_e + d2·v_e|v_e| + d3·sign(ẏ) [N]."""
    ve = equivalent_velocity(v, d1=d1, d2=d2, d3=d3, d1_bypass=d1_bypass, d2_bypass=d2_bypass,
                             f_crit=f_crit)
    return m * a + d1 * ve + d2 * ve * jnp.abs(ve) + d3 * jnp.sign(v)


def play_operator(y, y0_piston, half_width):
    """Piston position x under free play ±δ_b around the input y (section 4.1).

    Exact at the samples for an input monotone between samples (the play operator is rate
    independent): x_n = clip(x_{n−1}, y_n − δ_b, y_n + δ_b). Shape of `y`: `[n]`.
    """

    def step(x, yn):
        xn = jnp.clip(x, yn - half_width, yn + half_width)
        return xn, xn

    _, xs = jax.lax.scan(step, y0_piston, y)
    return xs


def backlash_force(y, v, a, *, half_width, d1, d2, d3=0.0, m=0.0):
    """M4, eq 12: inside the play F = m·ÿ; with the play taken up, M1 driven by ẋ = ẏ.

    Arrays `y`, `v`, `a` of shape `[n]` (sampled input); returns (F, x, ẋ), each `[n]`.
    The piston starts centred in the play (x₀ = y₀).
    """
    x = play_operator(y, y[0], half_width)
    gap = y - x
    tol = 1e-12 * (1.0 + jnp.abs(half_width))
    engaged = ((gap >= half_width - tol) & (v > 0)) | ((gap <= -half_width + tol) & (v < 0))
    xdot = jnp.where(engaged, v, 0.0)
    f = m * a + jnp.where(engaged, d1 * v + d2 * v * jnp.abs(v) + d3 * jnp.sign(v), 0.0)
    return f, x, xdot


# ---- Params-level wrappers --------------------------------------------------------------


def m1_coefficients(p: Params) -> dict:
    """d1, d2, d3, m of eq 7 from physical parameters."""
    return dict(d1=p.d1, d2=p.d2, d3=p.d3, m=p.m)


# ---- the algebraic laws as damper models of a host's kinematics (`AbstractDamperModel`) ----
class AlgebraicDamper(AbstractDamperModel):
    """An algebraic damper law (M1 eq 7, M2 eq 9/10, M3 section 3.2) in a host (a vehicle):
    no states, F(ẏ, ÿ). M4 (backlash) has memory: `BacklashDamper` carries the piston."""

    law: str = eqx.field(static=True, default="algebraic")
    n_state = 1          # the (absent) work state of the ODE models' convention
    seats = ()

    @property
    def name(self):
        return self.law

    def make_args(self, p: Params, drive=None):
        return p

    def damper_rhs(self, t, sd, p, kin):
        return jnp.zeros((0,), dtype=jnp.result_type(float))

    def damper_force(self, t, sd, p, kin):
        _, v, a = kin
        c = m1_coefficients(p)
        if self.law == "algebraic":
            return algebraic_force(v, a, **c)
        if self.law == "constant-pressure":
            return constant_pressure_force(v, a, **c, d1_bypass=p.d1_bypass,
                                               f_crit=p.critical_force)
        return equivalent_velocity_force(v, a, **c, d1_bypass=p.d1_bypass,
                                             d2_bypass=p.d2_bypass, f_crit=p.critical_force)

    def valve_lifts(self, sd, p):
        return ()


class BacklashDamper(AbstractDamperModel):
    """M4 (section 4.1, eq 12; docs/models.md) in a host (a vehicle): M1 behind a free play of
    half-width δ_b = `backlash` between the damper's input y and its piston x.

    The play operator is rate independent and has memory, so the piston position is a state
    (`damper_rhs` gives its rate), not an algebraic function of y, ẏ:

        ẋ = ẏ  while the play is taken up and y moves on outward
               ((y − x ≥ δ_b and ẏ > 0) or (y − x ≤ −δ_b and ẏ < 0)),  else ẋ = 0
        F  = m·ÿ + [d1·ẋ + d2·ẋ|ẋ| + d3·sign(ẋ)]     (the bracket only while engaged)

    as `jaxdamper.models.algebraic.backlash_force` for a prescribed stroke (the piston starts
    centred: x = y = 0 at rest). While engaged, x and y advance with the same stage rates, so the
    Runge–Kutta update keeps y − x exactly at its value; a release (ẏ through 0) is continuous;
    an engagement is a jump of ẋ and F (the knock of the play) that the step-size control
    locates by rejecting steps whose error estimate it spoils, as it does a valve landing.
    """

    n_state = 2          # the play state, plus the (absent) work state of the ODE convention
    seats = ()
    name = "backlash"

    def make_args(self, p: Params, drive=None):
        return p

    def _engaged(self, sd, p, kin):
        y, v, _ = kin
        gap = y - sd[0]
        return ((gap >= p.backlash) & (v > 0)) | ((gap <= -p.backlash) & (v < 0))

    def damper_rhs(self, t, sd, p, kin):
        v = kin[1]
        return jnp.stack([jnp.where(self._engaged(sd, p, kin), v, 0.0)])

    def damper_force(self, t, sd, p, kin):
        _, v, a = kin
        c = m1_coefficients(p)
        xd = jnp.where(self._engaged(sd, p, kin), v, 0.0)
        return algebraic_force(xd, a, **c)

    def valve_lifts(self, sd, p):
        return ()
