"""M5: quasi-static valve flow split with valve dynamics, incompressible oil (section 4.2).

State `[X̂, V̂, W]` (valve travel and speed scaled as in `full.py`, work in f·ν). At each
instant the flow A·ẏ splits between orifice and valve with equal pressure drop (eq 11, 13, 15,
18); the split is the root of eq 19, a·Q_v² + b·Q_v − c = 0, taken in the form
Q_v = 2c/(b + sqrt(b² + 4ac)) that stays finite as R → 0 and a → 0. Divided through by R this
is Q_v = 2R·c'/(R·b' + sqrt(R²b'² + 4a·c')) with b = R²b', c = R²c', exact on the seat (R = 0).
The valve obeys eq 21/22, m_v·Ẍ + δẊ + k(X + X_c) = A_v·ΔP_v, ΔP_v = ΔP − B1·Q_v − B2·Q_v²;
the force is F = A·ΔP (eq 15 times A).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from jaxdamper.groups import scales
from jaxdamper.models.base import AbstractPrescribedDamper
from jaxdamper.models.flow import orifice_pressure, valve_R
from jaxdamper.models.seat import seat_acceleration
from jaxdamper.models.terms import (
    add_rig_force,
    at_oil_temperature,
    at_state_temperature,
    check_thermal_layout,
    extension_columns,
    extension_outputs,
    friction_power,
    thermal_args,
    thermal_initial,
    thermal_rhs,
)
from jaxdamper.params import Params, head_loss_D2, laminar_D1


def valve_flow_split(q, R, D1, D2, B1, B2):
    """Q_v [m³/s] for total flow `q` = A·ẏ and valve coefficient `R` (eq 19, mirrored for q < 0).

    Returns the valve flow with the sign of q; 0 when the valve is shut (R = 0) or q = 0.
    """
    qa = jnp.abs(q)
    a = 1.0 - R * R * (D2 - B2)
    bp = D1 + 2.0 * D2 * qa + B1
    cp = D1 * qa + D2 * qa * qa
    disc = jnp.maximum(R * R * bp * bp + 4.0 * a * cp, 0.0)
    den = R * bp + jnp.sqrt(jnp.where(disc > 0, disc, 1.0))
    ok = (disc > 0) & (den > 0)
    qv = jnp.where(ok, 2.0 * R * cp / jnp.where(ok, den, 1.0), 0.0)
    return jnp.sign(q) * jnp.minimum(qv, qa)


class ValveFlowArgs(eqx.Module):
    p: Params
    drive: eqx.Module
    D1: object
    D2: object
    B1: object
    B2: object
    x_ref: object
    v_ref: object
    work_scale: object
    rig: bool = eqx.field(static=True, default=True)
    e_seat: object = None  # docs/models.md §10 seat restitution; None = the inelastic seat
    th: object = None      # docs/models.md §10 self-heating; None = off (absent from the code)
    cav: object = None     # cavitation: nothing to act on in incompressible oil (always None)


class ValveFlowModel(AbstractPrescribedDamper):
    """M5 (eq 13–22) as an ODE model for `simulate`."""

    name = "valve-flow"
    n_state = 3
    seats = ((0, 1),)
    columns = ("t", "y", "ydot", "force", "z", "x", "xdot", "q_orifice", "q_valve")

    def make_args(self, p: Params, drive):
        s = scales(p)
        x_ref = p.A_v * s.xi / p.k
        return ValveFlowArgs(p=p, drive=drive, D1=p.D1, D2=p.D2,
                             B1=laminar_D1(p.eta, p.l_b, p.d_b),
                             B2=head_loss_D2(p.c_h, p.rho, p.d_b),
                             x_ref=x_ref, v_ref=x_ref * jnp.sqrt(p.k / p.m_v),
                             work_scale=s.f * s.nu, rig=p.has_rig_terms,
                             e_seat=p.e_seat if p.has_bounce else None,
                             th=thermal_args(p))

    # the laminar coefficients (∝ η, eq 16) of the orifice and of the valve's exit bore
    _ETA_FIELDS = ("D1", "B1")

    def initial_state(self, args):
        if args.th is None:
            return jnp.zeros(3)
        return jnp.concatenate([thermal_initial(args, 2), jnp.zeros(1)])

    def _at_temperature(self, t, sd, args):
        """`args` at the oil temperature: the thermal state with self-heating (docs/models.md
        §10), else a recording's temperature column (§8), else `args` itself."""
        if args.th is None:
            return at_oil_temperature(args, t, self._ETA_FIELDS)
        return at_state_temperature(args, t, sd, 2, self._ETA_FIELDS)

    def _split_kin(self, s, args, ydot):
        p = args.p
        x, v = args.x_ref * s[0], args.v_ref * s[1]
        q = p.A * ydot
        R = valve_R(p.valve, x, p.rho)
        qv = valve_flow_split(q, R, args.D1, args.D2, args.B1, args.B2)
        qo = q - qv
        dp = orifice_pressure(qo, args.D1, args.D2)
        dpv = dp - args.B1 * qv - args.B2 * qv * jnp.abs(qv)
        return ydot, x, v, qo, qv, dp, dpv

    def _split(self, t, s, args):
        return self._split_kin(s, args, args.drive(t)[1])

    def damper_rhs(self, t, sd, args, kin):
        """Derivative of `sd = [X̂, V̂(, θ, H)]` (eq 21/22; the thermal states of
        docs/models.md §10 with self-heating) for the piston kinematics `kin`.

        With self-heating the dissipated power is the pressure drop times the flow through
        orifice and valve, ΔP·(Q_o + Q_v) = ΔP·A·ẏ (both see the same ΔP, eq 13/15), plus the
        seal friction's f_c·tanh(ẏ/v_f)·ẏ: incompressible oil stores nothing."""
        p = args.p
        args = self._at_temperature(t, sd, args)
        _, x, v, qo, qv, dp, dpv = self._split_kin(sd, args, kin[1])
        acc = (p.A_v * jnp.abs(dpv) - p.delta * v - p.k * (x + p.x_pre)) / p.m_v
        acc = seat_acceleration(x, v, acc)
        out = [v / args.x_ref, acc / args.v_ref]
        if args.th is not None:
            check_thermal_layout(sd, 2, args)
            out += thermal_rhs(sd, args, 2, dp * (qo + qv) + friction_power(args, kin))
        return jnp.stack(out)

    def damper_force(self, t, sd, args, kin):
        """F = A·ΔP (eq 13; incompressible, so no inertia term is carried) + §8 rig terms."""
        dp = self._split_kin(sd, self._at_temperature(t, sd, args), kin[1])[5]
        return add_rig_force(args.p.A * dp, args, kin)

    def valve_lifts(self, sd, args):
        return (args.x_ref * sd[0],)

    def valve_speed_scales(self, args):
        """Physical speed [m/s] of one unit of the scaled valve velocity state."""
        return (args.v_ref,)

    def outputs(self, t, s, args):
        y, ydot, _ = args.drive(t)
        fa = args if args.th is None else at_state_temperature(args, t, s, 2, self._ETA_FIELDS)
        _, x, v, qo, qv, dp, _ = self._split(t, s, fa)
        force = add_rig_force(args.p.A * dp, args, (y, ydot))
        out = dict(t=t, y=y, ydot=ydot, force=force, z=dp, x=x, xdot=v, q_orifice=qo,
                   q_valve=qv, work=s[-1] * args.work_scale)
        return extension_outputs(out, s, args, 2)

    def columns_for(self, args):
        return self.columns + extension_columns(args)
