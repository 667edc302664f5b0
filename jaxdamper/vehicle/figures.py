"""Pictures of the damper in a vehicle: a run's panels (`jaxdamper vehicle --plot`), the
comfort vs road-holding trade-off curve and the body-acceleration PSD with and without the
blow-off valve (docs/figures/vehicle_*.png, made by benchmarks/bench_vehicle.py), and the oil
temperature of a self-heating damper over a long rough road (`heating_figure`,
docs/figures/fig_p7_quarter_car_heating.png, made by benchmarks/fig_quarter_car_heating.py)."""

from __future__ import annotations

import numpy as np

from jaxdamper._atomic import atomic_path

__all__ = ["run_panels", "tradeoff_figure", "psd_figure", "heating_figure"]


from jaxdamper._mpl import pyplot as _pyplot  # noqa: E402


def run_panels(run, path: str, title: str = "") -> None:
    """Road and body/wheel heights, suspension travel, damper force and tyre load over time."""
    plt = _pyplot()
    d = run.data
    t = d["t"]
    fig, ax = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    ax[0].plot(t, 1e3 * d["road"], "k", lw=0.8, label="road z_r")
    ax[0].plot(t, 1e3 * d["z_u"], lw=0.8, label="wheel z_u")
    ax[0].plot(t, 1e3 * d["z_s"], lw=1.2, label="body z_s")
    ax[0].set_ylabel("height [mm]")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(t, 1e3 * d["travel"], lw=0.8)
    ax[1].set_ylabel("travel z_s − z_u [mm]")
    ax[2].plot(t, 1e-3 * d["damper_force"], lw=0.8)
    ax[2].set_ylabel("damper force [kN]")
    ax[3].plot(t, 1e-3 * d["tyre_force"], lw=0.8)
    ax[3].set_ylabel("tyre load [kN]")
    ax[3].set_xlabel("t [s]")
    m = run.metrics
    ax[0].set_title((title + "\n" if title else "") +
                    f"a_wk,rms = {m['rms_body_acc_wk']:.3g} m/s², tyre load ratio "
                    f"{m['rms_tyre_load_ratio']:.3g}, lift-off {m['tyre_lift_off']}", fontsize=9)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def tradeoff_figure(path, curves, optimum=None, limit=None, title=""):
    """Comfort (Wk-weighted RMS body acceleration) against road holding (RMS dynamic tyre load
    ratio). `curves`: list of (label, x [n], y [n], parameter values [n], parameter name);
    `optimum`: (x, y, text) marked with a star; `limit`: a vertical constraint line."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 5))
    for label, x, y, pv, pname in curves:
        ax.plot(x, y, "o-", ms=3, lw=1, label=label)
        for i in (0, len(pv) // 2, len(pv) - 1):
            ax.annotate(f"{pname}={pv[i]:.3g}", (x[i], y[i]), fontsize=7,
                        textcoords="offset points", xytext=(4, 4))
    if limit is not None:
        ax.axvline(limit, color="r", ls="--", lw=1, label=f"tyre load ratio ≤ {limit}")
    if optimum is not None:
        ax.plot([optimum[0]], [optimum[1]], "*", color="crimson", ms=16, label=optimum[2])
    ax.set_xlabel("RMS dynamic tyre load / static load  (road holding, lower is better)")
    ax.set_ylabel("Wk-weighted RMS body acceleration [m/s²]  (comfort, lower is better)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def psd_figure(path, series, title=""):
    """Body-acceleration PSD [(m/s²)²/Hz] of several runs: `series` list of (label, t, a)."""
    from scipy.signal import welch

    from jaxdamper.vehicle.iso2631 import wk_gain

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 5))
    for label, t, a in series:
        fs = 1.0 / float(np.mean(np.diff(t)))
        f, G = welch(np.asarray(a), fs=fs, nperseg=min(len(a), 4096))
        ax.loglog(f[1:], G[1:], lw=1.2, label=label)
    ax2 = ax.twinx()
    fw = np.geomspace(0.3, 80, 200)
    ax2.semilogx(fw, wk_gain(fw), "k:", lw=1, label="ISO 2631-1 Wk gain")
    ax2.set_ylabel("Wk gain [–]")
    ax2.set_ylim(0, 1.2)
    ax.set_xlim(0.3, 80)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("body acceleration PSD [(m/s²)²/Hz]")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3, which="both")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=8, loc="lower left")
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def heating_figure(path, run, params, title=""):
    """A self-heating damper in the quarter-car (`run` a `VehicleRun` with the `temperature`
    column, `params` its damper's `Params`): the oil temperature and η(T)/η(T_ref) over time,
    and the damper's power, averaged over 1 s (docs/models.md §10.3)."""
    plt = _pyplot()
    d = run.data
    t, T = d["t"], d["temperature"]
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax[0].plot(t, T - 273.15, lw=1.4, color="crimson", label="oil temperature")
    ax[0].set_ylabel("T [°C]")
    ax0 = ax[0].twinx()
    ax0.plot(t, np.asarray(params.andrade_factor(T)), lw=1.0, ls="--", color="0.3",
             label="η(T)/η(T_ref)")
    ax0.set_ylabel("η(T)/η(T_ref) [–]")
    h1, l1 = ax[0].get_legend_handles_labels()
    h2, l2 = ax0.get_legend_handles_labels()
    ax[0].legend(h1 + h2, l1 + l2, fontsize=8, loc="center right")
    # mean damper power over 1 s windows, from the work integral the run carries
    W = d["int_w_damper"]
    n = max(1, int(round(1.0 / float(np.mean(np.diff(t))))))
    P = (W[n:] - W[:-n]) / (t[n:] - t[:-n])
    ax[1].plot(t[n:], 1e-3 * P, lw=1.0, label="damper power (1 s mean)")
    C, hA, T_amb = (float(np.asarray(v)) for v in params.thermal()[:3])
    ax[1].plot(t, 1e-3 * hA * (T - T_amb), lw=1.0, label="heat to ambient hA(T − T_amb)")
    ax[1].set_ylabel("power [kW]")
    ax[1].set_xlabel("t [s]")
    ax[1].legend(fontsize=8)
    m = run.metrics
    ax[0].set_title((title + "\n" if title else "") +
                    f"C_th = {C:g} J/K, hA_th = {hA:g} W/K: T_max = "
                    f"{m['temperature_max'] - 273.15:.1f} °C, rise {m['temperature_rise']:.1f} K; "
                    f"a_wk,rms = {m['rms_body_acc_wk']:.3g} m/s²", fontsize=9)
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
