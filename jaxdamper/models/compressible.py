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
from jaxdamper.models.driven import prescribed_rhs
from jaxdamper.models.flow import orifice_flow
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


# ---- docs/models.md §10: casing compliance, cavitation, self-heating ---------------------------
def with_casing(p: Params) -> Params:
    """`p` with the oil's β replaced by β_eff = β + D_c/(t_c·E_c) (thin-walled casing, the
    paper's ref [8]; docs/models.md §10) and the casing fields cleared, so that a model built
    from it is, by construction, the model with β = β_eff. `p` itself without a casing."""
    if not p.has_casing:
        return p
    q = eqx.tree_at(lambda r: r.beta, p, p.beta_eff)
    return eqx.tree_at(lambda r: (r.D_c, r.t_c, r.E_c), q, (None, None, None),
                       is_leaf=lambda x: x is None)


def cavitation_args(p: Params):
    """(p₀, p_v) in gauge [Pa]: the chambers' pressure at rest (p_gas) and the vapour pressure
    p_vap − p_atm; None without `p_vap` (docs/models.md §10)."""
    if not p.has_cavitation:
        return None
    return (jnp.asarray(p.p_gas, float), p.p_vap - p.atmosphere)


def chamber_pressures(z, args):
    """Virtual chamber pressures π₁ = p₀ + z/(1+ζ), π₂ = p₀ − ζz/(1+ζ) [Pa, gauge] of the
    state z (eq 25: ζπ₁ + π₂ stays (1+ζ)p₀, as the two chambers' oil-volume balances say)."""
    p0, _ = args.cav
    zeta = args.p.zeta
    return p0 + z / (1.0 + zeta), p0 - zeta * z / (1.0 + zeta)


def chamber_z(z, args):
    """The pressure difference p₁ − p₂ the oil sees [Pa] for the state z (docs/models.md §10).

    Without cavitation z itself. With it, each chamber's pressure is p_i = max(π_i, p_v): a
    chamber whose oil-volume balance asks for less holds vapour, of volume β·V_i·(p_v − π_i),
    at the vapour pressure. Written as z + c₁ − c₂, c_i = max(p_v − π_i, 0), so that a p_vap
    that is never reached gives z to the last bit."""
    if args.cav is None:
        return z
    _, pv = args.cav
    pi1, pi2 = chamber_pressures(z, args)
    return z + jnp.maximum(pv - pi1, 0.0) - jnp.maximum(pv - pi2, 0.0)


def vapour_volume(z, args):
    """Vapour volume in the two chambers [m³]: β·V·c₁ + β·(V/ζ)·c₂ (0 without cavitation)."""
    if args.cav is None:
        return jnp.zeros_like(z)
    _, pv = args.cav
    p = args.p
    pi1, pi2 = chamber_pressures(z, args)
    return p.beta * p.V * (jnp.maximum(pv - pi1, 0.0)
                           + jnp.maximum(pv - pi2, 0.0) / p.zeta)


def thermal_args(p: Params):
    """(C_th, hA_th, T_amb, T0) of self-heating (docs/models.md §10), None without `C_th`."""
    return p.thermal() if p.has_heating else None


def oil_temperature(sd, args, n_base):
    """T [K] of the thermal state θ = T/T0 at index `n_base` of the damper's states."""
    return sd[n_base] * args.th[3]


def at_state_temperature(args, t, sd, n_base, fields=("D1c", "D1r")):
    """`args` with the laminar coefficients scaled by η(T)/η(T_ref) (Andrade, §8/§10) at the
    oil temperature: the thermal state when self-heating is on, else a recording's
    temperature column (`at_oil_temperature`)."""
    if args.th is None:
        return at_oil_temperature(args, t, fields)
    f = args.p.andrade_factor(oil_temperature(sd, args, n_base))
    return eqx.tree_at(lambda a: tuple(getattr(a, n) for n in fields), args,
                       tuple(getattr(args, n) * f for n in fields))


def thermal_rhs(sd, args, n_base, power):
    """[dθ/dt, dH/dt] of self-heating: C_th·dT/dt = P − hA_th·(T − T_amb), θ = T/T0, H the
    heat given to the ambient in units of f·ν (docs/models.md §10)."""
    C, hA, T_amb, T0 = args.th
    loss = hA * (oil_temperature(sd, args, n_base) - T_amb)
    return [(power - loss) / (C * T0), loss / args.work_scale]


def thermal_initial(args, n_base):
    """Initial damper states: zeros, θ = 1 (T = T0) when self-heating is on."""
    if args.th is None:
        return jnp.zeros(n_base)
    return jnp.concatenate([jnp.zeros(n_base), jnp.ones(1), jnp.zeros(1)])


def friction_power(args, kin):
    """Coulomb friction's dissipated power f_c·tanh(ẏ/v_f)·ẏ [W] (§8), 0 without rig terms."""
    if not args.rig:
        return 0.0
    p = args.p
    return p.f_c * jnp.tanh(kin[1] / p.v_f) * kin[1]


def check_thermal_layout(sd, n_base, args):
    """The damper's states must include the two thermal states when self-heating is on (a host
    that slices a fixed number of damper states would silently read past them)."""
    want = n_base + (2 if args.th is not None else 0)
    if sd.shape[0] < want:
        raise ValueError(f"the damper carries {want} states here (self-heating adds 2), got "
                         f"{sd.shape[0]}: this host does not support C_th")


def add_rig_force(force, args, kin):
    """`force` plus the gas spring and Coulomb friction of docs/models.md §8 (`Params.rig_force`),
    unless `args.rig` says they are switched off (then `force` itself, untouched)."""
    return force + args.p.rig_force(kin[0], kin[1]) if args.rig else force


def orifice_flow_by_sign(z, args):
    """Q_o(z) [m³/s] (eq 33) with the compression (z >= 0) or rebound (z < 0) coefficients
    `args.D1c, D2c` / `args.D1r, D2r` (figure 11's asymmetric orifice)."""
    D1 = jnp.where(z >= 0, args.D1c, args.D1r)
    D2 = jnp.where(z >= 0, args.D2c, args.D2r)
    return orifice_flow(z, D1, D2)


def at_oil_temperature(args, t, fields=("D1c", "D1r")):
    """`args` with its laminar coefficients (eq 16, ∝ η) scaled by η(T(t))/η when the input
    logs the oil temperature (a recording's `temperature(t)`, docs/models.md §8); else `args`."""
    temperature = getattr(args.drive, "temperature", None)
    if temperature is None:
        return args
    f = args.p.viscosity_factor(temperature(t))
    return eqx.tree_at(lambda a: tuple(getattr(a, n) for n in fields), args,
                       tuple(getattr(args, n) * f for n in fields))


class CompressibleModel(eqx.Module):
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

    def rhs(self, t, s, args):
        return prescribed_rhs(self, t, s, args)

    def outputs(self, t, s, args):
        y, ydot, yddot = args.drive(t)
        z, qo = self._flows(s, args if args.th is None else at_state_temperature(args, t, s, 1))
        force = add_rig_force(args.p.m * yddot + args.p.A * z, args, (y, ydot))
        out = dict(t=t, y=y, ydot=ydot, force=force, z=z, q_orifice=qo,
                   work=s[-1] * args.work_scale)
        return extension_outputs(out, s, args, 1)

    def columns_for(self, args):
        return self.columns + extension_columns(args)


def extension_outputs(out, s, args, n_base):
    """`out` plus the §10 columns: `vapour_volume` [m³] with cavitation, `temperature` [K] and
    `heat_lost` [J] with self-heating."""
    if args.cav is not None:
        out["vapour_volume"] = vapour_volume(args.xi * s[0], args)
    if args.th is not None:
        out["temperature"] = oil_temperature(s, args, n_base)
        out["heat_lost"] = s[n_base + 1] * args.work_scale
    return out


def extension_columns(args):
    cols = ()
    if args.cav is not None:
        cols += ("vapour_volume",)
    if args.th is not None:
        cols += ("temperature", "heat_lost")
    return cols
