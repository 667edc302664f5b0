"""`jaxdamper vehicle` (docs/cli.md): JSON keys, CSV columns, provenance, bad input → exit 2."""

import json

import numpy as np
import pytest

from jaxdamper.cli import main

KEYS = ("rms_body_acc", "rms_body_acc_wk", "rms_tyre_load_ratio", "rms_travel", "max_travel",
        "damper_power", "tyre_lift_off")


def test_json_csv_and_plot(tmp_path, capsys):
    out, png = tmp_path / "run.csv", tmp_path / "run.png"
    rc = main(["vehicle", "--road", "iso8608:B:15:4", "--t-end", "3", "--t-start", "1",
               "--set", "d=1.2e-3", "--set", "m_s=4000", "--json", "--out", str(out),
               "--plot", str(png), "--n-save", "301"])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    for k in KEYS:
        assert k in d
    assert isinstance(d["tyre_lift_off"], bool)
    assert d["road_info"]["seed"] == 4 and d["road_info"]["road_class"] == "B"
    assert d["params"]["m_s"] == 4000.0 and d["params"]["d"] == 1.2e-3
    assert d["provenance"]["config"]["road"] == "iso8608:B:15:4"
    lines = out.read_text().splitlines()
    # provenance in the README's PATH.meta.json sidecar (issue 23), the CSV plain
    meta = json.loads((tmp_path / "run.csv.meta.json").read_text())
    assert meta["config"]["road"] == "iso8608:B:15:4" and "jax" in meta["versions"]
    assert lines[0].split(",")[:6] == ["t", "z_s", "z_u", "road", "travel", "damper_force"]
    data = np.genfromtxt(out, delimiter=",", names=True)
    assert data.shape == (301,) and data["t"][0] == 1.0 and data["t"][-1] == 3.0
    assert png.stat().st_size > 10_000


def test_config_file_and_algebraic_damper(tmp_path, capsys):
    cfg = tmp_path / "qc.toml"
    cfg.write_text('damper_model = "algebraic"\nroad = "bump:0.03:1.0:10"\nt_end = 1.0\n'
                   "[params]\nd = 1.7e-3\nk_s = 3.0e5\n")
    assert main(["vehicle", "--config", str(cfg), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["damper_model"] == "algebraic" and d["params"]["k_s"] == 3.0e5
    assert d["road_info"]["kind"] == "bump" and d["t_start"] == 0.0


@pytest.mark.parametrize("argv, fragment", [
    (["--road", "iso8608:Q:20"], "class 'Q'"),
    (["--road", "bump:0.05"], "bump:HEIGHT_M:LENGTH_M:SPEED_M_S"),
    (["--road", "sine:0.01:x"], "FREQ_HZ must be a number"),
    (["--road", "csv:/nope.csv"], "cannot read road CSV"),
    (["--road", "washboard"], "unknown road"),
    (["--set", "wheelbase=3"], "unknown parameter 'wheelbase'"),
    (["--set", "m_s=-5"], "m_s=-5.0 is invalid"),
    (["--set", "k_t=nan"], "finite"),
    (["--model", "hysteresis"], "invalid choice"),
    (["--t-end", "-1"], "t_end"),
    (["--t-start", "5", "--t-end", "3"], "t_start"),
    (["--out", "run.txt"], "must be a .csv path"),
    (["--plot", "/no/such/dir/p.png"], "does not exist"),
])
def test_bad_input_exits_2_with_one_line(argv, fragment, capsys):
    assert main(["vehicle"] + argv) == 2
    err = capsys.readouterr().err.strip()
    assert fragment in err and "\n" not in err and "Traceback" not in err


def test_unknown_config_key(tmp_path, capsys):
    cfg = tmp_path / "qc.toml"
    cfg.write_text('roads = "iso8608:C:20"\n')
    assert main(["vehicle", "--config", str(cfg)]) == 2
    assert "unknown key 'roads'" in capsys.readouterr().err


@pytest.mark.slow
def test_optimize_dispatches_quarter_car_designs(tmp_path, capsys):
    cfg = tmp_path / "qc_design.toml"
    cfg.write_text('[design]\nmodel = "quarter-car"\ninput = "iso8608:C:20:0"\nt_end = 1.5\n'
                   't_start = 0.5\n[design.variables]\nk = { low = 2e4, high = 1e6 }\n'
                   '[design.constraints]\nmax_travel = 0.02\n[optimizer]\nmax_steps = 3\n'
                   'starts = 1\n[params]\nd = 2e-3\n')
    out = tmp_path / "res"
    assert main(["optimize", str(cfg), "--out", str(out), "--json", "--no-check"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["model"] == "quarter-car" and "k" in d["params"] and d["n_traces"] == 1
    assert d["provenance"]["config"]["config"]["params"]["d"] == 2e-3
    assert (out / "result.json").exists() and (out / "history.csv").exists()
    # a bad design variable is refused before any work, one line
    cfg.write_text('[design]\nmodel = "quarter-car"\n[design.variables]\n'
                   'wheelbase = { low = 1, high = 2 }\n')
    assert main(["optimize", str(cfg), "--out", str(out)]) == 2
    assert "unknown design variable 'wheelbase'" in capsys.readouterr().err
