"""A damper inside a host (docs/models.md §10, the paper's use ii), written once for every
host — the quarter-car (`jaxdamper.vehicle`), the drop test and the storey
(`jaxdamper.hosts`):

* `AbstractHost`: a model (`AbstractModel`) whose state is `N_HOST` states of its own, then
  the damper's own states, then its integrals; the valve seats are the damper's, shifted by
  `N_HOST` (`shifted_seats`), so `jaxdamper.solver.SeatedSolver` lands them as in a
  prescribed-input solve.
* `force_split`: every damper force is affine in the piston acceleration (the inertia term
  m·ÿ of eq 7/35/38), F = F_a + m_eff·ÿ, so a host solves its Newton equations for ÿ in closed
  form, without an algebraic loop.
* `tyre_contact`: a tyre as a unilateral spring–damper (it pushes, never pulls).
"""

import equinox as eqx
import jax.numpy as jnp
from equinox import AbstractVar

from jaxdamper.models.base import AbstractModel


def shifted_seats(host) -> tuple:
    """The damper's `(travel, speed)` seat indices in the host's state vector."""
    return tuple((host.N_HOST + x, host.N_HOST + v) for x, v in host.damper.seats)


def damper_initial(damper, dargs):
    """The damper's own initial states (without the work state of a prescribed input)."""
    return damper.initial_state(dargs)[:-1]


def damper_temperature(sd, dargs):
    """The oil temperature T [K] of a self-heating damper's states `sd` (its thermal states
    θ = T/T0 and H are its last two, docs/models.md §10)."""
    return sd[-2] * dargs.th[3]


def thermal_outputs(out: dict, sd, dargs) -> dict:
    """`out` plus a self-heating damper's `temperature` [K] and `heat_lost` [J] (the heat given
    to the ambient; docs/models.md §10); `out` itself without self-heating."""
    if getattr(dargs, "th", None) is None:
        return out
    return dict(out, temperature=damper_temperature(sd, dargs),
                heat_lost=sd[-1] * dargs.work_scale)


def thermal_metrics(peaks: dict, outputs: dict) -> dict:
    """A host's temperature metrics (docs/models.md §10) from its monitor's peaks and its saved
    outputs (the first saved time the start of the run): `temperature_max` [K] (the running
    maximum the monitor took over every step), `temperature_end` [K] and `temperature_rise`
    [K] (T(t_end) − T0); {} without self-heating."""
    if "temperature" not in peaks:
        return {}
    T = outputs["temperature"]
    return dict(temperature_max=peaks["temperature"], temperature_end=T[-1],
                temperature_rise=T[-1] - T[0])


def force_split(damper, t, sd, dargs, y, ydot):
    """(F_a, m_eff) with F = F_a + m_eff·ÿ for the damper's states `sd` at stroke `y` and
    stroke rate `ydot` (two force evaluations, at ÿ = 0 and ÿ = 1)."""
    zero = jnp.zeros_like(ydot)
    Fa = damper.damper_force(t, sd, dargs, (y, ydot, zero))
    return Fa, damper.damper_force(t, sd, dargs, (y, ydot, zero + 1.0)) - Fa


def tyre_contact(preload, k_t, c_t, deflection, rate):
    """(F_raw, F) of a tyre: F_raw = preload + k_t·deflection + c_t·rate [N], and the contact
    force F = max(F_raw, 0) (the tyre leaves the ground rather than pull)."""
    raw = preload + k_t * deflection + c_t * rate
    return raw, jnp.where(raw > 0.0, raw, 0.0)


class AbstractHost(AbstractModel):
    """A host carrying `damper` (an `AbstractDamperModel`) after `N_HOST` states of its own."""

    damper: AbstractVar[eqx.Module]
    N_HOST: AbstractVar[int]

    @property
    def n_damper(self) -> int:
        """The damper's own states without self-heating (its work state is the host's
        business). A self-heating damper (`C_th`) carries two more, θ = T/T0 and H
        (docs/models.md §10); a host therefore builds its initial state from
        `damper_initial` and slices the damper's states off by its own states at both ends."""
        return self.damper.n_state - 1

    @property
    def seats(self):
        return shifted_seats(self)
