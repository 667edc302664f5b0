"""The dyno's own view of a fitted test log (`jaxdamper fit --recordings LOG.toml --plot`):
per cycle, the peak compression and rebound force against the cycle's peak velocity, measured
and model, the damper curve of every recording on one chart, and each recording's F–v and F–x
loops, on one page (`fit_report.png`, docs/calibration.md §10).

Peaks are taken per cycle (between upward mid-stroke crossings of the smoothed displacement)
from the rig's samples, for the measurement and for the model alike (the model is evaluated at
the rig's sample instants, so both see the same grid)."""

from __future__ import annotations

import math

import numpy as np

from jaxdamper._atomic import atomic_path

__all__ = ["cycle_cuts", "cycle_peaks", "loop_regions", "report_figure", "REGIONS"]


def cycle_cuts(rec) -> list:
    """The sample indices where `rec`'s smoothed stroke crosses mid-stroke upwards, each after
    a dip below a quarter of the amplitude (so that noise at mid-stroke cuts once): the
    boundaries of its complete cycles."""
    y = rec.y_smooth
    amp = 0.5 * np.ptp(y)
    cuts, armed = [], False
    for i in range(1, y.size):
        if y[i] < -0.25 * amp:
            armed = True
        if armed and y[i - 1] < 0 <= y[i]:
            cuts.append(i)
            armed = False
    return cuts


def cycle_peaks(rec, force) -> dict:
    """Per complete cycle of `rec` (between upward mid-stroke crossings, `cycle_cuts`; fitted
    samples only): peak compression (+) and rebound (−) velocity [m/s] and the force extremes
    in the same cycle [N]."""
    y = rec.y_smooth
    v = rec.velocity()
    cuts = cycle_cuts(rec)
    if len(cuts) < 2:  # no complete cycle: the whole record as one
        cuts = [0, y.size]
    F = np.asarray(force)
    out = {k: [] for k in ("v_comp", "f_comp", "v_reb", "f_reb")}
    for a, b in zip(cuts[:-1], cuts[1:]):
        m = rec.mask[a:b]
        if b - a < 10 or not np.all(m):
            continue
        out["v_comp"].append(float(np.max(v[a:b])))
        out["f_comp"].append(float(np.max(F[a:b])))
        out["v_reb"].append(float(np.min(v[a:b])))
        out["f_reb"].append(float(np.min(F[a:b])))
    return {k: np.asarray(x) for k, x in out.items()}


# where in the loop a residual sits: |ẏ| bands [m/s] (reversal: the seal's presliding step;
# low: bleed and knee; high: the open valve's slope), each split by compression / rebound
REGIONS = (("reversal", 0.0, 0.01), ("low", 0.01, 0.05), ("high", 0.05, math.inf))


def loop_regions(rec, force) -> dict:
    """The residual model − measured of `rec` (fitted samples) by part of the loop: for each
    `REGIONS` band of |ẏ| and each direction (`comp` ẏ > 0, `reb` ẏ < 0), the RMS [N], the mean
    (bias) [N] and the share of samples; keys like `"high_comp"`. A bias tells which way the
    model is wrong there (a knee force too low in compression: `low_comp` mean < 0)."""
    v = rec.velocity()[rec.mask]
    r = np.asarray(force)[rec.mask] - rec.force[rec.mask]
    out = {}
    for name, lo, hi in REGIONS:
        for side, sgn in (("comp", 1.0), ("reb", -1.0)):
            m = (sgn * v > 0) & (np.abs(v) >= lo) & (np.abs(v) < hi)
            if not np.any(m):
                continue
            out[f"{name}_{side}"] = dict(rms=float(np.sqrt(np.mean(r[m] ** 2))),
                                         mean=float(np.mean(r[m])),
                                         share=float(np.mean(m)))
    return out


def report_figure(recs, model_forces, path: str, res=None, title: str = "",
                  max_points: int = 3000) -> None:
    """One page for the whole log: the damper curves (peak force vs peak velocity, per
    cycle) of all recordings, RMS against baseline per recording, and the F–v / F–x loops of
    each recording (measured grey, model coloured; long recordings thinned to `max_points`)."""
    from jaxdamper._mpl import pyplot

    plt = pyplot()
    n = len(recs)
    ncol = 4
    nrow = 1 + int(np.ceil(n / 2))
    fig = plt.figure(figsize=(16, 3.1 * nrow))
    gs = fig.add_gridspec(nrow, ncol)
    ax_curve = fig.add_subplot(gs[0, :2])
    ax_bar = fig.add_subplot(gs[0, 2:])
    per = {e["name"]: e for e in (res.per_recording if res is not None else [])}
    names, rms, base = [], [], []
    for i, (rec, Fm) in enumerate(zip(recs, model_forces)):
        c = f"C{i % 10}"
        meas = cycle_peaks(rec, rec.force)
        mod = cycle_peaks(rec, Fm)
        lab = rec.name.removesuffix(".csv")
        for key_v, key_f in (("v_comp", "f_comp"), ("v_reb", "f_reb")):
            ax_curve.plot(meas[key_v], meas[key_f], "o", ms=4, mfc="none", color=c,
                          label=lab if key_v == "v_comp" else None)
            ax_curve.plot(mod[key_v], mod[key_f], "x", ms=4, color=c)
        m = rec.mask
        r = np.asarray(Fm)[m] - rec.force[m]
        names.append(lab.replace("_s", "\ns", 1))
        rms.append(float(np.sqrt(np.mean(r**2))))
        base.append(per.get(rec.name, {}).get("baseline_rms", np.nan))
        # loops
        row, col = 1 + i // 2, 2 * (i % 2)
        step = max(1, int(m.sum()) // max_points)
        v = rec.velocity()[m][::step]
        y = rec.y_smooth[m][::step] * 1e3
        F = rec.force[m][::step]
        Fmm = np.asarray(Fm)[m][::step]
        a = fig.add_subplot(gs[row, col])
        a.plot(v, F, ".", ms=0.8, color="0.55", label="measured")
        a.plot(v, Fmm, ".", ms=0.8, color=c, label="model")
        a.set_title(f"{lab}: F–v, rms {rms[-1]:.1f} N ({100 * rms[-1] / np.ptp(rec.force[m]):.1f}"
                    " % p-p)", fontsize=8)
        a.set_xlabel("v [m/s] (+ compression)", fontsize=7)
        a.set_ylabel("F [N]", fontsize=7)
        a.tick_params(labelsize=7)
        a.grid(alpha=0.3)
        a = fig.add_subplot(gs[row, col + 1])
        a.plot(y, F, ".", ms=0.8, color="0.55")
        a.plot(y, Fmm, ".", ms=0.8, color=c)
        a.set_title(f"{lab}: F–x", fontsize=8)
        a.set_xlabel("x from mid stroke [mm] (+ compression)", fontsize=7)
        a.tick_params(labelsize=7)
        a.grid(alpha=0.3)
    ax_curve.axhline(0, color="k", lw=0.5)
    ax_curve.axvline(0, color="k", lw=0.5)
    ax_curve.set_xlabel("peak velocity of the cycle [m/s] (+ compression, − rebound)")
    ax_curve.set_ylabel("peak force [N]")
    ax_curve.set_title("damper curves per cycle: o measured, x model", fontsize=9)
    ax_curve.legend(fontsize=7, ncol=2)
    ax_curve.grid(alpha=0.3)
    xs = np.arange(n)
    ax_bar.bar(xs - 0.2, rms, 0.4, label="model (joint fit)")
    ax_bar.bar(xs + 0.2, base, 0.4, label="algebraic baseline (own fit, 7 terms)")
    ax_bar.set_xticks(xs)
    ax_bar.set_xticklabels(names, fontsize=6)
    ax_bar.set_ylabel("RMS [N]")
    ax_bar.legend(fontsize=7)
    ax_bar.grid(alpha=0.3, axis="y")
    head = title or "jaxdamper fit --recordings: one damper, every run of the log"
    if res is not None:
        head += f" — rms {res.rms:.2f} N over {res.n_samples} samples, R² {res.r2:.4f}"
    fig.suptitle(head, fontsize=10)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=72)
    plt.close(fig)
