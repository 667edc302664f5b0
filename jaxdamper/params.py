"""Physical parameters of the damper (docs/models.md §1), as immutable pytrees.

Every field is SI. Defaults are the reconstructed Table 1 reference set (docs/models.md §4).
Parameters are validated when they are built from concrete numbers; inside `jit`, `vmap`
or `grad` the same class carries tracers and is not re-validated.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Optional

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

# Allowed ranges: "pos" > 0, "nonneg" >= 0, "angle" in (0, pi/2].
_VALVE_RULES = {
    "m_v": "pos",
    "delta": "nonneg",
    "k": "pos",
    "x_pre": "nonneg",
    "A_v": "pos",
    "d_v": "pos",
    "alpha": "angle",
    "C_v": "pos",
    "gamma": "pos",
}

_RULES = {
    "eta": "pos",
    "rho": "pos",
    "beta": "pos",
    "zeta": "pos",
    "V": "pos",
    "A": "pos",
    "m": "nonneg",
    "f_c": "nonneg",
    "d": "pos",
    "l": "pos",
    "c_h": "nonneg",
    "d_b": "pos",
    "l_b": "pos",
    "f_crit": "pos",
    "backlash": "nonneg",
    "d_reb": "pos",
    "l_reb": "pos",
    # docs/models.md §8 (rig terms; p_gas = A_rod = eta_T = 0 switch them off)
    "p_gas": "nonneg",
    "A_rod": "nonneg",
    "V_gas": "pos",
    "n_gas": "pos",
    "v_f": "pos",
    "eta_T": "nonneg",
    "T_ref": "pos",
    "E_eta": "nonneg",
    "k_f": "pos",
    "p_hys": "pos",
    "mu_p": "nonneg",
    "r_f": "nonneg",
    "f_c_reb": "nonneg",
    "m_air": "nonneg",
    "p_knee": "pos",
    # docs/models.md §10 (what the paper leaves for later; None / e_seat = 0 switch them off)
    "e_seat": "nonneg",
    "D_c": "pos",
    "t_c": "pos",
    "E_c": "pos",
    "p_vap": "nonneg",
    "p_atm": "pos",
    "C_th": "pos",
    "hA_th": "nonneg",
    "T_amb": "pos",
    "T0": "pos",
    **_VALVE_RULES,
}

_ALLOWED_TEXT = {
    "pos": "a finite number > 0",
    "nonneg": "a finite number >= 0",
    "angle": "an angle in (0, pi/2] rad",
}


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def check_value(name: str, value, rule: str) -> None:
    """Raise `ValueError` naming `name` if a concrete `value` breaks `rule`."""
    if value is None or not _is_concrete(value):
        return
    arr = np.asarray(value, dtype=float)
    ok = np.isfinite(arr)
    if rule == "pos":
        ok &= arr > 0
    elif rule == "nonneg":
        ok &= arr >= 0
    elif rule == "angle":
        ok &= (arr > 0) & (arr <= math.pi / 2 + 1e-12)
    if not np.all(ok):
        bad = arr[~ok] if arr.ndim else arr
        raise ValueError(f"parameter {name}={float(np.ravel(bad)[0])!r} is invalid: "
                         f"must be {_ALLOWED_TEXT[rule]}")


# Physical ranges (issue 11), on top of the sign rules: generous bounds of what a damper can
# have (unit in the message), chosen so that every derived coefficient of eq 16/17 and every
# scale of eq 39/40 stays representable in float64: d = 1e-100 m would make D1 = 128ηl/(πd⁴)
# overflow. Relations between parameters (an orifice narrower than its piston) follow below.
_RANGES = {
    "eta": (1e-9, 1e6, "Pa s"), "rho": (1e-6, 1e6, "kg/m^3"), "beta": (1e-20, 1e-2, "1/Pa"),
    "zeta": (1e-9, 1e9, ""), "V": (1e-15, 1e3, "m^3"), "A": (1e-12, 1e2, "m^2"),
    "m": (0.0, 1e9, "kg"), "f_c": (0.0, 1e12, "N"), "d": (1e-9, 1e2, "m"),
    "l": (1e-9, 1e6, "m"), "c_h": (0.0, 1e6, ""), "d_reb": (1e-9, 1e2, "m"),
    "l_reb": (1e-9, 1e6, "m"), "d_b": (1e-9, 1e2, "m"), "l_b": (1e-9, 1e6, "m"),
    "f_crit": (1e-12, 1e15, "N"), "backlash": (0.0, 1e3, "m"),
}
_VALVE_RANGES = {
    "m_v": (1e-12, 1e9, "kg"), "delta": (0.0, 1e15, "N s/m"), "k": (1e-12, 1e18, "N/m"),
    "x_pre": (0.0, 1e6, "m"), "A_v": (1e-18, 1e2, "m^2"), "d_v": (1e-9, 1e2, "m"),
    "C_v": (1e-9, 1e3, ""), "gamma": (1e-9, 1e18, "1/m"),
}
# Physical ranges of the names of docs/models.md §8 (rig terms, quarter-car), §9 (adjusters)
# and §10 (terms the paper leaves for later), as §1 has above (issue 23: p_gas = 1e300 gave
# forces of 1e308 N, V_gas = 1e-300 or m_s = 1e300 every vehicle metric 0.0). One table for
# every layer: `Params` checks the names it has, `VehicleParams` its own; a name that is no
# field (yet) is skipped. Bounds are generous: anything a damper, a rig or a vehicle can have.
PHYSICAL_RANGES = {
    # §8, a real damper on a rig
    "p_gas": (0.0, 1e9, "Pa"), "A_rod": (0.0, 1e2, "m^2"), "V_gas": (1e-12, 1e3, "m^3"),
    "n_gas": (0.1, 10.0, ""), "v_f": (1e-9, 1e3, "m/s"), "eta_T": (0.0, 1.0, ""),
    "T_ref": (1.0, 1e4, "K"), "E_eta": (0.0, 1e6, "K"), "k_f": (1e-3, 1e12, "N/m"),
    "p_hys": (1e-3, 1e9, "Pa"), "p_knee": (1e-3, 1e9, "Pa"),
    "mu_p": (0.0, 1e3, ""), "f_c_reb": (0.0, 1e12, "N"), "m_air": (0.0, 20.0, ""),
    "r_f": (0.0, 1e9, "1/s"),
    # §8, quarter-car
    "m_s": (1e-6, 1e9, "kg"), "m_u": (1e-6, 1e9, "kg"), "k_s": (1e-6, 1e15, "N/m"),
    "k_t": (1e-6, 1e15, "N/m"), "c_t": (0.0, 1e12, "N s/m"), "r_m": (1e-3, 1e3, ""),
    # §9, adjuster positions (turns or clicks, as logged)
    "hsc": (-1e6, 1e6, ""), "hsr": (-1e6, 1e6, ""), "lsc": (-1e6, 1e6, ""),
    "lsr": (-1e6, 1e6, ""),
    # §10, optional terms
    "e_seat": (0.0, 1.0, ""), "D_c": (1e-6, 1e2, "m"), "t_c": (1e-9, 1e1, "m"),
    "E_c": (1e3, 1e15, "Pa"), "p_vap": (0.0, 1e8, "Pa"), "p_atm": (1.0, 1e8, "Pa"),
    "C_th": (1e-6, 1e12, "J/K"),
    "hA_th": (0.0, 1e9, "W/K"), "T_amb": (1.0, 1e4, "K"), "T0": (1.0, 1e4, "K"),
}


def check_physical_ranges(obj, names=None) -> None:
    """`check_range` of every `PHYSICAL_RANGES` name that `obj` has as a field (concrete
    values only; a missing field or None is skipped)."""
    for name in (PHYSICAL_RANGES if names is None else names):
        value = getattr(obj, name, None)
        if value is not None:
            lo, hi, unit = PHYSICAL_RANGES[name]
            check_range(name, value, lo, hi, unit)


# Diameters that must be smaller than the piston's, sqrt(4A/π): the orifices and the bypass
# run through the piston, and the valve sits in it.
_INSIDE_PISTON = {"d": "orifice", "d_reb": "rebound orifice", "d_b": "bypass", "d_v": "valve"}


def _concrete_array(value):
    if value is None or not _is_concrete(value):
        return None
    return np.asarray(value, dtype=float)


def check_range(name: str, value, lo: float, hi: float, unit: str) -> None:
    """Raise `ValueError` naming `name` if a concrete finite `value` lies outside [lo, hi]."""
    arr = _concrete_array(value)
    if arr is None:
        return
    bad = np.isfinite(arr) & ((arr < lo) | (arr > hi))
    if np.any(bad):
        v = float(np.ravel(arr[bad] if arr.ndim else arr)[0])
        u = f" {unit}" if unit else ""
        raise ValueError(f"parameter {name}={v!r} is invalid: must be between {lo:g} and "
                         f"{hi:g}{u} (a physical value that float64 can carry through the "
                         f"model)")


def _check_physics(p) -> None:
    """The ranges and relations above for the concrete fields of `p` (Params)."""
    for name, (lo, hi, unit) in _RANGES.items():
        check_range(name, getattr(p, name, None), lo, hi, unit)
    check_physical_ranges(p)
    area = _concrete_array(p.A)
    if area is None:
        return
    rod = _concrete_array(getattr(p, "A_rod", None))
    if rod is not None and np.any(np.broadcast_to(rod >= area, np.broadcast_shapes(
            rod.shape, area.shape))):
        raise ValueError(f"parameter A_rod={float(np.max(rod))!r} is invalid: the rod must be "
                         f"narrower than the piston, A_rod < A = {float(np.min(area)):.4g} m^2")
    piston = np.sqrt(4.0 * area / np.pi)
    checks = [(n, getattr(p, n)) for n in _INSIDE_PISTON]
    if p.rebound is not None:
        checks.append(("reb_d_v", p.rebound.d_v))
    for name, value in checks:
        arr = _concrete_array(value)
        if arr is None:
            continue
        bad = np.broadcast_to(arr >= piston, np.broadcast_shapes(arr.shape, piston.shape))
        if np.any(bad):
            v = float(np.ravel(np.broadcast_to(arr, bad.shape)[bad])[0])
            dp = float(np.ravel(np.broadcast_to(piston, bad.shape)[bad])[0])
            what = _INSIDE_PISTON[name.removeprefix("reb_")]
            raise ValueError(f"parameter {name}={v!r} is invalid: the {what} must be narrower "
                             f"than the piston, whose diameter sqrt(4A/pi) is {dp:.4g} m")
    # eq 16/17 of every orifice: finite, D1 > 0 (the bounds above guarantee it; kept as the
    # last line of defence for combinations the bounds do not foresee)
    for dn, ln in (("d", "l"), ("d_reb", "l_reb"), ("d_b", "l_b")):
        dv, lv, eta = (_concrete_array(getattr(p, n)) for n in (dn, ln, "eta"))
        if dv is None or lv is None or eta is None:
            continue
        with np.errstate(all="ignore"):
            d1 = 128.0 * eta * lv / (np.pi * dv**4)
        if not np.all(np.isfinite(d1) & (d1 > 0)):
            raise ValueError(f"parameter {dn}={float(np.ravel(dv)[0])!r} is invalid: the laminar "
                             f"coefficient D1 = 128*eta*{ln}/(pi*{dn}^4) (eq 16) is not "
                             f"representable")


class ValveParams(eqx.Module):
    """One spring-loaded blow-off valve (section 4.2, eq 14 and 22).

    **Fields** (SI): `m_v` effective mass [kg], `delta` damping [N·s/m], `k` spring stiffness
    [N/m], `x_pre` precompression X_c [m], `A_v` area the pressure acts on [m²], `d_v` valve
    diameter [m], `alpha` half angle [rad], `C_v` discharge coefficient [–], `gamma` opening
    shape constant [1/m].
    """

    m_v: Any = 0.01
    delta: Any = 50.0
    k: Any = 2.0e5
    x_pre: Any = 1.0e-3
    A_v: Any = 7.9e-5
    d_v: Any = 0.0136
    alpha: Any = math.pi / 4
    C_v: Any = 0.7
    gamma: Any = 4.0e7

    def __check_init__(self):
        for name, rule in _VALVE_RULES.items():
            check_value(name, getattr(self, name), rule)
        for name, (lo, hi, unit) in _VALVE_RANGES.items():
            check_range(name, getattr(self, name), lo, hi, unit)

    def flow_coefficient(self, x):
        """R(X) of the Hayashi valve law (eq 14), without the sqrt(2/ρ) factor.

        Guarded so that X <= 0 (valve on its seat) gives exactly 0 with finite gradients.
        """
        xp = jnp.maximum(x, 0.0)
        gx = self.gamma * xp
        return self.C_v * (gx / (1.0 + gx)) * xp * jnp.pi * self.d_v * jnp.sin(self.alpha)

    @property
    def opening_force(self):
        """Spring preload k·X_c [N]: the valve lifts once A_v·|ΔP| exceeds it."""
        return self.k * self.x_pre


VALVE_FIELDS = tuple(f.name for f in dataclasses.fields(ValveParams))


class Params(eqx.Module):
    """Physical parameters of the damper (docs/models.md §1). All SI; defaults = reference set §4.

    **Fields** — oil: `eta` [Pa·s], `rho` [kg/m³], `beta` compressibility [1/Pa];
    chambers: `zeta` size ratio V₁/V₂ [–], `V` mean volume of chamber 1 [m³];
    piston: `A` area [m²], `m` mass [kg], `f_c` Coulomb friction [N], `backlash` half play [m];
    orifice: `d` diameter [m], `l` length [m], `c_h` exit head-loss coefficient [–];
    optional rebound orifice `d_reb`, `l_reb` [m] (None = same as `d`, `l`; figure 11);
    bypass of the section 3 models: `d_b`, `l_b` [m], `f_crit` [N] (None = derived from the valve,
    A·k·X_c/A_v); valve: the `ValveParams` fields, flat (`m_v`, `delta`, `k`, …), and an optional
    separate rebound valve `rebound` (None = one symmetric valve driven by |z|, as the paper).
    """

    eta: Any = 0.016
    rho: Any = 870.0
    beta: Any = 1.9e-9
    zeta: Any = 1.0
    V: Any = 3.9e-4
    A: Any = 4.0e-3
    m: Any = 0.0
    f_c: Any = 0.0
    d: Any = 5.0e-4
    l: Any = 0.017
    c_h: Any = 0.5
    d_reb: Optional[Any] = None
    l_reb: Optional[Any] = None
    d_b: Any = 2.0e-3
    l_b: Any = 0.017
    f_crit: Optional[Any] = None
    backlash: Any = 0.0
    m_v: Any = 0.01
    delta: Any = 50.0
    k: Any = 2.0e5
    x_pre: Any = 1.0e-3
    A_v: Any = 7.9e-5
    d_v: Any = 0.0136
    alpha: Any = math.pi / 4
    C_v: Any = 0.7
    gamma: Any = 4.0e7
    # docs/models.md §8: what a dyno shows beyond the paper (defaults switch every term off).
    p_gas: Any = 0.0
    A_rod: Any = 0.0
    V_gas: Any = 1.0e-4
    n_gas: Any = 1.0
    v_f: Any = 5.0e-3
    eta_T: Any = 0.0
    T_ref: Any = 311.15
    E_eta: Any = 2140.0
    # issue 18: presliding stiffness of the seal friction (Dahl); read only by a model built
    # with friction = "dahl" (calibration's quasi-static-valve), else unused
    k_f: Any = 2.0e5
    # issue 18: half-width of the valves' opening/closing hysteresis (shim-stack friction) [Pa];
    # read only by the quasi-static-valve model built with valve = "hysteresis", else unused
    p_hys: Any = 5.0e4
    # issue 18: half-width of a progressive crack [Pa] (the valve starts lifting p_knee below
    # its crack pressure, at full rate p_knee above); read only with valve = "progressive"
    p_knee: Any = 5.0e4
    # issue 18, §16: a rod seal whose lip load grows with the pressure it holds (friction =
    # "dahl_p"): level f_c·(1 + mu_p·p_seal/1 MPa), f_c_reb in rebound (None = f_c); and the
    # entrained air's exponent (compliance = "air_m": β ∝ p_abs^−m_air; 2 = "air")
    mu_p: Any = 0.0
    f_c_reb: Optional[Any] = None
    m_air: Any = 2.0
    # issue 18, §20: the rate [1/s] at which the Dahl seal's presliding deflection relaxes (a
    # viscoelastic lip; friction = "dahl_r" reads it, 0 = Dahl's law)
    r_f: Any = 0.0
    # docs/models.md §10: the terms the paper leaves for later, every one off by default (None,
    # or e_seat = 0): valve-seat restitution, casing compliance, cavitation, self-heating.
    e_seat: Optional[Any] = None
    D_c: Optional[Any] = None
    t_c: Optional[Any] = None
    E_c: Optional[Any] = None
    p_vap: Optional[Any] = None
    p_atm: Optional[Any] = None
    C_th: Optional[Any] = None
    hA_th: Optional[Any] = None
    T_amb: Optional[Any] = None
    T0: Optional[Any] = None
    rebound: Optional[ValveParams] = None

    def __check_init__(self):
        for name, rule in _RULES.items():
            check_value(name, getattr(self, name), rule)
        for name, (lo, hi, unit) in _VALVE_RANGES.items():
            check_range(name, getattr(self, name), lo, hi, unit)
        _check_physics(self)
        _check_extensions(self)

    # ---- rig terms (docs/models.md §8) -------------------------------------------------------
    def rig_force(self, y, ydot):
        """Gas-spring plus Coulomb force [N] added to the hydraulic force (docs/models.md §8).

        Gas: the reservoir (gauge p_gas, volume V_gas at y = 0, y > 0 = rod moving in)
        is compressed polytropically by the rod volume A_rod·y, F_gas = A_rod·(p_abs(y) − p_atm),
        p_abs = (p_gas + p_atm)·(V_gas/(V_gas − A_rod·y))^n_gas. Friction: f_c·tanh(ẏ/v_f), a
        smoothed sign with a finite gradient at ẏ = 0. Both are exactly 0 with the defaults.
        """
        vol = jnp.maximum(self.V_gas - self.A_rod * y, 1e-3 * self.V_gas)
        p_abs = (self.p_gas + P_ATM) * (self.V_gas / vol) ** self.n_gas
        return self.A_rod * (p_abs - P_ATM) + self.f_c * jnp.tanh(ydot / self.v_f)

    @property
    def has_rig_terms(self) -> bool:
        """False when A_rod and f_c are concrete zeros: the models then leave the §8 force
        terms out of the computation altogether, so earlier results stay bit-identical."""
        return not all(_is_concrete(v) and np.all(np.asarray(v) == 0)
                       for v in (self.A_rod, self.f_c))

    # ---- what the paper leaves for later (docs/models.md §10) ------------------------------
    @property
    def has_bounce(self) -> bool:
        """True unless `e_seat` is None or a concrete 0 (the paper's inelastic seat, untouched)."""
        return not _absent_or_zero(self.e_seat)

    @property
    def has_casing(self) -> bool:
        """True when the casing's bore, wall and modulus (`D_c`, `t_c`, `E_c`) are given."""
        return self.D_c is not None

    @property
    def beta_eff(self):
        """β + D_c/(t_c·E_c) [1/Pa]: the oil's compressibility plus the thin-walled casing's
        (docs/models.md §10; the paper's ref [8]); `beta` itself without a casing."""
        if not self.has_casing:
            return self.beta
        return self.beta + self.D_c / (self.t_c * self.E_c)

    @property
    def has_cavitation(self) -> bool:
        """True when a vapour pressure `p_vap` is given."""
        return self.p_vap is not None

    @property
    def atmosphere(self):
        """p_atm [Pa]: the field, or the standard atmosphere 101325 Pa when it is None."""
        return P_ATM if self.p_atm is None else self.p_atm

    @property
    def has_heating(self) -> bool:
        """True when a heat capacity `C_th` is given (self-heating, docs/models.md §10)."""
        return self.C_th is not None

    def thermal(self):
        """(C_th, hA_th, T_amb, T0) with the defaults of docs/models.md §10 resolved: no
        hA_th = adiabatic (0), no T_amb = T_ref, no T0 = T_amb."""
        hA = 0.0 if self.hA_th is None else self.hA_th
        T_amb = self.T_ref if self.T_amb is None else self.T_amb
        T0 = T_amb if self.T0 is None else self.T0
        return self.C_th, hA, T_amb, T0

    def andrade_factor(self, T):
        """η(T)/η(T_ref) = exp(E_eta·(1/T − 1/T_ref)) (Andrade, docs/models.md §8; eq 48)."""
        return jnp.exp(self.E_eta * (1.0 / T - 1.0 / self.T_ref))

    def viscosity_factor(self, T):
        """η(T)/η (Andrade, docs/models.md §8): exp(E_eta·(1/T − 1/T_ref)) if eta_T > 0, else 1."""
        return jnp.where(self.eta_T > 0, jnp.exp(self.E_eta * (1.0 / T - 1.0 / self.T_ref)), 1.0)

    # ---- valves -------------------------------------------------------------------------
    @property
    def valve(self) -> ValveParams:
        """The compression (or, without `rebound`, the symmetric) valve."""
        return ValveParams(**{n: getattr(self, n) for n in VALVE_FIELDS})

    @property
    def rebound_valve(self) -> ValveParams:
        """The valve that opens for z < 0: `rebound` if given, else the symmetric valve."""
        return self.rebound if self.rebound is not None else self.valve

    # ---- orifice coefficients (eq 16, 17) -----------------------------------------------
    def orifice_D(self, rebound: bool = False):
        """(D1, D2) of the main orifice: ΔP = D1 Q + D2 Q|Q| (eq 15–17)."""
        d = self.d if not rebound or self.d_reb is None else self.d_reb
        l = self.l if not rebound or self.l_reb is None else self.l_reb
        return laminar_D1(self.eta, l, d), head_loss_D2(self.c_h, self.rho, d)

    @property
    def D1(self):
        return laminar_D1(self.eta, self.l, self.d)

    @property
    def D2(self):
        return head_loss_D2(self.c_h, self.rho, self.d)

    @property
    def d1(self):
        """Linear orifice force coefficient A²·D1 = 8πηl(A/A_o)² [N·s/m] (eq 7)."""
        return self.A**2 * self.D1

    @property
    def d2(self):
        """Quadratic orifice force coefficient A³·D2 = ½cρ(A/A_o)²A [N·s²/m²] (eq 7)."""
        return self.A**3 * self.D2

    @property
    def d3(self):
        """Coulomb friction coefficient [N] (eq 7)."""
        return self.f_c

    @property
    def d1_bypass(self):
        """Laminar bypass coefficient 8πη l_b (A/A_b)² [N·s/m] (eq 10)."""
        return self.A**2 * laminar_D1(self.eta, self.l_b, self.d_b)

    @property
    def d2_bypass(self):
        """Head-loss bypass coefficient ½cρ(A/A_b)²A [N·s²/m²] (section 3.2)."""
        return self.A**3 * head_loss_D2(self.c_h, self.rho, self.d_b)

    @property
    def critical_force(self):
        """F_crit [N]: `f_crit`, or A·k·X_c/A_v from the valve when `f_crit` is None."""
        if self.f_crit is not None:
            return self.f_crit
        return self.A * self.k * self.x_pre / self.A_v

    def with_rebound_valve(self) -> "Params":
        """`self` with a separate rebound valve (a copy of the compression valve if none yet),
        so `reb_*` fields can be set or traced."""
        if self.rebound is not None:
            return self
        return self.replace(**{"reb_" + VALVE_FIELDS[0]: getattr(self, VALVE_FIELDS[0])})

    def replace(self, **changes) -> "Params":
        """A copy with fields changed; accepts flat rebound-valve names `reb_k`, `reb_x_pre`, …"""
        return replace_params(self, changes)


PARAM_FIELDS = tuple(f.name for f in dataclasses.fields(Params) if f.name != "rebound")
REBOUND_FIELDS = tuple("reb_" + n for n in VALVE_FIELDS)
ALL_NAMES = PARAM_FIELDS + REBOUND_FIELDS


P_ATM = 101325.0  # Pa, the atmosphere the gas gauge pressure p_gas is read against


def _absent_or_zero(v) -> bool:
    return v is None or (_is_concrete(v) and bool(np.all(np.asarray(v) == 0)))


_CASING = ("D_c", "t_c", "E_c")
_THERMAL_ONLY = ("hA_th", "T_amb", "T0")


def _check_extensions(p) -> None:
    """Consistency of the §10 terms' fields (docs/models.md §10) for concrete values."""
    given = [n for n in _CASING if getattr(p, n) is not None]
    if given and len(given) != 3:
        missing = [n for n in _CASING if n not in given]
        raise ValueError(f"parameter {missing[0]} is missing: the casing compliance needs all "
                         f"of D_c, t_c, E_c (given: {', '.join(given)})")
    if p.C_th is None:
        extra = [n for n in _THERMAL_ONLY if getattr(p, n) is not None]
        if extra:
            raise ValueError(f"parameter {extra[0]} is given without C_th: self-heating needs "
                             f"the heat capacity C_th > 0 [J/K]")
    e = _concrete_array(p.e_seat)
    if e is not None and np.any(e >= 1.0):
        raise ValueError(f"parameter e_seat={float(np.ravel(e)[0])!r} is invalid: the "
                         f"coefficient of restitution must be in [0, 1)")
    pv, pa = _concrete_array(p.p_vap), _concrete_array(p.atmosphere)
    pg = _concrete_array(p.p_gas)
    if pv is not None and pa is not None and pg is not None and np.any(pv >= pg + pa):
        raise ValueError(f"parameter p_vap={float(np.ravel(pv)[0])!r} is invalid: the vapour "
                         f"pressure must lie below the absolute mean pressure p_gas + p_atm")


def laminar_D1(eta, l, d):
    """Laminar (Hagen–Poiseuille) coefficient D1 = 128ηl/(πd⁴) [Pa·s/m³] (eq 16)."""
    return 128.0 * eta * l / (jnp.pi * d**4)


def head_loss_D2(c_h, rho, d):
    """Exit head-loss coefficient D2 = cρ/(2A_o²), A_o = πd²/4 [Pa·s²/m⁶] (eq 17)."""
    area = jnp.pi * d**2 / 4.0
    return c_h * rho / (2.0 * area**2)


def replace_params(p: Params, changes: Mapping[str, Any]) -> Params:
    """Return `p` with `changes` applied, validating names and values.

    Names are those of docs/models.md §1; `reb_<valve field>` sets a field of a separate rebound
    valve (created from the compression valve's values on first use).
    """
    direct, reb = {}, {}
    for name, value in changes.items():
        if name in PARAM_FIELDS:
            direct[name] = value
        elif name in REBOUND_FIELDS:
            reb[name[4:]] = value
        else:
            raise ValueError(
                f"unknown parameter {name!r}: allowed names are {', '.join(ALL_NAMES)}"
            )
    kwargs = {f.name: getattr(p, f.name) for f in dataclasses.fields(Params)}
    kwargs.update(direct)
    if reb:
        base = p.rebound if p.rebound is not None else p.valve
        vk = {n: getattr(base, n) for n in VALVE_FIELDS}
        vk.update(reb)
        try:
            kwargs["rebound"] = ValveParams(**vk)
        except ValueError as e:  # name the rebound valve's field as the user gave it
            text = str(e)
            if text.startswith("parameter "):
                text = "parameter reb_" + text[len("parameter "):]
            raise ValueError(text) from None
    return Params(**kwargs)


def params_from_mapping(values: Mapping[str, Any], base: Optional[Params] = None) -> Params:
    """Build `Params` from a flat `name = value` mapping (a TOML table, `--set` pairs)."""
    clean = {}
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise ValueError(f"parameter {name}={value!r} is invalid: must be a number")
        clean[name] = float(value)
    return replace_params(base if base is not None else Params(), clean)


def params_as_dict(p: Params) -> dict:
    """Flat dict of the concrete parameter values (None fields omitted)."""
    out = {}
    for n in PARAM_FIELDS:
        v = getattr(p, n)
        if v is not None:
            out[n] = float(np.asarray(v))
    if p.rebound is not None:
        for n in VALVE_FIELDS:
            out["reb_" + n] = float(np.asarray(getattr(p.rebound, n)))
    return out
