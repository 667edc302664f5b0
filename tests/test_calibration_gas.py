"""The reservoir's gas volume as a fitted parameter of a test log (issue 18, round 6,
docs/calibration.md §17): a joint fit over two gas pressures with V_gas in `free` recovers the
V_gas a synthetic damper was made with (its spring n·A_rod²·p_abs/V_gas is the slope every F–x
loop shares); the default free set leaves V_gas to the config."""

import json
import os

import pytest

from jaxdamper.calibration.config import FitConfig, start_params
from jaxdamper.calibration.fit import DEFAULT_FREE, model_by_name
from jaxdamper.calibration.synthetic import synthetic_samples, write_rig_csv
from jaxdamper.cli import main
from jaxdamper.cli._fit import default_free

PSI = 6894.757293168


def test_the_default_free_set_frees_the_gas_volume_for_a_log_only():
    # one recording has one gas pressure: V_gas stays at its start; a test log's three fix the
    # gas spring's slope, and since round 7 (a correct Jacobian, two stages, the rod held, §18)
    # the log default frees it, and the rebound orifice's laminar length l_reb (§18)
    qs = DEFAULT_FREE["quasi-static-valve"]
    assert default_free("quasi-static-valve", "dahl_p") == qs + ("k_f", "mu_p", "f_c_reb")
    assert default_free("quasi-static-valve", "tanh") == qs
    assert default_free("quasi-static-valve", "dahl") == qs + ("k_f",)
    assert default_free("quasi-static-valve", "dahl", log=True) == qs + ("k_f", "V_gas", "l_reb")
    assert "V_gas" not in default_free("full", "tanh")


@pytest.mark.slow  # one joint fit of two synthetic runs (~1-3 min on the shared 2 cores)
def test_joint_fit_recovers_the_gas_volume(tmp_path, capsys):
    truth = start_params(FitConfig()).replace(V_gas=4e-6)  # the dyno's ~4 cm³ (§17)
    qs = model_by_name("quasi-static-valve")
    lines = []
    for psi in (50, 150):
        p = truth.replace(p_gas=psi * PSI)
        t, y, F, Fm, ym, T = synthetic_samples(qs, p, cycles=1.5, rate=150.0, freq=0.5,
                                               temperature_c=26.0)
        name = f"t1_1_1_18_18_s1_n2_{psi}psi.csv"
        write_rig_csv(os.path.join(tmp_path, name), t, y, Fm, T)
        lines += ["[[recording]]", f'file = "{name}"', "hsc = 1", "hsr = 1", "lsc = 18",
                  "lsr = 18", f"p_gas = {psi * PSI}", ""]
    (tmp_path / "log.toml").write_text("\n".join(lines))
    # the truth's friction and compressibility laws; V_gas starts at the 20 cm³ of DYNO_START
    (tmp_path / "fit.toml").write_text('starts = 1\nrefine = 1\nrtol = 1e-9\natol = 1e-11\n'
                                       'friction = "tanh"\ncompliance = "constant"\n'
                                       '[recording]\nsmoothing = "none"\n'
                                       f'[params]\nd = {truth.d * 1.1}\nV_gas = 2e-5\n')
    out = tmp_path / "fit"
    rc = main(["fit", "--recordings", str(tmp_path / "log.toml"), "--config",
               str(tmp_path / "fit.toml"), "--free", "d,V_gas", "--out", str(out), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0 and {"d", "V_gas"} <= set(doc["free"])
    assert doc["params"]["V_gas"] == pytest.approx(4e-6, rel=1e-3)
    assert doc["params"]["d"] == pytest.approx(truth.d, rel=1e-4)
    # the slope is what tells: with V_gas held at the start the same fit is far worse
    rc = main(["fit", "--recordings", str(tmp_path / "log.toml"), "--config",
               str(tmp_path / "fit.toml"), "--free", "d", "--out", str(tmp_path / "fix"),
               "--json"])
    fixed = json.loads(capsys.readouterr().out)
    assert rc == 0 and fixed["rms"] > 20 * doc["rms"]
