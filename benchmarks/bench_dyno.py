"""Does the dyno, target-curve fit and click search meet issue 19's targets (accuracy against
the event-located reference, recovery of hidden parameters, time)?

    python benchmarks/bench_dyno.py [--only a,b,…] [--from-json]

Writes benchmarks/results/dyno.json (raw: each part's dict; → dyno.md by render.py);
`--from-json` rebuilds the tables from the raw parts already there (no solve).

Parts: `reference` the dyno curve of the paper's full model (reference set) against the
event-located SciPy M7 of tests/scipy_reference.py at five speeds; `speed` a 4-speed dyno of one
design after compile; `recovery` a target made by the model at hidden (d, k, X_c) recovered
from four starts; `unreachable` the same target with d held above its true value; `clicks` a
10 000-setting exhaustive click sweep of a four-way adjustable quasi-static-valve damper
(synthetic adjuster map); `brute` the click search against a brute force of plain re-solves on
a small grid. Wall and CPU seconds (this process, all threads) for each; the machine is shared.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

import numpy as np
from _common import ROOT, Clock, Result

sys.path.insert(0, ROOT)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jaxdamper as jd  # noqa: E402
from jaxdamper.design.clicks import search_clicks  # noqa: E402
from jaxdamper.design.target import (  # noqa: E402
    CurveEvaluator,
    CurveProblem,
    TargetCurve,
    Variable,
    curve_report,
    fit_curve,
)
from jaxdamper.dyno import DEFAULT_SPEEDS, dyno  # noqa: E402

STROKE, CYCLES = 0.02, 2
SPEEDS = (0.05, 0.13, 0.26, 0.52, 1.05)
HIDDEN = dict(d=3.0e-3, k=1.5e5, x_pre=1.2e-3)


def part_reference():
    sys.path.insert(0, ROOT)
    from tests.scipy_reference import REF
    from tests.test_dyno import _reference_curve

    with Clock() as c:
        cur = dyno(jd.Params(), stroke=STROKE, speeds=SPEEDS, cycles=CYCLES)
    rows = []
    with Clock() as cr:
        for i, v in enumerate(SPEEDS):
            ref = _reference_curve(REF, STROKE, v, cycles=CYCLES)
            rows.append(dict(speed=v, **{k: dict(jaxdamper=float(getattr(cur, k)[i]),
                                                  reference=ref[k],
                                                  rel=float(getattr(cur, k)[i]) / ref[k] - 1)
                                         for k in ("force_compression", "force_rebound",
                                                   "energy")},
                             openings=int(cur.extra["valve_openings"][i])))
    return dict(rows=rows, wall=c.wall, cpu=c.cpu, ref_wall=cr.wall)


def part_speed():
    with Clock() as c0:
        dyno(jd.Params(), speeds=DEFAULT_SPEEDS)
    walls, cpus = [], []
    for f in (1.1, 1.2, 0.9, 0.8, 1.05):
        with Clock() as c:
            r = dyno(jd.Params().replace(d=5e-4 * f, k=2e5 / f), speeds=DEFAULT_SPEEDS)
        assert np.all(r.extra["status"] == 0)
        walls.append(c.wall)
        cpus.append(c.cpu)
    return dict(first_wall=c0.wall, first_cpu=c0.cpu, median_wall=statistics.median(walls),
                median_cpu=statistics.median(cpus), steps=[int(v) for v in r.extra["n_steps"]],
                speeds=list(DEFAULT_SPEEDS), stroke=0.05, cycles=3)


def _hidden_target():
    c = dyno(jd.Params().replace(**HIDDEN), stroke=STROKE, speeds=SPEEDS, cycles=CYCLES,
             rtol=1e-9, atol=1e-11)
    return TargetCurve(SPEEDS, tuple(c.force_compression), tuple(c.force_rebound),
                       stroke=STROKE, cycles=CYCLES)


def part_recovery():
    t = _hidden_target()
    pb = CurveProblem(t, (Variable("d", 1e-3, 5e-3), Variable("k", 5e4, 8e5),
                          Variable("x_pre", 2e-4, 3e-3)))
    with Clock() as c:
        res = fit_curve(pb, starts=4, seed=1, max_iter=25)
    b = res["best"]
    rep = curve_report(pb, res["x"][b], {k: v[b] for k, v in res["evaluation"]["aux"].items()})
    starts = []
    for s in range(res["x"].shape[0]):
        e = curve_report(pb, res["x"][s], {k: v[s] for k, v in
                                            res["evaluation"]["aux"].items()})
        starts.append(dict(x=[float(v) for v in res["x"][s]],
                           rms=e["curve_rms_relative"]))
    return dict(wall=c.wall, cpu=c.cpu, iterations=res["iterations"], best=b,
                rms=rep["curve_rms_relative"], x=[float(v) for v in res["x"][b]],
                param_err={n: float(res["x"][b, j] / HIDDEN[n] - 1)
                           for j, n in enumerate(pb.names)}, starts=starts)


def part_unreachable():
    t = _hidden_target()
    pb = CurveProblem(t, (Variable("d", 3.6e-3, 5e-3), Variable("x_pre", 2e-4, 3e-3)))
    with Clock() as c:
        res = fit_curve(pb, jd.Params().replace(k=HIDDEN["k"]), starts=2, seed=3, max_iter=20)
    b = res["best"]
    rep = curve_report(pb, res["x"][b], {k: v[b] for k, v in res["evaluation"]["aux"].items()},
                       u=res["u"][b], grad=res["grad"][b])
    return dict(wall=c.wall, cpu=c.cpu, rms=rep["curve_rms_relative"],
                max_err=rep["max_relative_error"], binding=rep["binding_bounds"],
                x=[float(v) for v in res["x"][b]], errors=rep["relative_errors"])


def qs_map(base, x):
    """A synthetic four-way adjuster law (the shape of the calibration's: exp for the bleeds,
    linear for the preloads): lsc → d, lsr → d_reb, hsc → x_pre, hsr → reb_x_pre."""
    return base.replace(d=2e-3 * jax.numpy.exp(0.08 * (x[2] - 4.5)),
                        d_reb=1.8e-3 * jax.numpy.exp(0.08 * (x[3] - 4.5)),
                        x_pre=0.8e-3 * (1 + 0.1 * (x[0] - 4.5)),
                        reb_x_pre=1.0e-3 * (1 + 0.1 * (x[1] - 4.5)))


def _qs_problem():
    from jaxdamper.calibration.fit import model_by_name

    model = model_by_name("quasi-static-valve", separate_valves=True)
    base = jd.Params().with_rebound_valve()
    ref = dyno(qs_map(base, np.array([3.0, 6.0, 2.0, 7.0])), model=model, stroke=0.05,
               speeds=DEFAULT_SPEEDS, cycles=2)
    bump = np.array([1.01, 0.99, 1.02, 0.995])
    t = TargetCurve(DEFAULT_SPEEDS, tuple(ref.force_compression * bump),
                    tuple(ref.force_rebound * bump[::-1]), stroke=0.05, cycles=2)
    var = tuple(Variable(n, 0, 9, integer=True, scale="linear")
                for n in ("hsc", "hsr", "lsc", "lsr"))
    return CurveProblem(t, var), model, base, ref


def part_clicks():
    pb, model, base, ref = _qs_problem()
    ev = CurveEvaluator(pb, base, model=model, param_map=qs_map)
    with Clock() as c0:  # compile + one chunk
        ev.evaluate(np.zeros((256, 4)) + 0.5)
    with Clock() as c:
        res = search_clicks(pb, ev, top=5, exhaustive_limit=10_000, chunk=256)
    with Clock() as cl:  # the same problem by relaxation + rounding + local search
        loc = search_clicks(pb, ev, top=5, exhaustive_limit=0, starts=4, max_iter=15)
    return dict(settings=res["grid_size"], method=res["method"], wall=c.wall, cpu=c.cpu,
                compile_wall=c0.wall, steps=[int(v) for v in ref.extra["n_steps"]],
                top=[dict(x=[int(v) for v in t["x"]], cost=t["cost"]) for t in res["top"]],
                local=dict(wall=cl.wall, cpu=cl.cpu, evaluated=loc["evaluated"],
                           top=[dict(x=[int(v) for v in t["x"]], cost=t["cost"])
                                for t in loc["top"][:3]]))


def part_brute():
    from tests.test_clicks import SPEEDS as SP2
    from tests.test_clicks import STROKE as S2
    from tests.test_clicks import synthetic_map

    ref = dyno(synthetic_map(jd.Params(), np.array([2.0, 1.0])), stroke=S2, speeds=SP2,
               cycles=2)
    bump = np.array([1.02, 0.99, 1.01])
    t = TargetCurve(SP2, tuple(ref.force_compression * bump),
                    tuple(ref.force_rebound * bump[::-1]), stroke=S2, cycles=2)
    pb = CurveProblem(t, (Variable("lsc", 0, 5, integer=True, scale="linear"),
                          Variable("hsc", 0, 4, integer=True, scale="linear")))
    ev = CurveEvaluator(pb, jd.Params(), param_map=synthetic_map)
    brute = {}
    with Clock() as cb:
        for lsc in range(6):
            for hsc in range(5):
                c = dyno(synthetic_map(jd.Params(), np.array([lsc, hsc], float)), stroke=S2,
                         speeds=SP2, cycles=2)
                e = np.concatenate([c.force_compression / np.array(t.force_compression) - 1,
                                    c.force_rebound / np.array(t.force_rebound) - 1])
                brute[(lsc, hsc)] = float(np.mean(e**2))
    with Clock() as ce:
        ex = search_clicks(pb, ev, top=30)
    with Clock() as cl:
        loc = search_clicks(pb, ev, top=3, exhaustive_limit=0, starts=3, max_iter=10)
    order = sorted(brute, key=brute.get)
    got = [tuple(int(v) for v in r["x"]) for r in ex["top"]]
    return dict(grid=30, brute_best=list(order[0]), exhaustive_best=list(got[0]),
                ranking_equal=got == order,
                max_cost_rel=float(max(abs(r["cost"] / brute[g] - 1)
                                       for r, g in zip(ex["top"], got))),
                local_best=[int(v) for v in loc["top"][0]["x"]], local_evaluated=loc["evaluated"],
                wall=dict(brute=cb.wall, exhaustive=ce.wall, local=cl.wall))


PARTS = dict(reference=part_reference, speed=part_speed, recovery=part_recovery,
             unreachable=part_unreachable, clicks=part_clicks, brute=part_brute)


def to_result(parts: dict, res: Result) -> Result:
    """The tables of the raw parts (each part's dict as measured)."""
    res.table("Against the issue's targets", ["target", "wanted", "measured", "met"],
              _summary(parts))
    r = parts.get("reference")
    if r:
        res.table("Dyno curve of the paper's full model against the event-located reference",
                  ["speed [m/s]", "F_c jaxdamper [N]", "F_c ref [N]", "rel", "F_r rel",
                   "energy rel", "openings"],
                  [[w["speed"], w["force_compression"]["jaxdamper"],
                    w["force_compression"]["reference"], w["force_compression"]["rel"],
                    w["force_rebound"]["rel"], w["energy"]["rel"], w["openings"]]
                   for w in r["rows"]], formats=["g", ".1f", ".1f", "+.2e", "+.2e", "+.2e", ""],
                  note=f"Reference set, stroke {STROKE * 1e3:g} mm, {CYCLES} cycles, the last "
                  "evaluated; jaxdamper at its defaults (rtol 1e-6, atol 1e-8, one vmapped "
                  "batch); reference SciPy DOP853 with the seat by event location, rtol 1e-10 "
                  f"(tests/scipy_reference.py). jaxdamper {r['wall']:.1f} s wall with compile; "
                  f"the reference {r['ref_wall']:.0f} s.")
    s = parts.get("speed")
    if s:
        res.note(f"A 4-speed dyno of one design (speeds {s['speeds']} m/s, stroke "
                 f"{s['stroke'] * 1e3:g} mm, {s['cycles']} cycles, full model): first call "
                 f"{s['first_wall']:.1f} s wall ({s['first_cpu']:.1f} CPU-s, compile included); "
                 f"then, new parameters each call (no recompile), median of 5: "
                 f"{s['median_wall']:.3f} s wall, {s['median_cpu']:.3f} CPU-s. Steps per speed "
                 f"{s['steps']}.")
    r = parts.get("recovery")
    if r:
        res.table("A target made by the model at hidden parameters: the starts",
                  ["start", "d [m]", "k [N/m]", "X_c [m]", "curve RMS"],
                  [[i] + st["x"] + [st["rms"]] for i, st in enumerate(r["starts"])],
                  formats=["", ".4g", ".4g", ".4g", ".2e"],
                  note=f"Hidden d = 3 mm, k = 1.5·10⁵ N/m, X_c = 1.2 mm; target = their curve "
                  f"at {SPEEDS} m/s (rtol 1e-9); free d ∈ [1, 5] mm, k ∈ [5·10⁴, 8·10⁵], X_c ∈ "
                  f"[0.2, 3] mm from 4 starts, projected Levenberg–Marquardt, "
                  f"{r['iterations']} iterations: best start {r['best']}, parameter errors "
                  + ", ".join(f"{n} {v:+.2e}" for n, v in r["param_err"].items())
                  + f"; {r['wall']:.0f} s wall, {r['cpu']:.0f} CPU-s with compile. The other "
                  "starts end in local minima (a larger orifice with a stiffer preload mimics "
                  "the knee): the multi-start is needed.")
    u = parts.get("unreachable")
    if u:
        res.note(f"Unreachable target (d held to [3.6, 5] mm, true 3 mm): d = {u['x'][0]:.4g} m,"
                 f" X_c = {u['x'][1]:.4g} m, curve RMS {u['rms']:.3f} (largest point "
                 f"{u['max_err']:.3f}); binding: "
                 + ", ".join(f"{b['name']} at its {b['bound']} bound {b['value']:g} (∂J/∂u = "
                             f"{b['sensitivity']:.3g})" for b in u["binding"])
                 + f". {u['wall']:.0f} s wall, {u['cpu']:.0f} CPU-s.")
    c = parts.get("clicks")
    if c:
        res.table("A 10 000-setting click sweep: top settings (hsc, hsr, lsc, lsr)",
                  ["method", "setting", "J"],
                  [["exhaustive", t["x"], t["cost"]] for t in c["top"]]
                  + [["relaxation + rounding + local search", t["x"], t["cost"]]
                     for t in c["local"]["top"][:1]], formats=["", "", ".2e"],
                  note="Four-way adjustable quasi-static-valve damper, synthetic adjuster map, "
                  f"positions 0–9 each: {c['settings']} settings × 4 speeds exhaustively in "
                  f"chunks of 256 settings: {c['wall']:.1f} s wall, {c['cpu']:.1f} CPU-s after a "
                  f"{c['compile_wall']:.1f} s compile + first chunk; the local search solved "
                  f"{c['local']['evaluated']} settings in {c['local']['wall']:.0f} s. Target "
                  "made at (3, 6, 2, 7) and perturbed by 1–2 %.")
    b = parts.get("brute")
    if b:
        res.note(f"Click search against brute force ({b['grid']} settings, full model): brute "
                 f"force best {b['brute_best']}, exhaustive {b['exhaustive_best']} (ranking "
                 f"equal: {b['ranking_equal']}, costs within {b['max_cost_rel']:.1e}), local "
                 f"search {b['local_best']} after {b['local_evaluated']} settings.")
    res.raw.update(parts)
    return res


def _summary(res) -> list:
    """The issue's targets, one row each."""
    rows = []
    r = res.get("reference")
    if r:
        worst = max(abs(row[k]["rel"]) for row in r["rows"]
                    for k in ("force_compression", "force_rebound", "energy"))
        rows.append(("dyno curve of the full model vs event-located reference", "≤ 0.5 %",
                     f"{worst:.1e} at {len(r['rows'])} speeds", worst <= 5e-3))
    r = res.get("recovery")
    if r:
        pe = max(abs(v) for v in r["param_err"].values())
        rows.append(("hidden-parameter recovery: curve RMS / parameters", "≤ 1 % / ≤ 3 %",
                     f"{r['rms']:.1e} / {pe:.1e}", r["rms"] <= 1e-2 and pe <= 3e-2))
        rows.append(("… its time, 4 starts, compile included", "≤ 2 min on 2 cores",
                     f"{r['wall']:.0f} s wall, {r['cpu']:.0f} CPU-s", r["wall"] <= 120))
    u = res.get("unreachable")
    if u:
        rows.append(("unreachable target: best compromise, binding bound named", "names d low",
                     ", ".join(f"{b['name']} {b['bound']}" for b in u["binding"]),
                     [(b["name"], b["bound"]) for b in u["binding"]] == [("d", "low")]))
    b = res.get("brute")
    if b:
        rows.append(("click search vs brute force (30 settings)", "same optimum",
                     f"exhaustive {b['exhaustive_best']}, local {b['local_best']}, brute "
                     f"{b['brute_best']}", b["exhaustive_best"] == b["brute_best"]
                     == b["local_best"]))
    s = res.get("speed")
    if s:
        rows.append(("4-speed dyno of one design after compile", "≤ 2 s",
                     f"{s['median_wall']:.2f} s wall", s["median_wall"] <= 2))
    c = res.get("clicks")
    if c:
        rows.append(("10 000-setting click sweep", "≤ 2 min",
                     f"{c['wall']:.0f} s wall, {c['cpu']:.0f} CPU-s (+{c['compile_wall']:.0f} s "
                     "compile)", c["wall"] <= 120))
    return [list(r) for r in rows]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", default=",".join(PARTS))
    ap.add_argument("--from-json", action="store_true",
                    help="rebuild the tables from the raw parts in results/dyno.json")
    a = ap.parse_args()
    res = Result("dyno", "Do the dyno, target-curve fit and click search meet issue 19's "
                 "targets?", __file__)
    old = res.previous()
    parts = dict(old.get("raw", {}))
    if a.from_json:
        res.rebuilt_from(old)
    else:
        for name in a.only.split(","):
            print(f"--- {name}", flush=True)
            parts[name] = PARTS[name]()
            print(json.dumps(parts[name], default=str)[:2000], flush=True)
    if not a.from_json:
        res.kept(set(parts) & set(PARTS) - set(a.only.split(",")), old)
    to_result({k: v for k, v in parts.items() if k in PARTS}, res).save()


if __name__ == "__main__":
    main()
