"""M6: the compressible model without a valve (section 4.3, eq 23–35).

State `[Z, W]`: Z = z/ξ is the chamber pressure difference p₁ − p₂ in units of the pressure
scale ξ, W the work done by the input in units of f·ν. Physical time t [s].
ż = (1+ζ)/(βV)·(A·ẏ − Q_o(z)) (eq 27 with eq 33), F = m·ÿ + A·z (eq 35). The orifice
coefficients D1, D2 may differ in compression (z > 0) and rebound (z < 0) (figure 11).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from jaxdamper.groups import scales
from jaxdamper.models.base import AbstractPrescribedDamper
from jaxdamper.models.terms import (
    add_rig_force,
    at_state_temperature,
    cavitation_args,
    chamber_z,
    check_thermal_layout,
    extension_columns,
    extension_outputs,
    friction_power,
    orifice_flow_by_sign,
    thermal_args,
    thermal_initial,
    thermal_rhs,
    with_casing,
)
from jaxdamper.params import Params


class CompressibleArgs(eqx.Module):
    p: Params
    drive: eqx.Module
    xi: object
    work_scale: object
    D1c: object
    D2c: object
    D1r: object
    D2r: object
    rig: bool = eqx.field(static=True, default=True)
    # docs/models.md §10 terms; None = off (the computation then does not contain them at all)
    cav: object = None
    th: object = None


class CompressibleModel(AbstractPrescribedDamper):
    """M6 (eq 23–35) as an ODE model for `simulate`."""

    name = "compressible"
    n_state = 2
    seats = ()
    columns = ("t", "y", "ydot", "force", "z", "q_orifice")

    def make_args(self, p: Params, drive):
        p = with_casing(p)
        s = scales(p)
        D1c, D2c = p.orifice_D(False)
        D1r, D2r = p.orifice_D(True)
        return CompressibleArgs(p=p, drive=drive, xi=s.xi, work_scale=s.f * s.nu,
                                D1c=D1c, D2c=D2c, D1r=D1r, D2r=D2r, rig=p.has_rig_terms,
                                cav=cavitation_args(p), th=thermal_args(p))

    def initial_state(self, args):
        if args.th is None:
            return jnp.zeros(2)
        return jnp.concatenate([thermal_initial(args, 1), jnp.zeros(1)])

    @staticmethod
    def _flows(s, args):
        z = chamber_z(args.xi * s[0], args)
        return z, orifice_flow_by_sign(z, args)

    def damper_rhs(self, t, sd, args, kin):
        """Derivative of `sd = [Z(, θ, H)]` for the piston kinematics `kin = (y, ẏ, ÿ)`
        (eq 27; the thermal states of docs/models.md §10 when self-heating is on)."""
        p = args.p
        z, qo = self._flows(sd, at_state_temperature(args, t, sd, 1))
        dz = (1.0 + p.zeta) / (p.beta * p.V) * (p.A * kin[1] - qo)
        if args.th is None:
            return (dz / args.xi)[None]
        check_thermal_layout(sd, 1, args)
        power = z * qo + friction_power(args, kin)
        return jnp.stack([dz / args.xi, *thermal_rhs(sd, args, 1, power)])

    def damper_force(self, t, sd, args, kin):
        """F = m·ÿ + A·z (eq 35) + the gas spring and Coulomb friction (docs/models.md §8)."""
        z = chamber_z(args.xi * sd[0], args)
        return add_rig_force(args.p.m * kin[2] + args.p.A * z, args, kin)

    def valve_lifts(self, sd, args):
        return ()

    def outputs(self, t, s, args):
        y, ydot, yddot = args.drive(t)
        z, qo = self._flows(s, args if args.th is None else at_state_temperature(args, t, s, 1))
        force = add_rig_force(args.p.m * yddot + args.p.A * z, args, (y, ydot))
        out = dict(t=t, y=y, ydot=ydot, force=force, z=z, q_orifice=qo,
                   work=s[-1] * args.work_scale)
        return extension_outputs(out, s, args, 1)

    def columns_for(self, args):
        return self.columns + extension_columns(args)
