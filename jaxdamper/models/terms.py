"""The terms every damper model shares (docs/models.md §8, §10), written once: the orifice
with compression/rebound coefficients (eq 33, figure 11), the rig's gas spring and seal
friction (§8), the oil's viscosity at its temperature (§8, Andrade), and the §10 terms —
casing compliance (β_eff), cavitation (chamber pressures clipped at the vapour pressure) and
self-heating (a thermal state). Each is off unless its parameters are set, and then absent
from the computation (a `None` in the model's args), so the paper's model is untouched.

M5 (`valve_flow`), M6 (`compressible`), M7 (`full`) and the quasi-static valve (`qs_valve`)
call these; a host (`jaxdamper.hosts`, `jaxdamper.vehicle`) gets them through its damper.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from jaxdamper.models.flow import orifice_flow
from jaxdamper.params import Params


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
