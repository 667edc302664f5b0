"""The force-driven hosts (drop test, storey; docs/models.md §10) through the engines: sweep
(`model = "drop-test"/"storey"` into the engine's store, against single runs), sensitivity
(forward mode against central finite differences of independent solves), Sobol, design (the
optimum against a brute-force scan over the same variable), and bad input (one line, CLI exit
2 before any work). The default selection shares one drop-test kernel setting (T_END, the
metric) so that its sweep, the finite-difference neighbours and the scan compile once."""

from __future__ import annotations

import json

import make_references as mr
import numpy as np
import pytest

import jaxdamper as jd
from jaxdamper.cli import main
from jaxdamper.hosts import SineForce, StoreyParams, drop_test, storey_run
from jaxdamper.hosts.records import kanai_tajimi, write_record
from jaxdamper.sweep.config import SweepConfig
from jaxdamper.sweep.pool import run_sweep
from jaxdamper.sweep.storage import open_dataset

T_END = 0.3
METRIC = "acceleration_max_g"
D0, H = 1.6e-3, 1e-3
DROP = dict(model="drop-test", t_end=T_END, metrics=[METRIC], base={"k": 2.0e5},
            grid={"d": {"values": [D0 * (1 - H), D0, D0 * (1 + H), 2.4e-3]}},
            sensitivities=["d"], rtol=1e-8, atol=1e-10, chunk_size=4)


def single_drop_run(d):
    """The metric of one point from a plain `drop_test` run (tighter tolerances, not the
    sweep engine)."""
    _, met, st = drop_test(jd.Params(d=d, k=2.0e5), t_end=T_END, n_save=2, rtol=1e-9,
                           atol=1e-11)
    return {METRIC: float(met[METRIC]), "status": int(st["result"])}


# The single runs, computed once by tests/make_references.py into tests/data/sweep_refs.json
# (their kernel no other default test of this module needs); recomputed and compared under
# -m slow (tests/test_sweep.py::test_stored_references_are_current).
REFERENCES = {mr.sweep_key("drop_run", d): (single_drop_run, (d,))
              for d in (float(DROP["grid"]["d"]["values"][1]),
                        float(DROP["grid"]["d"]["values"][3]))}


def test_drop_test_sweep_against_single_runs_and_central_differences(tmp_path):
    """A drop-test sweep through the engine: its values against single runs (`drop_test`,
    tighter tolerances), its forward-mode ∂/∂d against the central difference of its own
    neighbouring grid points (independent solves at d0·(1 ± 1e-3)), and a resume."""
    cfg = SweepConfig.from_dict(DROP)
    assert type(cfg).__name__ == "HostSweepConfig"
    assert cfg.variables == (METRIC, f"d_{METRIC}_d_d", "n_steps", "status")
    again = SweepConfig.from_dict(cfg.to_dict())
    assert again.digest == cfg.digest and again.t_end == T_END
    out = str(tmp_path / "drop.zarr")
    summary = run_sweep(cfg, out, progress=False, jobs=1)
    assert summary["complete"] and summary["failures"] == 0
    ds = open_dataset(out)
    assert ds[METRIC].dims == ("d",) and ds.attrs["jaxdamper_sweep"]["config"]["model"] \
        == "drop-test"
    assert ds[METRIC].attrs["units"] == "g" and ds["d"].attrs["units"] == "m"
    assert ds[f"d_{METRIC}_d_d"].attrs["units"] == "(g)/(m)"
    vals, grads = ds[METRIC].values, ds[f"d_{METRIC}_d_d"].values
    for i, d in enumerate(ds["d"].values[[1, 3]]):
        met = mr.stored_sweep_reference(mr.sweep_key("drop_run", float(d)))  # single_drop_run
        assert met["status"] == 0
        assert vals[[1, 3][i]] == pytest.approx(met[METRIC], rel=1e-5)
    assert np.all(np.isfinite(grads)) and np.all(ds["n_steps"].values > 100)
    fd = (vals[2] - vals[0]) / (2 * H * D0)
    assert grads[1] == pytest.approx(fd, rel=1e-2)
    # a wider orifice: a softer strut, a smaller peak deceleration
    assert grads[1] < 0 and grads[3] < 0 and vals[3] < vals[1]
    again = run_sweep(cfg, out, resume=True, progress=False, jobs=1)
    assert again["complete"] and again["chunks_computed"] == 0


@pytest.mark.slow
def test_drop_test_sensitivity_against_central_differences():
    """Forward mode through the drop test (valve seat, tyre contact, host and damper names)
    against central differences of independent solves at p(1 ± 1e-3)."""
    # through the library's entry point (`jaxdamper.sensitivity(model="drop-test")`)
    res = jd.sensitivity(METRIC, ["d", "k", "M", "v_sink"], {"k": 2.0e5, "M": 400.0},
                         model="drop-test",
                         options=jd.SolveOptions(rtol=1e-8, atol=1e-10, max_steps=200_000))
    assert res.flags == [] and res.consistent, (res.flags, res.fd_error)
    assert res.values["M"] == 400.0 and res.unit == "g"
    for n in res.gradient:
        assert np.isfinite(res.gradient[n])
        assert res.fd_error[n] < 1e-2, (n, res.gradient[n], res.fd_gradient[n])
    # signs a landing-gear engineer expects: a wider orifice softens the deceleration, a
    # faster sink raises it
    assert res.gradient["d"] < 0 and res.gradient["v_sink"] > 0


@pytest.mark.parametrize("change, fragment", [
    (dict(grid={"wheelbase": {"values": [1.0]}}), "unknown parameter 'wheelbase'"),
    (dict(base={"m_st": 1e4}), "unknown parameter 'm_st' in [base]"),
    (dict(metrics=["drift_max"]), "unknown drop-test metric 'drift_max'"),
    (dict(damper_model="algebraic"), "damper_model='algebraic' is invalid for the drop-test"),
    (dict(input="kanai-tajimi"), "the drop test has no input"),
    (dict(grid={"v_sink": {"values": [-1.0]}}), "v_sink=-1.0 is invalid"),
    (dict(t_end=-1.0), "t_end=-1.0 is invalid"),
    (dict(periodz=2), "unknown drop-test sweep key 'periodz'"),
    (dict(sensitivities=["reb_k"]), "sensitivity to 'reb_k' is not supported"),
    (dict(model="storey"), "the storey needs an input"),
    (dict(model="storey", input="force-sine:1e4:6.0"), "a force input needs t_end"),
    (dict(model="storey", input="kanai-tajimi:x"), "record 'kanai-tajimi:x' is invalid"),
    (dict(model="storey", input="csv:/nonexistent/rec.csv"), "cannot be read"),
])
def test_bad_host_sweep_configs(change, fragment):
    cfg = {**DROP, **change}
    if change.get("model") == "storey":
        cfg = {k: v for k, v in cfg.items() if k not in ("metrics", "base")}
        cfg.pop("t_end", None)
    with pytest.raises(ValueError) as e:
        SweepConfig.from_dict(cfg)
    assert fragment in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_cli_bad_host_input_exits_2_before_any_work(tmp_path, capsys):
    sweep = tmp_path / "s.toml"
    sweep.write_text('model = "storey"\n[grid]\nd = { values = [1e-3] }\n')
    out = tmp_path / "s.zarr"
    assert main(["sweep", str(sweep), "--out", str(out)]) == 2
    assert not out.exists()
    err = capsys.readouterr().err.strip()
    assert "the storey needs an input" in err and "\n" not in err
    for argv, frag in (
            (["sensitivity", "--host", "storey", "--wrt", "d"], "the storey needs an input"),
            (["sensitivity", "--host", "drop-test", "--wrt", "wheelbase"],
             "unknown parameter 'wheelbase'"),
            (["sensitivity", "--host", "drop-test", "--metric", "energy"],
             "unknown drop-test metric 'energy'"),
            (["sensitivity", "--host", "drop-test", "--model", "compressible", "--mode",
              "reverse"], "forward mode only"),
            (["sensitivity", "--record", "kanai-tajimi"], "--record and --t-end need --host")):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert frag in err and "\n" not in err, (argv, err)
    design = tmp_path / "d.toml"
    for body, frag in (
            ('[design]\nmodel = "drop-test"\n[design.variables]\nd = { low = 1e-3, high = '
             '3e-3 }\n[design.constraints]\nstroke_max = 0.07\n[params]\nwheelbase = 2.0\n',
             "unknown parameter 'wheelbase'"),
            ('[design]\nmodel = "drop-test"\n[design.variables]\nd = { low = 1e-3, high = '
             '3e-3 }\n', "no constraints"),
            ('[design]\nmodel = "drop-test"\ndamper_model = "algebraic"\n[design.variables]\n'
             'd = { low = 1e-3, high = 3e-3 }\n[design.constraints]\nstroke_max = 0.07\n',
             "damper_model='algebraic'"),
            ('[design]\nmodel = "storey"\n[design.variables]\nd = { low = 1e-3, high = 3e-3 }'
             '\n[design.constraints]\ndamper_force_max = 2e4\n', "the storey needs an input"),
            ('[design]\nmodel = "drop-test"\nobjective = "drift_max"\n[design.variables]\n'
             'd = { low = 1e-3, high = 3e-3 }\n[design.constraints]\nstroke_max = 0.07\n',
             "objective 'drift_max'")):
        design.write_text(body)
        res = tmp_path / "res"
        assert main(["optimize", str(design), "--out", str(res)]) == 2, body
        err = capsys.readouterr().err.strip()
        assert frag in err and "\n" not in err, (frag, err)
        assert not res.exists()


def test_shipped_host_files_load():
    from jaxdamper.hosts.design import load_host_design
    from jaxdamper.sweep.config import load_config
    from jaxdamper.toml_io import read_toml

    drop, storey = load_config("sweeps/drop_test.toml"), load_config("sweeps/storey.toml")
    assert (drop.model, drop.n_points, drop.dims) == ("drop-test", 20, ("d", "v_sink"))
    assert (storey.model, storey.n_points, storey.t_end) == ("storey", 12, 5.0)
    cfg = read_toml("sweeps/drop_test_design.toml")
    prob = load_host_design(cfg["design"], cfg["params"])
    assert prob.names == ("d", "k") and prob.limits == (("stroke_max", 0.07),)
    assert dict(prob.base) == {"M": 400.0, "v_sink": 3.05} and prob.goal == "min"


# ---- slow: the storey, Sobol, the design against a scan, the example files ---------------


@pytest.mark.slow
def test_storey_sweep_under_a_csv_record_and_a_force_matches_single_runs(tmp_path):
    rec = kanai_tajimi(duration=2.0, pga=3.0, seed=1)
    path = tmp_path / "rec.csv"
    write_record(rec, str(path))
    cfg = SweepConfig.from_dict(dict(model="storey", input=f"csv:{path}",
                                     metrics=["drift_max", "damper_force_max"],
                                     grid={"d": {"values": [1.5e-3, 2.5e-3]}}))
    assert cfg.t_end == pytest.approx(2.0)   # the record's duration
    out = str(tmp_path / "st.zarr")
    assert run_sweep(cfg, out, progress=False, jobs=1)["failures"] == 0
    ds = open_dataset(out)
    for d in (1.5e-3, 2.5e-3):
        _, met, _ = storey_run(jd.Params(d=d), record=rec, t_end=2.0, n_save=2, rtol=1e-8,
                               atol=1e-10)
        for m in ("drift_max", "damper_force_max"):
            assert float(ds[m].sel(d=d)) == pytest.approx(met[m], rel=1e-4), m
    # editing the record changes the sweep's digest (a resumed store would be refused)
    write_record(kanai_tajimi(duration=2.0, pga=2.0, seed=1), str(path))
    assert SweepConfig.from_dict(cfg.to_dict()).digest != cfg.digest
    fcfg = SweepConfig.from_dict(dict(model="storey", input="force-sine:2e4:6.0", t_end=1.5,
                                      metrics=["drift_max"], grid={"m_st": {"values": [2e4]}}))
    fout = str(tmp_path / "f.zarr")
    assert run_sweep(fcfg, fout, progress=False, jobs=1)["failures"] == 0
    _, met, _ = storey_run(jd.Params(), StoreyParams(m_st=2e4), force=SineForce(2e4, 6.0),
                           t_end=1.5, n_save=2, rtol=1e-8, atol=1e-10)
    assert float(open_dataset(fout)["drift_max"].sel(m_st=2e4)) == pytest.approx(
        met["drift_max"], rel=1e-4)


@pytest.mark.slow
def test_storey_sensitivity_cli_against_central_differences(capsys):
    """`jaxdamper sensitivity --host storey` under a Kanai–Tajimi record: forward mode over a
    damper, a host and a structural name against central differences of independent solves."""
    assert main(["sensitivity", "--host", "storey", "--record", "kanai-tajimi:3.0:0:2",
                 "--metric", "damper_energy", "--wrt", "d,m_st,c_st", "--set", "m_st=1.8e4",
                 "--rtol", "1e-8", "--atol", "1e-10", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["host"] == "storey" and r["unit"] == "J" and r["values"]["m_st"] == 1.8e4
    assert r["consistent"] and r["flags"] == [], r
    for n, g in r["gradient"].items():
        assert np.isfinite(g) and r["fd_check"]["error"][n] < 1e-2, (n, r["fd_check"])
    assert set(r["metrics"]) >= {"drift_max", "damper_share"}


@pytest.mark.slow
def test_sobol_ranks_a_wide_range_above_a_narrow_one(tmp_path, capsys):
    cfg = tmp_path / "sobol.toml"
    cfg.write_text('[sobol]\nmodel = "drop-test"\nt_end = 0.3\nmetrics = ["stroke_max"]\n'
                   'n_base = 16\nchunk = 32\n[sobol.ranges]\nd = [1.5e-3, 3.0e-3]\n'
                   'v_sink = [3.0, 3.05]\n[params]\nk = 2.0e5\n')
    assert main(["sensitivity", "--sobol", str(cfg), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["model"] == "drop-test" and r["names"] == ["d", "v_sink"]
    st = r["indices"]["stroke_max"]["ST"]
    assert st[0] > 0.8 and st[1] < 0.1, st


@pytest.mark.slow
def test_drop_test_design_matches_a_scan(tmp_path):
    """Minimise the peak deceleration over the orifice d with the stroke used <= 70 mm: a
    wider orifice is softer but strokes further, so the optimum sits on the stroke limit; it
    must agree with a brute-force scan over d within the scan's resolution."""
    from jaxdamper.design.auglag import OptimizerSettings
    from jaxdamper.hosts.design import (
        HostDesignProblem,
        check_host_design,
        optimize_host_design,
    )
    from jaxdamper.hosts.engine import host_base_values, host_batch

    lo, hi, limit = 1.2e-3, 3.5e-3, 0.07
    prob = HostDesignProblem(host="drop-test", names=("d",), lower=(lo,), upper=(hi,),
                             limits=(("stroke_max", limit),), objective=METRIC,
                             base=(("k", 2.0e5),), t_end=T_END)
    d_start = host_base_values("drop-test", {"k": 2.0e5})["d"]    # the optimizer's start
    start = host_batch("drop-test", {"d": [d_start]}, {"k": 2.0e5}, t_end=T_END)
    res = optimize_host_design(prob, settings=OptimizerSettings(
        max_steps=80, inner_steps=10, learning_rate=0.05, mu=100.0), starts=1)
    assert res["optimizer"].n_traces == 1
    ds = np.geomspace(lo, hi, 61)
    scan = host_batch("drop-test", {"d": ds}, {"k": 2.0e5}, t_end=T_END, chunk=61)
    feas = scan["stroke_max"] <= limit
    assert feas.any() and not feas.all()           # the stroke limit binds
    i = int(np.argmin(np.where(feas, scan[METRIC], np.inf)))
    step = ds[1] / ds[0]
    assert ds[i] / step <= res["params"]["d"] <= ds[i] * step
    assert res["objective_value"] <= scan[METRIC][i] * 1.002
    assert res["objective_value"] < start[METRIC][0]          # improved from the start
    assert res["metrics"]["stroke_max"] <= limit * (1 + 2e-3)
    chk = check_host_design(prob, res)
    assert chk["passed"], chk


@pytest.mark.slow
def test_storey_design_matches_a_scan():
    """The storey at resonance (F0·sin(2π·t), 1 Hz storey): minimise the peak drift over the
    valve preload x_pre with the peak damper force <= 12 kN (the brace's capacity): a higher
    preload holds the valve shut longer, less drift but more force, so the optimum sits on the
    force limit; it must agree with a brute-force scan within the scan's resolution."""
    from jaxdamper.design.auglag import OptimizerSettings
    from jaxdamper.hosts.design import HostDesignProblem, optimize_host_design
    from jaxdamper.hosts.engine import host_batch

    lo, hi, limit = 2e-4, 3e-3, 1.2e4
    setting = dict(input="force-sine:2e4:6.283", t_end=2.0)
    prob = HostDesignProblem(host="storey", names=("x_pre",), lower=(lo,), upper=(hi,),
                             limits=(("damper_force_max", limit),), objective="drift_max",
                             base=(("d", 1.5e-3),), **setting)
    res = optimize_host_design(prob, settings=OptimizerSettings(
        max_steps=120, inner_steps=10, learning_rate=0.05, mu=100.0), starts=1)
    xs = np.geomspace(lo, hi, 31)
    scan = host_batch("storey", {"x_pre": xs}, {"d": 1.5e-3}, chunk=31,
                      metrics=("drift_max", "damper_force_max"), **setting)
    feas = scan["damper_force_max"] <= limit
    assert feas.any() and not feas.all()           # the force limit binds
    i = int(np.argmin(np.where(feas, scan["drift_max"], np.inf)))
    step = xs[1] / xs[0]
    assert xs[i] / step <= res["params"]["x_pre"] <= xs[i] * step, (res["params"], xs[i])
    # the objective within what one scan step changes it (drift falls ~2 % a step here)
    one_step = abs(scan["drift_max"][i - 1] - scan["drift_max"][i])
    assert res["objective_value"] <= scan["drift_max"][i] + one_step
    assert res["metrics"]["damper_force_max"] <= limit * (1 + 2e-3)


@pytest.mark.slow
@pytest.mark.parametrize("path, jobs", [("sweeps/drop_test.toml", "2"),
                                        ("sweeps/storey.toml", "1")])
def test_example_host_sweeps_run(tmp_path, capsys, path, jobs):
    """The shipped files through the CLI, the drop test's in two worker processes (each
    imports `jaxdamper`, which registers the hosts with the sweep engine)."""
    out = tmp_path / "x.zarr"
    assert main(["sweep", path, "--out", str(out), "--jobs", jobs, "--no-progress",
                 "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["complete"] and s["failures"] == 0
    ds = open_dataset(str(out))
    assert ds.attrs["jaxdamper_sweep"]["config"]["model"] in ("drop-test", "storey")
    assert np.all(ds["status"].values == 0)


@pytest.mark.slow
def test_example_host_design_runs(tmp_path, capsys):
    out = tmp_path / "opt"
    assert main(["optimize", "sweeps/drop_test_design.toml", "--out", str(out), "--json",
                 "--quiet"]) == 0
    r = json.loads((out / "result.json").read_text())
    assert r["model"] == "drop-test" and r["check"]["passed"]
    assert r["metrics"]["stroke_max"] <= 0.07 * 1.005
    assert (out / "history.csv").read_text().splitlines()[0].startswith("iteration,start,d")
