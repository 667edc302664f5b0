"""Does the recording smoother keep a long or tiled dyno recording's stroke and prediction?
(issue 18 item 1; `python benchmarks/bench_smoothing.py`, writes results/smoothing.json)

Needs ../shared/data/dyno/. One fit (`jaxdamper fit` of `t1_1_1_18_18_s6_n10_100psi.csv`, the
default model and free set) is predicted over
* the shared 100-cycle `t1_3_3_18_18_s5_n100_50psi.csv` with the new smoother (auto: zero-phase
  low-pass at 20× the cycle frequency) and with two reference smoothers: scipy's global GCV
  smoothing spline (the old one, which happens to survive on this file: its stroke is within
  0.08 mm of the raw one) and GCV splines fitted on windows of 3000 samples (overlapping by 500,
  blended linearly), which cannot collapse a long record;
* the 10-cycle s6 recording tiled 10× (timestamps continued), new smoother against the same
  recording untiled.
Each smoother's stroke against the raw one, and the predictions' RMS against the measured force
and against each other.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np
from _common import ROOT, Result

DYNO = os.path.join(ROOT, "..", "shared", "data", "dyno")
F100 = os.path.join(DYNO, "t1_3_3_18_18_s5_n100_50psi.csv")
F11 = os.path.join(DYNO, "t1_1_1_18_18_s6_n10_100psi.csv")


def windowed_gcv(t, y, win=3000, overlap=500):
    """GCV smoothing splines on overlapping windows, blended linearly over the overlaps."""
    from scipy.interpolate import make_smoothing_spline

    n = t.size
    acc, wsum = np.zeros(n), np.zeros(n)
    start = 0
    while True:
        stop = min(n, start + win)
        seg = slice(start, stop)
        ys = make_smoothing_spline(t[seg], y[seg])(t[seg])
        w = np.ones(stop - start)
        ramp = np.linspace(0, 1, overlap + 2)[1:-1]
        if start > 0:
            w[:overlap] = ramp
        if stop < n:
            w[-overlap:] = ramp[::-1]
        acc[seg] += w * ys
        wsum[seg] += w
        if stop == n:
            break
        start = stop - overlap
    return acc / wsum


def main():
    from jaxdamper.calibration.config import FitConfig, recording_config_for
    from jaxdamper.calibration.predict import predict
    from jaxdamper.calibration.recording import read_recording, recording_from_arrays

    if not os.path.isdir(DYNO):
        sys.exit("benchmarks/bench_smoothing.py needs ../shared/data/dyno/")
    load0 = os.getloadavg()[0]
    tmp = tempfile.mkdtemp()
    out = os.path.join(tmp, "f11")
    t0 = time.time()
    subprocess.run([sys.executable, "-m", "jaxdamper", "fit", F11, "--out", out, "--quiet"],
                   check=True)
    fit_wall = time.time() - t0
    with open(os.path.join(out, "fit.json")) as fh:
        fit = json.load(fh)
    cfg = FitConfig()
    rows = []

    rec = read_recording(F100, recording_config_for(cfg, F100))
    raw = read_recording(F100, dict(recording_config_for(cfg, F100), smoothing="none"))
    c0 = time.process_time()
    res_new, F_new = predict(fit, rec, dict(rec.overrides))
    cpu_predict = time.process_time() - c0
    smoothers = {"new (auto low-pass, %.3g Hz)" % rec.info["smoothing_cutoff_hz"]: (rec.y_smooth,
                                                                                  F_new, res_new)}
    from scipy.interpolate import make_smoothing_spline

    refs = {"global GCV spline (old)": make_smoothing_spline(raw.t, raw.y)(raw.t),
            "GCV splines on 3000-sample windows": windowed_gcv(raw.t, raw.y)}
    for name, ys in refs.items():
        r2 = read_recording(F100, dict(recording_config_for(cfg, F100), smoothing="none"))
        r2.y_smooth = ys
        res, F = predict(fit, r2, dict(r2.overrides))
        smoothers[name] = (ys, F, res)
    res_none, F_none = predict(fit, raw, dict(raw.overrides))
    smoothers["none (raw)"] = (raw.y, F_none, res_none)
    m = rec.mask
    for name, (ys, F, res) in smoothers.items():
        rows.append((name, np.ptp(ys) * 1e3, res["rms"], res["rms_relative"] * 100,
                     {k: 100 * np.sqrt(np.mean((F[m] - Fr[m]) ** 2)) / np.ptp(rec.force[m])
                      for k, (_, Fr, _) in smoothers.items()}))

    # tiled 10x
    r11 = read_recording(F11, recording_config_for(cfg, F11))
    raw11 = read_recording(F11, dict(recording_config_for(cfg, F11), smoothing="none"))
    dt = float(np.median(np.diff(raw11.t)))
    span = raw11.t[-1] + dt
    tt = np.concatenate([raw11.t + k * span for k in range(10)])
    tiled = recording_from_arrays(tt, np.tile(-raw11.y, 10), np.tile(raw11.force, 10),
                                  config={"force_sign": 1}, name="tiled")
    tiled.overrides = dict(r11.overrides)
    gcv_tiled = make_smoothing_spline(tt, tiled.y)(tt)
    res_t, F_t = predict(fit, tiled, dict(tiled.overrides))
    res_1, F_1 = predict(fit, r11, dict(r11.overrides))

    names = list(smoothers)
    res = Result("smoothing", "Does the recording smoother keep a long or tiled dyno "
                 "recording's stroke and prediction?", __file__)
    res.d["load"]["start"] = round(load0, 2)
    res.table(f"The shared 100-cycle recording `{os.path.basename(F100)}` ({len(raw.t):,} "
              f"samples, raw stroke {np.ptp(raw.y) * 1e3:.3f} mm)",
              ["smoother", "stroke p-p [mm]", "predict RMS [N]", "of p-p [%]"]
              + [f"vs {n} [% p-p]" for n in names],
              [[name, ptp, rms, rel] + [d[n] for n in names] for name, ptp, rms, rel, d in rows],
              formats=["", ".3f", ".3f", ".2f"] + [".3f"] * len(names),
              note=f"Fit: `jaxdamper fit {os.path.basename(F11)}` (default model and free set, "
              f"RMS {fit['rms']:.3g} N, wall {fit_wall:.0f} s), predicted over the recording "
              "with its own p_gas.")
    ref = "GCV splines on 3000-sample windows"
    rel_diff = abs(rows[0][2] - smoothers[ref][2]["rms"]) / smoothers[ref][2]["rms"] * 100
    res.value("predict_rms_rel_diff_pct", rel_diff,
              f"Predicting with the new smoother is within **{rel_diff:.2f} %** of the same "
              f"prediction with a correct smoother ({ref}; target 2 %); the two predicted "
              f"forces differ by {rows[0][4][ref]:.3f} % of the measured peak-to-peak (RMS).")
    res.note(f"CPU time of the prediction with the new smoother {cpu_predict:.1f} s; process "
             f"CPU time (user+sys of this script and its children) {_cpu():.0f} s.")
    res.table(f"`{os.path.basename(F11)}` tiled 10× ({len(tt):,} samples, timestamps "
              "continued, 9 jumps at the seams)", ["smoother", "stroke p-p [mm]",
                                                    "predict RMS [N]"],
              [["raw", np.ptp(tiled.y) * 1e3, None],
               ["global GCV spline (old)", np.ptp(gcv_tiled) * 1e3, None],
               ["new, tiled", np.ptp(tiled.y_smooth) * 1e3, res_t["rms"]],
               ["new, the untiled recording", np.ptp(r11.y_smooth) * 1e3, res_1["rms"]]],
              formats=["", ".3f", ".3f"],
              note="The tiled prediction's RMS includes the 9 seams, where the model is "
              "restarted by nothing: the displacement jumps between two samples.")
    res.save()


def _cpu():
    a = resource.getrusage(resource.RUSAGE_SELF)
    b = resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


if __name__ == "__main__":
    main()
