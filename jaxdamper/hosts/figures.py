"""Figures of the force-driven hosts (docs/models.md §10): `host_figures(out_dir)`.

- `p5_drop`: landing-gear drop test: strut force against stroke, with its efficiency.
- `p6_storey`: a storey on a damper brace under a Kanai–Tajimi record.
"""

from __future__ import annotations

import numpy as np

from jaxdamper.figures.physics import _fig, _jd, _save, draw_figures

KEYS = ("p5_drop", "p6_storey")


def p5_drop(path):
    jd = _jd()
    from jaxdamper.hosts import drop_test

    fig, ax = _fig(2)
    for label, model in (("full model (valve)", "full"),
                         ("compressible, no valve", "compressible")):
        out, met, _ = drop_test(jd.Params(), model=model, t_end=0.4, n_save=2001)
        first = np.arange(out["t"].size) <= np.argmax(out["stroke"])
        ax[0].plot(out["stroke"][first] * 1e3, out["strut_force"][first] / 1e3, lw=1,
                   label=f"{label}: η = {met['efficiency']:.2f}, "
                         f"{met['acceleration_max_g']:.1f} g")
        ax[1].plot(out["t"], out["acceleration_g"], lw=1, label=label)
    ax[0].set(xlabel="stroke [mm]", ylabel="strut force [kN]",
              title="drop test 400 kg, 3.05 m/s: compression")
    ax[0].legend(fontsize=6)
    ax[1].set(xlabel="t [s]", ylabel="deceleration of the mass [g]")
    ax[1].legend(fontsize=6)
    _save(fig, path)


def p6_storey(path):
    jd = _jd()
    from jaxdamper.hosts import kanai_tajimi, storey_run

    fig, ax = _fig(2)
    rec = kanai_tajimi(duration=15.0, pga=3.0, seed=0)
    for label, ch in (("damper brace (reference damper)", {}),
                      ("weak brace (orifice d ×6)", dict(d=3.0e-3, x_pre=5e-3))):
        out, met, _ = storey_run(jd.Params(**ch), record=rec, t_end=15.0, n_save=3001)
        ax[0].plot(out["t"], out["drift"] * 1e3, lw=0.7,
                   label=f"{label}: peak {met['drift_max'] * 1e3:.0f} mm")
        ax[1].plot(out["drift"] * 1e3, out["damper_force"] / 1e3, lw=0.5, label=label)
    ax[0].set(xlabel="t [s]", ylabel="storey drift [mm]",
              title="20 t, 1 Hz storey, Kanai–Tajimi 0.3 g")
    ax[0].legend(fontsize=6)
    ax[1].set(xlabel="drift [mm]", ylabel="damper force [kN]")
    _save(fig, path)


def host_figures(out_dir: str, only=None) -> list:
    """Compute and draw the hosts' figures into `out_dir` (`only`: a subset of `KEYS`)."""
    return draw_figures(out_dir, {k: globals()[k] for k in KEYS}, only)
