"""Design to a target damper curve (jaxdamper.design.target, `optimize` with
`objective = "target_curve"`): the config's bad-input paths, the report's formulas, and the
known answers — a target made by the model at hidden parameters is recovered, an unreachable
target gives the best compromise (checked against plain re-solves) and names the binding bound.
The known answers compile a forward-mode Jacobian of the dyno batch (~1 min of CPU): `-m slow`."""

import json
import textwrap

import numpy as np
import pytest

import jaxdamper as jd
from jaxdamper.cli import main
from jaxdamper.design.target import (
    CurveProblem,
    TargetCurve,
    Variable,
    binding_bounds,
    curve_report,
    fit_curve,
)
from jaxdamper.dyno import dyno

SPEEDS = (0.05, 0.13, 0.26, 0.52, 1.05)
STROKE, CYCLES = 0.02, 2
HIDDEN = dict(d=3.0e-3, k=1.5e5, x_pre=1.2e-3)

GOOD = """
[design]
objective = "target_curve"
[design.target]
stroke = 0.02
cycles = 2
speeds = [0.05, 0.26, 1.05]
force_compression = [800.0, 10000.0, 20000.0]
force_rebound = [-800.0, -10000.0, -20000.0]
[design.variables]
d = { low = 1e-3, high = 5e-3 }
[optimizer]
starts = 2
max_steps = 4
"""


def _write(tmp_path, text):
    path = tmp_path / "t.toml"
    path.write_text(textwrap.dedent(text))
    return str(path)


@pytest.mark.parametrize("edit, msg", [
    (("speeds = [0.05, 0.26, 1.05]", "speeds = [0.05, 0.26]"), "one per speed"),
    (("force_rebound = [-800.0", "force_rebound = [800.0"), "must be < 0"),
    (("force_compression = [800.0", "force_compression = [-800.0"), "must be > 0"),
    (("stroke = 0.02", "stroke = -0.02"), "stroke"),
    (("cycles = 2", "cycles = 0"), "cycles"),
    (("stroke = 0.02", "stroke = 0.02\nspeed = 3"), "'speed'"),
    (("d = { low = 1e-3, high = 5e-3 }", "dd = { low = 1e-3, high = 5e-3 }"), "'dd'"),
    (("d = { low = 1e-3, high = 5e-3 }", "d = { low = 5e-3, high = 1e-3 }"), "low < high"),
    (("d = { low = 1e-3, high = 5e-3 }", "d = { low = 1e-3, high = 5e-3, integer = true }"),
     "integer"),
    (("[optimizer]", "[design.constraints]\nchatter = 3\n[optimizer]"), "'chatter'"),
    (("max_steps = 4", "max_steps = 0"), "max_steps"),
    (("[design.target]", "[design.targets]"), "target"),
])
def test_bad_target_configs_exit_2_before_work(tmp_path, capsys, edit, msg):
    path = _write(tmp_path, GOOD.replace(*edit))
    assert main(["optimize", path, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert msg in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_report_formulas_and_binding_bounds():
    t = TargetCurve((0.1, 0.2), (100.0, 200.0), (-100.0, -200.0))
    pb = CurveProblem(t, (Variable("d", 1e-3, 2e-3), Variable("k", 1e5, 2e5),
                          Variable("x_pre", 1e-4, 1e-3)), force_max_limit=210.0)
    aux = dict(force_compression=np.array([110.0, 200.0]),
               force_rebound=np.array([-100.0, -180.0]), energy=np.array([1.0, 2.0]),
               valve_openings=np.array([2.0, 2.0]))
    rep = curve_report(pb, np.array([1e-3, 1.5e5, 1e-3]), aux, u=np.array([0.0, 0.5, 1.0]),
                       grad=np.array([0.3, -0.2, -0.1]))
    assert rep["curve_rms_relative"] == pytest.approx(np.sqrt((0.1**2 + 0.1**2) / 4))
    assert rep["max_relative_error"] == pytest.approx(0.1)
    assert rep["constraints"]["force_max"] == dict(limit=210.0, value=200.0, active=False)
    # d on its low bound with the gradient pushing down: binds; k interior; x_pre on its
    # high bound, pushed up: binds
    assert [(b["name"], b["bound"]) for b in rep["binding_bounds"]] == [("d", "low"),
                                                                        ("x_pre", "high")]
    assert binding_bounds(pb, np.array([0.0, 0.5, 1.0]), np.array([-0.3, 0.0, 0.1])) == []


@pytest.fixture(scope="module")
def hidden_target():
    c = dyno(jd.Params().replace(**HIDDEN), stroke=STROKE, speeds=SPEEDS, cycles=CYCLES,
             rtol=1e-9, atol=1e-11)
    return TargetCurve(SPEEDS, tuple(c.force_compression), tuple(c.force_rebound),
                       stroke=STROKE, cycles=CYCLES)


@pytest.mark.slow
def test_hidden_parameters_are_recovered(hidden_target):
    """Issue target: ≤ 1 % RMS of the curve, ≤ 3 % in each parameter, from several starts."""
    pb = CurveProblem(hidden_target, (Variable("d", 1e-3, 5e-3), Variable("k", 5e4, 8e5),
                                      Variable("x_pre", 2e-4, 3e-3)))
    res = fit_curve(pb, starts=4, seed=1, max_iter=25)
    b = res["best"]
    rep = curve_report(pb, res["x"][b], {k: v[b] for k, v in res["evaluation"]["aux"].items()})
    assert rep["curve_rms_relative"] <= 1e-2
    for j, n in enumerate(pb.names):
        assert res["x"][b, j] == pytest.approx(HIDDEN[n], rel=3e-2), n
    assert res["evaluator"].n_traces == 1  # one Jacobian kernel for every iteration


@pytest.mark.slow
def test_unreachable_target_gives_the_best_compromise_and_names_the_bound(hidden_target):
    """d is held to [3.6, 5] mm while the target was made at 3 mm: d binds at its low bound,
    x_pre compensates, and no plain re-solve along x_pre at that d does better."""
    pb = CurveProblem(hidden_target, (Variable("d", 3.6e-3, 5e-3),
                                      Variable("x_pre", 2e-4, 3e-3)),)
    base = jd.Params().replace(k=HIDDEN["k"])
    res = fit_curve(pb, base, starts=2, seed=3, max_iter=20)
    b = res["best"]
    rep = curve_report(pb, res["x"][b], {k: v[b] for k, v in res["evaluation"]["aux"].items()},
                       u=res["u"][b], grad=res["grad"][b])
    assert [(x["name"], x["bound"]) for x in rep["binding_bounds"]] == [("d", "low")]
    assert res["x"][b, 0] == pytest.approx(3.6e-3, rel=1e-9)
    assert rep["curve_rms_relative"] > 1e-2  # unreachable, and said so
    j_best = float(res["cost"][b])
    t = hidden_target
    for f in (0.97, 0.99, 1.01, 1.03):  # neighbours along the free direction
        c = dyno(base.replace(d=3.6e-3, x_pre=float(res["x"][b, 1]) * f), stroke=STROKE,
                 speeds=SPEEDS, cycles=CYCLES)
        e = np.concatenate([c.force_compression / np.array(t.force_compression) - 1,
                            c.force_rebound / np.array(t.force_rebound) - 1])
        assert float(np.mean(e**2)) >= j_best * (1 - 1e-3)


@pytest.mark.slow
def test_cli_target_curve_result_json(tmp_path, capsys):
    path = _write(tmp_path, GOOD)
    assert main(["optimize", path, "--out", str(tmp_path / "o"), "--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    for k in ("params", "curve", "curve_rms_relative", "binding_bounds", "relative_errors",
              "constraints", "target", "starts", "reachable"):
        assert k in out
    assert set(out["curve"]) >= {"stroke", "speeds", "frequency", "force_compression",
                                 "force_rebound", "energy"}
    on_disk = json.loads((tmp_path / "o" / "result.json").read_text())
    assert on_disk["curve_rms_relative"] == out["curve_rms_relative"]
    assert (tmp_path / "o" / "curve.png").exists() and (tmp_path / "o" / "history.csv").exists()
