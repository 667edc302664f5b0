"""The damper in a quarter-car (docs/models.md §8): one right-hand side for the vehicle, any damper
model inside it, the Wk filter and the integrals the ride metrics need.

Coordinates are deviations from static equilibrium (gravity, the spring preload and a gas
spring's static force cancel):

    m_s·z̈_s = −k_s·(z_s − z_u) + r_m·(F − F₀)
    m_u·z̈_u =  k_s·(z_s − z_u) − r_m·(F − F₀) + (F_c − F_st)
    F_c     = max(F_st + k_t·(z_r − z_u) + c_t·(ż_r − ż_u), 0)     tyre contact force ≥ 0

with F_st = (m_s + m_u)·g the static wheel load, F the damper force for the damper's own
kinematics y = r_m·(z_u − z_s), ẏ, ÿ (force-driven use) and F₀ its value at rest (the gas
spring's A_rod·p_gas; 0 without rig terms). The force on each mass is r_m·F by virtual work,
F·ẏ = r_m·F·(ż_u − ż_s).

Sign: y > 0 is the damper's compression (wheel moving up towards the body), the convention
of the damper models themselves (z = p₁ − p₂ > 0 and the `d`/`l` orifice and compression valve
in compression, `d_reb`/rebound valve in rebound, `Params.rig_force`'s "y > 0 = rod moving
in"). docs/models.md §8 writes y = r_m·(z_s − z_u); with that sign a rebound orifice would work in
compression, so the magnitude is §8's and the sign the models' (docs/vehicle.md).

ÿ is needed only by the inertia term m·ÿ of eq 7/35/38. Every damper force is affine in ÿ,
F = F_a + m_eff·ÿ, so ÿ = r_m(z̈_u − z̈_s) is solved in closed form, no algebraic loop:
ÿ = (B − C·F_a)/(1 + C·m_eff), C = r_m²(1/m_s + 1/m_u), B = r_m·(z̈_u − z̈_s)|_{F=0} (+ C·F₀);
m_eff is read off the damper as F(ÿ=1) − F(ÿ=0).

State `[z_s, ż_s, z_u, ż_u, damper states…, 8 Wk states, integrals…(, T follower)]`: the
damper's states are exactly those of its `damper_rhs` (valve seats keep their exact semantics
through `SeatedSolver`, with the seat indices shifted by the 4 vehicle states), its two thermal
states θ = T/T0 and H included when the damper heats itself (`C_th`, docs/models.md §10); the
Wk states are the ISO 2631-1 filter of `iso2631.py` driven by z̈_s; the integrals
(`INTEGRALS`) are integrated by the solver to its tolerance, so the metrics come from the
integration, not from a sample grid. With self-heating one more state follows: a running-maximum
follower of θ (`T_PEAK_RATE`, from t_meas on) for the peak oil temperature. The layout after
the vehicle's 4 states is read from the end of the state vector (`layout`), so the damper's
states may be as many as its `initial_state` says.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax.numpy as jnp

from jaxdamper.models import registry as _registry
from jaxdamper.models.coupling import (
    AbstractHost,
    damper_initial,
    damper_temperature,
    force_split,
    tyre_contact,
)
from jaxdamper.params import Params
from jaxdamper.vehicle.iso2631 import N_WK, wk_rhs

__all__ = ["VehicleParams", "VEHICLE_FIELDS", "VEHICLE_UNITS", "GRAVITY", "DAMPER_MODELS",
           "QuarterCar", "quarter_car", "INTEGRALS",
           "split_changes", "replace_vehicle"]

GRAVITY = 9.80665  # m/s^2 (standard gravity)


class VehicleParams(eqx.Module):
    """Quarter-car parameters (docs/models.md §8 names), SI. Defaults: one corner of a heavy truck
    or bus drive axle (docs/vehicle.md gives the sources and why it suits the reference damper):

    **Fields:** `m_s` sprung mass [kg] (body share of the corner), `m_u` unsprung mass [kg]
    (half axle, twin wheels, brake), `k_s` suspension spring [N/m], `k_t` tyre vertical
    stiffness [N/m] (twin tyres), `c_t` tyre damping [N·s/m], `r_m` motion ratio [–] (damper
    travel per unit wheel travel).
    """

    m_s: Any = 4500.0
    m_u: Any = 500.0
    k_s: Any = 4.0e5
    k_t: Any = 2.0e6
    c_t: Any = 2.0e3
    r_m: Any = 1.0

    def __check_init__(self):
        from jaxdamper.params import check_physical_ranges, check_value

        for name in VEHICLE_FIELDS:
            check_value(name, getattr(self, name), "nonneg" if name == "c_t" else "pos")
        check_physical_ranges(self, VEHICLE_FIELDS)

    @property
    def static_load(self):
        """F_st = (m_s + m_u)·g [N], the static wheel load."""
        return (self.m_s + self.m_u) * GRAVITY


VEHICLE_FIELDS = ("m_s", "m_u", "k_s", "k_t", "c_t", "r_m")
VEHICLE_UNITS = dict(m_s="kg", m_u="kg", k_s="N/m", k_t="N/m", c_t="N s/m", r_m="1")


def replace_vehicle(v: VehicleParams, changes) -> VehicleParams:
    kw = {n: getattr(v, n) for n in VEHICLE_FIELDS}
    for k, val in changes.items():
        if k not in VEHICLE_FIELDS:
            raise ValueError(f"unknown vehicle parameter {k!r}: allowed are "
                             f"{', '.join(VEHICLE_FIELDS)}")
        kw[k] = val
    return VehicleParams(**kw)


def split_changes(changes):
    """Split a flat `name = value` mapping into (vehicle changes, damper changes)."""
    veh = {k: v for k, v in changes.items() if k in VEHICLE_FIELDS}
    dmp = {k: v for k, v in changes.items() if k not in VEHICLE_FIELDS}
    return veh, dmp


DAMPER_MODELS = _registry.DAMPER_MODELS


def damper_model(name: str, separate_valves: bool = False):
    """The damper object for a model name (`DAMPER_MODELS`, `jaxdamper.models.registry`)."""
    return _registry.damper_model(name, separate_valves=separate_valves)


# ---- the coupled model -----------------------------------------------------------------------
INTEGRALS = (
    "acc2",        # ∫ z̈_s² dt                       [m²/s³]
    "acc_wk2",     # ∫ a_wk² dt                      [m²/s³]
    "tyre2",       # ∫ ((F_c − F_st)/F_st)² dt       [s]
    "travel2",     # ∫ (z_s − z_u)² dt               [m²·s]
    "w_damper",    # ∫ (F − F₀)·ẏ dt, work done on the damper [J]
    "w_tyre",      # ∫ (F_c − F_st)·(ż_r − ż_u) dt, work done on the tyre [J]
    "w_road",      # ∫ (F_c − F_st)·ż_r dt, work done by the road [J]
    "d_tyre",      # ∫ c_t·(ż_r − ż_u)² dt while in contact, tyre damping dissipation [J]
    "lift",        # ∫ max(−F_raw, 0)/F_st dt, lift-off impulse ratio [s]
    "travel_max",  # running maximum of |z_s − z_u| from t_meas on (peak follower) [m]
)
# Rate of the running-maximum follower m' = K·max(|travel| − m, 0) (t >= t_meas): it lags a
# sinusoidal peak by ≈ A·ω²/(2K²), 0.12 % of the amplitude at the 11 Hz wheel hop; its
# eigenvalue −K stays below the valve's −δ/m_v = −5000 1/s, so it does not limit the step.
PEAK_RATE = 2000.0
# Rate of the oil-temperature peak follower θ_max' = K·max(θ − θ_max, 0) (t >= t_meas), θ = T/T0:
# it starts at 0 and reaches θ(t_meas) within ~20 ms, then lags a rising temperature by Ṫ/K
# (5e-4 K at 1 K/s); the oil's temperature changes far more slowly than that.
T_PEAK_RATE = 2000.0
N_VEH = 4


class QuarterCarArgs(eqx.Module):
    veh: VehicleParams
    dargs: Any
    road: Any
    F_st: Any
    F_rest: Any   # damper force at rest (gas spring), carried by the spring preload
    t_meas: Any   # start of the metrics window [s] (the travel maximum is taken from here)


class QuarterCar(AbstractHost):
    """The quarter-car with `damper` (any `AbstractDamperModel` of
    `jaxdamper.models.registry`) inside.

    A host (`jaxdamper.models.coupling.AbstractHost`: `make_args`, `initial_state`, `rhs`,
    `outputs`, `seats`, `columns`), so `jaxdamper.vehicle.solve.solve_vehicle` integrates it
    with the solver core of `jaxdamper.solve` and the same seat treatment.
    """

    damper: Any
    N_HOST = N_VEH
    name = "quarter-car"
    columns = ("t", "z_s", "z_u", "road", "travel", "damper_force", "tyre_force",
               "body_acc", "body_acc_wk", "damper_velocity", "ydot_s", "ydot_u")

    @property
    def i_wk(self) -> int:
        """Index of the first Wk state without self-heating (`layout` for any damper)."""
        return N_VEH + self.n_damper

    @property
    def i_int(self) -> int:
        """Index of the first integral without self-heating (`layout` for any damper)."""
        return self.i_wk + N_WK

    @property
    def n_state(self) -> int:
        """States without self-heating (with it: + 2 thermal states + the T follower)."""
        return self.i_int + len(INTEGRALS)

    @staticmethod
    def layout(n: int, heated: bool) -> tuple:
        """(i_wk, i_int, i_tmax) for a state vector of length `n`: the first Wk state, the
        first integral and the temperature follower (None without self-heating)."""
        i_tmax = n - 1 if heated else None
        i_int = n - len(INTEGRALS) - (1 if heated else 0)
        return i_int - N_WK, i_int, i_tmax

    @staticmethod
    def heated(args) -> bool:
        """Whether the damper heats itself (its args carry the thermal parameters)."""
        return getattr(args.dargs, "th", None) is not None

    def make_args(self, vehicle: VehicleParams, params: Params, road,
                  t_meas=0.0) -> QuarterCarArgs:
        dargs = self.damper.make_args(params, None)
        zero = jnp.zeros(())
        sd0 = damper_initial(self.damper, dargs)
        F_rest = self.damper.damper_force(zero, sd0, dargs, (zero, zero, zero))
        return QuarterCarArgs(veh=vehicle, dargs=dargs, road=road, F_st=vehicle.static_load,
                              F_rest=F_rest, t_meas=jnp.asarray(t_meas, dtype=float))

    def initial_state(self, args):
        # at rest in static equilibrium on the road height at t = 0 (roads start flat)
        h0, _ = args.road(jnp.zeros(()))
        if not self.heated(args):
            s = jnp.zeros(self.n_state)
            return s.at[0].set(h0).at[2].set(h0)
        sd0 = damper_initial(self.damper, args.dargs)
        head = jnp.zeros(N_VEH).at[0].set(h0).at[2].set(h0)
        return jnp.concatenate([head, sd0, jnp.zeros(N_WK + len(INTEGRALS) + 1)])

    def _parts(self, t, s, args):
        """Everything the right-hand side and the output columns need, as a dict."""
        v = args.veh
        zs, vs, zu, vu = s[0], s[1], s[2], s[3]
        sd = s[N_VEH:self.layout(s.shape[0], self.heated(args))[0]]
        zr, vr = args.road(t)
        travel, dtravel = zs - zu, vs - vu
        y, ydot = -v.r_m * travel, -v.r_m * dtravel       # compression positive
        F_raw, Fc = tyre_contact(args.F_st, v.k_t, v.c_t, zr - zu, vr - vu)
        contact = F_raw > 0.0
        Fdyn = Fc - args.F_st
        spring = v.k_s * travel
        # damper force is affine in yddot: F = Fa + m_eff*yddot (closed form, no loop)
        Fa, m_eff = force_split(self.damper, t, sd, args.dargs, y, ydot)
        B = v.r_m * ((spring + Fdyn) / v.m_u + spring / v.m_s)
        C = v.r_m**2 * (1.0 / v.m_s + 1.0 / v.m_u)
        yddot = (B - C * (Fa - args.F_rest)) / (1.0 + C * m_eff)
        F = Fa + m_eff * yddot
        Fn = F - args.F_rest
        a_s = (-spring + v.r_m * Fn) / v.m_s
        a_u = (spring - v.r_m * Fn + Fdyn) / v.m_u
        return dict(zs=zs, vs=vs, zu=zu, vu=vu, sd=sd, zr=zr, vr=vr, travel=travel, y=y,
                    ydot=ydot, yddot=yddot, F=F, Fn=Fn, Fc=Fc, F_raw=F_raw, Fdyn=Fdyn,
                    contact=contact, a_s=a_s, a_u=a_u)

    def rhs(self, t, s, args):
        q = self._parts(t, s, args)
        v = args.veh
        heated = self.heated(args)
        i_wk, i_int, i_tmax = self.layout(s.shape[0], heated)
        dsd = self.damper.damper_rhs(t, q["sd"], args.dargs, (q["y"], q["ydot"], q["yddot"]))
        dwk, a_wk = wk_rhs(s[i_wk:i_int], q["a_s"])
        de = q["vr"] - q["vu"]
        ints = jnp.stack([
            q["a_s"] ** 2,
            a_wk**2,
            (q["Fdyn"] / args.F_st) ** 2,
            q["travel"] ** 2,
            q["Fn"] * q["ydot"],
            q["Fdyn"] * de,
            q["Fdyn"] * q["vr"],
            jnp.where(q["contact"], v.c_t * de * de, 0.0),
            jnp.maximum(-q["F_raw"], 0.0) / args.F_st,
            jnp.where(t >= args.t_meas, PEAK_RATE * jnp.maximum(
                jnp.abs(q["travel"]) - s[i_int + len(INTEGRALS) - 1], 0.0), 0.0),
        ])
        veh = jnp.stack([q["vs"], q["a_s"], q["vu"], q["a_u"]])
        if not heated:
            return jnp.concatenate([veh, dsd, dwk, ints])
        theta = damper_temperature(q["sd"], args.dargs) / args.dargs.th[3]
        dtmax = jnp.where(t >= args.t_meas,
                          T_PEAK_RATE * jnp.maximum(theta - s[i_tmax], 0.0), 0.0)
        return jnp.concatenate([veh, dsd, dwk, ints, dtmax[None]])

    def outputs(self, t, s, args):
        q = self._parts(t, s, args)
        heated = self.heated(args)
        i_wk, i_int, i_tmax = self.layout(s.shape[0], heated)
        _, a_wk = wk_rhs(s[i_wk:i_int], q["a_s"])
        out = dict(t=t, z_s=q["zs"], z_u=q["zu"], road=q["zr"], travel=q["travel"],
                   damper_force=q["F"], tyre_force=q["Fc"], body_acc=q["a_s"],
                   body_acc_wk=a_wk, damper_velocity=q["ydot"], ydot_s=q["vs"], ydot_u=q["vu"],
                   road_rate=q["vr"], wheel_acc=q["a_u"])
        lifts = self.damper.valve_lifts(q["sd"], args.dargs)
        if lifts:
            out["valve_lift"] = lifts[0]
        for i, name in enumerate(INTEGRALS):
            out["int_" + name] = s[i_int + i]
        if heated:
            # docs/models.md §10: the oil temperature [K], the heat given to the ambient [J]
            # and the running peak of the temperature from t_meas on [K]
            out["temperature"] = damper_temperature(q["sd"], args.dargs)
            out["heat_lost"] = q["sd"][-1] * args.dargs.work_scale
            out["temperature_peak"] = s[i_tmax] * args.dargs.th[3]
            out["temperature_initial"] = args.dargs.th[3] + 0.0 * t   # T0
        return out


def quarter_car(damper_model_name: str = "full", separate_valves: bool = False) -> QuarterCar:
    """The coupled model with the named damper (`DAMPER_MODELS`)."""
    return QuarterCar(damper=damper_model(damper_model_name, separate_valves))
