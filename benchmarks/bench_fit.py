"""Issue 10's targets on the shared dyno recordings, measured: `python benchmarks/bench_fit.py`
(writes benchmarks/results/fit.md and, with --figures, docs/figures/fit_*.png).

Issue 18, the test log: `python benchmarks/bench_fit.py --log-variant NAME OUT.json` (one
physics variant, VARIANTS: the joint fit and leave-one-setting-out, in one process; run the
variants in parallel), then `python benchmarks/bench_fit.py --log tanh=A.json,dahl=B.json`
(times the `fit --recordings` command and the 100-cycle `predict`, writes the report page and
fit.md's section after the issue 10 part).

Needs ../shared/data/dyno/ (the recordings may not be copied into the repository).
Rows: fit RMS against the README's baseline for both settings, the 150 psi prediction with only
p_gas changed, wall time of one `jaxdamper fit` command (cold process: import + compile + fit)
and of a fit in a warm process (median of 3), one residual+Jacobian of the quasi-static-valve
model against the paper's M7 with valve dynamics (same recording, same free set, same run),
the no-valve M6 fit, the temperature-following viscosity, and the residual autocorrelation.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
DYNO = os.path.join(ROOT, "..", "shared", "data", "dyno")
F33 = os.path.join(DYNO, "t1_3_3_24_24_s5_n10_100psi.csv")
F11 = os.path.join(DYNO, "t1_1_1_18_18_s6_n10_100psi.csv")
F150 = os.path.join(DYNO, "t1_1_1_18_18_s5_n10_150psi.csv")


def cli_fit(path, out, extra=()):
    t0 = time.time()
    subprocess.run([sys.executable, "-m", "jaxdamper", "fit", path, "--out", out, "--quiet",
                    *extra], check=True, capture_output=True)
    wall = time.time() - t0
    with open(os.path.join(out, "fit.json")) as fh:
        return json.load(fh), wall


def main(figures: bool):
    import jax

    import jaxdamper  # noqa: F401
    from jaxdamper.calibration.baseline import fit_baseline
    from jaxdamper.calibration.config import FitConfig, recording_config_for, start_params
    from jaxdamper.calibration.fit import DEFAULT_FREE, Problem, fit_model, model_by_name
    from jaxdamper.calibration.predict import predict
    from jaxdamper.calibration.recording import read_recording

    if not os.path.isdir(DYNO):
        sys.exit("benchmarks/bench_fit.py needs ../shared/data/dyno/")
    load0 = os.getloadavg()[0]
    tmp = tempfile.mkdtemp()
    # 1. the two fits as a user runs them: one command each, cold process
    fit33, wall33 = cli_fit(F33, os.path.join(tmp, "f33"))
    fit11, wall11 = cli_fit(F11, os.path.join(tmp, "f11"))
    cfg = FitConfig()
    rec33 = read_recording(F33, recording_config_for(cfg, F33))
    rec11 = read_recording(F11, recording_config_for(cfg, F11))
    rec150 = read_recording(F150, recording_config_for(cfg, F150))
    base_pred = fit_baseline(rec11).rms_on(rec150)
    pred, force150 = predict(fit11, rec150, {"p_gas": 1034e3})
    pred_same, _ = predict(fit11, rec150, {"p_gas": fit11["params"]["p_gas"]})
    # 2. warm process: median of 3 fits of the 10-cycle 3_3 recording
    base = start_params(cfg)
    warm = []
    t0 = time.time()
    fit_model([rec33], base=base, progress=False)  # compile
    first = time.time() - t0
    for _ in range(3):
        t0 = time.time()
        res = fit_model([rec33], base=base, progress=False)
        warm.append(time.time() - t0)
    # 3. per-evaluation cost: quasi-static valve vs M7 with valve dynamics, same free set
    free = DEFAULT_FREE["quasi-static-valve"]
    theta = np.log([v for v in res.values])
    evals = {}
    for name in ("quasi-static-valve", "full"):
        pr = Problem(model_by_name(name, True), [base.with_rebound_valve().replace(
            **rec33.overrides)], free, [rec33])
        pr.residual_jac(theta)
        ts = []
        for _ in range(3):
            t0 = time.time()
            r, J, ok = pr.residual_jac(theta)
            ts.append(time.time() - t0)
        evals[name] = (statistics.median(ts), float(np.sqrt(np.mean(r**2))), ok)
    # 4. M6 without valve (what the knee needs), and eta(T) following the oil temperature
    m6 = fit_model([rec33], model="compressible", base=base, progress=False)
    thermal = fit_model([rec33], base=base.replace(eta_T=1.0, T_ref=301.15), progress=False)
    joint = fit_model([rec11, rec150], base=base, progress=False)  # per-run p_gas from names
    load1 = os.getloadavg()[0]
    if figures:
        from jaxdamper.calibration.plots import fit_figure

        figs = os.path.join(ROOT, "docs", "figures")
        os.makedirs(figs, exist_ok=True)
        for f, rec, name in ((fit33, rec33, "fit_3_3_24_24.png"),
                             (fit11, rec11, "fit_1_1_18_18.png")):
            _, force = predict(f, rec)
            fit_figure(rec, force, os.path.join(figs, name),
                       title=f"jaxdamper fit: {rec.name} (model quasi-static-valve)",
                       baseline_force=fit_baseline(rec).predict(rec))
        fit_figure(rec150, force150, os.path.join(figs, "fit_predict_150psi.png"),
                   title="predict: fitted on 1_1_18_18 at 100 psi, run at 150 psi "
                         "(only p_gas changed)")

    def row(*c):
        return "| " + " | ".join(str(x) for x in c) + " |"

    L = ["# Calibration to the dyno recordings (issue 10)", "",
         f"Machine: {platform.machine()}, {os.cpu_count()} CPU cores (shared with other jobs), "
         f"jax {jax.__version__} on {jax.default_backend()}, float64. Produced by "
         "`python benchmarks/bench_fit.py --figures`. Load average (1 min) at start "
         f"{load0:.1f}, at the end {load1:.1f}.", "",
         "Model: `quasi-static-valve` (M7 compressible oil with a valve at its static lift, "
         "separate compression and rebound valves), default free set "
         f"`{','.join(free)}`, 4 starts screened, 2 refined by LM, rtol 1e-6. RMS over every "
         "sample of the recording, as the README's baseline.", "",
         "## Targets", "",
         row("target", "baseline", "goal", "measured", "met"), row(*["---"] * 5),
         row("fit `t1_3_3_24_24_s5_n10_100psi`, RMS", f"{fit33['baseline_rms']:.1f} N",
             f"<= {0.5 * fit33['baseline_rms']:.1f} N",
             f"**{fit33['rms']:.1f} N** ({100 * fit33['rms_relative']:.2f} % of p-p, "
             f"R² {fit33['r2']:.4f})", fit33["rms"] <= 0.5 * fit33["baseline_rms"]),
         row("fit `t1_1_1_18_18_s6_n10_100psi`, RMS", f"{fit11['baseline_rms']:.1f} N",
             f"< {fit11['baseline_rms']:.1f} N",
             f"**{fit11['rms']:.2f} N** ({100 * fit11['rms_relative']:.2f} %, "
             f"R² {fit11['r2']:.4f})", fit11["rms"] < fit11["baseline_rms"]),
         row("predict `t1_1_1_18_18_s5_n10_150psi` from the 100 psi fit, only p_gas = 1034 kPa",
             f"{base_pred:.1f} N", f"< {base_pred:.1f} N",
             f"**{pred['rms']:.2f} N** ({100 * pred['rms_relative']:.2f} %)",
             pred["rms"] < base_pred),
         row("one `jaxdamper fit` of a 10-cycle recording, wall of the command "
             "(import, read, compile, fit, write)", "–", "<= 60 s",
             f"**{wall33:.1f} s** (3_3), {wall11:.1f} s (1_1)", max(wall33, wall11) <= 60),
         "", "## More measurements", "",
         row("what", "value"), row("---", "---"),
         row("same prediction with p_gas left at 100 psi", f"{pred_same['rms']:.2f} N"),
         row("first fit in this process (compiles the residual and Jacobian)", f"{first:.1f} s"),
         row("fit in a warm process (compiled), median of 3", f"{statistics.median(warm):.1f} s "
             f"({', '.join(f'{w:.1f}' for w in warm)})"),
         row("one residual + 9-column Jacobian, quasi-static valve",
             f"{evals['quasi-static-valve'][0]:.2f} s"),
         row("the same with M7's valve dynamics (`full`, m_v = 2 g)",
             f"{evals['full'][0]:.2f} s ({evals['full'][0] / evals['quasi-static-valve'][0]:.1f}×"
             f"), RMS at the same parameters {evals['full'][1]:.1f} N vs "
             f"{evals['quasi-static-valve'][1]:.1f} N"),
         row("M6 without valve (`compressible`, free d,d_reb,beta,A_rod,f_c), 3_3 RMS",
             f"{m6.rms:.1f} N: no blow-off knee"),
         row("η(T) following the oil temperature (eta_T = 1, T_ref 28 °C, E_eta 2140 K), 3_3 RMS",
             f"{thermal.rms:.2f} N (vs {res.rms:.2f} N isothermal; the oil warms 2 K)"),
         row("joint fit of 1_1_18_18 at 100 and 150 psi (one damper, per-run p_gas)",
             f"RMS {joint.rms:.2f} N (100 psi {joint.per_recording[0]['rms']:.2f}, 150 psi "
             f"{joint.per_recording[1]['rms']:.2f}); A_rod {joint.params.A_rod:.3g} m² vs "
             f"{fit11['params']['A_rod']:.3g} from 100 psi alone"),
         row("residual autocorrelation time τ, 3_3 / 1_1",
             f"{fit33['residual_tau']:.1f} / {fit11['residual_tau']:.1f} samples: the plain "
             f"standard errors are too small by sqrt(τ) = {np.sqrt(fit33['residual_tau']):.1f} / "
             f"{np.sqrt(fit11['residual_tau']):.1f}; fit.json's `stderr_corrected` carries it"),
         "", "## Fitted parameters (3_3_24_24 and 1_1_18_18, 100 psi)", "",
         row("name", "3_3_24_24", "± (τ-corrected)", "1_1_18_18", "± (τ-corrected)"),
         row(*["---"] * 5)]
    for n in free:
        L.append(row(n, f"{fit33['params'][n] if n in fit33['params'] else float('nan'):.4g}",
                     f"{fit33['stderr_corrected'][n]:.2g}",
                     f"{fit11['params'][n]:.4g}", f"{fit11['stderr_corrected'][n]:.2g}"))
    L += ["", "Warnings (|ρ| > 0.95): 3_3: " + ("; ".join(fit33["warnings"]) or "none")
          + ". 1_1: " + ("; ".join(fit11["warnings"]) or "none") + "."]
    with open(os.path.join(HERE, "results", "fit.md"), "w") as fh:
        fh.write("\n".join(L) + "\n")
    print("\n".join(L))


# ---- issue 18: the test log ------------------------------------------------------------------
LOG = os.path.join(DYNO, "recordings.toml")
MARK = "<!-- issue 18: test log (bench_fit.py --log) -->"
BASE_CFG = "starts = 2\nrefine = 1\nmax_iter = 30\nmax_cycles = 3\n"
DAHL_FREE = ('free = ["d", "d_reb", "beta", "x_pre", "reb_x_pre", "d_v", "reb_d_v", "A_rod", '
             '"f_c", "k_f"]\n')
LOG_LAWS = ('[adjusters]\nhsc = {parameter = "x_pre", law = "log"}\n'
            'hsr = {parameter = "reb_x_pre", law = "log"}\n')
# the lag's start and box: tau = delta/k from 2 ms (k = 2e4 N/m, DYNO_START) within 0.5..500 ms
LAG_START = "[params]\ndelta = 40.0\n[bounds]\ndelta = [10.0, 1e4]\nreb_delta = [10.0, 1e4]\n"
VARIANTS = {  # name -> (what it adds, extra fit-config lines)
    "tanh": ("seal friction f_c·tanh(v/v_f); hsc/hsr move the preloads, lsc/lsr the orifices",
             'friction = "tanh"\nfree = ["d", "d_reb", "beta", "x_pre", "reb_x_pre", "d_v", '
             '"reb_d_v", "A_rod", "f_c"]\n'),
    "dahl": ("+ Dahl presliding seal friction (state F_f, k_f free)",
             'friction = "dahl"\n' + DAHL_FREE),
    "air": ("+ Dahl, and the oil column's compressibility of entrained air, beta ~ 1/p_abs^2",
            'friction = "dahl"\ncompliance = "air"\n' + DAHL_FREE),
    "air_rod": ("as `air`, with A_rod fixed at the full-data joint fit's 4.08e-5 m² (the rod's "
                "section: geometry, not an adjuster effect)",
                'friction = "dahl"\ncompliance = "air"\nfree = ["d", "d_reb", "beta", "x_pre", '
                '"reb_x_pre", "d_v", "reb_d_v", "f_c", "k_f"]\n[params]\nA_rod = 4.08e-5\n'),
    "air_eta": ("as `air`, and η(T) following each run's oil temperature (eta_T = 1, "
                "E_eta 2140 K, T_ref 27 °C)",
                'friction = "dahl"\ncompliance = "air"\n' + DAHL_FREE
                + "[params]\neta_T = 1.0\nT_ref = 300.15\n"),
    "air_log": ("as `air`, with the log preload law for hsc/hsr "
                "(x_pre = x_pre_ref·(1 + c·ln(p/2)))",
                'friction = "dahl"\ncompliance = "air"\n' + DAHL_FREE + LOG_LAWS),
    "air_log_rod": ("as `air_log`, with A_rod fixed at 4.08e-5 m² (the rod's section as measured)",
                    'friction = "dahl"\ncompliance = "air"\nfree = ["d", "d_reb", "beta", '
                    '"x_pre", "reb_x_pre", "d_v", "reb_d_v", "f_c", "k_f"]\n' + LOG_LAWS
                    + "[params]\nA_rod = 4.08e-5\n"),
    "air_log_lag": ("as `air_log`, and the valve's lift lagging its static value by "
                    "tau = delta/k (valve = \"lag\", delta and reb_delta free)",
                    'friction = "dahl"\ncompliance = "air"\nvalve = "lag"\n'
                    + DAHL_FREE.replace('"k_f"]', '"k_f", "delta", "reb_delta"]') + LOG_LAWS
                    + LAG_START),
    "air_lag": ("as `air`, and the valve's lift lagging its static value (valve = \"lag\")",
                'friction = "dahl"\ncompliance = "air"\nvalve = "lag"\n'
                + DAHL_FREE.replace('"k_f"]', '"k_f", "delta", "reb_delta"]') + LAG_START),
    "air_exp": ("as `air`, with the exp (convex) preload law for hsc/hsr "
                "(x_pre = x_pre_ref·exp(c·(p − 2)))",
                'friction = "dahl"\ncompliance = "air"\n' + DAHL_FREE
                + LOG_LAWS.replace('"log"', '"exp"')),
    "air_gamma": ("as `air`, and the valves' opening shape free: gamma, reb_gamma (eq 14's "
                  "lift-dependent flow coefficient, gamma·X/(1 + gamma·X))",
                  'friction = "dahl"\ncompliance = "air"\n'
                  + DAHL_FREE.replace('"k_f"]', '"k_f", "gamma", "reb_gamma"]')),
    "air_lam": ("as `air`, and the orifice's laminar share free: its effective length L_eff "
                "per direction (`l`, `l_reb`: D1 = 128·η·L_eff/(π·d⁴) of eq 16, beside eq 17's "
                "turbulent D2; L_eff = 17 mm fixed before)",
                'friction = "dahl"\ncompliance = "air"\n'
                + DAHL_FREE.replace('"k_f"]', '"k_f", "l", "l_reb"]')),
    "air_lam_rod": ("as `air_lam`, with A_rod fixed at 4.08e-5 m² (the rod's section as "
                    "measured)",
                    'friction = "dahl"\ncompliance = "air"\nfree = ["d", "d_reb", "beta", '
                    '"x_pre", "reb_x_pre", "d_v", "reb_d_v", "f_c", "k_f", "l", "l_reb"]\n'
                    "[params]\nA_rod = 4.08e-5\n"),
    "air_lam_eta": ("as `air_lam`, and η(T) following each run's oil temperature (eta_T = 1, "
                    "E_eta 2140 K, T_ref 27 °C): the laminar share follows the oil",
                    'friction = "dahl"\ncompliance = "air"\n'
                    + DAHL_FREE.replace('"k_f"]', '"k_f", "l", "l_reb"]')
                    + "[params]\neta_T = 1.0\nT_ref = 300.15\n"),
    "air_knee": ("as `air`, and a progressive crack: the valves start lifting p_knee below "
                 "their crack pressure (valve = \"progressive\", p_knee free)",
                 'friction = "dahl"\ncompliance = "air"\nvalve = "progressive"\n'
                 + DAHL_FREE.replace('"k_f"]', '"k_f", "p_knee"]')),
    "air_hys": ("as `air`, and the valves' opening/closing hysteresis: crack p_hys above, "
                "reclose p_hys below the static crack pressure (valve = \"hysteresis\", p_hys "
                "free)",
                'friction = "dahl"\ncompliance = "air"\nvalve = "hysteresis"\n'
                + DAHL_FREE.replace('"k_f"]', '"k_f", "p_hys"]')),
    "air_seal": ("as `air`, and a pressure-loaded rod seal: Dahl's level f_c·(1 + "
                 "mu_p·p_seal/1 MPa), p_seal = p_gas − z the rod-side chamber's pressure, "
                 "f_c_reb in rebound (friction = \"dahl_p\", mu_p and f_c_reb free)",
                 'friction = "dahl_p"\ncompliance = "air"\n'
                 + DAHL_FREE.replace('"k_f"]', '"k_f", "mu_p", "f_c_reb"]')
                 + "[params]\nmu_p = 0.01\n"),
    "air_seal_v1": ("`air_seal`'s first version (its own normalised state S = F_f/f_c, whose "
                    "forward tangent could blow up, docs/calibration.md §16; superseded)",
                    'friction = "dahl_p"\ncompliance = "air"\n'
                    + DAHL_FREE.replace('"k_f"]', '"k_f", "mu_p", "f_c_reb"]')
                    + "[params]\nmu_p = 0.01\n"),
    "air_seal_rod": ("as `air_seal`, with A_rod fixed at 4.08e-5 m² (as `air_rod`: the "
                     "seal's direction asymmetry and the gas force A_rod·p_gas trade; run with "
                     "`air_seal_v1`'s code)",
                     'friction = "dahl_p"\ncompliance = "air"\nfree = ["d", "d_reb", "beta", '
                     '"x_pre", "reb_x_pre", "d_v", "reb_d_v", "f_c", "k_f", "mu_p", "f_c_reb"]\n'
                     "[params]\nA_rod = 4.08e-5\nmu_p = 0.01\n"),
    "seal_rod": ("`air_seal` (the current `dahl_p` code, §16) with A_rod fixed at the rod's "
                 "section 4.08e-5 m² (geometry, `[params] A_rod`, not in `free`)",
                 'friction = "dahl_p"\ncompliance = "air"\nfree = ["d", "d_reb", "beta", '
                 '"x_pre", "reb_x_pre", "d_v", "reb_d_v", "f_c", "k_f", "mu_p", "f_c_reb"]\n'
                 "[params]\nA_rod = 4.08e-5\nmu_p = 0.01\n"),
    "gas_rod": ("as `air_rod`, and the reservoir's gas volume V_gas free (the gas spring's "
                "stiffness n·A_rod²·p_abs/V_gas: the F–x loop's common slope, ~0.4 N/mm at "
                "150 psi against 0.1 with the 20 cm³ start)",
                'friction = "dahl"\ncompliance = "air"\nfree = ["d", "d_reb", "beta", "x_pre", '
                '"reb_x_pre", "d_v", "reb_d_v", "f_c", "k_f", "V_gas"]\n[params]\n'
                'A_rod = 4.08e-5\n'),
    "seal_gas_rod": ("as `seal_rod`, and V_gas free (as `gas_rod`)",
                     'friction = "dahl_p"\ncompliance = "air"\nfree = ["d", "d_reb", "beta", '
                     '"x_pre", "reb_x_pre", "d_v", "reb_d_v", "f_c", "k_f", "mu_p", "f_c_reb", '
                     '"V_gas"]\n[params]\nA_rod = 4.08e-5\nmu_p = 0.01\n'),
    "seal_gas": ("as `air_seal` (A_rod free), and V_gas free",
                 'friction = "dahl_p"\ncompliance = "air"\n'
                 + DAHL_FREE.replace('"k_f"]', '"k_f", "mu_p", "f_c_reb", "V_gas"]')
                 + "[params]\nmu_p = 0.01\n"),
    "gas": ("as `air` (Dahl, A_rod free), and V_gas free",
            'friction = "dahl"\ncompliance = "air"\n'
            + DAHL_FREE.replace('"k_f"]', '"k_f", "V_gas"]')),
    "air_m": ("as `air`, and the entrained air's exponent free: beta ~ p_abs^-m_air "
              "(compliance = \"air_m\", m_air free from 2 = `air`)",
              'friction = "dahl"\ncompliance = "air_m"\n'
              + DAHL_FREE.replace('"k_f"]', '"k_f", "m_air"]')),
    "dahl2": ("+ Dahl, and hsc/hsr also move the valve's flow gain d_v / reb_d_v (exp)",
              'friction = "dahl"\n' + DAHL_FREE + "[adjusters]\n"
              'hsc = [{parameter = "x_pre", law = "linear"}, {parameter = "d_v", law = "exp"}]\n'
              'hsr = [{parameter = "reb_x_pre", law = "linear"}, '
              '{parameter = "reb_d_v", law = "exp"}]\n'),
}
SETTING = ("hsc", "hsr", "lsc", "lsr")


def _timed(cmd):
    """(wall s, CPU s of the child = user + sys, completed process)."""
    import resource

    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.time()
    cp = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.time() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    if cp.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {cp.stderr[-2000:]}")
    return wall, cpu, cp


def _cpu():
    t = os.times()
    return t.user + t.system


def _log_fit(recs, entries, cfg, keep, start=None):
    """The log fit of runs `keep`; `start`: another fit.json of the same runs to start from (its
    free values and adjuster coefficients; a nested model then starts at the smaller model's
    optimum and can only improve on it)."""
    from jaxdamper.calibration.adjusters import adjuster_model_for_log
    from jaxdamper.calibration.config import start_params
    from jaxdamper.calibration.fit import DEFAULT_FREE, fit_model

    es = [entries[i] for i in keep]
    am, pos, _ = adjuster_model_for_log(es, cfg.adjusters)
    base, coef_start = start_params(cfg), None
    if start is not None:
        free = cfg.free or DEFAULT_FREE[cfg.model]
        base = base.with_rebound_valve().replace(
            **{n: start["params"][n] for n in free if n in start["params"]})
        coef_start = dict(zip(am.coef_names(), am.coefficients_from_json(start["adjusters"])))
    return fit_model([recs[i] for i in keep], model=cfg.model, base=base, coef_start=coef_start,
                     free=cfg.free, bounds=cfg.bounds,
                     starts=cfg.starts, refine=cfg.refine or 2, seed=cfg.seed,
                     max_iter=cfg.max_iter, separate_valves=True, adjusters=am, positions=pos,
                     max_cycles=cfg.max_cycles, friction=cfg.friction,
                     weighting="recordings", ftol=1e-6, progress=False,
                     compliance=cfg.compliance or "constant", valve=cfg.valve)


def log_variant(name, out_json):
    """One physics variant in this process: the joint fit and leave-one-setting-out (fits
    in-process: the recordings are read once, the kernels compile once per shape)."""
    from jaxdamper.calibration.config import load_fit_config, load_test_log, recording_config_for
    from jaxdamper.calibration.predict import predict
    from jaxdamper.calibration.recording import read_recording
    from jaxdamper.calibration.report import loop_regions

    entries = load_test_log(LOG)
    cfg_path = os.path.join(tempfile.mkdtemp(), f"{name}.toml")
    # BENCH_MAX_CYCLES=N fits N cycles of each run instead of 3; BENCH_SETTINGS=0,2 leaves out
    # only those settings (indices in log order) and skips the joint fit: split runs
    # BENCH_REFINE=N refines the N best starts by LM (default 1)
    base = BASE_CFG.replace("max_cycles = 3",
                            f"max_cycles = {os.environ.get('BENCH_MAX_CYCLES', 3)}").replace(
        "refine = 1", f"refine = {os.environ.get('BENCH_REFINE', 1)}")
    only = os.environ.get("BENCH_SETTINGS")
    with open(cfg_path, "w") as fh:
        fh.write(base + VARIANTS[name][1])
    cfg = load_fit_config(cfg_path)
    recs = [read_recording(e.file, dict(recording_config_for(cfg, e.file, False),
                                        set={"p_gas": e.p_gas})) for e in entries]
    # BENCH_START_FROM=V.json: every fit starts at the same fit of variant V's result (nested)
    src = os.environ.get("BENCH_START_FROM")
    if src:
        with open(src) as fh:
            src = json.load(fh)
    c0 = _cpu()
    t0 = time.time()
    out = dict(name=name, loso=[], max_cycles=cfg.max_cycles,
               start_from=src["name"] if src else None)
    if not only:
        joint = _log_fit(recs, entries, cfg, range(len(entries)), src["joint"] if src else None)
        out.update(joint=joint.as_json(), joint_wall=time.time() - t0, joint_cpu=_cpu() - c0)
        with open(out_json + ".joint", "w") as fh:  # kept if a later step fails
            json.dump(out, fh, indent=1)
        out["joint_regions"] = {}
        for i, e in enumerate(entries):
            try:
                _, f = predict(out["joint"], recs[i], dict(p_gas=e.p_gas, **e.positions))
            except ValueError as err:  # a solver failure: said in the results, not fatal
                out.setdefault("failed", []).append(f"joint, {e.file}: {err}")
                continue
            out["joint_regions"][os.path.basename(e.file)] = loop_regions(recs[i], f)
    settings = list(dict.fromkeys(tuple(e.positions[n] for n in SETTING) for e in entries))
    if only:
        settings = [settings[int(i)] for i in only.split(",")]
    skip = os.environ.get("BENCH_SKIP_SETTINGS")  # e.g. "3": the joint fit, not those settings
    if skip:
        settings = [st for i, st in enumerate(settings) if str(i) not in skip.split(",")]
    for key in settings:
        keep = [i for i, e in enumerate(entries) if tuple(e.positions[n] for n in SETTING) != key]
        c0 = _cpu()
        st = next((q["fit"] for q in src["loso"] if q["setting"] == list(key)), None) if src \
            else None
        fit = _log_fit(recs, entries, cfg, keep, st).as_json()
        cpu = _cpu() - c0
        for i, e in enumerate(entries):
            if i in keep:
                continue
            try:
                pr, f = predict(fit, recs[i], dict(p_gas=e.p_gas, **e.positions))
            except ValueError as err:
                out.setdefault("failed", []).append(f"left out {key}, {e.file}: {err}")
                continue
            out["loso"].append(dict(file=os.path.basename(e.file), setting=list(key),
                                    rms=pr["rms"], rms_relative=pr["rms_relative"],
                                    r2=pr["r2"], warnings=pr["warnings"], fit_cpu=cpu,
                                    regions=loop_regions(recs[i], f), fit=fit))
        print(f"{name}: left out {key}: done", file=sys.stderr, flush=True)
    with open(out_json, "w") as fh:
        json.dump(out, fh, indent=1)


def _sub_log(raw, folder, keep, path):
    """A test log TOML of the entries `keep` of `raw` (the `[[recording]]` tables as read), each
    `file` made absolute against `folder` (the original log's): the recordings stay where they
    are."""
    lines = []
    for i in keep:
        r = dict(raw[i], file=os.path.join(folder, raw[i]["file"]))
        lines.append("[[recording]]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in r.items()]  # str/int/float/bool: TOML
        lines.append("")
    with open(path, "w") as fh:
        fh.write("\n".join(lines))
    return path


def loso_default(out_json, work=None, config=None):
    """Leave-one-setting-out of `jaxdamper fit --recordings` with its defaults (round 7: two
    stages, the rod held, V_gas free; docs/calibration.md §18) or with `--config config`: per
    setting, the CLI on the log without that setting's runs (its own process, wall and CPU),
    then `predict` of each left-out run at its positions and gas pressure. `work`: the folder
    for the sub-logs and the fits' fit.json (default: a new temporary folder). The JSON is
    rewritten after every setting; a failed fit or prediction is recorded under "failed" and
    the next setting goes on."""
    from jaxdamper.calibration.baseline import fit_baseline
    from jaxdamper.calibration.config import (
        load_fit_config,
        load_test_log,
        read_toml,
        recording_config_for,
    )
    from jaxdamper.calibration.predict import predict
    from jaxdamper.calibration.recording import read_recording

    entries = load_test_log(LOG)
    raw = read_toml(LOG)["recording"]
    folder = os.path.dirname(os.path.abspath(LOG))
    cfg = load_fit_config(config)  # None: the CLI's defaults (`fit --recordings`, no --config)
    settings = list(dict.fromkeys(tuple(e.positions[n] for n in SETTING) for e in entries))
    only = os.environ.get("BENCH_SETTINGS")  # e.g. "0,2": only those settings (log order)
    if only:
        settings = [settings[int(i)] for i in only.split(",")]
    work = work or tempfile.mkdtemp(prefix="loso_default_")
    os.makedirs(work, exist_ok=True)
    out = dict(loso=[], fits=[], failed=[], work=work, config=config,
               load_start=os.getloadavg())

    def dump():
        with open(out_json, "w") as fh:
            json.dump(dict(out, load_now=os.getloadavg()), fh, indent=1)

    for key in settings:
        keep = [i for i, e in enumerate(entries) if tuple(e.positions[n] for n in SETTING) != key]
        tag = "_".join(f"{v:g}" for v in key)
        sub = _sub_log(raw, folder, keep, os.path.join(work, f"without_{tag}.toml"))
        assert len(load_test_log(sub)) == len(keep)  # the sub-log reads back as a test log
        fit_dir = os.path.join(work, f"fit_{tag}")
        load0 = os.getloadavg()
        try:
            wall, cpu, cp = _timed([sys.executable, "-m", "jaxdamper", "fit", "--recordings",
                                    sub, "--out", fit_dir, "--quiet",
                                    *(("--config", config) if config else ())])
        except RuntimeError as err:
            out["failed"].append(f"left out {key}: the fit: {err}")
            print(f"left out {key}: the fit failed: {err}", file=sys.stderr, flush=True)
            dump()
            continue
        with open(os.path.join(fit_dir, "fit.json")) as fh:
            fit = json.load(fh)
        out["fits"].append(dict(
            setting=list(key), wall=wall, cpu=cpu, load_start=load0, load_end=os.getloadavg(),
            rms=fit["rms"], converged=fit["converged"], warnings=fit["warnings"],
            stderr=cp.stderr[-4000:], stage_1=fit.get("stage_1"), seconds=fit.get("seconds"),
            recordings=fit.get("recordings"), fit_json=os.path.join(fit_dir, "fit.json")))
        for i, e in enumerate(entries):
            if i in keep:
                continue
            rec = read_recording(e.file, dict(recording_config_for(cfg, e.file, False),
                                              set={"p_gas": e.p_gas}))
            try:
                pr, _ = predict(fit, rec, dict(p_gas=e.p_gas, **e.positions))
            except ValueError as err:  # a solver failure: said in the results, not fatal
                out["failed"].append(f"left out {key}, {e.file}: {err}")
                continue
            out["loso"].append(dict(file=os.path.basename(e.file), setting=list(key),
                                    rms=pr["rms"], rms_relative=pr["rms_relative"],
                                    r2=pr["r2"], baseline_rms=fit_baseline(rec).rms,
                                    warnings=pr["warnings"], fit_wall=wall, fit_cpu=cpu,
                                    fit_rms=fit["rms"]))
            print(f"left out {key}: {e.file}: {pr['rms']:.4g} N "
                  f"({100 * pr['rms_relative']:.2f} %), fit {wall:.0f} s wall, {cpu:.0f} s CPU, "
                  f"load {load0[0]:.2f}", file=sys.stderr, flush=True)
        dump()
    out["load_end"] = os.getloadavg()
    dump()


def _report_from_fit(fit_json):
    """The report page (calibration/report.py) of an existing log fit.json."""
    from jaxdamper.calibration.config import FitConfig, load_test_log, recording_config_for
    from jaxdamper.calibration.predict import predict
    from jaxdamper.calibration.recording import read_recording
    from jaxdamper.calibration.report import report_figure

    with open(fit_json) as fh:
        fit = json.load(fh)
    recs, forces = [], []
    for e in load_test_log(LOG):
        rec = read_recording(e.file, dict(recording_config_for(FitConfig(), e.file, False),
                                          set={"p_gas": e.p_gas}))
        _, f = predict(fit, rec, dict(p_gas=e.p_gas, **e.positions))
        recs.append(rec)
        forces.append(f)

    class _Res:  # what report_figure reads of a FitResult
        per_recording = [dict(name=r["file"], baseline_rms=r["baseline_rms"])
                         for r in fit["recordings"]]
        rms, n_samples, r2 = fit["rms"], fit["n_samples"], fit["r2"]

    png = os.path.join(ROOT, "docs", "figures", "fit_log_report.png")
    report_figure(recs, forces, png, _Res())
    _small_png(png)
    return fit


def _small_png(path):
    """A docs figure under the repository's 200 kB: the same pixels in a 128-colour palette."""
    from PIL import Image

    Image.open(path).convert("RGB").quantize(colors=128).save(path, optimize=True)


def _load_variants(variants, results):
    res = {}
    for v, path in zip(variants, results):
        while not os.path.exists(path):  # the variants may still be running
            time.sleep(20)
        with open(path) as fh:
            res[v] = json.load(fh)
    return res


def _row(*c):
    return "| " + " | ".join(str(x) for x in c) + " |"


def _setting(st):
    return f"{st['hsc']:g}/{st['hsr']:g}/{st['lsc']:g}/{st['lsr']:g}"


def _region_cell(reg) -> str:
    """One fit.md cell of `loop_regions`: RMS [N] c/r per band and the largest bias."""
    if not reg:
        return "–"
    parts = [f"{b} " + "/".join(f"{reg[f'{b}_{s}']['rms']:.0f}" if f"{b}_{s}" in reg
                                else "–" for s in ("comp", "reb"))
             for b in ("reversal", "low", "high")]
    k = max(reg, key=lambda k: abs(reg[k]["mean"]))
    return (", ".join(parts).replace("reversal", "rev") + f"; bias {k} "
            f"{reg[k]['mean']:+.0f}")


def _variant_tables(variants, res) -> list:
    """fit.md's tables of `log_variant` results: the joint fit per variant, leave one setting
    out, and the residual by part of the loop."""
    row, setting = _row, _setting
    L = []
    L += ["## Joint fit per physics variant (targets: each recording <= its own baseline or "
          "< 2 % of its p-p)", "",
          row("recording", "hsc/hsr/lsc/lsr, psi", "baseline (own fit)",
              *[f"`{v}` RMS (% p-p)" for v in variants]), row(*["---"] * (3 + len(variants)))]
    first = res[variants[0]]["joint"]["recordings"]
    for i, r in enumerate(first):
        cells = []
        for v in variants:
            q = res[v]["joint"]["recordings"][i]
            thr = max(q["baseline_rms"], 0.02 * q["rms"] / q["rms_relative"])
            cells.append(f"{q['rms']:.2f} N ({100 * q['rms_relative']:.2f} %) "
                         + ("met" if q["rms"] <= thr else "**not met**"))
        L.append(row(f"`{r['file']}`", f"{setting(r['set'])}, {r['set']['p_gas'] / 6894.757:.0f}",
                     f"{r['baseline_rms']:.2f} N", *cells))
    L.append(row("all samples", "", "", *[f"{res[v]['joint']['rms']:.2f} N, CPU "
                                          f"{res[v]['joint_cpu']:.0f} s" for v in variants]))
    L += ["", "Variants: " + "; ".join(f"`{v}`: {VARIANTS[v][0]}" for v in variants) + ".", ""]
    for v in variants:
        j = res[v]["joint"]
        L.append(f"* `{v}` adjusters: " + "; ".join(
            f"{n}: {a['formula']}, c = {a['coefficient']:.4g}" + "".join(
                f", {b['formula']}, c = {b['coefficient']:.4g}" for b in a.get("also", []))
            for n, a in j["adjusters"].items()) + ". Parameters at the reference: " + ", ".join(
            f"{n} = {j['params'][n]:.4g}" for n in j["free"] if n in j["params"]) + ". Warnings: "
            + ("; ".join(j["warnings"]) or "none") + ".")
    L += ["", "## Leave one setting out (target: every held-out recording <= 5 % of p-p)", "",
          "Each setting's recordings are left out of the fit in turn and predicted at their own "
          "positions and gas pressure.", "",
          row("held-out recording", "setting", *[f"`{v}` RMS (% p-p)" for v in variants],
              "extrapolated"), row(*["---"] * (3 + len(variants)))]
    def held(v, file):  # a variant run with BENCH_SKIP_SETTINGS may lack a held-out run
        return next((q for q in res[v]["loso"] if q["file"] == file), None)

    for i, r in enumerate(res[variants[0]]["loso"]):
        cells = []
        for v in variants:
            q = held(v, r["file"])
            cells.append("– (not run)" if q is None else
                         f"{q['rms']:.2f} N ({100 * q['rms_relative']:.2f} %) "
                         + ("met" if q["rms_relative"] <= 0.05 else "**not met**"))
        ex = "; ".join(sorted({w.split(" is outside")[0] for w in r["warnings"]
                               if "outside" in w})) or "–"
        L.append(row(f"`{r['file']}`", "/".join(f"{x:g}" for x in r["setting"]), *cells, ex))
    L += ["", "## Where in the loop the error sits", "",
          "Residual model − measured by part of the loop (`calibration/report.py` "
          "`loop_regions`): |ẏ| < 10 mm/s (rev: the reversal, the seal's presliding step), "
          "10–50 mm/s (low: bleed and knee), > 50 mm/s (high: the open valve), each "
          "compression/rebound; cells are RMS [N] c/r, and the largest bias (mean residual, "
          "negative = model below the measured force in that direction).", "",
          row("recording", "fit", *[f"`{v}`" for v in variants]),
          row(*["---"] * (2 + len(variants)))]

    cell = _region_cell

    for i, r in enumerate(first):
        L.append(row(f"`{r['file']}`", "joint", *[cell(res[v].get("joint_regions", {}).get(
            r["file"])) for v in variants]))
    for i, r in enumerate(res[variants[0]]["loso"]):
        L.append(row(f"`{r['file']}`", "held out", *[cell((held(v, r["file"]) or {}).get(
            "regions")) for v in variants]))
    L.append("")
    return L


MARK3 = "<!-- issue 18, round 3: adjuster laws, valve lag (bench_fit.py --round3) -->"


def round3_report(variants, results):
    """fit.md's section of issue 18's third round (docs/calibration.md §14), after the rest:
    the variant tables of `log_variant` results (3-cycle fits, refine 2)."""
    res = _load_variants(variants, results)
    L = [MARK3, "", "# Issue 18, round 3: adjuster laws, valve lag, the rod as measured", "",
         f"Produced by `python benchmarks/bench_fit.py --round3 ...` on {platform.machine()}, "
         f"{os.cpu_count()} CPU cores shared with other agents' jobs. Every variant as in the "
         "section above: `starts = 2, refine = 2, max_iter = 30, ftol = 1e-6`, `max_cycles = "
         "3`, every RMS over all samples; the fits in one process per variant (`--log-variant "
         "NAME`), CPU seconds per fit in the JSON (`joint_cpu`, `fit_cpu`).", ""]
    L += _variant_tables(variants, res)
    _write_section(MARK3, L)


def _write_section(mark, L):
    """fit.md with everything from `mark` on replaced by the lines `L` (which start with it)."""
    path = os.path.join(HERE, "results", "fit.md")
    with open(path) as fh:
        old = fh.read()
    head = old.split(mark)[0].rstrip() + "\n\n"
    with open(path, "w") as fh:
        fh.write(head + "\n".join(L) + "\n")
    print("\n".join(L))


MARK4 = "<!-- issue 18, round 4: the orifice's laminar share, valve hysteresis (--round4) -->"


MARK5 = "<!-- issue 18, round 5: pressure-loaded seal, the air's exponent (--round5) -->"


def _full_fit_lines(fit_json, timing, title=None, command=None):
    """fit.md lines of a full-data `fit --recordings` (its fit.json; `timing` "wall,cpu,load0,
    load1" of the command as measured with /usr/bin/time -v; `title`, `command` another
    heading and command line than the default's)."""
    with open(fit_json) as fh:
        fit = json.load(fh)
    wall, cpu, l0, l1 = (float(x) for x in timing.split(","))
    L = [title or (f"## The full-data joint fit with friction `{fit['friction']}` (this "
                   "round's default of a log fit, from the default starts)"), "",
         (command or "`jaxdamper fit --recordings recordings.toml --out DIR --plot`")
         + " (friction "
         f"`{fit['friction']}`, compliance `{fit['compliance']}`, valve "
         f"`{fit.get('valve', 'static')}`; "
         + ("starts 4, refine 2" if len(fit.get("starts", [])) != 1 else "starts 1, refine 1")
         + f", max_iter 40, every sample fitted): wall **{wall:.0f} s**, CPU "
         f"{cpu:.0f} s (`/usr/bin/time -v`, load average {l0:.1f} at the start, {l1:.1f} at "
         f"the end, shared machine); converged {fit['converged']}, RMS {fit['rms']:.2f} N over "
         f"{fit['n_samples']} samples. Target <= 10 min.", "",
         "| recording | baseline | RMS (% p-p) | met |", "| --- | --- | --- | --- |"]
    for r in fit["recordings"]:
        thr = max(r["baseline_rms"], 0.02 * r["rms"] / r["rms_relative"])
        L.append(f"| `{r['file']}` | {r['baseline_rms']:.2f} N | {r['rms']:.2f} N "
                 f"({100 * r['rms_relative']:.2f} %) | "
                 + ("met" if r["rms"] <= thr else "**not met**") + " |")
    L += ["", "Parameters at the reference: " + ", ".join(
        f"{n} = {fit['params'][n]:.4g}" for n in fit["free"] if n in fit["params"])
        + f". Warnings ({len(fit['warnings'])}): " + ("; ".join(
            [w for w in fit["warnings"] if "correlated" not in w][:6]
            + [f"{sum('correlated' in w for w in fit['warnings'])} pairs of |rho| > 0.95"])
            if fit["warnings"] else "none") + ".", ""]
    return L


def _round_summary(variants, res) -> dict:
    """Per variant, what a round's JSON keeps: the joint fit, its regions, the held-out fits."""
    return {v: dict(start_from=res[v].get("start_from"), max_cycles=res[v]["max_cycles"],
                    joint_cpu=res[v].get("joint_cpu"),
                    joint={k: res[v]["joint"][k] for k in ("rms", "free", "params",
                                                            "adjusters", "warnings",
                                                            "recordings")},
                    joint_regions=res[v].get("joint_regions", {}),
                    loso=[{k: q[k] for k in ("file", "setting", "rms", "rms_relative", "r2",
                                             "warnings", "fit_cpu", "regions")}
                          | {"params": q["params"] if "params" in q else q["fit"]["params"]}
                          for q in res[v]["loso"]])
            for v in variants}


def round4_report(variants, results, mark=MARK4, round_no=4,
                  title="the orifice's laminar share, valve hysteresis, a progressive knee",
                  full_fit=None):
    """fit.md's section of issue 18's fourth round (docs/calibration.md §15), after round 3:
    the variant tables (3-cycle fits, refine 2, nested starts); with `mark`, `round_no`,
    `title` another round's (round 5, §16: `--round5`), after the rounds before it."""
    res = _load_variants(variants, results)
    L = [mark, "", f"# Issue 18, round {round_no}: {title}", "",
         f"Produced by `python benchmarks/bench_fit.py --round{round_no} ...` on "
         f"{platform.machine()}, "
         f"{os.cpu_count()} CPU cores shared with other agents' jobs. Variants as in round 3 "
         "(`starts = 2, refine = 2, max_iter = 30, ftol = 1e-6`, `max_cycles = 3`, every RMS "
         "over all samples); " + "; ".join(
             f"`{v}` started at `{res[v]['start_from']}`'s optimum of the same runs"
             for v in variants if res[v].get("start_from")) + " (`BENCH_START_FROM`: a nested "
         "model starts where the smaller one ended, its new parameters at their default "
         "starts).", ""]
    only = [f"`{v}`" for v in variants if not res[v]["loso"]]
    if only:
        L += ["Joint fit only (the leave-one-setting-out fits not run): " + ", ".join(only)
              + ".", ""]
    fails = [f"`{v}`: {m}" for v in variants for m in res[v].get("failed", [])]
    if fails:
        L += ["Solver failures (the run is missing from its table): " + "; ".join(fails), ""]
    if full_fit:
        L += _full_fit_lines(full_fit, os.environ["BENCH_FIT_TIME"])
    L += _variant_tables(variants, res)
    summary = _round_summary(variants, res)
    with open(os.path.join(HERE, "results", f"fit_round{round_no}.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    _write_section(mark, L)


def log_report(variants, results, default_cfg: str, fit_json=None):
    """The command as a user runs it (wall, CPU; --plot for the report page) — or, with
    `fit_json`, the report page of that earlier fit (its command's time as measured then) —,
    the 100-cycle prediction's time, and fit.md's section from `log_variant`'s JSON files."""
    tmp = tempfile.mkdtemp()
    load0 = os.getloadavg()[0]
    out = os.path.join(tmp, "joint")
    if fit_json is None:
        cfg = out + ".toml"
        with open(cfg, "w") as fh:
            fh.write(default_cfg)
        wall, cpu, cp = _timed([sys.executable, "-m", "jaxdamper", "fit", "--recordings", LOG,
                                "--config", cfg, "--out", out, "--plot"])
        fit_json = os.path.join(out, "fit.json")
        with open(fit_json) as fh:
            cli_fit = json.load(fh)
        import shutil

        shutil.copy(os.path.join(out, "fit_report.png"),
                    os.path.join(ROOT, "docs", "figures", "fit_log_report.png"))
        _small_png(os.path.join(ROOT, "docs", "figures", "fit_log_report.png"))
    else:
        cli_fit = _report_from_fit(fit_json)
        wall, cpu = cli_fit["seconds"], float("nan")
    f100 = os.path.join(DYNO, "t1_3_3_18_18_s5_n100_50psi.csv")
    pw, pc, pcp = _timed([sys.executable, "-m", "jaxdamper", "predict", f100, "--fit",
                          fit_json, "--json"])
    pred100 = json.loads(pcp.stdout)
    load1 = os.getloadavg()[0]
    res = _load_variants(variants, results)

    def row(*c):
        return "| " + " | ".join(str(x) for x in c) + " |"

    def setting(st):
        return f"{st['hsc']:g}/{st['hsr']:g}/{st['lsc']:g}/{st['lsr']:g}"

    timed = os.environ.get("BENCH_FIT_TIME")  # "wall,cpu,load0,load1" of the fit command
    lf = load1
    if timed:
        wall, cpu, load0, lf = (float(x) for x in timed.split(","))
    L = [MARK, "", "# The test log: joint fits, adjusters, leave-one-setting-out (issue 18)", "",
         f"Produced by `python benchmarks/bench_fit.py --log` on {platform.machine()}, "
         f"{os.cpu_count()} CPU cores **shared with other agents' jobs** (load averages quoted "
         "with each timing): wall times are inflated by the sharing; CPU times (user + sys) "
         "are what the work costs. Log: `../shared/data/dyno/recordings.toml` (six recordings, "
         "four settings, 55,400 samples). The variant tables: quasi-static-valve, separate "
         "valves, adjuster laws of docs/calibration.md §9, `weighting = \"recordings\"`, "
         f"`starts = 2, refine = {os.environ.get('BENCH_REFINE', 1)}, max_iter = 30, ftol = 1e-6`, "
         "`max_cycles = 3` (every run is fitted on its first 3 cycles, 4,900 of the 55,400 "
         "samples, for time; **every RMS below is over all samples**).", "",
         "## The command", "",
         "`jaxdamper fit --recordings recordings.toml --out DIR --plot` with "
         + ("the defaults of a log fit (Dahl friction, entrained-air compressibility, starts 4, "
            "refine 2, max_iter 40, every sample fitted)" if timed else
            f"`{default_cfg.strip()}`") + f": wall **{wall:.0f} s**, CPU {cpu:.0f} s "
         f"(`/usr/bin/time -v`, load average {load0:.1f} at the start, {lf:.1f} at the end; "
         "reading, compiling, fitting, plotting the report); converged "
         f"{cli_fit['converged']}, RMS "
         f"{cli_fit['rms']:.2f} N over {cli_fit['n_samples']} samples. Target <= 10 min.", "",
         f"`jaxdamper predict t1_3_3_18_18_s5_n100_50psi.csv --fit fit.json` (28,750 samples, "
         f"96 s, positions from the file name): wall **{pw:.1f} s**, CPU {pc:.1f} s (load "
         f"{load1:.1f}); RMS {pred100['rms']:.2f} N ({100 * pred100['rms_relative']:.2f} % of "
         "p-p). Target <= 30 s.", "",
         "Per recording, that fit (target: at or below its own algebraic baseline, or < 2 % of "
         "p-p):", "", "| recording | baseline | RMS (% p-p) | met |", "| --- | --- | --- | --- |"]
    for r in cli_fit["recordings"]:
        thr = max(r["baseline_rms"], 0.02 * r["rms"] / r["rms_relative"])
        ok = "met" if r["rms"] <= thr else "**not met**"
        L.append(f"| `{r['file']}` | {r['baseline_rms']:.2f} N | {r['rms']:.2f} N "
                 f"({100 * r['rms_relative']:.2f} %) | {ok} |")
    L += ["", "![report](../../docs/figures/fit_log_report.png)", ""]
    L += _variant_tables(variants, res)
    L.append("")
    path = os.path.join(HERE, "results", "fit.md")
    with open(path) as fh:
        old = fh.read()
    head = old.split(MARK)[0].rstrip() + "\n\n"
    tail = "\n" + MARK3 + old.split(MARK3)[1] if MARK3 in old else ""  # round 3 stays
    with open(path, "w") as fh:
        fh.write(head + "\n".join(L) + "\n" + tail)
    print("\n".join(L))
    print(json.dumps(cli_fit["recordings"], indent=1))



# ---- issue 18, round 6: what no periodic model can fit (the floor) -------------------------
def floor_of(rec, n_phase=512, n_x=200):
    """The part of a recording's force that is not periodic: each complete cycle (between
    upward mid-stroke crossings) resampled on a phase grid (time since the crossing / the
    cycle's period) and, separately, on a stroke grid per half-stroke (the force at the same
    displacement and direction). Returns the RMS spread about the mean cycle of cycles 2..n
    (the least RMS any periodic model can reach on them), the same with cycle 1 in, cycle 1's
    RMS distance from the mean of the others (the first-stroke effect), the per-cycle drift of
    the force extremes and the temperature."""
    from jaxdamper.calibration.report import cycle_cuts

    t, F, y = rec.t, rec.force, rec.y_smooth
    v = rec.velocity()
    cuts = cycle_cuts(rec)  # the report's cycles
    ph = np.linspace(0.0, 1.0, n_phase, endpoint=False)
    cyc = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        tt = t[a:b + 1]
        cyc.append(np.interp(tt[0] + ph * (tt[-1] - tt[0]), tt, F[a:b + 1]))
    C = np.asarray(cyc)
    rest = C[1:]
    m_rest = rest.mean(0)
    floor_rest = float(np.sqrt(np.mean((rest - m_rest) ** 2)))
    floor_all = float(np.sqrt(np.mean((C - C.mean(0)) ** 2)))
    first = float(np.sqrt(np.mean((C[0] - m_rest) ** 2)))
    first_bias = float(np.mean(C[0] - m_rest))
    # the stroke view: per half-stroke, F and ẏ at the same y (removes the crank's phase jitter)
    amp = 0.5 * np.ptp(y)
    xg = np.linspace(-0.9 * amp, 0.9 * amp, n_x)
    # half-strokes between the turning points of the smoothed stroke (per cycle its top, then
    # its bottom): top → bottom rebound, bottom → next top compression; the first of each
    # direction is the first stroke
    tp = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        top = a + int(np.argmax(y[a:b]))
        tp += [top, top + int(np.argmin(y[top:b]))]
    br = {"comp": [], "reb": []}
    vb = {"comp": [], "reb": []}
    for i0, i1 in zip(tp[:-1], tp[1:]):
        r = np.arange(i0, i1 + 1)
        sgn = 1.0 if y[i1] > y[i0] else -1.0
        side = "comp" if sgn > 0 else "reb"
        yy = sgn * y[r]  # increasing along the half-stroke; xg is symmetric
        o = np.argsort(yy)
        br[side].append(np.interp(xg, yy[o], F[r][o]))
        vb[side].append(np.interp(xg, yy[o], v[r][o]))
    xs = {}
    for side in br:
        B = np.asarray(br[side])[1:]
        V = np.asarray(vb[side])[1:]
        xs[side] = dict(rms=float(np.sqrt(np.mean((B - B.mean(0)) ** 2))),
                        v_spread=float(np.sqrt(np.mean((V - V.mean(0)) ** 2))))
    xfloor = float(np.sqrt(0.5 * (xs["comp"]["rms"] ** 2 + xs["reb"]["rms"] ** 2)))
    # drift: per-cycle extremes and mean temperature, a line through cycles 2..n
    fmax = C.max(1)
    fmin = C.min(1)
    k = np.arange(C.shape[0])
    drift_max = float(np.polyfit(k[1:], fmax[1:], 1)[0] * (len(k) - 2)) if len(k) > 2 else 0.0
    drift_min = float(np.polyfit(k[1:], fmin[1:], 1)[0] * (len(k) - 2)) if len(k) > 2 else 0.0
    T = rec.temperature
    Tc = [float(np.mean(T[a:b]) - 273.15) for a, b in zip(cuts[:-1], cuts[1:])] if T is not None \
        else []
    ptp = float(np.ptp(F))
    per_cycle = np.sqrt(np.mean((C - m_rest) ** 2, axis=1)).tolist()
    return dict(file=rec.name, n_cycles=int(C.shape[0]), ptp=ptp, floor=floor_rest,
                per_cycle=per_cycle,
                floor_all=floor_all, floor_x=xfloor, x_sides=xs, first=first,
                first_bias=first_bias, drift_fmax=drift_max, drift_fmin=drift_min,
                T_first=Tc[0] if Tc else None, T_last=Tc[-1] if Tc else None,
                fmax=fmax.tolist(), fmin=fmin.tolist(), T_cycles=Tc,
                noise=float(rec.info["force_noise_n"]))


def floor_table(out_json=None):
    """The floor of every recording of the shared log (round 6 of issue 18)."""
    from jaxdamper.calibration.config import FitConfig, load_test_log, recording_config_for
    from jaxdamper.calibration.recording import read_recording

    rows = []
    for e in load_test_log(LOG):
        rec = read_recording(e.file, dict(recording_config_for(FitConfig(), e.file, False),
                                          set={"p_gas": e.p_gas}))
        rows.append(floor_of(rec))
    if out_json:
        with open(out_json, "w") as fh:
            json.dump(rows, fh, indent=1)
    for r in rows:
        print(f"{r['file']}: p-p {r['ptp']:.1f} N, floor {r['floor']:.2f} N "
              f"({100 * r['floor'] / r['ptp']:.2f} %), with cycle 1 {r['floor_all']:.2f} N, "
              f"x-aligned {r['floor_x']:.2f} N, first {r['first']:.2f} N (bias "
              f"{r['first_bias']:+.2f}), drift max {r['drift_fmax']:+.2f} min "
              f"{r['drift_fmin']:+.2f} N, T {r['T_first']:.2f}->{r['T_last']:.2f} C, noise "
              f"{r['noise']:.2f} N; x-sides {r['x_sides']}")
    return rows


MARK6 = "<!-- issue 18, round 6: the floor, the gas spring (--round6) -->"
# round 5's full-data default fit (fit.md, round 5: dahl_p, air, A_rod free), per recording [N]
ROUND5_FULL = {"t1_3_3_24_24_s5_n10_100psi.csv": 33.28, "t1_2_2_24_24_s5_n10_100psi.csv": 18.51,
               "t1_3_3_18_18_s5_n100_50psi.csv": 3.65, "t1_1_1_18_18_s6_n10_100psi.csv": 9.10,
               "t1_1_1_18_18_s5_n10_150psi.csv": 10.00, "t1_1_1_18_18_s1_n10_150psi.csv": 5.21}


def floor_lines(rows, fits=None) -> list:
    """fit.md's floor table (round 6): `rows` of `floor_of`; `fits` {file: joint RMS} of the
    round-5 default fit, for the share of its error that a periodic model could remove."""
    L = ["## The floor: what no periodic model can fit", "",
         "Each complete cycle (between upward mid-stroke crossings of the smoothed stroke) cut "
         "into its two half-strokes (turning point to turning point) and the measured force "
         "resampled on one stroke grid per direction (200 points over ±90 % of the half-stroke): "
         "the spread about the mean half-stroke of cycles 2..n is the least RMS a model driven "
         "by the measured stroke could reach if it repeated itself every cycle (`floor_of` in "
         "`bench_fit.py`; `--floor`). Beside it the same on a phase grid (time since the "
         "crossing / the cycle's period: it adds the crank's own cycle-to-cycle timing, which "
         "the model sees through the measured stroke), cycle 1's RMS distance from the mean of "
         "the others (the first-stroke effect), the drift of the force extremes over cycles "
         "2..n (a line through them, its change over the run), the oil temperature of the "
         "first and last cycle and the force noise (second differences).", "",
         _row("recording", "p-p", "floor, stroke-aligned", "phase-aligned", "cycle 1 vs rest "
              "(bias)", "drift of max / min", "T first → last", "noise",
              "round-5 full-data fit RMS"),
         _row(*["---"] * 9)]
    for r in rows:
        pp = r["ptp"]
        fr = (fits or {}).get(r["file"])
        L.append(_row(f"`{r['file']}`", f"{pp:.0f} N",
                      f"**{r['floor_x']:.2f} N ({100 * r['floor_x'] / pp:.2f} %)**",
                      f"{r['floor']:.2f} N ({100 * r['floor'] / pp:.2f} %)",
                      f"{r['first']:.2f} N ({100 * r['first'] / pp:.2f} %, "
                      f"{r['first_bias']:+.1f} N)",
                      f"{r['drift_fmax']:+.1f} / {r['drift_fmin']:+.1f} N",
                      f"{r['T_first']:.1f} → {r['T_last']:.1f} °C", f"{r['noise']:.2f} N",
                      f"{fr:.2f} N ({100 * fr / pp:.2f} %)" if fr else "–"))
    L.append("")
    return L


def round6_report(variants, results, floor_json, full_fit=None, note=()):
    """fit.md's round-6 section: the floor table, then the variant tables (as round 5)."""
    with open(floor_json) as fh:
        rows = json.load(fh)
    fits = ROUND5_FULL
    res = _load_variants(variants, results)
    L = [MARK6, "", "# Issue 18, round 6: the floor, the gas spring's stiffness, the rod as "
         "geometry", "",
         f"Produced by `python benchmarks/bench_fit.py --floor` and `--round6 ...` on "
         f"{platform.machine()}, {os.cpu_count()} CPU cores shared with other agents' jobs "
         "(load average 5–6). Variants as in rounds 3–5 (`starts = 2, refine = 2, max_iter = "
         "30, ftol = 1e-6`, `max_cycles = 3`, every RMS over all samples); " + "; ".join(
             f"`{v}` started at `{res[v]['start_from']}`'s optimum of the same runs"
             for v in variants if res[v].get("start_from")) + ".", ""]
    L += list(note)
    L += floor_lines(rows, fits)
    heads = {  # the CLI's full-data fits of this round: (heading, command)
        "default": ("## Full data, the defaults and V_gas free (from the default starts; not "
                    "kept)", "`jaxdamper fit --recordings recordings.toml --out DIR --plot` "
                    "with V_gas in the default free set (as it was during this run; reverted)"),
        "rod": ("## Full data, the rod held and V_gas free (from the default starts)",
                "`jaxdamper fit --recordings recordings.toml --config rod.toml --out DIR "
                "--plot` (rod.toml: `friction = \"dahl\"`, `measured = [\"A_rod\"]`, "
                "`[params] A_rod = 4.08e-5`; V_gas then in the default free set)"),
        "stage2": ("## Full data, the rod held and V_gas free, started at the 3-cycle "
                   "`gas_rod` optimum's parameters (the adjusters' coefficients at their "
                   "default starts)",
                   "`jaxdamper fit --recordings recordings.toml --config stage2.toml --out "
                   "DIR` (stage2.toml: rod.toml, `free` = `gas_rod`'s, `[params]` = its "
                   "joint values, starts 1, refine 1)")}
    for kind, (path, timing) in (full_fit or {}).items():
        L += _full_fit_lines(path, timing, *heads[kind])
    L += _variant_tables(variants, res)
    summary = _round_summary(variants, res)
    summary["floor"] = rows
    with open(os.path.join(HERE, "results", "fit_round6.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    _write_section(MARK6, L)

if __name__ == "__main__":
    if "--floor" in sys.argv:  # python bench_fit.py --floor [OUT.json]
        i = sys.argv.index("--floor")
        floor_table(sys.argv[i + 1] if len(sys.argv) > i + 1 else None)
    elif "--loso-default" in sys.argv:
        # python bench_fit.py --loso-default OUT.json [WORK] [--loso-config FIT.toml]
        i = sys.argv.index("--loso-default")
        c = sys.argv.index("--loso-config") + 1 if "--loso-config" in sys.argv else None
        w = sys.argv[i + 2] if len(sys.argv) > i + 2 and not sys.argv[i + 2].startswith("--") \
            else None
        loso_default(sys.argv[i + 1], w, sys.argv[c] if c else None)
    elif "--log-variant" in sys.argv:  # python bench_fit.py --log-variant NAME OUT.json
        i = sys.argv.index("--log-variant")
        log_variant(sys.argv[i + 1], sys.argv[i + 2])
    elif "--round6" in sys.argv:  # --round6 a=A.json,b=B.json --floor-json=F [--fit=fit.json]
        i = sys.argv.index("--round6")
        pairs = [p.split("=", 1) for p in sys.argv[i + 1].split(",")]
        # --fit-default=fit.json@wall,cpu,load0,load1 and --fit-rod=… (the CLI's full fits)
        fulls = {a[6:].split("=", 1)[0]: tuple(a.split("=", 1)[1].split("@"))
                 for a in sys.argv if a.startswith("--fit-")}
        fl = [a.split("=", 1)[1] for a in sys.argv if a.startswith("--floor-json=")][0]
        note = [a.split("=", 1)[1] for a in sys.argv if a.startswith("--note=")]
        round6_report([a for a, _ in pairs], [b for _, b in pairs], fl, fulls,
                      [n + "\n" for n in note])
    elif "--round5" in sys.argv:  # python bench_fit.py --round5 air=A.json,air_seal=B.json
        i = sys.argv.index("--round5")
        pairs = [p.split("=", 1) for p in sys.argv[i + 1].split(",")]
        fj = [a.split("=", 1)[1] for a in sys.argv if a.startswith("--fit=")]
        round4_report([a for a, _ in pairs], [b for _, b in pairs], MARK5, 5,
                      "a pressure-loaded rod seal, the entrained air's exponent",
                      fj[0] if fj else None)
    elif "--round4" in sys.argv:  # python bench_fit.py --round4 a=A.json,b=B.json
        i = sys.argv.index("--round4")
        pairs = [p.split("=", 1) for p in sys.argv[i + 1].split(",")]
        round4_report([a for a, _ in pairs], [b for _, b in pairs])
    elif "--round3" in sys.argv:  # python bench_fit.py --round3 air=A.json,air_lag=B.json
        i = sys.argv.index("--round3")
        pairs = [p.split("=", 1) for p in sys.argv[i + 1].split(",")]
        round3_report([a for a, _ in pairs], [b for _, b in pairs])
    elif "--log" in sys.argv:  # python bench_fit.py --log tanh=A.json,dahl=B.json
        i = sys.argv.index("--log")
        pairs = [p.split("=", 1) for p in sys.argv[i + 1].split(",")]
        fj = [a.split("=", 1)[1] for a in sys.argv if a.startswith("--fit=")]
        log_report([p[0] for p in pairs], [p[1] for p in pairs],
                   BASE_CFG if "--full" not in sys.argv else BASE_CFG.replace(
                       "max_cycles = 3\n", ""), fj[0] if fj else None)
    else:
        main("--figures" in sys.argv)
