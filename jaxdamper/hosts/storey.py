"""A mass on the damper with a spring, driven by a force or by a ground motion
(docs/models.md §10, the paper's use ii): a building storey on a damper brace under an
earthquake record, or a machine on a damped mount under a force.

Relative displacement x of the mass m_st to its base (the storey drift), the damper in the
brace along it (y = x, compression positive), the storey's own stiffness k_st and damping c_st:

    m_st·ẍ = F_in(t) − k_st·x − c_st·ẋ − F_damper(x, ẋ, ẍ),   F_in = −m_st·a_g(t)  (ground motion)

with a_g the ground acceleration of a record (`records.py`: a CSV `t,a` or a synthetic
Kanai–Tajimi record), or a given force F_in(t) = F0·sin(ωt) (`ForcedMass`). ẍ is solved in
closed form (`core.force_split`). Integrals: the input energy ∫F_in·ẋ dt, the damper's
∫F_damper·ẋ dt and the storey damping's ∫c_st·ẋ² dt. Peaks (from the integration): drift |x|,
absolute acceleration |ẍ + a_g| [g], damper force |F|.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax.numpy as jnp

from jaxdamper.hosts.core import GRAVITY
from jaxdamper.models.coupling import (
    AbstractHost,
    damper_initial,
    damper_temperature,
    force_split,
    thermal_metrics,
    thermal_outputs,
)

STOREY_FIELDS = ("m_st", "k_st", "c_st")
STOREY_UNITS = dict(m_st="kg", k_st="N/m", c_st="N s/m")


class StoreyParams(eqx.Module):
    """A one-storey frame (SI). Defaults: 20 t, 1 Hz (k_st = m_st·(2π)²), 2 % structural damping."""

    m_st: Any = 2.0e4
    k_st: Any = 2.0e4 * (2.0 * jnp.pi) ** 2
    c_st: Any = 2.0 * 0.02 * 2.0e4 * 2.0 * jnp.pi

    def __check_init__(self):
        from jaxdamper.params import check_value

        for n in STOREY_FIELDS:
            check_value(n, getattr(self, n), "nonneg" if n == "c_st" else "pos")


class StoreyArgs(eqx.Module):
    hp: StoreyParams
    dargs: Any
    ground: Any     # callable t -> ground acceleration [m/s²] (None for a force input)
    force: Any      # callable t -> force on the mass [N] (None for a ground motion)


class Storey(AbstractHost):
    """The mass–spring–damper host with `damper` (an ODE damper model) in the brace."""

    damper: Any
    N_HOST = 2
    name = "storey"
    columns = ("t", "drift", "drift_rate", "damper_force", "abs_acceleration_g", "ground_acc")

    @property
    def n_state(self):
        """States without self-heating; a self-heating damper adds 2 (`damper_initial`)."""
        return self.N_HOST + self.n_damper + 3

    def make_args(self, hp: StoreyParams, params, ground=None, force=None) -> StoreyArgs:
        if (ground is None) == (force is None):
            raise ValueError("give the storey a ground motion or a force, one of them")
        return StoreyArgs(hp=hp, dargs=self.damper.make_args(params, None), ground=ground,
                          force=force)

    def initial_state(self, args):
        sd0 = damper_initial(self.damper, args.dargs)
        return jnp.concatenate([jnp.zeros(2), sd0, jnp.zeros(3)])

    def _parts(self, t, s, args):
        hp = args.hp
        x, v = s[0], s[1]
        sd = s[self.N_HOST:-3]
        ag = args.ground(t) if args.ground is not None else 0.0 * t
        Fin = -hp.m_st * ag if args.ground is not None else args.force(t)
        Fa, m_eff = force_split(self.damper, t, sd, args.dargs, x, v)
        a = (Fin - hp.k_st * x - hp.c_st * v - Fa) / (hp.m_st + m_eff)
        Fd = Fa + m_eff * a
        return dict(x=x, v=v, sd=sd, ag=ag, Fin=Fin, a=a, Fd=Fd)

    def rhs(self, t, s, args):
        q = self._parts(t, s, args)
        dsd = self.damper.damper_rhs(t, q["sd"], args.dargs, (q["x"], q["v"], q["a"]))
        ints = jnp.stack([q["Fin"] * q["v"], q["Fd"] * q["v"], args.hp.c_st * q["v"] ** 2])
        return jnp.concatenate([jnp.stack([q["v"], q["a"]]), dsd, ints])

    def peaks(self, t, s, args):
        q = self._parts(t, s, args)
        out = dict(drift=jnp.abs(q["x"]), abs_acceleration_g=jnp.abs(q["a"] + q["ag"]) / GRAVITY,
                   damper_force=jnp.abs(q["Fd"]), stroke=jnp.abs(q["x"]), energy=s[-2])
        if getattr(args.dargs, "th", None) is not None:   # self-heating (docs/models.md §10)
            out["temperature"] = damper_temperature(q["sd"], args.dargs)
        return out

    def outputs(self, t, s, args):
        q = self._parts(t, s, args)
        out = dict(t=t, drift=q["x"], drift_rate=q["v"], damper_force=q["Fd"],
                   abs_acceleration_g=(q["a"] + q["ag"]) / GRAVITY, ground_acc=q["ag"],
                   work_input=s[-3], work_damper=s[-2], work_structure=s[-1])
        return thermal_outputs(out, q["sd"], args.dargs)


def storey_metrics(peaks: dict, outputs: dict) -> dict:
    """Peak drift [m], peak absolute acceleration [g], peak damper force [N], the energy the
    record put in and the share the damper dissipated (docs/models.md §10)."""
    e_in = outputs["work_input"][-1]
    e_d = outputs["work_damper"][-1]
    return dict(drift_max=peaks["drift"], abs_acceleration_max_g=peaks["abs_acceleration_g"],
                damper_force_max=peaks["damper_force"], energy_input=e_in, damper_energy=e_d,
                damper_share=e_d / jnp.where(e_in != 0, e_in, 1.0),
                **thermal_metrics(peaks, outputs))


class SineForce(eqx.Module):
    """F(t) = F0·sin(ωt) [N] on the mass (a machine's unbalance, a shaker)."""

    F0: Any
    omega: Any

    def __call__(self, t):
        return self.F0 * jnp.sin(self.omega * t)
