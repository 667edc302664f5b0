"""What does the comfort vs road-holding trade-off of the quarter-car look like over the valve
spring, where is the gradient optimum, and what does the blow-off valve do to the body
acceleration PSD? (issue 13)

    python benchmarks/bench_vehicle_design.py [--from-json]

1. k swept (24 values, 1e4…1e6 N/m) at d = 1.5, 2, 3 mm on ISO 8608 class C at 20 m/s; the
   gradient optimum (min Wk-weighted acceleration s.t. tyre load ratio ≤ 0.3, travel ≤ 25 mm)
   over k at d = 2 mm and over (d, k), each checked against its neighbours
   → docs/figures/vehicle_tradeoff.png.
2. 40 s with the valve working at the k optimum and held shut → docs/figures/vehicle_psd.png.
Writes results/vehicle_design.json (→ vehicle_design.md by render.py).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
from _common import ROOT, Result

FIG = os.path.join(ROOT, "docs", "figures")


def tradeoff(report):
    from jaxdamper.design.auglag import OptimizerSettings
    from jaxdamper.vehicle.design import (
        VehicleDesignProblem,
        check_vehicle_design,
        optimize_vehicle_design,
    )
    from jaxdamper.vehicle.figures import tradeoff_figure
    from jaxdamper.vehicle.sweep import vehicle_batch

    setting = dict(road="iso8608:C:20:0", t_end=7.0, t_start=2.0, rtol=1e-5, atol=1e-7)
    ks = np.geomspace(1e4, 1e6, 24)
    t = time.perf_counter()
    curves = []
    scans = {}
    for d in (1.5e-3, 2.0e-3, 3.0e-3):
        r = vehicle_batch({"k": ks}, {"d": d}, **setting, chunk=24)
        scans[d] = r
        curves.append((f"k swept, d = {d * 1e3:.1f} mm", r["rms_tyre_load_ratio"],
                       r["rms_body_acc_wk"], ks, "k"))
    t_scan = time.perf_counter() - t
    limits = (("rms_tyre_load_ratio", 0.3), ("max_travel", 0.025))
    prob = VehicleDesignProblem(names=("k",), lower=(1e4,), upper=(1e6,), limits=limits,
                                base=(("d", 2e-3),), **setting)
    st = OptimizerSettings(max_steps=80, inner_steps=10, learning_rate=0.05, mu=100.0)
    t = time.perf_counter()
    res = optimize_vehicle_design(prob, settings=st, starts=1)
    t_opt = time.perf_counter() - t
    chk = check_vehicle_design(prob, res)
    prob2 = VehicleDesignProblem(names=("d", "k"), lower=(1e-3, 1e4), upper=(3e-3, 1e6),
                                 limits=limits, **setting)
    t = time.perf_counter()
    res2 = optimize_vehicle_design(prob2, settings=st, starts=2)
    t_opt2 = time.perf_counter() - t
    chk2 = check_vehicle_design(prob2, res2)
    m = res["metrics"]
    m2 = res2["metrics"]
    tradeoff_figure(
        os.path.join(FIG, "vehicle_tradeoff.png"), curves,
        optimum=(m["rms_tyre_load_ratio"], m["rms_body_acc_wk"],
                 f"gradient optimum, d = 2 mm: k = {res['params']['k']:.3g} N/m "
                 "(travel ≤ 25 mm binds)"),
        limit=0.3,
        title="full damper (M7) in a heavy-truck corner on ISO 8608 class C at 20 m/s: "
              "comfort vs road holding")
    r20 = scans[2.0e-3]
    i_c = int(np.argmin(r20["rms_body_acc_wk"]))
    i_r = int(np.argmin(r20["rms_tyre_load_ratio"]))
    report.update(tradeoff=dict(
        scan_s=t_scan, k=ks.tolist(), d2mm={k: np.asarray(v).tolist() for k, v in r20.items()},
        comfort_best_k=float(ks[i_c]), comfort_best_wk=float(r20["rms_body_acc_wk"][i_c]),
        road_best_k=float(ks[i_r]), road_best_ratio=float(r20["rms_tyre_load_ratio"][i_r]),
        opt1=dict(params=res["params"], metrics=m, iterations=res["iterations"],
                  wall_s=t_opt, check=chk, n_traces=res["optimizer"].n_traces),
        opt2=dict(params=res2["params"], metrics=m2, iterations=res2["iterations"],
                  wall_s=t_opt2, check=chk2)))
    return res


def psd(report, k_opt):
    from jaxdamper.params import Params
    from jaxdamper.vehicle import simulate_vehicle
    from jaxdamper.vehicle.figures import psd_figure

    runs = []
    t = time.perf_counter()
    for label, p in ((f"blow-off valve working (d = 2 mm, k = {k_opt:.3g} N/m)",
                      Params(d=2e-3, k=k_opt)),
                     ("valve held shut (same orifice; preload 1 m)", Params(d=2e-3, k=k_opt,
                                                                            x_pre=1.0))):
        r = simulate_vehicle(params=p, road="iso8608:C:20:0", t_end=42.0, t_start=2.0,
                             n_save=16001, rtol=1e-6, atol=1e-8, max_steps=2_000_000)
        runs.append((label, r))
    psd_figure(os.path.join(FIG, "vehicle_psd.png"),
               [(f"{lab}: a_wk,rms = {r.metrics['rms_body_acc_wk']:.3g} m/s²", r["t"],
                 r["body_acc"]) for lab, r in runs],
               title="body acceleration, ISO 8608 class C at 20 m/s, 40 s measured")
    report["psd"] = dict(wall_s=time.perf_counter() - t, runs=[
        dict(label=lab, metrics=r.metrics, n_steps=r.n_steps) for lab, r in runs])


def to_result(r: dict, res: Result) -> Result:
    t = r.get("tradeoff")
    if t:
        rows = []
        for lab, o in (("k (d = 2 mm)", t["opt1"]), ("d, k", t["opt2"])):
            mm = o["metrics"]
            rows.append([lab, ", ".join(f"{n} = {v:.4g}" for n, v in o["params"].items()),
                         mm["rms_body_acc_wk"], mm["rms_tyre_load_ratio"],
                         1e3 * mm["max_travel"], o["iterations"], o["wall_s"],
                         f"{'passed' if o['check']['passed'] else 'FAILED'} "
                         f"({o['check']['sweep_better']} of {o['check']['sweep_points']} "
                         "neighbours better)"])
        res.table("Gradient design (min rms_body_acc_wk s.t. rms_tyre_load_ratio ≤ 0.3, "
                  "max_travel ≤ 25 mm)", ["variables", "optimum", "a_wk [m/s²]", "tyre ratio",
                                          "max travel [mm]", "iterations", "wall [s]", "check"],
                  rows, formats=["", "", ".4f", ".4f", ".2f", "", ".0f", ""],
                  note="Augmented Lagrangian + Adam, forward mode through the solve.")
        res.note(f"k swept (24 values) at d = 1.5, 2, 3 mm: {t['scan_s']:.1f} s for the 72 "
                 f"points. At d = 2 mm comfort is best at k = {t['comfort_best_k']:.3g} N/m "
                 f"(a_wk = {t['comfort_best_wk']:.3f} m/s²) and road holding at k = "
                 f"{t['road_best_k']:.3g} N/m (ratio {t['road_best_ratio']:.3f}): between the "
                 "two lies the trade-off (docs/figures/vehicle_tradeoff.png).")
    p = r.get("psd")
    if p:
        res.table("Body acceleration with and without the blow-off valve (40 s measured)",
                  ["run", "a_rms [m/s²]", "a_wk [m/s²]", "tyre ratio", "max travel [mm]",
                   "damper power [W]", "steps"],
                  [[w["label"], w["metrics"]["rms_body_acc"], w["metrics"]["rms_body_acc_wk"],
                    w["metrics"]["rms_tyre_load_ratio"], 1e3 * w["metrics"]["max_travel"],
                    w["metrics"]["damper_power"], w["n_steps"]] for w in p["runs"]],
                  formats=["", ".3f", ".3f", ".3f", ".1f", ".0f", ""],
                  note="ISO 8608 class C at 20 m/s, d = 2 mm at the k optimum; 'held shut' "
                  "sets the preload to 1 m with the same orifice (docs/figures/vehicle_psd.png).")
    res.raw.update(r)
    return res


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--from-json", action="store_true", help="only rebuild the tables")
    a = ap.parse_args(argv)
    import jaxdamper  # noqa: F401

    res = Result("vehicle_design", "What does the quarter-car's comfort vs road-holding "
                 "trade-off look like, where is the gradient optimum, and what does the valve do "
                 "to the body acceleration?", __file__)
    if a.from_json:
        old = res.previous()
        res.rebuilt_from(old)
        to_result(old["raw"], res).save()
        return 0
    os.makedirs(FIG, exist_ok=True)
    report = {}
    opt = tradeoff(report)
    psd(report, opt["params"]["k"])
    to_result(report, res).save()
    return 0


if __name__ == "__main__":
    sys.exit(main())
