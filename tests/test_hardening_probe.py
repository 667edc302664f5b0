"""Issue 23: the hostile-user probe's cheap cases, each a regression test of a defect that was
there (silent wrong result, crash, wrong exit code, work before checks, a bad message).

Every CLI case runs `jaxdamper.cli.main` in-process (no new Python + JAX start); where a case
must be refused before any solve, `no_solve` makes any solve fail the test. The store cases
are in test_hardening_stores.py, the recording smoother in test_recording_smoothing.py, the
signal cases (subprocesses) in test_hardening_signals.py.
"""

# ruff: noqa: F811  (the fixtures no_solve, read_only_dir are imported from test_hardening)
from __future__ import annotations

import gzip
import json
import os
import textwrap

import numpy as np
import pytest
from test_hardening import check_bad, no_solve, read_only_dir, run_cli, sweep_toml  # noqa: F401

from jaxdamper.cli import main


# ---- A: parameters outside their physical ranges (§8, §9, §10) -------------------------------
@pytest.mark.parametrize("argv,words", [
    (["simulate", "--set", "p_gas=1e300"], ("p_gas=1e+300", "between 0 and 1e+09 Pa")),
    (["simulate", "--set", "A_rod=5e-3"], ("A_rod=0.005", "narrower than the piston")),
    (["simulate", "--set", "V_gas=1e-300"], ("V_gas=1e-300", "between 1e-12 and 1000 m^3")),
    (["simulate", "--set", "n_gas=50"], ("n_gas=50", "between 0.1 and 10")),
    (["simulate", "--set", "eta_T=3"], ("eta_T=3", "between 0 and 1")),
    (["simulate", "--set", "reb_k=-1"], ("reb_k=-1",)),        # was named `k`
    (["vehicle", "--set", "m_s=1e300"], ("m_s=1e+300", "between 1e-06 and 1e+09 kg")),
    (["vehicle", "--set", "k_t=1e300"], ("k_t=1e+300", "N/m")),
    (["vehicle", "--set", "r_m=1e-9"], ("r_m=1e-09",)),
])
def test_out_of_range_parameters_exit_2_naming_the_range(argv, words, no_solve, capsys):
    rc, out, err = run_cli(argv, capsys)
    check_bad(rc, out, err, *words)


def test_one_range_table_lists_every_section_8_9_10_name_and_skips_missing_fields():
    from jaxdamper.params import PHYSICAL_RANGES, check_physical_ranges

    names = {"p_gas", "A_rod", "V_gas", "n_gas", "v_f", "eta_T", "T_ref", "E_eta",   # §8
             "m_s", "m_u", "k_s", "k_t", "c_t", "r_m",                             # §8 car
             "hsc", "hsr", "lsc", "lsr",                                           # §9
             "e_seat", "D_c", "t_c", "E_c", "p_vap", "C_th", "hA_th", "T_amb", "T0"}  # §10
    assert names <= set(PHYSICAL_RANGES)
    for lo, hi, _ in PHYSICAL_RANGES.values():
        assert lo < hi and np.isfinite(lo) and np.isfinite(hi)

    class Partial:  # a layer with only some of the names: the others are skipped
        e_seat = 0.5
        T0 = 300.0

    check_physical_ranges(Partial())
    Partial.e_seat = 1.5
    with pytest.raises(ValueError, match=r"e_seat=1.5 is invalid: must be between 0 and 1"):
        check_physical_ranges(Partial())


def test_sobol_ranges_outside_the_physical_ranges_are_refused(tmp_path, no_solve, capsys):
    cfg = tmp_path / "sobol.toml"
    cfg.write_text('[sobol]\nn_base = 4\n[sobol.ranges]\nd = [1e-12, 1e-3]\n')
    rc, out, err = run_cli(["sensitivity", "--sobol", str(cfg)], capsys)
    check_bad(rc, out, err, "range 'd'", "d=1e-12", "between 1e-09")


def test_optimize_bounds_outside_the_physical_ranges_are_refused(tmp_path, capsys,
                                                                 monkeypatch):
    import jaxdamper.design as design

    monkeypatch.setattr(design, "optimize_design",
                        lambda *a, **k: pytest.fail("optimized before the bounds were checked"))
    cfg = tmp_path / "des.toml"
    cfg.write_text(textwrap.dedent("""\
        [design]
        model = "full"
        [design.variables]
        p_gas = { low = 1e3, high = 1e300 }
        [design.constraints]
        force_max = 15000.0
        """))
    rc, out, err = run_cli(["optimize", str(cfg), "--out", str(tmp_path / "o")], capsys)
    check_bad(rc, out, err, "'p_gas'", "1e+300", "between 0 and 1e+09")
    assert not (tmp_path / "o").exists()


def test_sobol_seed_0_twice_gives_the_same_confidence_intervals():
    """SALib draws from numpy's global state for seed = 0 (it tests `if seed:`)."""
    from jaxdamper.derivatives.sobol import ishigami, sobol_indices

    def f(x):
        return {"y": ishigami(x)}

    lo, hi = [-np.pi] * 3, [np.pi] * 3
    a = sobol_indices(f, ["a", "b", "c"], lo, hi, n_base=64, seed=0, n_bootstrap=50)
    np.random.seed(12345)  # whatever the global state is
    b = sobol_indices(f, ["a", "b", "c"], lo, hi, n_base=64, seed=0, n_bootstrap=50)
    assert a["indices"]["y"]["S1_conf"] == b["indices"]["y"]["S1_conf"]
    assert a["indices"]["y"]["ST_conf"] == b["indices"]["y"]["ST_conf"]
    c = sobol_indices(f, ["a", "b", "c"], lo, hi, n_base=64, seed=1, n_bootstrap=50)
    assert c["indices"]["y"]["S1_conf"] != a["indices"]["y"]["S1_conf"]


# ---- A: recordings whose columns carry no unit -----------------------------------------------
def _unitless_csv(path, scale):
    t = np.arange(400) / 300.0
    x = scale * (31.4 - 18.5 * np.cos(2 * np.pi * 1.25 * t))   # a 37 mm stroke, in mm * scale
    F = 100.0 * np.sin(2 * np.pi * 1.25 * t)
    path.write_text("t (s),Force,Displacement\n"
                    + "".join(f"{float(a)!r},{float(b)!r},{float(c)!r}\n"
                              for a, b, c in zip(t, F, x)))
    return str(path)


def test_unitless_displacement_in_mm_is_refused_not_read_as_metres(tmp_path, capsys):
    path = _unitless_csv(tmp_path / "r.csv", 1.0)   # 12.9 … 49.9: mm, but no unit given
    rc, out, err = run_cli(["fit", path, "--out", str(tmp_path / "o"), "--quiet"], capsys)
    check_bad(rc, out, err, "'Displacement' has no unit", "37 m", "displacement_unit")
    assert not (tmp_path / "o").exists()


def test_unitless_columns_in_si_say_which_unit_was_assumed(tmp_path, capsys):
    from jaxdamper.calibration.recording import read_recording

    rec = read_recording(_unitless_csv(tmp_path / "r.csv", 1e-3))
    err = capsys.readouterr().err.strip().splitlines()
    assert any("'Displacement' has no unit: m assumed" in line for line in err), err
    assert any("'Force' has no unit: N assumed" in line for line in err), err
    assert np.ptp(rec.y) == pytest.approx(0.037, rel=1e-3)
    # with the unit in the config nothing is assumed and nothing said
    read_recording(_unitless_csv(tmp_path / "r.csv", 1.0),
                   {"displacement_unit": "mm", "force_unit": "N"})
    assert "assumed" not in capsys.readouterr().err


# ---- B: configs, pipes, Dask, two sweeps --------------------------------------------------
@pytest.mark.parametrize("line,words", [
    ("road = 5", ("road=5", "must be a string", "iso8608")),
    ("t_end = \"long\"", ("t_end='long'", "must be a number")),
    ("seed = 1.5", ("seed=1.5", "must be an integer")),
    ("damper_model = 3", ("damper_model=3", "must be a string")),
])
def test_vehicle_config_values_of_the_wrong_type_exit_2(line, words, tmp_path, capsys):
    cfg = tmp_path / "qc.toml"
    cfg.write_text(line + "\n")
    rc, out, err = run_cli(["vehicle", "--config", str(cfg)], capsys)
    check_bad(rc, out, err, *words)


def test_closed_stdout_is_said_once_and_never_a_traceback(monkeypatch, capsys):
    import sys

    monkeypatch.setattr(sys, "stdout", None)
    rc = main(["groups", "--json"])
    err = capsys.readouterr().err
    assert rc == 0
    assert err.strip() == "jaxdamper: warning: stdout is closed: what this command prints is lost"


def test_reader_that_left_the_pipe_ends_quietly_with_141(monkeypatch, capsys):
    import sys

    class Gone:  # `| head -0`: every write to stdout raises EPIPE
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

        def flush(self):
            raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(sys, "stdout", Gone())
    rc = main(["groups", "--json"])
    assert rc == 141
    assert capsys.readouterr().err == ""


def test_second_sweep_on_one_out_is_refused_and_removes_nothing(tmp_path, capsys, no_solve):
    from jaxdamper.sweep.storage import store_lock

    cfg = sweep_toml(tmp_path)
    out = str(tmp_path / "o.zarr")
    winner_tmp = tmp_path / f".o.zarr.creating-{os.getpid()}"   # the winner's store, half built
    winner_tmp.mkdir()
    with store_lock(out):
        rc, stdout, err = run_cli(["sweep", cfg, "--out", out, "--no-progress"], capsys)
        check_bad(rc, stdout, err, "another jaxdamper sweep", f"pid {os.getpid()}", "o.zarr")
        assert winner_tmp.is_dir()
    assert not os.path.exists(tmp_path / ".o.zarr.lock")   # released with the run


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    from jaxdamper.sweep.config import load_config
    from jaxdamper.sweep.pool import run_sweep

    d = tmp_path_factory.mktemp("fin")
    cfg = sweep_toml(d, chunk=1, n=2)
    out = str(d / "f.zarr")
    assert run_sweep(load_config(cfg), out, progress=False, jobs=1)["complete"]
    return cfg, out


def test_workers_resume_of_a_finished_store_is_complete_without_a_cluster(finished, capsys,
                                                                         monkeypatch):
    pytest.importorskip("distributed")
    import jaxdamper.sweep.distributed as dist

    monkeypatch.setattr(dist, "_connect", lambda *a: pytest.fail("started a cluster"))
    cfg, out = finished
    rc, stdout, err = run_cli(["sweep", cfg, "--out", out, "--resume", "--workers", "2",
                               "--no-progress"], capsys)
    assert rc == 0, err
    assert "complete" in stdout and "No clients" not in err


# ---- C: outputs checked before the work ------------------------------------------------------
def test_predict_plot_into_a_read_only_folder_is_refused_first(read_only_dir, tmp_path,
                                                               capsys, monkeypatch):
    import sys

    import jaxdamper.calibration.predict  # noqa: F401  (the package exports a function too)

    monkeypatch.setattr(sys.modules["jaxdamper.calibration.predict"], "predict",
                        lambda *a, **k: pytest.fail("predicted first"))
    rc, out, err = run_cli(["predict", str(tmp_path / "r.csv"), "--fit",
                            str(tmp_path / "fit.json"), "--plot",
                            os.path.join(read_only_dir, "p.png")], capsys)
    check_bad(rc, out, err, "--plot", "cannot write in")


@pytest.mark.parametrize("argv_tail", [["--out", "{ro}/run.csv"], ["--plot", "{ro}/p.png"]])
def test_vehicle_outputs_in_a_read_only_folder_are_refused_first(argv_tail, read_only_dir,
                                                                 no_solve, capsys,
                                                                 monkeypatch):
    import jaxdamper.vehicle.simulate as vs

    monkeypatch.setattr(vs, "simulate_vehicle", lambda *a, **k: pytest.fail("solved first"))
    argv = ["vehicle"] + [a.format(ro=read_only_dir) for a in argv_tail]
    rc, out, err = run_cli(argv, capsys)
    check_bad(rc, out, err, "cannot write in")


# ---- D: messages ---------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["recording", "toml", "input"])
def test_gzip_files_are_named_as_gzip(kind, tmp_path, capsys):
    gz = tmp_path / "f.gz"
    with gzip.open(gz, "wt") as fh:
        fh.write("t,y\n0,0\n1,1\n")
    if kind == "recording":
        argv = ["fit", str(gz), "--out", str(tmp_path / "o")]
    elif kind == "toml":
        argv = ["sweep", str(gz), "--out", str(tmp_path / "o.zarr")]
    else:
        argv = ["simulate", "--input", f"csv:{gz}"]
    rc, out, err = run_cli(argv, capsys)
    check_bad(rc, out, err, "gzip-compressed", "gunzip")


def test_messages_carry_no_numpy_reprs(tmp_path, capsys):
    path = tmp_path / "r.csv"
    t = np.arange(60) / 300.0
    t[30] = t[29]
    path.write_text("t (s),Force (N),Displacement (mm)\n" + "".join(
        f"{float(a)!r},{float(np.sin(a))!r},{float(10 * np.cos(6 * a))!r}\n" for a in t))
    rc, out, err = run_cli(["fit", str(path), "--out", str(tmp_path / "o")], capsys)
    check_bad(rc, out, err, "times must increase strictly", "t=0.0966")
    assert "np." not in err
    from jaxdamper.cli import _one_line

    assert _one_line(ValueError("t=np.float64(0.666667) n=np.int64(3) ok=np.True_")) == \
        "t=0.666667 n=3 ok=True"


def test_full_disk_without_a_file_name_names_the_output():
    import errno

    from jaxdamper.cli import _os_error_line

    e = OSError(errno.ENOSPC, "No space left on device")
    assert _os_error_line(e, "o.zarr") == "No space left on device (while writing 'o.zarr')"
    e2 = OSError(errno.ENOSPC, "No space left on device", "/x/o.zarr/_chunks/energy/c/7")
    assert _os_error_line(e2, "o.zarr").endswith("'/x/o.zarr/_chunks/energy/c/7'")


def test_failed_sidecar_leaves_neither_file(tmp_path, monkeypatch):
    import errno

    import jaxdamper._atomic as atomic

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    def write(text):
        return lambda p: open(p, "w").write(text)

    path = str(tmp_path / "s.csv")
    monkeypatch.setattr(json, "dump", full)   # the sidecar's write fails (a full disk)
    with pytest.raises(OSError):
        atomic.write_csv_with_sidecar(write("t,y\n0,0\n"), path, {"a": 1})
    assert os.listdir(tmp_path) == []
    (tmp_path / "s.csv").write_text("old\n")  # an earlier s.csv stays as it was
    with pytest.raises(OSError):
        atomic.write_csv_with_sidecar(write("new\n"), path, {"a": 1})
    assert (tmp_path / "s.csv").read_text() == "old\n"
    assert sorted(os.listdir(tmp_path)) == ["s.csv"]
    monkeypatch.undo()
    atomic.write_csv_with_sidecar(write("t,y\n0,0\n"), path, {"a": 1})
    assert json.loads((tmp_path / "s.csv.meta.json").read_text()) == {"a": 1}
    assert (tmp_path / "s.csv").read_text() == "t,y\n0,0\n"


def test_a_signal_swallowed_by_a_gc_callback_is_delivered_again(monkeypatch):
    """Ctrl-C raised while Python ran JAX's gc callback was printed as "Exception ignored" and
    lost: the run went on. The CLI's unraisable hook delivers it again."""
    import signal
    import sys
    import threading

    import jaxdamper.cli as cli

    if threading.current_thread() is not threading.main_thread():
        pytest.skip("the redelivery interrupts the main thread, where the CLI runs")
    # A process started in the background by a non-interactive shell (CI) inherits SIGINT
    # ignored, and Python then leaves it so: the test installs Python's own handler, as an
    # interactive start has it, and puts back what it found.
    found = signal.signal(signal.SIGINT, signal.default_int_handler)
    monkeypatch.setattr(sys, "unraisablehook", sys.unraisablehook)
    cli._redeliver_swallowed_signals()

    class Finaliser:
        def __del__(self):
            raise KeyboardInterrupt

    import time

    try:
        with pytest.raises(KeyboardInterrupt):
            obj = Finaliser()
            del obj  # the exception is unraisable here, as in a gc callback
            for _ in range(400):  # delivered again within 20 ms; Python code between short
                time.sleep(0.005)  # calls (one long sleep would hold the signal to its end)
    finally:
        signal.signal(signal.SIGINT, found)


def test_vehicle_optimize_bounds_and_output_are_checked_first(tmp_path, read_only_dir,
                                                             capsys, monkeypatch):
    import jaxdamper.vehicle.design as vd

    monkeypatch.setattr(vd, "optimize_vehicle_design",
                        lambda *a, **k: pytest.fail("optimized before the checks"))
    cfg = tmp_path / "veh.toml"
    body = textwrap.dedent("""\
        [design]
        model = "quarter-car"
        [design.variables]
        m_s = {{ low = 100.0, high = {high} }}
        """)
    cfg.write_text(body.format(high="1e300"))
    rc, out, err = run_cli(["optimize", str(cfg), "--out", str(tmp_path / "o")], capsys)
    check_bad(rc, out, err, "bounds of 'm_s'", "m_s=1e+300", "between 1e-06 and 1e+09 kg")
    cfg.write_text(body.format(high="5000.0"))
    rc, out, err = run_cli(["optimize", str(cfg), "--out", os.path.join(read_only_dir, "o")],
                           capsys)
    check_bad(rc, out, err, "--out", "cannot write in")


@pytest.mark.slow  # one optimization step with its compile: minutes on the shared machine
def test_optimize_removes_a_stale_history_png_beside_its_new_result(tmp_path, capsys):
    cfg = tmp_path / "des.toml"
    cfg.write_text(textwrap.dedent("""\
        [design]
        model = "full"
        periods = 1
        [design.variables]
        d = { low = 4.0e-4, high = 1.0e-3 }
        [design.constraints]
        force_max = 15000.0
        [optimizer]
        max_steps = 1
        starts = 1
        """))
    out = tmp_path / "o"
    out.mkdir()
    (out / "history.png").write_bytes(b"an old plot")
    rc, stdout, err = run_cli(["optimize", str(cfg), "--out", str(out), "--no-plot",
                               "--no-check", "--quiet"], capsys)
    assert rc == 0, err
    assert (out / "result.json").exists() and not (out / "history.png").exists()
