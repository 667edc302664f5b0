"""Figures of the terms the paper leaves for later (docs/models.md §10), each against the
paper's model: `physics_figures(out_dir)` computes and draws them (small PNGs, ~90 dpi).

- `p1_casing`: force–velocity on eq 41 without casing, with a steel and an aluminium tube.
- `p2_cavitation`: dyno curves (peak force per sine speed, and the loops) with and without
  cavitation, a gas-backed chamber 2 (ζ = 0.01): the rebound force is clipped at high speed.
- `p3_heating`: a long eq 41 run: oil temperature and energy per cycle (the fade).
- `p4_bounce`: valve lift through landings for e_seat = 0 (the paper), 0.3, 0.6.

The hosts' figures (drop test, storey) are `jaxdamper.hosts.figures`.
"""

from __future__ import annotations

import os

import numpy as np

from jaxdamper._atomic import atomic_path
from jaxdamper._mpl import pyplot

DPI = 80
KEYS = ("p1_casing", "p2_cavitation", "p3_heating", "p4_bounce")


def _jd():
    """The names these figures use (simulate, Params, inputs), as one namespace."""
    from types import SimpleNamespace

    from jaxdamper.inputs import eq41, sine
    from jaxdamper.params import Params
    from jaxdamper.solve import simulate

    return SimpleNamespace(simulate=simulate, Params=Params, eq41=eq41, sine=sine)


def _save(fig, path):
    plt = pyplot()
    try:
        fig.tight_layout()
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=DPI)
    finally:
        plt.close(fig)


def _fig(ncols=2):
    plt = pyplot()
    return plt.subplots(1, ncols, figsize=(4.2 * ncols, 3.2))


def p1_casing(path):
    jd = _jd()

    fig, ax = _fig(1)
    ax = [ax]
    cases = [("paper (rigid casing)", {}),
             ("steel tube, 36 mm bore, 2 mm wall", dict(D_c=0.036, t_c=0.002, E_c=2.1e11)),
             ("aluminium tube, 36 mm bore, 1.5 mm wall", dict(D_c=0.036, t_c=0.0015, E_c=7.0e10))]
    for label, ch in cases:
        tr = jd.simulate(jd.Params(**ch), jd.eq41(), periods=2, n_save=1201)
        half = tr["t"] >= tr["t"][-1] / 2
        beff = float(jd.Params(**ch).beta_eff)
        ax[0].plot(tr["ydot"][half], tr["force"][half] / 1e3, lw=1,
                   label=f"{label}: β_eff = {beff:.3g} 1/Pa")
    ax[0].set(xlabel="piston velocity ẏ [m/s]", ylabel="force [kN]",
              title="casing compliance (eq 41, last period)")
    ax[0].legend(fontsize=6)
    _save(fig, path)


def p2_cavitation(path):
    jd = _jd()

    fig, ax = _fig(2)
    # ζ = 0.01: chamber 2 a hundred times more compliant than chamber 1, as a chamber backed
    # by the gas of a monotube's floating piston is (V_gas/(n·p) against β·V)
    base = dict(zeta=0.01, p_gas=1.0e6)
    amps = np.array([2.0, 4.0, 6.0, 8.0, 10.0, 12.0]) * 1e-3
    om = 30.0
    for label, ch, style in (("no cavitation (paper)", {}, "-"),
                             ("p_vap = 3 kPa", dict(p_vap=3.0e3), "--")):
        fmax, fmin = [], []
        for a in amps:
            tr = jd.simulate(jd.Params(**base, **ch), jd.sine(float(a), om), periods=2,
                             n_save=801)
            last = tr["t"] >= tr["t"][-1] / 2
            fmax.append(np.max(tr["force"][last]))
            fmin.append(np.min(tr["force"][last]))
            if a == amps[-1]:
                ax[1].plot(tr["ydot"][last], tr["force"][last] / 1e3, style, lw=1, label=label)
        ax[0].plot(amps * om, np.array(fmax) / 1e3, "o" + style, ms=3,
                   label=f"{label}: compression")
        ax[0].plot(amps * om, -np.array(fmin) / 1e3, "s" + style, ms=3, label=f"{label}: rebound")
    p = jd.Params(**base)
    cap = (float(p.p_gas) + 101325.0 - 3.0e3) * float(p.A) / 1e3
    ax[0].axhline(cap, color="0.5", lw=0.8, ls=":")
    ax[0].text(amps[0] * om, cap * 1.03, "A·(p_gas + p_atm − p_vap)", fontsize=6)
    ax[0].set(xlabel="peak piston speed [m/s]", ylabel="|peak force| [kN]",
              title="dyno curve: ζ = 0.01, p_gas = 10 bar")
    ax[0].legend(fontsize=5)
    ax[1].set(xlabel="ẏ [m/s]", ylabel="force [kN]", title=f"loop at {amps[-1] * om:.2f} m/s")
    ax[1].legend(fontsize=6)
    _save(fig, path)


def p3_heating(path):
    jd = _jd()

    fig, ax = _fig(2)
    drive = jd.eq41()
    n_per = 100
    heat = dict(C_th=2000.0, hA_th=15.0, T_amb=293.15, T0=293.15, T_ref=311.15)
    t_end = n_per * float(drive.period)
    ts_n = n_per + 1
    temps = None
    for label, ch in (("paper (η fixed at 38 °C)", dict(T_ref=311.15)),
                      ("self-heating, C_th = 2 kJ/K, hA = 15 W/K", heat)):
        tr = jd.simulate(jd.Params(**ch), drive, t_end=t_end, n_save=ts_n, max_steps=4_000_000)
        e = np.diff(tr["work"])
        ax[1].plot(np.arange(2, n_per + 1), e[1:] / e[1], lw=1, label=f"energy/cycle: {label}")
        if "temperature" in tr.data:
            temps = tr["temperature"]
            ax[0].plot(tr["t"], temps - 273.15, lw=1, color="C1")
    p = jd.Params(**heat)
    visc = np.asarray(p.andrade_factor(temps[1:]) / p.andrade_factor(temps[1]))
    ax[1].plot(np.arange(1, n_per + 1), visc, lw=1, ls="--", color="C2",
               label="η(T)/η(T0): the laminar (bleed) coefficient A²·D1")
    ax[0].set(xlabel="t [s]", ylabel="oil temperature [°C]", title="self-heating on eq 41")
    ax[1].set(xlabel="cycle", ylabel="relative to cycle 2",
              title="fade at the reference set")
    ax[1].legend(fontsize=5)
    _save(fig, path)


def p4_bounce(path):
    from jaxdamper.metrics import period_metrics
    from jaxdamper.models.full import FullModel

    jd = _jd()

    fig, ax = _fig(2)
    import jax.numpy as jnp

    from jaxdamper.solve import default_solver, solve_ode

    model = FullModel()
    # the fastest landing of the second period of eq 41 (0.08 m/s, 0.3865 s), a period earlier
    ts = jnp.linspace(0.1767, 0.1777, 1001)
    for e in (0.0, 0.3, 0.6):
        args = model.make_args(jd.Params(e_seat=e), jd.eq41())
        _, out, _ = solve_ode(model, args, ts, default_solver(), jnp.asarray(1e-8),
                              jnp.asarray(1e-10), 400_000, t0=0.0)
        ax[0].plot(np.asarray(ts) * 1e3, np.asarray(out["x"]) * 1e6, lw=0.8,
                   label=f"e_seat = {e}" + (" (paper)" if e == 0 else ""))
    ax[0].set(xlabel="t [ms]", ylabel="valve lift X [µm]", title="a landing on eq 41")
    ax[0].legend(fontsize=6)
    es = np.array([0.0, 0.2, 0.4, 0.5, 0.6, 0.7, 0.8])
    imp, opn = [], []
    for e in es:
        r = period_metrics(FullModel(), jd.Params(e_seat=float(e)), jd.eq41())
        imp.append(float(r["valve_impacts"]))
        opn.append(float(r["valve_openings"]))
    ax[1].plot(es, imp, "o-", ms=3, label="valve_impacts (landings, bounces included)")
    ax[1].plot(es, opn, "s--", ms=3, label="valve_openings (lift-offs after a rest)")
    ax[1].set(xlabel="e_seat", ylabel="per period", title="what the seat sees")
    ax[1].legend(fontsize=6)
    _save(fig, path)


def draw_figures(out_dir: str, drawers: dict, only=None) -> list:
    """Draw every figure of `drawers` (key -> function of the PNG path), or those whose keys
    `only` names, into `out_dir/fig_<key>.png`; returns the paths. The driver of the §10
    figures here and of the hosts' (`jaxdamper.hosts.figures`)."""
    keys = tuple(drawers) if only is None else tuple(only)
    unknown = [k for k in keys if k not in drawers]
    if unknown:
        raise ValueError(f"unknown figure {unknown[0]!r}: allowed are {', '.join(drawers)}")
    os.makedirs(out_dir, exist_ok=True)
    done = []
    for key in keys:
        path = os.path.join(out_dir, f"fig_{key}.png")
        drawers[key](path)
        done.append(path)
    return done


def physics_figures(out_dir: str, only=None) -> list:
    """Compute and draw the §10 figures into `out_dir` (`only`: a subset of `KEYS`)."""
    return draw_figures(out_dir, {k: globals()[k] for k in KEYS}, only)
