"""The landing-gear drop test (docs/models.md §10, force-driven use): a mass falls at a sink
speed onto a shock strut (the damper with an air spring) on a wheel and tyre.

Displacements downward from the touchdown position, u_M of the mass M (the airframe share of
the gear), u_w of the wheel m_w; the stroke y = u_M − u_w (compression positive, the damper
models' convention) and the tyre deflection δ = u_w:

    M·ü_M   = M·g·(1 − L) − F_s
    m_w·ü_w = m_w·g + F_s − F_t,      F_s = F_damper(y, ẏ, ÿ) + k_h·y + F_h0
    F_t     = max(k_t·δ + c_t·δ̇, 0)   (the tyre pushes, never pulls)

with lift ratio L (L = 1: wing lift equals the weight, the certification drop; L = 0: a free
drop), strut air spring k_h (linear, preload F_h0), at t = 0 both masses at u = 0 moving down at
v_sink. ÿ = ü_M − ü_w is solved in closed form (`core.force_split`). Integrals: the work of the
strut force ∫F_s·ẏ dt and of the damper alone ∫F_damper·ẏ dt.

What a landing-gear engineer reads off (`drop_metrics`): peak acceleration of the mass [g],
stroke used (the largest y), peak strut force, energy absorbed by the strut up to the largest
stroke E = ∫₀^{y_max} F_s dy, and the shock-absorber efficiency η = E/(F_s,max·y_max) (1 for
an ideal square force–stroke diagram; oleo-pneumatic struts reach 0.75–0.9). y_max is the
largest stroke of the run: with L = 1 (the default) that is the first compression's; a free drop
(L = 0) on a soft air spring sinks on after it, so end such a run at the first compression.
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
    tyre_contact,
)

DROP_FIELDS = ("M", "m_w", "v_sink", "k_h", "F_h0", "k_t", "c_t", "L")
DROP_UNITS = dict(M="kg", m_w="kg", v_sink="m/s", k_h="N/m", F_h0="N", k_t="N/m", c_t="N s/m",
                  L="1")


class DropParams(eqx.Module):
    """Drop-test parameters (SI). Defaults: a light-aircraft main gear share (400 kg) landing at
    the 3.05 m/s (10 ft/s) limit sink speed, on a 30 kg wheel and a 0.4 MN/m tyre, with wing
    lift equal to the weight (L = 1, as the certification drop tests assume; L = 0 is a free
    drop, whose mass then settles on the air spring k_h after the impact)."""

    M: Any = 400.0
    m_w: Any = 30.0
    v_sink: Any = 3.05
    k_h: Any = 2.0e4
    F_h0: Any = 0.0
    k_t: Any = 4.0e5
    c_t: Any = 500.0
    L: Any = 1.0

    def __check_init__(self):
        from jaxdamper.params import check_value

        for n in DROP_FIELDS:
            check_value(n, getattr(self, n), "pos" if n in ("M", "m_w", "k_t") else "nonneg")


class DropArgs(eqx.Module):
    hp: DropParams
    dargs: Any


class DropTest(AbstractHost):
    """The drop test with `damper` (an ODE damper model) in the strut."""

    damper: Any
    N_HOST = 4
    name = "drop-test"
    columns = ("t", "stroke", "stroke_rate", "strut_force", "damper_force", "tyre_force",
               "acceleration_g", "u_mass", "u_wheel")

    @property
    def n_state(self):
        """States without self-heating; a self-heating damper adds 2 (`damper_initial`)."""
        return self.N_HOST + self.n_damper + 2

    def make_args(self, hp: DropParams, params, drive=None) -> DropArgs:
        return DropArgs(hp=hp, dargs=self.damper.make_args(params, None))

    def initial_state(self, args):
        sd0 = damper_initial(self.damper, args.dargs)
        v = jnp.asarray(args.hp.v_sink, float)
        head = jnp.stack([0.0 * v, v, 0.0 * v, v])
        return jnp.concatenate([head, sd0, jnp.zeros(2)])

    def _parts(self, t, s, args):
        hp = args.hp
        uM, vM, uw, vw = s[0], s[1], s[2], s[3]
        sd = s[self.N_HOST:-2]
        y, ydot = uM - uw, vM - vw
        _, Ft = tyre_contact(0.0, hp.k_t, hp.c_t, uw, vw)
        spring = hp.k_h * y + hp.F_h0
        Fa, m_eff = force_split(self.damper, t, sd, args.dargs, y, ydot)
        B = -GRAVITY * hp.L + Ft / hp.m_w
        C = 1.0 / hp.M + 1.0 / hp.m_w
        yddot = (B - C * (Fa + spring)) / (1.0 + C * m_eff)
        Fd = Fa + m_eff * yddot
        Fs = Fd + spring
        aM = GRAVITY * (1.0 - hp.L) - Fs / hp.M
        aw = GRAVITY + (Fs - Ft) / hp.m_w
        return dict(uM=uM, vM=vM, uw=uw, vw=vw, sd=sd, y=y, ydot=ydot, yddot=yddot, Fd=Fd,
                    Fs=Fs, Ft=Ft, aM=aM, aw=aw)

    def rhs(self, t, s, args):
        q = self._parts(t, s, args)
        dsd = self.damper.damper_rhs(t, q["sd"], args.dargs, (q["y"], q["ydot"], q["yddot"]))
        head = jnp.stack([q["vM"], q["aM"], q["vw"], q["aw"]])
        ints = jnp.stack([q["Fs"] * q["ydot"], q["Fd"] * q["ydot"]])
        return jnp.concatenate([head, dsd, ints])

    def peaks(self, t, s, args):
        q = self._parts(t, s, args)
        # deceleration of the mass, positive upward (what the airframe feels), in g
        out = dict(acceleration_g=-q["aM"] / GRAVITY, stroke=q["y"], strut_force=q["Fs"],
                   tyre_force=q["Ft"], energy=s[-2])
        if getattr(args.dargs, "th", None) is not None:   # self-heating (docs/models.md §10)
            out["temperature"] = damper_temperature(q["sd"], args.dargs)
        return out

    def outputs(self, t, s, args):
        q = self._parts(t, s, args)
        out = dict(t=t, stroke=q["y"], stroke_rate=q["ydot"], strut_force=q["Fs"],
                   damper_force=q["Fd"], tyre_force=q["Ft"], acceleration_g=-q["aM"] / GRAVITY,
                   u_mass=q["uM"], u_wheel=q["uw"], work_strut=s[-2], work_damper=s[-1])
        return thermal_outputs(out, q["sd"], args.dargs)


def drop_metrics(peaks: dict, outputs: dict) -> dict:
    """The landing-gear figures of merit from the monitor's peaks (docs/models.md §10)."""
    stroke = peaks["stroke"]
    e = peaks["energy_at_stroke"]
    f = peaks["strut_force"]
    return dict(acceleration_max_g=peaks["acceleration_g"], stroke_max=stroke,
                strut_force_max=f, tyre_force_max=peaks["tyre_force"], energy_absorbed=e,
                efficiency=e / jnp.where(f * stroke > 0, f * stroke, 1.0),
                damper_energy=outputs["work_damper"][-1], **thermal_metrics(peaks, outputs))
