"""`jaxdamper simulate` and `jaxdamper groups` against the contract of docs/cli.md.

Bad input: exit status 2, exactly one line on stderr naming the item, no traceback, nothing on
stdout, no output file. Happy paths: the CSV header of the contract, one JSON object, a PNG,
the dimensionless columns, CSV input.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from jaxdamper.cli import main

N_SAVE = "201"  # one save-grid size for every happy path: one compilation per model


def run_cli(argv, capsys):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


# (argv after the subcommand, a word the one-line message must contain)
BAD_SIMULATE = [
    (["--set", "foo=1"], "foo"),
    (["--set", "beta=0"], "beta"),
    (["--set", "beta=-1e-9"], "beta"),
    (["--set", "d=0"], "d=0"),
    (["--set", "V=-1"], "V="),
    (["--set", "A=0"], "A="),
    (["--set", "m_v=0"], "m_v"),
    (["--set", "k=-5"], "k="),
    (["--set", "l=0"], "l="),
    (["--set", "beta=nan"], "beta"),
    (["--set", "d=inf"], "d="),
    (["--set", "x_pre=-1e-3"], "x_pre"),
    (["--set", "alpha=2"], "alpha"),
    (["--set", "beta"], "beta"),
    (["--set", "beta=abc"], "beta"),
    (["--set", "reb_k=0"], "k"),
    (["--model", "nope"], "--model"),
    (["--input", "sine:0.01"], "sine:0.01"),
    (["--input", "sine:a:30"], "sine:a:30"),
    (["--input", "sine:-0.01:30"], "amplitude"),
    (["--input", "sine:0.01:0"], "omega"),
    (["--input", "wave"], "wave"),
    (["--input", "csv:/nonexistent/in.csv"], "in.csv"),
    (["--n-save", "1"], "n_save"),
    (["--n-save", "many"], "--n-save"),
    (["--t-end", "-1"], "t_end"),
    (["--t-end", "nan"], "t_end"),
    (["--periods", "0"], "periods"),
    (["--t-end", "1", "--periods", "2"], "--periods"),
    (["--rtol", "0"], "rtol"),
    (["--atol", "2"], "atol"),
    (["--solver", "euler"], "--solver"),
    (["--dimensionless", "--set", "c9=1"], "c9"),
    (["--dimensionless", "--set", "c2=-1"], "c2"),
    (["--dimensionless", "--set", "beta=1e-9"], "beta"),
    (["--dimensionless", "--model", "compressible"], "dimensionless"),
    (["--max-steps", "3"], "solver"),
]


def check_bad(rc, out, err, word):
    assert rc == 2
    assert out == ""
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1 and lines[0].startswith("jaxdamper: error:"), err
    assert word in lines[0], (word, lines[0])
    assert "Traceback" not in err


@pytest.mark.parametrize("argv,word", BAD_SIMULATE, ids=[" ".join(a) for a, _ in BAD_SIMULATE])
def test_simulate_bad_input(argv, word, tmp_path, capsys):
    out_csv, plot = tmp_path / "run.csv", tmp_path / "run.png"
    rc, out, err = run_cli(["simulate", *argv, "--out", str(out_csv), "--plot", str(plot)],
                           capsys)
    check_bad(rc, out, err, word)
    assert os.listdir(tmp_path) == []  # no output file, complete or partial


@pytest.mark.parametrize("content,word", [
    ("beta = \n", "bad.toml"),                    # not TOML
    ("beta = 'x'\n", "beta"),                     # not a number
    ("beta = true\n", "beta"),
    ("beta = nan\n", "beta"),                     # TOML allows nan; the parameter does not
    ("beta = 0.0\n", "beta"),
    ("bogus = 1.0\n", "bogus"),                   # unknown name
    ("[valve]\nk = 1.0\n", "valve"),              # not flat
])
@pytest.mark.parametrize("command", ["simulate", "groups"])
def test_bad_params_file(content, word, command, tmp_path, capsys):
    path = write(tmp_path, "bad.toml", content)
    extra = ["--out", str(tmp_path / "o.csv")] if command == "simulate" else []
    rc, out, err = run_cli([command, "--params", path, *extra], capsys)
    check_bad(rc, out, err, word)
    assert sorted(os.listdir(tmp_path)) == ["bad.toml"]


def test_missing_params_file(tmp_path, capsys):
    rc, out, err = run_cli(["groups", "--params", str(tmp_path / "none.toml")], capsys)
    check_bad(rc, out, err, "none.toml")


@pytest.mark.parametrize("content,word", [
    ("t,y\n0,0\n0.1,1\n0.1,2\n0.3,3\n0.4,1\n", "t[2]"),      # repeated time
    ("t,y\n0,0\n0.2,1\n0.1,2\n0.3,3\n0.4,1\n", "t[2]"),      # decreasing time
    ("a,b\n0,0\n0.1,1\n0.2,2\n0.3,3\n", "t,y"),              # wrong header
    ("t,y\n0,0\n0.1,1\n", "samples"),                         # too short for a spline
    ("t,y\n0,0\n0.1,nan\n0.2,2\n0.3,3\n", "finite"),
])
def test_bad_input_csv(content, word, tmp_path, capsys):
    path = write(tmp_path, "in.csv", content)
    rc, out, err = run_cli(["simulate", "--input", f"csv:{path}", "--out",
                            str(tmp_path / "o.csv")], capsys)
    check_bad(rc, out, err, word)
    assert "in.csv" in err
    assert sorted(os.listdir(tmp_path)) == ["in.csv"]


@pytest.mark.parametrize("argv,word", [
    (["--set", "beta=0"], "beta"), (["--set", "foo=2"], "foo"), (["--set", "d"], "d"),
    (["--set", "m_v=nan"], "m_v"), (["--set", "k=0"], "k="), (["--set", "V=0"], "V="),
    (["--set", "A=-1"], "A="), (["--bogus"], "--bogus"),
])
def test_groups_bad_input(argv, word, capsys):
    rc, out, err = run_cli(["groups", *argv], capsys)
    check_bad(rc, out, err, word)


def test_bad_output_paths(tmp_path, capsys):
    rc, out, err = run_cli(["simulate", "--out", str(tmp_path / "x.txt")], capsys)
    check_bad(rc, out, err, "--out")
    rc, out, err = run_cli(["simulate", "--plot", str(tmp_path / "no" / "x.png")], capsys)
    check_bad(rc, out, err, "no")
    assert os.listdir(tmp_path) == []


# ---- happy paths --------------------------------------------------------------------------
def test_groups_json_is_one_object_with_the_contract_keys(capsys):
    rc, out, err = run_cli(["groups", "--json", "--set", "beta=3.8e-9"], capsys)
    assert rc == 0 and err == ""
    obj = json.loads(out)
    assert list(obj) == ["D1", "D2", "xi", "f", "T", "nu", "h", "c1", "c2", "c3", "c4", "c5"]
    # T and nu are proportional to beta (docs/models.md §3): doubled from the reference set's
    assert obj["T"] == pytest.approx(2 * 0.03285, rel=1e-3)
    assert obj["nu"] == pytest.approx(2 * 1.291e-4, rel=1e-3)


def test_simulate_csv_json_and_plot(tmp_path, capsys):
    csv, png = tmp_path / "run.csv", tmp_path / "run.png"
    rc, out, err = run_cli(["simulate", "--n-save", N_SAVE, "--out", str(csv), "--plot",
                            str(png), "--json"], capsys)
    assert rc == 0, err
    summary = json.loads(out)  # exactly one object on stdout
    assert out.count("\n") == 1 and summary["status"] == 0
    header = csv.read_text().splitlines()[0]
    assert header == "t,y,ydot,force,z,x,xdot,q_orifice,q_valve"
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert data.shape == (int(N_SAVE), 9)
    assert data[0, 0] == 0.0 and data[-1, 0] == pytest.approx(2 * 2 * math.pi / 30, rel=1e-9)
    np.testing.assert_allclose(data[:, 3], 4.0e-3 * data[:, 4], rtol=1e-8)  # F = A·z (m = 0)
    assert summary["force_max"] == pytest.approx(data[:, 3].max(), rel=1e-8)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("model,cols", [
    ("compressible", "t,y,ydot,force,z,q_orifice"),
    ("valve-flow", "t,y,ydot,force,z,x,xdot,q_orifice,q_valve"),
    ("algebraic", "t,y,ydot,force"),
    ("backlash", "t,y,ydot,force,x,xdot"),
])
def test_simulate_other_models_columns(model, cols, tmp_path, capsys):
    csv = tmp_path / "m.csv"
    rc, _, err = run_cli(["simulate", "--model", model, "--n-save", N_SAVE, "--out", str(csv),
                          "--set", "backlash=1e-4"], capsys)
    assert rc == 0, err
    assert csv.read_text().splitlines()[0] == cols


def test_simulate_dimensionless_columns(tmp_path, capsys):
    csv = tmp_path / "d.csv"
    rc, _, err = run_cli(["simulate", "--dimensionless", "--set", "c1=66", "--n-save", N_SAVE,
                          "--out", str(csv)], capsys)
    assert rc == 0, err
    lines = csv.read_text().splitlines()
    assert lines[0] == "tau,Y,dY,G,Z,H,dH"
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    # two periods of eq 41 at the reference T = 0.03285 s: about 12.8 τ
    assert data[-1, 0] == pytest.approx(2 * (2 * math.pi / 30) / 0.03285, rel=1e-3)
    np.testing.assert_array_equal(data[:, 3], data[:, 4])  # G = Z


def test_simulate_csv_input_matches_the_input_it_samples(tmp_path, capsys):
    """A CSV of eq 41 (2001 samples of two periods, from its coefficients here) against the
    command's default input, eq 41 itself: the kernel test_simulate_csv_json_and_plot
    compiled (before: a sine input of its own, one more compile)."""
    from jaxdamper.inputs import EQ41_COS_MM, EQ41_OMEGA, EQ41_SIN_MM

    t = np.linspace(0.0, 2 * 2 * math.pi / EQ41_OMEGA, 2001)
    n = np.arange(1, len(EQ41_COS_MM) + 1)[:, None]
    y = 1e-3 * (np.asarray(EQ41_COS_MM)[:, None] * np.cos(n * EQ41_OMEGA * t)
                + np.asarray(EQ41_SIN_MM)[:, None] * np.sin(n * EQ41_OMEGA * t)).sum(axis=0)
    path = write(tmp_path, "in.csv", "t,y\n" + "\n".join(
        f"{a:.17g},{b:.17g}" for a, b in zip(t, y)) + "\n")
    rc, out_csv, err = run_cli(["simulate", "--input", f"csv:{path}", "--n-save", N_SAVE,
                                "--json"], capsys)
    assert rc == 0, err
    rc2, out_eq41, _ = run_cli(["simulate", "--n-save", N_SAVE, "--json"], capsys)
    assert rc2 == 0
    a, b = json.loads(out_csv), json.loads(out_eq41)
    assert a["force_max"] == pytest.approx(b["force_max"], rel=1e-4)
    assert a["force_min"] == pytest.approx(b["force_min"], rel=1e-4)


def test_subprocess_bad_input_has_no_traceback(tmp_path):
    out_csv = tmp_path / "o.csv"
    proc = subprocess.run([sys.executable, "-m", "jaxdamper", "simulate", "--set", "beta=0",
                           "--out", str(out_csv)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "beta" in lines[0] and "Traceback" not in proc.stderr
    assert not out_csv.exists()
