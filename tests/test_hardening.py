"""Issue 11, rows 1–9: every bad input, fault and signal ends cleanly and nothing is lost.

Bad input: exit 2 and exactly one line on stderr naming the item, nothing on stdout, no file
left, and (where it matters) no solve started. The signal rows are in test_hardening_signals.py.
"""

from __future__ import annotations

import errno
import json
import math
import os
import textwrap

import numpy as np
import pytest

from jaxdamper.cli import main

OMEGA = 30.0


def run_cli(argv, capsys):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def check_bad(rc, out, err, *words):
    assert rc == 2, (rc, err)
    assert out == ""
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1 and lines[0].startswith("jaxdamper: error:"), err
    for w in words:
        assert w in lines[0], (w, lines[0])


def sine_csv(path, periods=1.0, n=211, amplitude=0.005):
    """One period of y = 0.005 sin 30t sampled at n points (the issue's row 1 file)."""
    t = np.linspace(0.0, periods * 2 * math.pi / OMEGA, n)
    path.write_text("t,y\n" + "\n".join(f"{a:.17g},{amplitude * math.sin(OMEGA * a):.17g}"
                                        for a in t) + "\n")
    return str(path)


@pytest.fixture
def no_solve(monkeypatch):
    """Fail the test if any ODE solve starts (outputs must be refused before the work)."""
    import jaxdamper.cli._simulate as sim
    import jaxdamper.sweep.chunk as chunk
    import jaxdamper.sweep.pool as pool

    def boom(*a, **k):
        raise AssertionError("a solve started before the bad input was refused")

    monkeypatch.setattr(sim, "simulate", boom)
    monkeypatch.setattr(sim, "simulate_dimensionless", boom)
    monkeypatch.setattr(pool, "run_sweep", boom)  # where the command line looks it up
    monkeypatch.setattr(chunk, "run_chunk", boom)  # where the pool and Dask tasks look it up


@pytest.fixture
def read_only_dir(tmp_path):
    """A folder nobody can create files in (root ignores permissions: then /proc)."""
    if os.geteuid() == 0:
        yield "/proc"
        return
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    yield str(d)
    d.chmod(0o755)


SWEEP_TOML = textwrap.dedent("""\
    model = "full"
    periods = 1
    input = "{input}"
    chunk_size = {chunk}
    metrics = ["energy", "force_max"]
    [grid]
    beta = {{ logspace = [1e-9, 2e-9, {n}] }}
    """)


def sweep_toml(tmp_path, input="sine:0.005:30", chunk=1, n=2, name="s.toml"):
    p = tmp_path / name
    p.write_text(SWEEP_TOML.format(input=input, chunk=chunk, n=n))
    return str(p)


# ---- row 1: csv: inputs in sweep, sensitivity and optimize --------------------------------
def test_row1_csv_input_in_a_sweep_matches_the_sine_it_samples(tmp_path):
    from jaxdamper.sweep.config import load_config
    from jaxdamper.sweep.pool import run_sweep
    from jaxdamper.sweep.storage import open_dataset

    csv = sine_csv(tmp_path / "in.csv")
    res = {}
    for name, spec in (("csv", f"csv:{csv}"), ("sine", "sine:0.005:30")):
        # chunk 1 as every sweep of this module: the sine's kernel is compiled once
        cfg = load_config(sweep_toml(tmp_path, input=spec, chunk=1, name=f"{name}.toml"))
        out = str(tmp_path / f"{name}.zarr")
        summary = run_sweep(cfg, out, progress=False, jobs=1)
        assert summary["complete"] and summary["failures"] == 0
        res[name] = open_dataset(out).load()
    # a C² spline through 211 samples of the sine: the same damper energy to ~1e-6
    np.testing.assert_allclose(res["csv"]["energy"].values, res["sine"]["energy"].values,
                               rtol=1e-4)
    np.testing.assert_allclose(res["csv"]["force_max"].values, res["sine"]["force_max"].values,
                               rtol=1e-4)


def test_row1_csv_input_in_sensitivity(tmp_path, capsys):
    """Forward-mode derivative through a sampled input, checked by finite differences."""
    csv = sine_csv(tmp_path / "in.csv")
    rc, out, err = run_cli(["sensitivity", "--wrt", "beta", "--periods", "1", "--json",
                            "--input", f"csv:{csv}"], capsys)
    assert rc == 0, err
    a = json.loads(out)
    assert a["value"] > 0 and math.isfinite(a["gradient"]["beta"])
    assert a["fd_check"]["gradient"]["beta"] == pytest.approx(a["gradient"]["beta"], rel=1e-2)
    assert a["consistent"] and not a["flags"]


def test_row1_csv_input_in_optimize_and_its_provenance(tmp_path, capsys):
    csv = sine_csv(tmp_path / "in.csv")
    cfg = tmp_path / "des.toml"
    cfg.write_text(textwrap.dedent(f"""\
        [design]
        model = "full"
        input = "csv:{csv}"
        periods = 1
        [design.variables]
        d = {{ low = 2.0e-4, high = 2.0e-3 }}
        [design.constraints]
        force_max = 15000.0
        [optimizer]
        max_steps = 2
        starts = 1
        """))
    out = tmp_path / "opt"
    rc, stdout, err = run_cli(["optimize", str(cfg), "--out", str(out), "--no-plot",
                               "--no-check", "--quiet", "--json"], capsys)
    assert rc == 0, err
    result = json.loads((out / "result.json").read_text())
    assert result["energy"] > 0 and math.isfinite(result["energy"])
    prov = result["provenance"]
    assert prov["versions"]["jax"] and prov["config"]["design"]["design"]["input"] == f"csv:{csv}"
    assert len(prov["config_digest"]) == 16


def test_optimize_refuses_a_bad_config_without_leaving_a_folder(tmp_path, capsys):
    cfg = tmp_path / "des.toml"
    cfg.write_text("[design]\nmodel = 'nope'\n")
    out = tmp_path / "opt"
    rc, stdout, err = run_cli(["optimize", str(cfg), "--out", str(out)], capsys)
    check_bad(rc, stdout, err)
    assert not out.exists()


# ---- row 2: a damaged store is refused, a finished one stays bit-identical ----------------
def _tree_bytes(path):
    out = {}
    for dirpath, _, files in os.walk(path):
        for f in files:
            p = os.path.join(dirpath, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, path)] = fh.read()
    return out


@pytest.fixture(scope="module")
def finished_store(tmp_path_factory):
    from jaxdamper.sweep.config import load_config
    from jaxdamper.sweep.pool import run_sweep

    d = tmp_path_factory.mktemp("store")
    cfg_path = sweep_toml(d, chunk=1, n=3)
    out = str(d / "done.zarr")
    assert run_sweep(load_config(cfg_path), out, progress=False, jobs=1)["complete"]
    return cfg_path, out


def _copy_store(finished_store, tmp_path):
    import shutil

    cfg, out = finished_store
    dst = str(tmp_path / "copy.zarr")
    shutil.copytree(out, dst)
    return cfg, dst


def test_row2_resume_of_a_finished_store_changes_no_byte(finished_store, tmp_path, capsys,
                                                         monkeypatch):
    import jaxdamper.sweep.chunk as chunk

    cfg, out = _copy_store(finished_store, tmp_path)
    before = _tree_bytes(out)
    monkeypatch.setattr(chunk, "run_chunk", lambda *a: pytest.fail("recomputed a chunk"))
    rc, stdout, err = run_cli(["sweep", cfg, "--out", out, "--resume", "--jobs", "1",
                               "--no-progress"], capsys)
    assert rc == 0, err
    assert "complete" in stdout
    assert _tree_bytes(out) == before


def test_row2_resume_with_chunks_deleted_is_refused_and_changes_nothing(finished_store,
                                                                        tmp_path, capsys):
    import shutil

    import xarray as xr

    cfg, out = _copy_store(finished_store, tmp_path)
    ref = xr.open_zarr(out).load()
    shutil.rmtree(os.path.join(out, "_chunks"))
    before = _tree_bytes(out)
    rc, stdout, err = run_cli(["sweep", cfg, "--out", out, "--resume", "--jobs", "1",
                               "--no-progress"], capsys)
    check_bad(rc, stdout, err, "damaged", "_chunks")
    assert _tree_bytes(out) == before
    after = xr.open_zarr(out).load()
    for var in ("energy", "force_max", "n_steps", "status"):
        np.testing.assert_array_equal(after[var].values, ref[var].values)
    assert ref["n_steps"].values.max() < 10**7  # never the uninitialised 4.6e18 of the issue


@pytest.mark.parametrize("damage,words", [
    ("status_chunk", ("chunk 1", "status")),
    ("order", ("order",)),
    ("format", ("format",)),
    ("root_energy", ("energy",)),
    ("not_a_store", ("not a jaxdamper sweep store",)),
])
def test_row2_every_damage_is_named(damage, words, finished_store, tmp_path, capsys):
    import shutil

    import zarr

    cfg, out = _copy_store(finished_store, tmp_path)
    if damage == "status_chunk":
        os.remove(os.path.join(out, "_chunks", "status", "c", "1"))
    elif damage == "order":
        g = zarr.open_group(out, mode="r+", use_consolidated=False)
        o = g["_chunks/order"][:]
        g["_chunks/order"][:] = o[::-1]
    elif damage == "format":
        g = zarr.open_group(out, mode="r+", use_consolidated=False)
        meta = dict(g.attrs["jaxdamper_sweep"])
        meta["format"] = 99
        g.attrs["jaxdamper_sweep"] = meta
    elif damage == "root_energy":
        shutil.rmtree(os.path.join(out, "energy"))
    elif damage == "not_a_store":
        shutil.rmtree(out)
        os.makedirs(os.path.join(out, "something"))
    before = _tree_bytes(out)
    rc, stdout, err = run_cli(["sweep", cfg, "--out", out, "--resume", "--no-progress"], capsys)
    check_bad(rc, stdout, err, *words)
    assert _tree_bytes(out) == before


def test_store_records_provenance(finished_store):
    import zarr

    from jaxdamper.sweep.config import load_config

    cfg, out = finished_store
    attrs = zarr.open_group(out, mode="r").attrs
    prov = attrs["provenance"]
    assert set(prov["versions"]) >= {"jaxdamper", "jax", "diffrax", "numpy"}
    assert prov["config"] == load_config(cfg).to_dict()
    assert attrs["jaxdamper_sweep"]["finalized"] is True


# ---- full disk while a sweep writes: exit 2 naming the path, the store resumes ------------
def test_full_disk_mid_sweep_exits_2_and_the_store_resumes(tmp_path, capsys, monkeypatch):
    import jaxdamper.sweep.storage as st
    from jaxdamper.sweep.config import load_config

    cfg = sweep_toml(tmp_path, chunk=1, n=3)
    out = str(tmp_path / "disk.zarr")
    real = st.write_chunk
    calls = []

    def full_after_one(path, config, index, values):
        calls.append(index)
        if len(calls) > 1:
            raise OSError(errno.ENOSPC, "No space left on device",
                          os.path.join(path, "_chunks", "energy", "c", str(index)))
        return real(path, config, index, values)

    monkeypatch.setattr(st, "write_chunk", full_after_one)
    rc, stdout, err = run_cli(["sweep", cfg, "--out", out, "--jobs", "1", "--no-progress"],
                              capsys)
    check_bad(rc, stdout, err, "No space left on device", "disk.zarr")
    st.verify_store(out, load_config(cfg))
    assert len(st.done_chunks(out)) == 1
    monkeypatch.setattr(st, "write_chunk", real)
    rc, stdout, err = run_cli(["sweep", cfg, "--out", out, "--resume", "--jobs", "1",
                               "--no-progress"], capsys)
    assert rc == 0, err
    assert "2 computed, 1 resumed" in stdout


# ---- row 4: outputs checked before any work; OSError -> exit 2, one line ------------------
def test_row4_simulate_outputs_refused_before_the_solve(tmp_path, read_only_dir, no_solve,
                                                        capsys):
    f = tmp_path / "file.txt"
    f.write_text("x")
    cases = [
        (["--out", os.path.join(read_only_dir, "r.csv")], ("--out", "cannot write")),
        (["--plot", os.path.join(read_only_dir, "r.png")], ("--plot", "cannot write")),
        (["--out", str(tmp_path / "d.csv")], ("directory",)),
        (["--out", str(f / "r.csv")], ("is a file",)),
    ]
    (tmp_path / "d.csv").mkdir()
    for argv, words in cases:
        rc, out, err = run_cli(["simulate", "--periods", "1", *argv], capsys)
        check_bad(rc, out, err, *words)
    assert sorted(os.listdir(tmp_path)) == ["d.csv", "file.txt"]


def test_row4_sweep_outputs_refused_before_any_chunk(tmp_path, read_only_dir, no_solve,
                                                     capsys):
    cfg = sweep_toml(tmp_path)
    f = tmp_path / "file.txt"
    f.write_text("x")
    cases = [
        (["--out", str(tmp_path / "o.zarr"), "--plot", str(f)], ("--plot", "not a folder")),
        (["--out", str(tmp_path / "o.zarr"), "--netcdf", os.path.join(read_only_dir, "x.nc")],
         ("--netcdf", "cannot write")),
        (["--out", os.path.join(read_only_dir, "o.zarr")], ("--out", "cannot write")),
        (["--out", str(f / "o.zarr")], ("is a file",)),
        (["--out", str(f)], ("already exists",)),
        (["--out", str(f), "--resume"], ("not a sweep store",)),
    ]
    for argv, words in cases:
        rc, out, err = run_cli(["sweep", cfg, *argv], capsys)
        check_bad(rc, out, err, *words)
    assert sorted(os.listdir(tmp_path)) == ["file.txt", "s.toml"]


def test_row4_config_and_params_that_are_directories(tmp_path, capsys):
    rc, out, err = run_cli(["groups", "--params", str(tmp_path)], capsys)
    check_bad(rc, out, err, "directory")
    rc, out, err = run_cli(["sweep", str(tmp_path), "--out", str(tmp_path / "o.zarr")], capsys)
    check_bad(rc, out, err, "directory")
    assert os.listdir(tmp_path) == []


def test_row4_other_plot_outputs(tmp_path, read_only_dir, capsys):
    rc, out, err = run_cli(["optimum-linear", "--plot", os.path.join(read_only_dir, "o.png")],
                           capsys)
    check_bad(rc, out, err, "--plot")
    (tmp_path / "d.png").mkdir()
    rc, out, err = run_cli(["sensitivity", "--plot", str(tmp_path / "d.png")], capsys)
    check_bad(rc, out, err, "--plot", "directory")
    f = tmp_path / "f"
    f.write_text("")
    rc, out, err = run_cli(["figures", "--out", str(f), "--only", "7"], capsys)
    check_bad(rc, out, err, "--out", "not a folder")


def test_row4_any_oserror_is_one_line_naming_the_path(monkeypatch, capsys):
    import jaxdamper.cli._groups as grp

    def full(_):
        raise OSError(errno.ENOSPC, "No space left on device", "/data/run/out.csv")

    monkeypatch.setattr(grp, "groups_dict", full)
    rc, out, err = run_cli(["groups"], capsys)
    check_bad(rc, out, err, "No space left on device", "/data/run/out.csv")


def test_unexpected_error_is_one_line_exit_1(monkeypatch, capsys):
    import jaxdamper.cli._groups as grp

    monkeypatch.setattr(grp, "groups_dict", lambda _: 1 / 0)
    monkeypatch.delenv("JAXDAMPER_DEBUG", raising=False)
    rc, out, err = run_cli(["groups"], capsys)
    assert rc == 1 and out == ""
    assert len(err.strip().splitlines()) == 1 and "ZeroDivisionError" in err


# ---- row 5: sizes have limits -------------------------------------------------------------
@pytest.fixture
def memory_4g(monkeypatch):
    monkeypatch.setenv("JAXDAMPER_MAX_MEMORY", "4G")


def test_row5_huge_grid_is_refused_with_the_memory_it_needs(tmp_path, memory_4g, capsys):
    p = tmp_path / "big.toml"
    p.write_text(textwrap.dedent("""\
        [grid]
        beta = { logspace = [1e-10, 1e-8, 31623] }
        d = { linspace = [4e-4, 6e-4, 31623] }
        """))
    rc, out, err = run_cli(["sweep", str(p), "--out", str(tmp_path / "o.zarr")], capsys)
    check_bad(rc, out, err, "1000014129 points", "GiB", "allowed is 4.0 GiB")
    p.write_text("[grid]\nbeta = { logspace = [1e-10, 1e-8, 1000000000] }\n")
    rc, out, err = run_cli(["sweep", str(p), "--out", str(tmp_path / "o.zarr")], capsys)
    check_bad(rc, out, err, "grid.beta", "GiB")
    assert sorted(os.listdir(tmp_path)) == ["big.toml"]


def test_row5_chunk_size_is_capped_at_the_points_and_checked(tmp_path, memory_4g, capsys):
    from jaxdamper.sweep.config import SweepConfig

    cfg = SweepConfig.from_dict(dict(chunk_size=10**9, grid=dict(
        beta={"logspace": [1e-10, 1e-8, 12]})))
    assert cfg.chunk_size == 12 and cfg.n_chunks == 1
    p = tmp_path / "mid.toml"
    p.write_text("[grid]\nbeta = { logspace = [1e-10, 1e-8, 2000] }\n"
                 "d = { linspace = [4e-4, 6e-4, 1000] }\n")
    rc, out, err = run_cli(["sweep", str(p), "--out", str(tmp_path / "o.zarr"),
                            "--chunk-size", "100000000"], capsys)
    check_bad(rc, out, err, "--chunk-size", "chunk_size=2000000", "GiB")


def test_row5_n_save_and_starts(tmp_path, memory_4g, no_solve, capsys):
    rc, out, err = run_cli(["simulate", "--n-save", "1000000000"], capsys)
    check_bad(rc, out, err, "--n-save 1000000000", "GiB")
    rc, out, err = run_cli(["optimize", "sweeps/design.toml", "--starts", "100000000",
                            "--out", str(tmp_path / "o")], capsys)
    check_bad(rc, out, err, "--starts", "GiB")
    assert os.listdir(tmp_path) == []


def test_row5_recording_too_large_for_memory(tmp_path, monkeypatch):
    from jaxdamper.inputs import read_csv

    csv = sine_csv(tmp_path / "in.csv")
    assert read_csv(csv).period == pytest.approx(2 * math.pi / OMEGA, rel=1e-12)
    monkeypatch.setenv("JAXDAMPER_MAX_MEMORY", "1K")
    with pytest.raises(ValueError, match=r"in\.csv.*allowed is 1\.0 KiB") as e:
        read_csv(csv)
    assert "\n" not in str(e.value)


# ---- row 6: physical ranges ---------------------------------------------------------------
@pytest.mark.parametrize("cmd", [["groups"], ["groups", "--json"],
                                 ["simulate", "--model", "algebraic", "--json"],
                                 ["simulate", "--json"]])
@pytest.mark.parametrize("setting,words", [
    ("d=1e-100", ("d=1e-100",)),
    ("d=1", ("d=1.0", "piston", "0.07136")),          # 71 mm piston of the reference set
    ("d_v=0.2", ("d_v=0.2", "piston")),
    ("d_b=0.5", ("d_b=0.5", "piston")),
    ("reb_d_v=0.1", ("reb_d_v", "piston")),
    ("eta=1e-300", ("eta=1e-300",)),
    ("beta=1e300", ("beta=1e+300",)),
])
def test_row6_nonsense_parameters_never_reach_a_solver(cmd, setting, words, no_solve, capsys):
    rc, out, err = run_cli([*cmd, "--set", setting], capsys)
    check_bad(rc, out, err, *words)


def test_piston_diameter_rule_against_the_formula():
    from jaxdamper.params import Params

    A = 4.0e-3
    piston = math.sqrt(4 * A / math.pi)  # 71.4 mm
    Params(A=A, d=0.99 * piston, d_b=1e-3)  # a wide orifice, but inside the piston: allowed
    with pytest.raises(ValueError, match="narrower than the piston"):
        Params(A=A, d=1.01 * piston)
    with pytest.raises(ValueError, match="narrower than the piston"):
        Params(A=A / 100, d_v=0.0136)  # the reference valve in a 7 mm piston


def test_row6_algebraic_json_is_never_half_printed(monkeypatch, capsys):
    from jaxdamper.cli._common import UsageError, print_json

    with pytest.raises(UsageError, match="force_max"):
        print_json(dict(model="algebraic", force_max=float("nan")))
    assert capsys.readouterr().out == ""


# ---- row 7: small CLI messages ------------------------------------------------------------
@pytest.mark.parametrize("content,words", [
    ("", ("in.csv", "empty")),
    ("t,y\n0,0\n0.1,1,7\n0.2,2\n0.3,3\n", ("in.csv", "line 3", "3 columns")),
    ("t,y\n0,0\n0.1,x\n0.2,2\n0.3,3\n", ("in.csv", "line 3", "numbers")),
    ("\n\n# only a comment\n", ("in.csv", "empty")),
    ("\xff\xfe\x00", ("in.csv",)),
])
def test_row7_bad_csv_is_one_line(content, words, tmp_path, no_solve, capsys):
    p = tmp_path / "in.csv"
    p.write_bytes(content.encode("latin-1"))
    rc, out, err = run_cli(["simulate", "--input", f"csv:{p}"], capsys)
    check_bad(rc, out, err, *words)


@pytest.mark.parametrize("argv,words", [
    (["--max-steps", "0"], ("--max-steps 0", "max_steps")),
    (["--max-steps=-5"], ("--max-steps -5", "max_steps")),
    (["--dimensionless", "--periods", "-1"], ("--periods", "periods")),
    (["--periods", "inf"], ("--periods",)),
])
def test_row7_simulate_messages_name_the_option(argv, words, no_solve, capsys):
    rc, out, err = run_cli(["simulate", *argv], capsys)
    check_bad(rc, out, err, *words)
    assert "t_end" not in err


def test_row7_sensitivity_max_steps(capsys):
    rc, out, err = run_cli(["sensitivity", "--max-steps", "0"], capsys)
    check_bad(rc, out, err, "max_steps")


# ---- row 9 ------------------------------------------------------------------------------
@pytest.mark.parametrize("only", ["", ",,", " , "])
def test_row9_figures_only_naming_nothing_is_refused(only, tmp_path, capsys):
    rc, out, err = run_cli(["figures", "--out", str(tmp_path / "f"), "--only", only], capsys)
    check_bad(rc, out, err, "--only", "names no figure")
    assert not (tmp_path / "f").exists()


def _reference_stroke(d1_low, d1_high, eps=1.0, omega=1.0):
    """The maximum of eq 44 by SciPy on a fine bracket, in a scaled stroke (independent of
    the package): W(Y) = 4Y²ω[d1π/4 − Δ(θ − sinθcosθ)/2], cosθ = (ε/(Y²ω) − d1⁽²⁾)/Δ."""
    from scipy.optimize import minimize_scalar

    r = d1_high / d1_low

    def w(u):  # scale-free: d1_low = eps = omega = 1, Y = u·sqrt(ε/(ω d1_low))
        c = (1.0 / u**2 - r) / (1.0 - r)
        th = math.acos(min(max(c, -1.0), 1.0))
        return 4 * u**2 * (math.pi / 4 - (1 - r) * (th - math.sin(th) * math.cos(th)) / 2)

    res = minimize_scalar(lambda u: -w(u), bounds=(1.0, 1.0 / math.sqrt(r)), method="bounded",
                          options=dict(xatol=1e-12))
    return res.x * math.sqrt(eps / (omega * d1_low)), -res.fun * eps


@pytest.mark.parametrize("d1_low,d1_high", [(1e-300, 1e-301), (2.0, 0.1), (1e200, 3e199)])
def test_row9_optimum_linear_ascent_agrees_at_any_scale(d1_low, d1_high, capsys):
    rc, out, err = run_cli(["optimum-linear", "--d1-low", repr(d1_low), "--d1-high",
                            repr(d1_high), "--json"], capsys)
    assert rc == 0, err
    obj = json.loads(out)
    stroke, energy = _reference_stroke(d1_low, d1_high)
    assert obj["stroke"] == pytest.approx(stroke, rel=1e-5)
    assert obj["energy_cycle"] == pytest.approx(energy, rel=1e-8)
    ga = obj["gradient_ascent"]
    assert ga["agrees"] is True
    assert ga["stroke"] == pytest.approx(obj["stroke"], rel=1e-8)


def test_row9_a_disagreeing_ascent_is_flagged(monkeypatch, capsys):
    import jaxdamper.cli._optimum_linear as ol

    real = ol.gradient_ascent

    def off(*a, **k):
        r = real(*a, **k)
        return dict(r, stroke=2 * r["stroke"])

    monkeypatch.setattr(ol, "gradient_ascent", off)
    rc, out, err = run_cli(["optimum-linear", "--json"], capsys)
    assert rc == 0
    assert json.loads(out)["gradient_ascent"]["agrees"] is False
    rc, out, err = run_cli(["optimum-linear"], capsys)
    assert "WARNING" in err and "does not confirm" in err


def test_a_killed_store_creation_leaves_nothing_behind(tmp_path):
    """A `.NAME.creating-PID` folder of a process that no longer exists (killed while creating
    the store) is removed by the next creation; the store then appears complete."""
    import subprocess
    import sys

    from jaxdamper.sweep.config import load_config
    from jaxdamper.sweep.storage import create_store, verify_store

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    stale = tmp_path / f".s.zarr.creating-{dead}"
    (stale / "_chunks").mkdir(parents=True)
    cfg = load_config(sweep_toml(tmp_path))
    create_store(str(tmp_path / "s.zarr"), cfg, resume=False)
    verify_store(str(tmp_path / "s.zarr"), cfg)
    assert sorted(os.listdir(tmp_path)) == ["s.toml", "s.zarr"]
