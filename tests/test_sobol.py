"""Sobol indices: the estimator against the Ishigami function's analytic indices, and the damper
runs against facts that need no estimator (a parameter the model does not use has no effect)."""

import json

import numpy as np
import pytest

from jaxdamper.batch import SolveOptions
from jaxdamper.cli import main
from jaxdamper.derivatives.sobol import (
    damper_sobol,
    ishigami,
    ishigami_indices,
    parse_ranges,
    sobol_from_config,
    sobol_indices,
)


def test_ishigami_analytic_indices_are_right():
    # Independent check of the closed form by brute-force conditional variances on a grid.
    g = np.linspace(-np.pi, np.pi, 121)[:-1] + np.pi / 120
    x1, x2, x3 = np.meshgrid(g, g, g, indexing="ij")
    f = ishigami(np.stack([x1.ravel(), x2.ravel(), x3.ravel()], 1)).reshape(x1.shape)
    v = f.var()
    s1 = [f.mean(axis=(1, 2)).var() / v, f.mean(axis=(0, 2)).var() / v,
          f.mean(axis=(0, 1)).var() / v]
    st = [f.var(axis=0).mean() / v, f.var(axis=1).mean() / v, f.var(axis=2).mean() / v]
    ref = ishigami_indices()
    np.testing.assert_allclose(s1, ref["S1"], atol=2e-3)
    np.testing.assert_allclose(st, ref["ST"], atol=2e-3)


def test_estimator_on_ishigami():
    ref = ishigami_indices()
    res = sobol_indices(lambda x: {"f": ishigami(x)}, ["x1", "x2", "x3"], [-np.pi] * 3,
                        [np.pi] * 3, n_base=4096, seed=1)
    ind = res["indices"]["f"]
    assert res["n_evaluations"] == 4096 * 5
    np.testing.assert_allclose(ind["S1"], ref["S1"], atol=0.02)
    np.testing.assert_allclose(ind["ST"], ref["ST"], atol=0.02)
    # the bootstrap intervals cover the truth (loosely: 2 half-widths)
    for k in ("S1", "ST"):
        assert np.all(np.abs(np.array(ind[k]) - ref[k]) <= 2 * np.array(ind[k + "_conf"]))


def test_estimator_log_ranges():
    # f = ln x1 with x1 log-uniform is uniform in u = ln x1: all variance is x1's.
    res = sobol_indices(lambda x: {"f": np.log(x[:, 0]) + 0 * x[:, 1]}, ["a", "b"], [1e-3, 1.0],
                        [1e3, 2.0], log=[True, False], n_base=256)
    ind = res["indices"]["f"]
    assert ind["ST"][1] == 0.0 and ind["ST"][0] == pytest.approx(1.0, abs=0.05)


def test_damper_sobol_unused_parameter_has_zero_index():
    # l_b (bypass length of the section 3 models) is not in M7: its total index is exactly 0,
    # and all the variance is k's.
    # one period from rest (a batch kernel of one solve, half the compile of two); the CLI test
    # below runs the same kernel (periods = 1, chunk 16)
    res = damper_sobol({"k": {"low": 1e5, "high": 4e5, "log": True}, "l_b": [0.01, 0.03]},
                       metrics=("energy", "force_max"), n_base=8, chunk=16,
                       options=SolveOptions(periods=1.0))
    assert res["n_evaluations"] == 8 * 4
    for m in ("energy", "force_max"):
        ind = res["indices"][m]
        assert ind["ST"][1] == 0.0 and ind["S1"][1] == 0.0
        assert ind["ST"][0] == pytest.approx(1.0, abs=0.35)


@pytest.mark.parametrize("ranges,word", [({}, "no ranges"), ({"k": [2.0, 1.0]}, "smaller"),
                                         ({"k": {"low": -1, "high": 1, "log": True}}, "low > 0"),
                                         ({"k": [1, 2, 3]}, "malformed"),
                                         ({"k": {"low": 1, "high": 2, "lg": 1}}, "unknown key")])
def test_bad_ranges(ranges, word):
    with pytest.raises(ValueError, match=word):
        parse_ranges(ranges)


def test_bad_names_and_sizes():
    with pytest.raises(ValueError, match="unknown parameter 'kk'"):
        damper_sobol({"kk": [1.0, 2.0]})
    with pytest.raises(ValueError, match="power of 2"):
        sobol_indices(lambda x: {"f": x[:, 0]}, ["a"], [0.0], [1.0], n_base=100)
    with pytest.raises(ValueError, match="unknown metric"):
        damper_sobol({"k": [1e5, 2e5]}, metrics=("energyy",))


def test_cli_sobol(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    # chunk 16: the compiled batch of test_damper_sobol_unused_parameter_has_zero_index
    cfg.write_text('[sobol]\nn_base = 4\nmetrics = ["energy"]\nchunk = 16\nperiods = 1\n'
                   '[sobol.ranges]\nk = {low = 1.5e5, high = 2.5e5, log = true}\n'
                   'l_b = [0.01, 0.02]\n[params]\ndelta = 40.0\n')
    png = tmp_path / "s.png"
    assert main(["sensitivity", "--sobol", str(cfg), "--json", "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["names"] == ["k", "l_b"] and out["indices"]["energy"]["ST"][1] == 0.0
    assert png.stat().st_size > 1000
    bad = tmp_path / "b.toml"
    bad.write_text("[sobol]\nn_bse = 4\n")
    assert main(["sensitivity", "--sobol", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "n_bse" in err and "\n" not in err
    with pytest.raises(ValueError, match="missing"):
        (tmp_path / "e.toml").write_text("[params]\n")
        sobol_from_config(str(tmp_path / "e.toml"))
