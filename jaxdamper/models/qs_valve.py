"""M7 with a quasi-static valve: the limit m_v, δ → 0 of eq 22, for slow rig (dyno) inputs.

On a crank dyno at 1 Hz a shim or poppet valve whose natural frequency sqrt(k/m_v) is in the
kHz range follows the pressure instantly, so its lift is the static balance of eq 22,
X = max(A_v·z − k·X_c, 0)/k (compression valve, z > 0) and X_r = max(A_v,r·(−z) − k_r·X_c,r, 0)/k_r
(separate rebound valve, z < 0; with one symmetric valve, A_v·|z|). The oil stays compressible
(eq 36): ż = (1+ζ)/(βV)·(A·ẏ − Q_o(z) − Q_v), Q_v = sign(z)·R(X)·sqrt|z| (eq 14),
F = A·z (+ m·ÿ) plus the §8 gas spring and friction. One state instead of three (five), and no
valve-seat impacts, so an explicit solver takes few steps over a 10 s recording: this is what
makes a Levenberg–Marquardt fit with forward-mode Jacobians through the solve take seconds.
State `[Z, W]` as in M6 (Z = z/ξ, W the input's work in units of f·ν).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from jaxdamper.groups import scales
from jaxdamper.models.base import AbstractPrescribedDamper, prescribed_rhs
from jaxdamper.models.flow import valve_flow, valve_R
from jaxdamper.models.terms import add_rig_force, at_oil_temperature, orifice_flow_by_sign
from jaxdamper.params import Params

COMPLIANCE_LAWS = ("constant", "air", "air_m")
# the seal friction: tanh (smoothed sign), Dahl presliding, Dahl with a pressure-loaded lip,
# Dahl whose presliding deflection relaxes (a viscoelastic lip, docs/calibration.md §20)
QS_FRICTION_LAWS = ("tanh", "dahl", "dahl_p", "dahl_r")
DAHL_LAWS = QS_FRICTION_LAWS[1:]  # the laws with Dahl's presliding state: they read k_f
# the valve at its static lift, lagging it by tau = delta/k, or with opening/closing hysteresis
VALVE_LAWS = ("static", "lag", "hysteresis", "progressive")
_X_SCALE = 1.0e-3  # m: the lagged lifts are states in mm
P_ATM = 101_325.0  # Pa, the gauge pressures' zero
P_REF = 1.0e6  # Pa absolute: where `beta` is the compressibility with compliance="air"


def compressibility(z, p: Params, law: str = "constant"):
    """β [1/Pa] of the oil column at pressure difference z [Pa]: `p.beta`, or with entrained
    air (`law="air"`) p.beta·(P_REF/(p_atm + p_gas + |z|))² (docs/calibration.md §13), or
    with the exponent free (`law="air_m"`, §16) p.beta·(P_REF/(p_atm + p_gas + |z|))^m_air."""
    if law == "constant":
        return p.beta
    p_atm = P_ATM if p.p_atm is None else p.p_atm  # the §10 term when given
    m = p.m_air if law == "air_m" else 2
    return p.beta * (P_REF / (p_atm + p.p_gas + jnp.abs(z))) ** m


def seal_pressure(z, p: Params):
    """Gauge pressure [Pa] the rod seal holds (friction="dahl_p", docs/calibration.md §16):
    the rod-side (rebound) chamber's, p_gas − z (the reservoir feeds the compression chamber;
    z > 0 in compression draws the rod side down, z < 0 in rebound loads it), never below
    vacuum (−p_atm)."""
    p_atm = P_ATM if p.p_atm is None else p.p_atm
    return jnp.maximum(p.p_gas - z, -p_atm)


def seal_level(S, z, p: Params):
    """The pressure-loaded lip's Coulomb level [N] for Dahl state S (sign = direction):
    f_c (S ≥ 0, compression) or f_c_reb (S < 0; None = f_c) times
    1 + mu_p·p_seal/P_REF (the lip's contact load grows with the pressure behind it)."""
    f_reb = p.f_c if p.f_c_reb is None else p.f_c_reb
    level = jnp.where(S >= 0.0, p.f_c, f_reb)
    return level * (1.0 + p.mu_p * seal_pressure(z, p) / P_REF)


class QSArgs(eqx.Module):
    p: Params
    drive: eqx.Module
    xi: object
    work_scale: object
    D1c: object
    D2c: object
    D1r: object
    D2r: object
    f_scale: object = 1.0
    rig: bool = eqx.field(static=True, default=True)


class QuasiStaticValveModel(AbstractPrescribedDamper):
    """Compressible damper with quasi-static blow-off valve(s); `separate_valves=True` uses
    `Params.rebound` for z < 0 (otherwise one symmetric valve driven by |z|, as the paper).

    `friction="dahl"` (issue 18) replaces the seal friction's smoothed sign f_c·tanh(ẏ/v_f)
    by Dahl's presliding model, one more state F_f:
    dF_f/dt = k_f·(ẏ − |ẏ|·F_f/f_c) (Dahl 1968, exponent 1): a stiffness k_f [N/m] before the
    seal slides, F_f → f_c·sign(ẏ) over a displacement ~ f_c/k_f, whatever the speed (the step
    at velocity reversal of a slow dyno run, where a velocity law smears it over ±v_f). With
    `friction="tanh"` (default) the model is exactly the one before.

    `compliance="air"` (issue 18) makes the oil column's compressibility that of oil carrying
    a small volume of entrained air (isothermal ideal gas, volume ∝ 1/p, so dV/dp ∝ 1/p²):
    β(z) = β·(P_REF / (p_atm + p_gas + |z|))², the chamber under load at the reservoir's
    absolute pressure plus the pressure difference z. `beta` is then the compressibility at
    P_REF = 1 MPa absolute: no new constant, and the column stiffens at the stiff settings'
    higher pressures and at higher gas pressure, as the single-setting fits found (β 5·10⁻⁸
    at 3_3_24_24, 1.9·10⁻⁷ at 1_1_18_18). `compliance="constant"` (default): β as given.

    `valve="lag"` (issue 18, docs/calibration.md §14) keeps eq 22's damping and drops only the
    valve's mass: each valve's lift X is a state that follows its static lift X_s(z) with the
    time constant τ = δ/k, dX/dt = (k/δ)·(X_s(z) − X). While the valve opens (X_s > X > 0)
    this is eq 22 with m_v = 0 exactly, δ·Ẋ = A_v·z − k·(X + X_c); closing, the lift decays
    towards the seat exponentially instead of reaching it in finite time. Free `delta` /
    `reb_delta` then fit the lag. `valve="static"` (default): the model as before.

    `valve="hysteresis"` (issue 18, docs/calibration.md §15): a shim stack whose shims rub on
    each other opens at a higher pressure than it recloses. The valves' static lift (eq 22
    with m_v = δ = 0) is taken at z − P_h instead of z, P_h a state of Dahl's law in the
    pressure domain, dP_h/dt = ż − |ż|·P_h/p_hys: P_h → +p_hys while z rises, −p_hys while it
    falls (over a change of z of a few p_hys). The compression valve then cracks at
    z_c + p_hys and recloses at z_c − p_hys; the rebound valve (driven by −z) likewise, with
    one state for both (z falls through a rebound opening and rises through its closing).

    `valve="progressive"` (issue 18, §15): a knee of finite width. The static lift's
    max(u, 0), u = A_v·z − k·X_c, becomes the C¹ ramp r(u) = 0 for u ≤ −w,
    (u + w)²/(4w) for |u| < w, u for u ≥ w, w = A_v·p_knee: the valve starts lifting p_knee
    below its crack pressure and lifts at eq 22's full rate p_knee above it (a stack whose shims
    lift one after another); p_knee → 0 is the static valve.

    `friction="dahl_p"` (issue 18, docs/calibration.md §16): Dahl's law with a rod seal whose
    lip load grows with the pressure it holds. The state is friction="dahl"'s, bit for bit
    (F_d, dF_d/dt = k_f·(ẏ − |ẏ|·F_d/f_c)); its normalised presliding S = F_d/f_c sets the
    force F_f = L(S)·(1 + mu_p·p_seal/P_REF)·S, L = f_c in compression (S ≥ 0),
    f_c_reb in rebound (None: f_c), p_seal = p_gas − z the rod-side chamber's gauge pressure
    (`seal_pressure`): mu_p = 0 and f_c_reb = f_c are friction="dahl".

    `friction="dahl_r"` (issue 18, docs/calibration.md §20): Dahl's law whose presliding
    deflection relaxes at the rate r_f [1/s] (an elastomer lip is viscoelastic: held still,
    its stored deflection creeps out), dF_f/dt = k_f·(ẏ − |ẏ|·F_f/f_c) − r_f·F_f. At a
    constant speed v the seal's force settles at f_c·k_f|v|/(k_f|v| + r_f·f_c)·sign(v): f_c
    well above v* = r_f·f_c/k_f, falling towards 0 below it, so the force turns with the
    speed before the stroke reverses (Dahl's state cannot move while ẏ keeps its sign).
    r_f = 0 is friction="dahl" exactly (the same state, the same force).

    `compliance="air_m"` (§16): the entrained-air law with its exponent free,
    β(z) = β·(P_REF/(p_atm + p_gas + |z|))^m_air (m_air = 2: "air"; 1 + 1/n for a polytropic
    bubble of exponent n; m_air = 0: "constant")."""

    separate_valves: bool = eqx.field(static=True, default=False)
    friction: str = eqx.field(static=True, default="tanh")
    compliance: str = eqx.field(static=True, default="constant")
    valve: str = eqx.field(static=True, default="static")
    name = "quasi-static-valve"
    seats = ()
    columns = ("t", "y", "ydot", "force", "z", "x", "q_orifice", "q_valve")

    def __check_init__(self):
        if self.friction not in QS_FRICTION_LAWS:
            raise ValueError(f"friction={self.friction!r}: allowed are "
                             + ", ".join(f'"{c}"' for c in QS_FRICTION_LAWS))
        if self.valve not in VALVE_LAWS:
            raise ValueError(f"valve={self.valve!r}: allowed are "
                             + ", ".join(f'"{c}"' for c in VALVE_LAWS))
        if self.compliance not in COMPLIANCE_LAWS:
            raise ValueError(f"compliance={self.compliance!r}: allowed are "
                             + ", ".join(f'"{c}"' for c in COMPLIANCE_LAWS))

    @property
    def n_valves(self) -> int:
        return 2 if self.separate_valves else 1

    @property
    def n_state(self) -> int:
        """[Z, (F_f/f with Dahl), (lifts/_X_SCALE with valve="lag"), W]."""
        return (2 + (self.friction != "tanh")
                + (self.n_valves if self.valve == "lag" else 0) + (self.valve == "hysteresis"))

    @property
    def _i_lift(self) -> int:
        return 2 if self.friction != "tanh" else 1

    def make_args(self, p: Params, drive):
        s = scales(p)
        D1c, D2c = p.orifice_D(False)
        D1r, D2r = p.orifice_D(True)
        return QSArgs(p=p, drive=drive, xi=s.xi, work_scale=s.f * s.nu, D1c=D1c, D2c=D2c,
                      D1r=D1r, D2r=D2r, f_scale=s.f, rig=p.has_rig_terms)

    def initial_state(self, args):
        return jnp.zeros(self.n_state)

    def lifts(self, z, p: Params, ph=0.0):
        """Static valve lifts [m] (eq 22 with m_v = δ = 0) for pressure difference z [Pa],
        taken at z − `ph` (the hysteresis state P_h of valve="hysteresis"; 0 otherwise)."""
        zh = z - ph if self.valve == "hysteresis" else z
        if self.separate_valves:
            vc, vr = p.valve, p.rebound_valve
            xc = self._opening(vc.A_v * zh - vc.k * vc.x_pre, vc.A_v, p) / vc.k
            xr = self._opening(-vr.A_v * zh - vr.k * vr.x_pre, vr.A_v, p) / vr.k
            return (vc, xc), (vr, xr)
        v = p.valve
        za = jnp.abs(z) - jnp.sign(z) * ph if self.valve == "hysteresis" else jnp.abs(z)
        return ((v, self._opening(v.A_v * za - v.k * v.x_pre, v.A_v, p) / v.k),)

    def _opening(self, u, A_v, p: Params):
        """k·X of eq 22's static balance for the net opening force u = A_v·z − k·X_c [N]:
        max(u, 0), or with valve="progressive" the C¹ ramp of width 2·A_v·p_knee."""
        if self.valve != "progressive":
            return jnp.maximum(u, 0.0)
        w = A_v * p.p_knee
        return jnp.where(u >= w, u, jnp.where(u > -w, (u + w) ** 2 / (4.0 * w), 0.0))

    def _p_hys_state(self, sd, args):
        """P_h [Pa] (valve="hysteresis"), else 0."""
        return args.xi * sd[self._i_lift] if self.valve == "hysteresis" else 0.0

    def _flows(self, sd, args):
        p = args.p
        z = args.xi * sd[0]
        qo = orifice_flow_by_sign(z, args)
        lifts = self.lifts(z, p, self._p_hys_state(sd, args))
        if self.valve == "lag":  # the lifts are states (never below the seat)
            i = self._i_lift
            lifts = tuple((v, jnp.maximum(_X_SCALE * sd[i + j], 0.0))
                          for j, (v, _) in enumerate(lifts))
        R = sum(valve_R(v, x, p.rho) for v, x in lifts)
        return z, qo, valve_flow(z, R), lifts

    def _lift_rates(self, sd, z, p):
        """dX/dt = (k/δ)(X_s(z) − X) per valve, in state units (valve="lag")."""
        i = self._i_lift
        return [(v.k / v.delta) * (xs / _X_SCALE - sd[i + j])
                for j, (v, xs) in enumerate(self.lifts(z, p))]

    def damper_rhs(self, t, sd, args, kin):
        """ż (eq 36) with the valve at its static lift, for piston kinematics `kin`."""
        p = args.p
        z, qo, qv, _ = self._flows(sd, at_oil_temperature(args, t))
        beta = compressibility(z, p, self.compliance)
        dz = (1.0 + p.zeta) / (beta * p.V) * (p.A * kin[1] - qo - qv)
        out = [dz / args.xi]
        if self.friction != "tanh":  # Dahl: dF_f/dt = k_f (ẏ − |ẏ| F_f / f_c), F_f = f·S
            ff = args.f_scale * sd[1]
            dff = p.k_f * (kin[1] - jnp.abs(kin[1]) * ff / p.f_c)
            if self.friction == "dahl_r":  # the lip's deflection relaxes (§20)
                dff = dff - p.r_f * ff
            out.append(dff / args.f_scale)
        if self.valve == "lag":
            out.extend(self._lift_rates(sd, z, p))
        if self.valve == "hysteresis":  # Dahl in the pressure domain: P_h → ±p_hys
            ph = self._p_hys_state(sd, args)
            out.append((dz - jnp.abs(dz) * ph / p.p_hys) / args.xi)
        return jnp.stack(out)

    def damper_force(self, t, sd, args, kin):
        """F = A·z + m·ÿ + the §8 gas spring and friction (Dahl's state F_f instead of
        f_c·tanh(ẏ/v_f) with `friction="dahl"`)."""
        p = args.p
        f = p.A * (args.xi * sd[0]) + p.m * kin[2]
        if self.friction in ("dahl", "dahl_r"):
            gas = p.rig_force(kin[0], kin[1]) - p.f_c * jnp.tanh(kin[1] / p.v_f)
            return f + gas + args.f_scale * sd[1]
        if self.friction == "dahl_p":  # F_f = L(S)·(1 + mu_p·p_seal/P_REF)·S, S = F_dahl/f_c
            gas = p.rig_force(kin[0], kin[1]) - p.f_c * jnp.tanh(kin[1] / p.v_f)
            s_dahl = args.f_scale * sd[1] / p.f_c
            return f + gas + seal_level(s_dahl, args.xi * sd[0], p) * s_dahl
        return add_rig_force(f, args, kin)

    def valve_lifts(self, sd, args):
        if self.valve == "lag":
            return tuple(jnp.maximum(_X_SCALE * sd[self._i_lift + j], 0.0)
                         for j in range(self.n_valves))
        return tuple(x for _, x in self.lifts(args.xi * sd[0], args.p,
                                               self._p_hys_state(sd, args)))

    def rhs(self, t, s, args):
        return prescribed_rhs(self, t, s, args)

    def outputs(self, t, s, args):
        kin = args.drive(t)
        z, qo, qv, lifts = self._flows(s, at_oil_temperature(args, t))
        x = sum(x for _, x in lifts)
        return dict(t=t, y=kin[0], ydot=kin[1], force=self.damper_force(t, s, args, kin), z=z,
                    x=x, q_orifice=qo, q_valve=qv, work=s[-1] * args.work_scale)
