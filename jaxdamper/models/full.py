"""M7: the full model, compressible oil with valve dynamics (section 4.4, eq 36–40).

Physical form (eq 36/37), state `[Z, X̂, V̂, W]` with one symmetric valve or
`[Z, X̂_c, V̂_c, X̂_r, V̂_r, W]` with separate compression and rebound valves:

* Z = z/ξ, z = p₁ − p₂ [Pa];  ż = (1+ζ)/(βV)·(A·ẏ − Q_o(z) − Q_v)
* X̂ = X/x_ref, V̂ = Ẋ/(x_ref·ω_v) with x_ref = A_v·ξ/k (valve travel under pressure ξ) and
  ω_v = sqrt(k/m_v); open valve: m_v·Ẍ = A_v|z| − δẊ − k(X + X_c), seat as in `seat.py`
* Q_v = sign(z)·R(X)·sqrt|z| (eq 14), F = A·z (+ m·ÿ when m > 0, eq 38)
* W = ∫F·ẏ dt in units of f·ν (the work done by the input, for the energy per cycle).

Scaling the states this way makes one absolute tolerance meaningful for every component.
With separate valves, valve i is pushed by A_v,i·max(±z, 0) and passes flow either way while
open; with equal parameters and valves that reseat before z changes sign (the normal case)
this is the symmetric model.

Dimensionless form (eq 39/40), `DimensionlessFullModel`: τ = t/T, state `[Z, Ĥ, Ĥ′, W]` with
Ĥ = c2·H and Ĥ′ = sqrt(c2)·H′ (the same scaling as above, expressed in the groups):
Z′ = Y′ − sign Z·(sqrt(1+|Z|) − 1) − c4·(c5H/(1+c5H))·H·sign Z·sqrt|Z|,
H″ = |Z| − c1·H′ − c2·H − c3 while open.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from jaxdamper.groups import DimensionlessParams, scales
from jaxdamper.models.base import AbstractModel, AbstractPrescribedDamper
from jaxdamper.models.flow import safe_sqrt_abs, valve_flow, valve_R
from jaxdamper.models.seat import seat_acceleration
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


class FullArgs(eqx.Module):
    p: Params
    drive: eqx.Module
    xi: object
    work_scale: object
    D1c: object
    D2c: object
    D1r: object
    D2r: object
    x_ref: tuple
    v_ref: tuple
    rig: bool = eqx.field(static=True, default=True)
    # docs/models.md §10 terms; None = off (the computation then does not contain them at all)
    cav: object = None
    th: object = None
    e_seat: object = None


class FullModel(AbstractPrescribedDamper):
    """M7 in physical units (eq 36/37). `separate_valves=True` uses `Params.rebound`."""

    separate_valves: bool = eqx.field(static=True, default=False)
    name = "full"
    columns = ("t", "y", "ydot", "force", "z", "x", "xdot", "q_orifice", "q_valve")

    @property
    def n_state(self):
        return 6 if self.separate_valves else 4

    @property
    def seats(self):
        return ((1, 2), (3, 4)) if self.separate_valves else ((1, 2),)

    def valves(self, p: Params):
        return (p.valve, p.rebound_valve) if self.separate_valves else (p.valve,)

    @property
    def n_base(self):
        """Damper states without the thermal ones: Z and (X̂, V̂) per valve."""
        return self.n_state - 1

    def make_args(self, p: Params, drive):
        p = with_casing(p)
        s = scales(p)
        D1c, D2c = p.orifice_D(False)
        D1r, D2r = p.orifice_D(True)
        vs = self.valves(p)
        x_ref = tuple(v.A_v * s.xi / v.k for v in vs)
        v_ref = tuple(xr * jnp.sqrt(v.k / v.m_v) for xr, v in zip(x_ref, vs))
        return FullArgs(p=p, drive=drive, xi=s.xi, work_scale=s.f * s.nu, D1c=D1c, D2c=D2c,
                        D1r=D1r, D2r=D2r, x_ref=x_ref, v_ref=v_ref, rig=p.has_rig_terms,
                        cav=cavitation_args(p), th=thermal_args(p),
                        e_seat=p.e_seat if p.has_bounce else None)

    def initial_state(self, args):
        if args.th is None:
            return jnp.zeros(self.n_state)
        return jnp.concatenate([thermal_initial(args, self.n_base), jnp.zeros(1)])

    def _valve_states(self, s, args):
        n = len(args.x_ref)
        xs = [args.x_ref[i] * s[1 + 2 * i] for i in range(n)]
        vs = [args.v_ref[i] * s[2 + 2 * i] for i in range(n)]
        return xs, vs

    def _flows(self, s, args):
        p = args.p
        z = chamber_z(args.xi * s[0], args)
        qo = orifice_flow_by_sign(z, args)
        xs, vs = self._valve_states(s, args)
        R = sum(valve_R(v, x, p.rho) for v, x in zip(self.valves(p), xs))
        qv = valve_flow(z, R)
        return z, qo, qv, xs, vs

    def damper_rhs(self, t, sd, args, kin):
        """Derivative of the damper's own states `sd = [Z, X̂, V̂(, X̂_r, V̂_r)]` (eq 36/37) for
        the piston kinematics `kin = (y, ẏ, ÿ)`: prescribed by an input (`rhs`) or computed
        by a vehicle that carries the damper (force-driven use)."""
        p = args.p
        _, ydot, _ = kin
        z, qo, qv, xs, vs = self._flows(sd, at_state_temperature(args, t, sd, self.n_base))
        dz = (1.0 + p.zeta) / (p.beta * p.V) * (p.A * ydot - qo - qv)
        out = [dz / args.xi]
        if self.separate_valves:
            pushes = (jnp.maximum(z, 0.0), jnp.maximum(-z, 0.0))
        else:
            pushes = (jnp.abs(z),)
        for i, (valve, x, v, push) in enumerate(zip(self.valves(p), xs, vs, pushes)):
            acc = (valve.A_v * push - valve.delta * v - valve.k * (x + valve.x_pre)) / valve.m_v
            acc = seat_acceleration(x, v, acc)
            out += [v / args.x_ref[i], acc / args.v_ref[i]]
        if args.th is not None:
            check_thermal_layout(sd, self.n_base, args)
            out += thermal_rhs(sd, args, self.n_base, z * (qo + qv) + friction_power(args, kin))
        return jnp.stack(out)

    def damper_force(self, t, sd, args, kin):
        """Force the damper exerts, F = A·z (+ m·ÿ, eq 38) + gas spring and friction (§8)."""
        z = chamber_z(args.xi * sd[0], args)
        return add_rig_force(args.p.A * z + args.p.m * kin[2], args, kin)

    def valve_speed_scales(self, args):
        """Physical speed [m/s] of one unit of each valve's scaled velocity state."""
        return tuple(args.v_ref)

    def valve_lifts(self, sd, args):
        """Valve lifts X [m], one per valve (for the metrics of `metrics.py`)."""
        return tuple(self._valve_states(sd, args)[0])

    def outputs(self, t, s, args):
        p = args.p
        y, ydot, yddot = args.drive(t)
        fa = args if args.th is None else at_state_temperature(args, t, s, self.n_base)
        z, qo, qv, xs, vs = self._flows(s, fa)
        force = add_rig_force(p.A * z + p.m * yddot, args, (y, ydot))
        out = dict(t=t, y=y, ydot=ydot, force=force, z=z, x=xs[0], xdot=vs[0],
                   q_orifice=qo, q_valve=qv, work=s[-1] * args.work_scale)
        if self.separate_valves:
            out.update(x_rebound=xs[1], xdot_rebound=vs[1])
        return extension_outputs(out, s, args, self.n_base)

    def columns_for(self, args):
        return self.columns + extension_columns(args)


class ScaledDrive(eqx.Module):
    """A physical input seen in dimensionless time: Y(τ) = y(Tτ)/ν, Y′ = T·ẏ/ν, Y″ = T²·ÿ/ν."""

    drive: eqx.Module
    T: object
    nu: object

    def __call__(self, tau):
        y, yd, ydd = self.drive(self.T * tau)
        return y / self.nu, self.T * yd / self.nu, self.T**2 * ydd / self.nu


class DimensionlessArgs(eqx.Module):
    g: DimensionlessParams
    drive: ScaledDrive


class DimensionlessFullModel(AbstractModel):
    """M7 in the dimensionless form of eq 39/40 (time τ, columns tau,Y,dY,G,Z,H,dH)."""

    name = "full-dimensionless"
    n_state = 4
    seats = ((1, 2),)
    columns = ("tau", "Y", "dY", "G", "Z", "H", "dH")

    def make_args(self, g: DimensionlessParams, drive):
        return DimensionlessArgs(g=g, drive=ScaledDrive(drive, g.T, g.nu))

    def initial_state(self, args):
        return jnp.zeros(4)

    @staticmethod
    def _unpack(s, g):
        rc2 = jnp.sqrt(g.c2)
        return s[0], s[1] / g.c2, s[2] / rc2

    def rhs(self, tau, s, args):
        g = args.g
        _, dY, _ = args.drive(tau)
        Z, H, dH = self._unpack(s, g)
        Hp = jnp.maximum(H, 0.0)
        sgn = jnp.sign(Z)
        valve = g.c4 * (g.c5 * Hp / (1.0 + g.c5 * Hp)) * Hp * sgn * safe_sqrt_abs(Z)
        dZ = dY - sgn * (jnp.sqrt(1.0 + jnp.abs(Z)) - 1.0) - valve
        ddH = seat_acceleration(H, dH, jnp.abs(Z) - g.c1 * dH - g.c2 * H - g.c3)
        return jnp.stack([dZ, dH * g.c2, ddH * jnp.sqrt(g.c2), Z * dY])

    def outputs(self, tau, s, args):
        Y, dY, _ = args.drive(tau)
        Z, H, dH = self._unpack(s, args.g)
        return dict(tau=tau, Y=Y, dY=dY, G=Z, Z=Z, H=H, dH=dH, work=s[-1])
