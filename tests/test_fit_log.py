"""`jaxdamper fit --recordings LOG.toml` (issue 18): a joint fit over a synthetic test log with
an adjuster, fit.json's per-recording entries and `"adjusters"`, `predict --set lsc=…` at a
setting left out of the log, extrapolation warned; and the bad-input rows of issue 23 that live
in fit/predict (each exits 2 with one line before any work)."""

import json
import math
import os

import numpy as np
import pytest

from jaxdamper.calibration.adjusters import AdjusterModel
from jaxdamper.calibration.config import FitConfig, load_test_log, start_params
from jaxdamper.calibration.fit import model_by_name
from jaxdamper.calibration.synthetic import synthetic_samples, write_rig_csv
from jaxdamper.cli import main
from jaxdamper.params import params_as_dict
from jaxdamper.toml_io import ConfigError

TRUTH = start_params(FitConfig()).replace(p_gas=689e3)
QS = model_by_name("quasi-static-valve")
AM = AdjusterModel(names=("lsc",), targets=("d",), laws=("exp",), reference=(21.0,),
                   lo=(18.0,), hi=(24.0,))
C_LSC = -0.06  # d shrinks 6 % per click: the force grows with lsc, as on the dyno damper


def _write(folder, name, lsc, psi):
    p = AM.apply(TRUTH.replace(p_gas=psi * 6894.757293168), [C_LSC], [lsc])
    t, y, F, Fm, ym, T = synthetic_samples(QS, p, cycles=1.5, rate=150.0, temperature_c=26.0)
    path = os.path.join(folder, name)
    write_rig_csv(path, t, y, Fm, T, force_sign=-1.0 if lsc > 20 else 1.0)
    return path, F


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    d = tmp_path_factory.mktemp("log")
    runs = [("t1_1_1_18_18_s5_n2_100psi.csv", 18, 100), ("t1_1_1_24_24_s5_n2_150psi.csv", 24, 150),
            ("t1_1_1_20_20_s5_n2_50psi.csv", 20, 50)]
    lines = []
    for name, lsc, psi in runs:
        _write(str(d), name, lsc, psi)
        lines += ["[[recording]]", f'file = "{name}"', "hsc = 1", "hsr = 1", f"lsc = {lsc}",
                  "lsr = 1", f"p_gas = {psi * 6894.757293168}", "speed = 5", "cycles = 2", ""]
    (d / "log.toml").write_text("\n".join(lines))
    # the truth has tanh friction and a constant β (a log fit's defaults are Dahl's friction
    # and the entrained-air compressibility, docs/calibration.md §10, §13)
    (d / "fit.toml").write_text('starts = 1\nrefine = 1\nrtol = 1e-9\natol = 1e-11\n'
                                'friction = "tanh"\ncompliance = "constant"\n'
                                '[recording]\nsmoothing = "none"\n'
                                f'[params]\nd = {TRUTH.d * 1.15}\nA_rod = {TRUTH.A_rod * 1.2}\n')
    return d


@pytest.mark.slow  # one joint fit: compiles the residual and forward-mode Jacobian (~1-4 min)
def test_fit_test_log_then_predict_an_unseen_setting(log, tmp_path, capsys):
    out = tmp_path / "fit"
    rc = main(["fit", "--recordings", str(log / "log.toml"), "--config", str(log / "fit.toml"),
               "--free", "d,A_rod", "--out", str(out), "--json"])
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    assert rc == 0
    # hsc, hsr, lsr do not vary in this log: said, and not fitted
    assert "adjuster hsc is at 1 in every run" in cap.err and "iteration" in cap.err
    assert set(doc["adjusters"]) == {"lsc"} and doc["friction"] == "tanh"
    assert doc["compliance"] == "constant"
    a = doc["adjusters"]["lsc"]
    assert a["parameter"] == "d" and a["law"] == "exp" and a["fitted_range"] == [18, 24]
    assert a["reference"] == 21.0
    assert a["coefficient"] == pytest.approx(C_LSC, abs=1e-5)
    assert doc["params"]["d"] == pytest.approx(TRUTH.d, rel=1e-4)  # at the reference, 21
    assert doc["params"]["A_rod"] == pytest.approx(TRUTH.A_rod, rel=1e-4)
    recs = doc["recordings"]
    assert [r["file"] for r in recs] == ["t1_1_1_18_18_s5_n2_100psi.csv",
                                         "t1_1_1_24_24_s5_n2_150psi.csv",
                                         "t1_1_1_20_20_s5_n2_50psi.csv"]
    for r, (lsc, psi) in zip(recs, ((18, 100), (24, 150), (20, 50))):
        assert set(r) >= {"file", "rms", "rms_relative", "r2", "baseline_rms", "n_samples", "set"}
        assert r["set"]["lsc"] == lsc and r["set"]["p_gas"] == pytest.approx(psi * 6894.757, 1e-6)
        assert r["rms"] < 0.05 and r["r2"] > 0.9999
    n = sum(r["n_samples"] for r in recs)
    assert doc["n_samples"] == n
    assert doc["rms"] == pytest.approx(math.sqrt(sum(r["rms"]**2 * r["n_samples"]
                                                     for r in recs) / n), rel=1e-9)
    # predict a setting the log does not have (lsc 22), from --set, against its own truth
    path, F = _write(str(tmp_path), "t1_1_1_22_22_s5_n2_100psi.csv", 22, 100)
    fj = str(out / "fit.json")
    rc = main(["predict", path, "--fit", fj, "--set", "lsc=22", "--json",
               "--config", str(log / "fit.toml")])
    cap = capsys.readouterr()
    pred = json.loads(cap.out)
    assert rc == 0 and pred["rms"] < 0.05 and pred["positions"]["lsc"] == 22
    assert "warning" not in cap.err
    # the wrong setting is visibly wrong: lsc 18 for an lsc 22 run
    rc = main(["predict", path, "--fit", fj, "--set", "lsc=18", "--json",
               "--config", str(log / "fit.toml")])
    assert rc == 0 and json.loads(capsys.readouterr().out)["rms"] > 100 * pred["rms"]
    # outside the fitted range: allowed, one warning line on stderr
    rc = main(["predict", path, "--fit", fj, "--set", "lsc=27", "--json",
               "--config", str(log / "fit.toml")])
    cap = capsys.readouterr()
    assert rc == 0
    warn = [ln for ln in cap.err.splitlines() if "warning" in ln]
    assert len(warn) == 1 and "lsc=27 is outside the fitted range [18, 24]" in warn[0]
    assert json.loads(cap.out)["warnings"] == [warn[0].split("warning: ", 1)[1]]
    # without --set, the positions come from the dyno file name (said on stderr)
    rc = main(["predict", path, "--fit", fj, "--json", "--config", str(log / "fit.toml")])
    cap = capsys.readouterr()
    assert rc == 0 and json.loads(cap.out)["rms"] == pytest.approx(pred["rms"], rel=1e-6)
    assert "lsc=22" in cap.err


def test_test_log_errors(tmp_path):
    (tmp_path / "a.csv").write_text("t,y,force\n")
    (tmp_path / "b.csv").write_text("t,y,force\n")
    cases = [
        ("", "needs [[recording]]"),
        ('[[recording]]\nfile = "nope.csv"\n', "not found"),
        ('[[recording]]\nfile = "a.csv"\nlsc = "x"\n', "finite number"),
        ('[[recording]]\nfile = "a.csv"\nknob = 1\n', "unknown key 'knob'"),
        ('[[recording]]\nfile = "a.csv"\nlsc = 1\n[[recording]]\nfile = "b.csv"\n',
         "differ in adjuster 'lsc'"),
        ('[[recording]]\nfile = "a.csv"\n[[recording]]\nfile = "a.csv"\n', "appears twice"),
        ('[[recording]]\nfile = "a.csv"\np_gas = -1\n', "p_gas=-1"),
    ]
    for i, (text, match) in enumerate(cases):
        p = tmp_path / f"log{i}.toml"
        p.write_text(text)
        with pytest.raises(ConfigError, match=match.replace("[", r"\[").replace("]", r"\]")):
            load_test_log(str(p))


# ---- issue 23 rows in fit / predict: exit 2, one line, before any work ----------------------
def _exit2(argv, capsys, match):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1 and match in err, err
    return err


def _fit_json(tmp_path, params):
    path = tmp_path / "fit.json"
    path.write_text(json.dumps({"model": "quasi-static-valve", "params": params}))
    return str(path)


def test_predict_refuses_a_fit_json_lacking_parameters(log, tmp_path, capsys):
    rec = str(log / "t1_1_1_18_18_s5_n2_100psi.csv")
    full = params_as_dict(TRUTH)
    no_d = {k: v for k, v in full.items() if k != "d"}
    _exit2(["predict", rec, "--fit", _fit_json(tmp_path, no_d)], capsys, "fit.json lacks d ")
    _exit2(["predict", rec, "--fit", _fit_json(tmp_path, {})], capsys, "fit.json lacks eta")
    bad = dict(full, d="wide")
    _exit2(["predict", rec, "--fit", _fit_json(tmp_path, bad)], capsys, "d='wide'")


def test_fit_refuses_a_free_parameter_the_model_does_not_use(log, tmp_path, capsys):
    rec = str(log / "t1_1_1_18_18_s5_n2_100psi.csv")
    _exit2(["fit", rec, "--free", "d,delta", "--out", str(tmp_path / "o")], capsys,
           "delta does not affect this model")
    _exit2(["fit", rec, "--model", "compressible", "--free", "d,x_pre", "--out",
            str(tmp_path / "o")], capsys, "x_pre does not affect this model")
    assert not (tmp_path / "o").exists()


def test_fit_refuses_a_config_naming_a_recording_not_given(log, tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[recordings."other_150psi.csv"]\nset = { p_gas = 1e6 }\n')
    _exit2(["fit", str(log / "t1_1_1_18_18_s5_n2_100psi.csv"), "--config", str(cfg), "--out",
            str(tmp_path / "o")], capsys, "'other_150psi.csv'] names a recording that is not "
           "given")


@pytest.mark.parametrize("starts", ["0", "1000000"])
def test_fit_refuses_absurd_starts_with_the_allowed_range(log, tmp_path, capsys, starts):
    _exit2(["fit", str(log / "t1_1_1_18_18_s5_n2_100psi.csv"), "--starts", starts, "--out",
            str(tmp_path / "o")], capsys, "from 1 to 1000")
    cfg = tmp_path / "c.toml"
    cfg.write_text(f"starts = {starts}\n")
    _exit2(["fit", str(log / "t1_1_1_18_18_s5_n2_100psi.csv"), "--config", str(cfg), "--out",
            str(tmp_path / "o")], capsys, "starts")


def test_fit_refuses_an_unwritable_out_before_fitting(log, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    _exit2(["fit", str(log / "t1_1_1_18_18_s5_n2_100psi.csv"), "--out", str(blocker / "sub")],
           capsys, "is a file, not a folder")
    _exit2(["fit", str(log / "t1_1_1_18_18_s5_n2_100psi.csv"), "--out", str(blocker)],
           capsys, "not a folder")


def test_fit_needs_recordings_or_a_log_not_both(log, tmp_path, capsys):
    _exit2(["fit", "--out", str(tmp_path / "o")], capsys, "no recordings")
    _exit2(["fit", str(log / "t1_1_1_18_18_s5_n2_100psi.csv"), "--recordings",
            str(log / "log.toml"), "--out", str(tmp_path / "o")], capsys, "not both")


@pytest.mark.slow  # one fit (compile)
def test_a_parameter_at_its_bound_and_a_negative_r2_are_said(log, tmp_path, capsys):
    """A fit whose free parameter ends on its bound: the warning is in fit.json and on stderr
    even with --quiet; a prediction with R² <= 0 says so too."""
    rec = str(log / "t1_1_1_18_18_s5_n2_100psi.csv")
    cfg = tmp_path / "c.toml"
    lo, hi = TRUTH.d * 1.5, TRUTH.d * 3.0  # the truth (at lsc 18: d·e^0.18) is below the box
    cfg.write_text(f'starts = 1\nrefine = 1\nmax_iter = 8\n[recording]\nsmoothing = "none"\n'
                   f'[params]\nd = {TRUTH.d * 2}\n[bounds]\nd = [{lo}, {hi}]\n')
    rc = main(["fit", rec, "--config", str(cfg), "--free", "d", "--out", str(tmp_path / "o"),
               "--quiet", "--json"])
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    assert rc == 0 and doc["at_bound"] == ["d"]
    assert any("d ended on its bound" in w for w in doc["warnings"])
    assert "d ended on its bound" in cap.err
    # R² <= 0: a damper 30x too soft predicts less than the mean force
    soft = params_as_dict(TRUTH.replace(d=TRUTH.d * 6, x_pre=TRUTH.x_pre * 0.05))
    rc = main(["predict", rec, "--fit", _fit_json(tmp_path, soft), "--json", "--config",
               str(cfg)])
    cap = capsys.readouterr()
    pred = json.loads(cap.out)
    assert rc == 0 and pred["r2"] <= 0
    assert any("R²" in w for w in pred["warnings"]) and "R²" in cap.err
    assert np.isfinite(pred["rms"])


def test_report_page_and_per_run_figures_of_a_log_fit(log, tmp_path):
    """`fit --recordings --plot`'s pictures from a FitResult with an adjuster model (no fit:
    the truth's parameters), and the per-cycle peaks against their closed form."""
    from jaxdamper.calibration.fit import FitResult
    from jaxdamper.calibration.recording import read_recording, recording_from_arrays
    from jaxdamper.calibration.report import cycle_peaks
    from jaxdamper.cli._fit import _plots

    names = ["t1_1_1_18_18_s5_n2_100psi.csv", "t1_1_1_24_24_s5_n2_150psi.csv"]
    recs = [read_recording(str(log / n), {"smoothing": "none", "set": {"p_gas": 689e3}})
            for n in names]
    per = [dict(name=r.name, baseline_rms=1.0) for r in recs]
    res = FitResult(model="quasi-static-valve", params=TRUTH, free=("d",), values=np.ones(1),
                    stats={}, rms=1.0, rms_relative=0.01, r2=0.99, baseline_rms=1.0,
                    n_samples=sum(r.n_samples for r in recs), converged=True, recordings=names,
                    starts=[], per_recording=per, seconds=0.0, warnings=[],
                    separate_valves=False, rtol=1e-6, atol=1e-8, adjusters=AM.as_json([C_LSC]))
    p24 = res.params_for_recording(1, recs[1], {"lsc": 24.0})
    assert float(p24.d) == pytest.approx(TRUTH.d * math.exp(C_LSC * 3), rel=1e-12)
    _plots(res, recs, [{"lsc": 18.0}, {"lsc": 24.0}], "quasi-static-valve", str(tmp_path),
           log=True, quiet=True)
    for f in ("fit_report.png", "fit_t1_1_1_18_18_s5_n2_100psi.png"):
        assert (tmp_path / f).stat().st_size > 10_000
    # peaks per complete cycle: F = c·v on y = a·sin(ωt) gives c·aω and −c·aω each cycle
    t = np.arange(1500) / 300.0
    y = 0.015 * np.sin(2 * np.pi * t)
    rec = recording_from_arrays(t, -y, np.zeros_like(t), config={"force_sign": 1,
                                                                 "smoothing": "none"})
    pk = cycle_peaks(rec, 1000.0 * rec.velocity())
    vmax = 0.015 * 2 * np.pi
    assert len(pk["v_comp"]) == 3  # upward crossings at t = 1, 2, 3, 4 s: three complete cycles
    np.testing.assert_allclose(pk["v_comp"], vmax, rtol=2e-4)
    np.testing.assert_allclose(pk["f_reb"], -1000.0 * vmax, rtol=2e-4)


def test_loop_regions_split_the_residual_by_speed_band_and_direction():
    """A residual of +3 N in compression and −2 N in rebound, a known velocity profile: each
    band's RMS and bias are those numbers, the shares are the band's fraction of samples."""
    from types import SimpleNamespace

    from jaxdamper.calibration.report import loop_regions

    v = np.array([0.005, 0.02, 0.08, 0.08, -0.004, -0.03, -0.2, -0.2, 0.0, 0.003])
    meas = np.linspace(-50.0, 50.0, v.size)
    model = meas + np.where(v > 0, 3.0, -2.0)
    rec = SimpleNamespace(velocity=lambda: v, force=meas, mask=np.ones(v.size, bool))
    out = loop_regions(rec, model)
    assert set(out) == {"reversal_comp", "low_comp", "high_comp", "reversal_reb", "low_reb",
                        "high_reb"}
    for k, e in out.items():
        sgn = 3.0 if k.endswith("comp") else -2.0
        assert e["mean"] == pytest.approx(sgn) and e["rms"] == pytest.approx(abs(sgn))
    assert out["reversal_comp"]["share"] == pytest.approx(0.2)  # 0.005, 0.003 (0.0 in none)
    assert out["high_reb"]["share"] == pytest.approx(0.2)
    assert sum(e["share"] for e in out.values()) == pytest.approx(0.9)


# ---- [adjuster_starts]: a second stage starts where a first ended (docs/calibration.md §18) --
@pytest.mark.parametrize("text, match", [
    ("c_lsc = nan", "c_lsc=nan: must be a finite number"),
    ("c_lsc = inf", "must be a finite number"),
    ('c_lsc = "0.1"', "must be a finite number"),
    ("lsc = 0.1", "'lsc': not an adjuster coefficient's name"),
    ("c_hsc = 0.1", "'c_hsc': not a coefficient of this fit (its coefficients: c_lsc)"),
    ("c_lsc = 5.0", "c_lsc=5.0: must be a finite number in [-1, 1]"),
])
def test_fit_refuses_bad_adjuster_starts(log, tmp_path, capsys, text, match):
    # hsc is at 1 in every run of this log: not fitted, so c_hsc names no coefficient
    cfg = tmp_path / "c.toml"
    cfg.write_text(f"[adjuster_starts]\n{text}\n")
    _exit2(["fit", "--recordings", str(log / "log.toml"), "--config", str(cfg), "--out",
            str(tmp_path / "o")], capsys, match)
    assert not (tmp_path / "o").exists()


def test_adjuster_starts_need_a_log(log, tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[adjuster_starts]\nc_lsc = 0.1\n")
    _exit2(["fit", str(log / "t1_1_1_18_18_s5_n2_100psi.csv"), "--config", str(cfg), "--out",
            str(tmp_path / "o")], capsys, "it fits no adjusters")


def test_adjuster_starts_are_where_the_fit_starts(log, tmp_path, capsys, monkeypatch):
    # the LM is handed the config's coefficient as its start (and the screening reports it);
    # stopped there: this checks the start, not the iterations
    import jaxdamper.calibration.fit as fit_mod

    seen = {}

    def stop(problem, theta0, lo, hi, **kw):
        seen["theta0"] = np.array(theta0)
        raise RuntimeError("stop here")

    monkeypatch.setattr(fit_mod, "levenberg_marquardt", stop)
    cfg = tmp_path / "c.toml"
    cfg.write_text((log / "fit.toml").read_text().replace(
        "[recording]", "[adjuster_starts]\nc_lsc = -0.0612\n[recording]"))
    rc = main(["fit", "--recordings", str(log / "log.toml"), "--config", str(cfg), "--free",
               "d,A_rod", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 1 and "stop here" in err
    assert seen["theta0"][-1] == -0.0612  # theta = (log d, log A_rod, c_lsc)
    assert seen["theta0"][0] == pytest.approx(math.log(TRUTH.d * 1.15), rel=1e-12)


# ---- two stages (docs/calibration.md §18) ---------------------------------------------------
def test_a_log_fit_runs_two_stages_the_second_from_the_first(log, tmp_path, capsys, monkeypatch):
    # stage 1 fits the first `stage_cycles` cycles from the config's starts; stage 2 every
    # sample from stage 1's free values and adjuster coefficients, one start. The fits are
    # stand-ins here (the stages' plumbing, not the LM, is under test)
    from types import SimpleNamespace

    import jaxdamper.calibration.fit as fit_mod
    import jaxdamper.cli._fit as cli_fit

    calls = []

    def fake(recs, **kw):
        calls.append(kw)
        if len(calls) == 2:
            raise RuntimeError("stage 2 reached")
        b = kw["base"]
        return SimpleNamespace(params=b.replace(d=0.9 * b.d, p_gas=1.0e6), separate_valves=False,
                               free=("d", "A_rod", "c_lsc"), values=[0.9 * b.d, b.A_rod, -0.05],
                               rms=1.0, converged=True, seconds=0.0, n_fitted=10)

    monkeypatch.setattr(fit_mod, "fit_model", fake)
    cfg = tmp_path / "c.toml"
    cfg.write_text((log / "fit.toml").read_text().replace("starts = 1", "starts = 1\n"
                                                          "stage_cycles = 0.5"))
    rc = main(["fit", "--recordings", str(log / "log.toml"), "--config", str(cfg), "--free",
               "d,A_rod", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 1 and "stage 2 reached" in err and "stage 1 of 2" in err
    first, second = calls
    assert first["max_cycles"] == 0.5 and second["max_cycles"] is None
    assert second["starts"] == 1 and second["refine"] == 1
    assert second["coef_start"] == {"c_lsc": -0.05}
    # stage 2 starts at stage 1's end: its base carries stage 1's d, not the first run's own
    # p_gas (each run's comes from the log)
    assert second["base"].d == pytest.approx(0.9 * first["base"].d, rel=1e-15)
    assert second["base"].p_gas == first["base"].p_gas
    assert "V_gas" in cli_fit.default_free("quasi-static-valve", "dahl", log=True)


def test_stage_cycles_config_key(tmp_path):
    from jaxdamper.calibration.config import load_fit_config

    p = tmp_path / "c.toml"
    p.write_text("stage_cycles = 0\n")
    assert load_fit_config(str(p)).stage_cycles == 0.0
    assert load_fit_config(None).stage_cycles is None  # 3 for a log, one stage otherwise
    for bad in ("-1", "true", '"3"'):
        p.write_text(f"stage_cycles = {bad}\n")
        with pytest.raises(ConfigError, match="stage_cycles"):
            load_fit_config(str(p))


def test_load_cell_zero_config_key(tmp_path, capsys):
    from jaxdamper.calibration.config import load_fit_config

    p = tmp_path / "c.toml"
    p.write_text('load_cell_zero = "fitted"\n')
    assert load_fit_config(str(p)).load_cell_zero == "fitted"
    assert load_fit_config(None).load_cell_zero is None  # "none": the force as recorded
    for bad in ('"yes"', "true", "1"):
        p.write_text(f"load_cell_zero = {bad}\n")
        with pytest.raises(ConfigError, match='load_cell_zero.*allowed are "none"'):
            load_fit_config(str(p))
    # through the CLI: exit 2, one line, before any recording is read
    p.write_text('load_cell_zero = "per-run"\n')
    _exit2(["fit", "nothing.csv", "--config", str(p), "--out", str(tmp_path / "o")], capsys,
           "load_cell_zero")
