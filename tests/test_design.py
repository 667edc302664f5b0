"""The design optimizer: known answers (section 6 closed form; a damper optimum found by plain
root-finding on re-solves), one compilation for all steps, the CLI and its checks."""

import json
import math

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

from jaxdamper.cli import main
from jaxdamper.derivatives.sensitivity import batch_metrics
from jaxdamper.design import (
    DesignProblem,
    Optimizer,
    OptimizerSettings,
    load_config,
)
from jaxdamper.design import optimum_linear as ol


def _section6(x, data):
    """Maximise W_cycle(Y) (eq 44) subject to F_max = ε/Y (eq 43) <= limit; x = [ln Y]."""
    d1, d2, eps, om, limit = data
    y = jnp.exp(x[0])
    w = ol.work_per_cycle(y, d1, d2, eps, om)
    return w, jnp.stack([eps / y / limit - 1.0]), dict(energy=w)


def _section6_optimizer(d1=2.0, d2=0.1, steps=300):
    lo, hi = (float(v) for v in ol.valid_strokes(d1, d2))
    return Optimizer(_section6, [math.log(lo) + 1e-9], [math.log(hi) - 1e-9],
                     OptimizerSettings(max_steps=steps, learning_rate=0.05, inner_steps=10,
                                       tol=1e-7, xtol=1e-4))


def test_optimizer_reaches_the_section6_optimum_and_compiles_once():
    opt = _section6_optimizer()
    x0 = np.log([[0.8], [1.0], [2.0], [3.0]])
    data = tuple(jnp.asarray(v) for v in (2.0, 0.1, 1.0, 1.0, 10.0))  # limit inactive
    res = opt.run(x0, data)
    ref = ol.optimum(2.0, 0.1)
    y = np.exp(res["x"][:, 0])
    # every start converges to the closed-form optimum (eq 44/47, independent of the optimizer)
    np.testing.assert_allclose(y, ref["stroke"], rtol=1e-3)
    np.testing.assert_allclose(res["objective"], ref["energy_cycle"], rtol=1e-6)
    assert opt.n_traces == 1 and res["iterations"] > 50
    # other coefficients and an active constraint: the same compiled step (values are traced)
    data2 = tuple(jnp.asarray(v) for v in (2.0, 0.1, 1.0, 1.0, 0.7))
    res2 = opt.run(x0, data2)
    assert opt.n_traces == 1
    # active constraint: F_max = ε/Y = 0.7 → Y = 1/0.7, beyond the unconstrained optimum
    b = res2["best"]
    assert np.exp(res2["x"][b, 0]) == pytest.approx(1 / 0.7, rel=5e-4)  # constraint_tol 1e-3
    assert res2["feasible"][b]


def test_penalty_method_also_reaches_the_active_constraint():
    lo, hi = (float(v) for v in ol.valid_strokes(2.0, 0.1))
    opt = Optimizer(_section6, [math.log(lo)], [math.log(hi)],
                    OptimizerSettings(method="penalty", max_steps=300, learning_rate=0.05,
                                      inner_steps=10, mu=100.0, mu_max=1e6))
    res = opt.run(np.log([[1.0], [2.5]]), tuple(jnp.asarray(v) for v in (2, .1, 1, 1, .7)))
    # a quadratic penalty stops short of the boundary by O(1/μ)
    assert np.exp(res["x"][res["best"], 0]) == pytest.approx(1 / 0.7, rel=2e-3)


CONFIG = """
[design]
periods = {periods}
[design.variables]
x_pre = {{ low = 4.0e-4, high = 2.5e-3 }}
[design.constraints]
force_max = {limit}
[optimizer]
max_steps = {steps}
starts = 2
[check]
steps = [0.01, 0.03]
"""


@pytest.mark.slow
def test_cli_optimize_damper_known_answer(tmp_path, capsys):
    """One design variable (spring precompression): energy rises with x_pre, so the optimum
    is where force_max(x_pre) = limit. The reference is found by brentq on plain re-solves."""
    limit = 17000.0
    cfg = tmp_path / "d.toml"
    cfg.write_text(CONFIG.format(limit=limit, steps=150, periods=2))
    out = tmp_path / "out"
    assert main(["optimize", str(cfg), "--out", str(out), "--json", "--quiet"]) == 0
    res = json.loads(capsys.readouterr().out)
    # independent reference: the energy is increasing in x_pre over the bounds ...
    grid = np.geomspace(4e-4, 2.5e-3, 6)
    m = batch_metrics(["x_pre"], grid[:, None])
    assert np.all(np.diff(m["energy"]) > 0) and np.all(np.diff(m["force_max"]) > 0)
    # ... so the optimum is the root of force_max(x_pre) = limit
    fmax = lambda x: float(batch_metrics(["x_pre"], [[x]])["force_max"][0]) - limit
    x_ref = brentq(fmax, 4e-4, 2.5e-3, xtol=1e-9, rtol=1e-7)
    # force_max has elasticity ~0.33 in x_pre: constraint_tol 1e-3 is ~0.3 % in x_pre
    assert res["params"]["x_pre"] == pytest.approx(x_ref, rel=1e-2)
    assert 1 - 3e-3 <= res["force_max"] / limit <= 1 + 1e-3
    assert res["check"]["passed"] and res["check"]["constraint_holds"]
    assert res["check"]["sweep_better"] == 0 and res["n_traces"] == 1


def test_cli_optimize_writes_history_and_json(tmp_path, capsys):
    """The command's files and JSON. One period from rest (the measured period is the first):
    half the design kernel of two periods, whose compile is most of this test's CPU (the
    known-answer test above, `-m slow`, runs two)."""
    cfg = tmp_path / "d.toml"
    cfg.write_text(CONFIG.format(limit=17000.0, steps=6, periods=1))
    out = tmp_path / "out"
    assert main(["optimize", str(cfg), "--out", str(out), "--json", "--quiet", "--no-check",
                 "--starts", "2"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert set(res) >= {"params", "energy", "force_max"} and res["n_traces"] == 1
    assert len(res["starts"]) == 2 and res["iterations"] == 6
    hist = (out / "history.csv").read_text().splitlines()
    assert hist[0].startswith("iteration,start,energy,force_max")
    assert len(hist) == 1 + 2 * (6 + 1)  # header, (steps + final) × starts
    assert json.loads((out / "result.json").read_text())["params"] == res["params"]
    assert len(json.loads((out / "history.json").read_text())) == len(hist) - 1
    assert (out / "history.png").stat().st_size > 1000
    # the last history row of the best start is the reported design
    last = [r.split(",") for r in hist[1:] if r.split(",")[1] == str(res["best_start"])][-1]
    assert float(last[hist[0].split(",").index("x_pre")]) == pytest.approx(
        res["params"]["x_pre"], rel=1e-9)


@pytest.mark.parametrize("text,word", [
    ("[design]\n[design.variables]\nk = {low = 1e5, high = 2e5}\n", "no constraint"),
    ("[design]\n[design.constraints]\nforce_max = 1e4\n", "variables"),
    ("[design]\n[design.variables]\nk = {low = 2e5, high = 1e5}\n"
     "[design.constraints]\nforce_max = 1e4\n", "0 < low < high"),
    ("[design]\n[design.variables]\nkk = [1e5, 2e5]\n[design.constraints]\nforce_max = 1e4\n",
     "unknown parameter 'kk'"),
    ("[design]\n[design.variables]\nk = [1e5, 2e5]\n[design.constraints]\nforce = 1e4\n",
     "unknown constraint 'force'"),
    ("[design]\nmodell = 1\n", "unknown key 'modell'"),
    ("[design]\n[design.variables]\nk = [1e5, 2e5]\n[design.constraints]\nforce_max = 1e4\n"
     "[optimizer]\nmethod = 'newton'\n", "unknown method"),
    ("[design]\n[design.variables]\nk = [1e5, 2e5]\n[design.constraints]\nforce_max = -5\n",
     "force > 0"),
    ("[desig]\n", "unknown table"),
])
def test_bad_config(tmp_path, text, word, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    with pytest.raises(ValueError, match=word):
        load_config(str(cfg))
    assert main(["optimize", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and not (tmp_path / "o" / "result.json").exists()


def test_cli_optimize_missing_file(capsys):
    assert main(["optimize", "/nonexistent/design.toml"]) == 2
    assert "not found" in capsys.readouterr().err


def test_problem_and_settings_validation():
    with pytest.raises(ValueError, match="objective"):
        DesignProblem(("k",), (1e5,), (2e5,), force_max_limit=1e4, objective="valve_openings")
    with pytest.raises(ValueError, match="max_steps"):
        OptimizerSettings(max_steps=0)
    with pytest.raises(ValueError, match="lower"):
        Optimizer(_section6, [1.0], [0.0])
