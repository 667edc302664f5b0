"""The virtual dyno (jaxdamper.dyno, `jaxdamper dyno`): the damper curve of the paper's full
model against an event-located SciPy reference, the curve of a recording against closed forms,
the continuous profile against the steady orifice law, one compile for every speed list, and
the command line's contract and bad-input paths."""

import json
import math
import os

import numpy as np
import pytest

import jaxdamper as jd
from jaxdamper.cli import main
from jaxdamper.dyno import (
    check_test,
    continuous_profile,
    dyno,
    dyno_batch,
    recording_curve,
)
from tests.scipy_reference import REF, m7_reference, sample_segments

STROKE = 0.02
SPEEDS = (0.05, 0.26, 1.05)


def _reference_curve(p, stroke, speed, cycles=2, n=100_001):
    """Event-located M7 (tests/scipy_reference.py) under y = −(S/2)cos ωt: extremes of A·z over
    the last cycle (dense samples, refined by a bounded minimisation), work over it."""
    from scipy.optimize import minimize_scalar

    om = 2.0 * speed / stroke
    T = 2 * math.pi / om
    drive = lambda t: (-0.5 * stroke * math.cos(om * t), 0.5 * stroke * om * math.sin(om * t))
    stats = {}
    m7_reference(p, drive, cycles * T, np.array([cycles * T]), rtol=1e-10, stats=stats)
    ts = np.linspace((cycles - 1) * T, cycles * T, n)
    s = sample_segments(stats["segments"], ts, 4)
    f = p["A"] * s[:, 0]
    out = {}
    for name, sign in (("force_compression", 1.0), ("force_rebound", -1.0)):
        i = int(np.argmax(sign * f))
        lo, hi = ts[max(i - 1, 0)], ts[min(i + 1, n - 1)]
        g = lambda t: -sign * p["A"] * sample_segments(stats["segments"], np.array([t]), 4)[0, 0]
        r = minimize_scalar(g, bounds=(lo, hi), method="bounded", options=dict(xatol=1e-13))
        out[name] = sign * max(sign * f[i], -r.fun)
    w = sample_segments(stats["segments"], np.array([ts[0], ts[-1]]), 4)[:, 3]
    out["energy"] = float(w[1] - w[0])
    return out


@pytest.fixture(scope="module")
def curve():
    return dyno(jd.Params(), stroke=STROKE, speeds=SPEEDS, cycles=2)


def test_full_model_curve_matches_the_event_located_reference(curve):
    """Issue target: within 0.5 % of the reference at every speed (peak forces and energy)."""
    for i, v in enumerate(SPEEDS):
        ref = _reference_curve(REF, STROKE, v)
        for k in ("force_compression", "force_rebound", "energy"):
            got = float(getattr(curve, k)[i])
            assert got == pytest.approx(ref[k], rel=5e-3), (v, k, got, ref[k])
    assert np.all(curve.extra["status"] == 0)
    assert np.all(curve.force_compression > 0) and np.all(curve.force_rebound < 0)
    np.testing.assert_allclose(curve.frequency, np.array(SPEEDS) / (math.pi * STROKE))


def test_new_speeds_and_parameters_do_not_recompile(curve):
    from jaxdamper.dyno import _dyno_jit

    m = jd.FullModel()
    dyno_batch(m, jd.Params(), STROKE, SPEEDS, 2)
    n0 = _dyno_jit._cached._cache_size()
    r = dyno_batch(m, jd.Params().replace(d=6e-4, k=1.8e5), 0.03, (0.1, 0.3, 0.9), 2)
    assert _dyno_jit._cached._cache_size() == n0
    assert np.all(r["status"] == 0)


def test_recording_curve_of_a_linear_damper_is_the_closed_form():
    """F = c·ẏ + F0 under y = −a·cos ωt: peaks c·aω ± F0, energy π·c·a²·ω per cycle."""
    c, a, om, f0 = 2500.0, 0.02, 2 * math.pi * 1.3, 30.0
    t = np.linspace(0.0, 6 * 2 * math.pi / om, 6001)
    y, v = -a * np.cos(om * t), a * om * np.sin(om * t)
    cur = recording_curve(t, y, v, c * v + f0)
    assert cur.speeds[0] == pytest.approx(a * om, rel=1e-5)
    assert cur.force_compression[0] == pytest.approx(c * a * om + f0, rel=1e-5)
    assert cur.force_rebound[0] == pytest.approx(-c * a * om + f0, rel=1e-5)
    assert cur.energy[0] == pytest.approx(math.pi * c * a * a * om, rel=1e-4)
    assert cur.stroke == pytest.approx(2 * a, rel=1e-6)
    assert cur.frequency[0] == pytest.approx(om / (2 * math.pi), rel=1e-3)
    assert cur.extra["cycles_used"][0] == 4  # five complete cycles, the first left out
    with pytest.raises(ValueError, match="no complete cycle"):
        recording_curve(t[:500], y[:500], v[:500], v[:500])


def test_continuous_profile_against_the_scipy_m6_reference():
    """M6 (eq 27 + 33) over one cycle at the top speed from rest: the forces read at ẏ = ±vᵢ on
    the accelerating branches equal the SciPy reference's at the instants asin(vᵢ/v_max)/ω and
    T/2 + asin(vᵢ/v_max)/ω (tests/scipy_reference.py, rtol 1e-11)."""
    from tests.scipy_reference import m6_reference

    change = dict(beta=1e-10, d=2e-3)
    speeds, v_max = (0.1, 0.3, 0.6), 0.8
    prof = continuous_profile(jd.Params().replace(**change), model="compressible",
                              stroke=STROKE, speed_max=v_max, speeds=speeds, rtol=1e-10,
                              atol=1e-12, n_save=201)
    om = 2 * v_max / STROKE
    ph = np.arcsin(np.array(speeds) / v_max) / om
    ts = np.concatenate([[0.0], ph, math.pi / om + ph])
    drive = lambda t: (-0.5 * STROKE * math.cos(om * t), 0.5 * STROKE * om * math.sin(om * t))
    f_ref = REF["A"] * m6_reference(dict(REF, **change), drive, ts)[1:]
    np.testing.assert_allclose(prof["force_compression"], f_ref[:3], rtol=1e-5)
    np.testing.assert_allclose(prof["force_rebound"], f_ref[3:], rtol=1e-5)
    tr = prof["trace"]
    assert tr["ydot"].max() == pytest.approx(v_max, rel=1e-4) and prof["status"] == 0


@pytest.mark.parametrize("bad, match", [
    (dict(stroke=0.0), "stroke"), (dict(stroke=float("nan")), "stroke"),
    (dict(speeds=()), "speeds"), (dict(speeds=(0.1, -0.2)), "speed -0.2"),
    (dict(cycles=0), "cycles"), (dict(cycles=1.5), "cycles")])
def test_bad_tests_are_refused(bad, match):
    kw = dict(stroke=0.05, speeds=(0.1,), cycles=3) | bad
    with pytest.raises(ValueError, match=match):
        check_test(**kw)


@pytest.mark.parametrize("argv, msg", [
    (["--speeds", "0.1,-1"], "--speeds"), (["--speeds", "a,b"], "--speeds"),
    (["--stroke", "0"], "--stroke"), (["--cycles", "0"], "--cycles"),
    (["--model", "nope"], "--model"), (["--model", "full", "--fit", "x.json"], "not both"),
    (["missing.csv"], "not found"), (["--plot", "x.txt"], ".png"),
    (["--set", "beta=-1"], "beta"), (["--fit", "/nonexistent/fit.json"], "not found")])
def test_cli_bad_input_exits_2_before_work(argv, msg, capsys):
    assert main(["dyno", *argv]) == 2
    err = capsys.readouterr().err
    assert msg in err and len(err.strip().splitlines()) == 1


def test_cli_json_and_csv_contract(tmp_path, capsys):
    out = tmp_path / "dy"
    rc = main(["dyno", "--stroke", str(STROKE), "--speeds", ",".join(map(str, SPEEDS)),
               "--cycles", "2", "--json", "--out", str(out)])
    assert rc == 0
    js = json.loads(capsys.readouterr().out)
    for k in ("stroke", "speeds", "frequency", "force_compression", "force_rebound", "energy"):
        assert len(js[k]) == 3 if k != "stroke" else js[k] == STROKE
    head = (out / "curve.csv").read_text().splitlines()
    assert head[0].split(",")[:5] == ["speed", "frequency", "force_compression",
                                      "force_rebound", "energy"]
    assert len(head) == 4
    assert json.loads((out / "curve.json").read_text())["force_compression"] == \
        js["force_compression"]


def test_cli_recording_gives_the_same_json_shape(tmp_path, capsys):
    from jaxdamper.calibration.synthetic import write_rig_csv

    paths = []
    for i, f in enumerate((0.5, 1.0)):  # a linear damper, F = 2000·ẏ, as a rig writes it
        path = str(tmp_path / f"r{i}.csv")
        t = np.arange(0.0, 5.0 / f, 1.0 / 300.0)
        om = 2 * math.pi * f
        write_rig_csv(path, t, -0.0185 * np.cos(om * t), 2000.0 * 0.0185 * om * np.sin(om * t))
        paths.append(path)
    assert main(["dyno", *paths, "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["protocol"] == "recording" and len(js["speeds"]) == 2
    assert js["speeds"][0] < js["speeds"][1]
    assert js["force_compression"][1] > js["force_compression"][0] > 0 > js["force_rebound"][0]
    assert main(["dyno", paths[0], "--model", "full"]) == 2


@pytest.mark.skipif(not os.path.isdir(os.path.join(os.path.dirname(__file__), "..", "..",
                                                   "shared", "data", "dyno")),
                    reason="real dyno recordings not present")
def test_real_recordings_give_a_rising_curve(capsys):
    base = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data", "dyno")
    files = [os.path.join(base, f) for f in ("t1_1_1_18_18_s1_n10_150psi.csv",
                                             "t1_1_1_18_18_s5_n10_150psi.csv")]
    assert main(["dyno", *files, "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["speeds"][0] < 0.05 < js["speeds"][1]
    assert js["force_compression"][1] > js["force_compression"][0]


def test_cli_fit_json_is_the_fitted_damper(tmp_path, capsys):
    """`--fit fit.json` runs the fit's model with its parameters (+ `--set`), as `--model` with
    the same parameters does."""
    p = jd.Params().replace(d=2e-3, p_gas=5e5, A_rod=2e-4)
    fit = dict(model="quasi-static-valve", params=jd.params_as_dict(p))
    path = tmp_path / "fit.json"
    path.write_text(json.dumps(fit))
    common = ["--stroke", "0.04", "--speeds", "0.1,0.5", "--cycles", "2", "--json"]
    assert main(["dyno", "--fit", str(path), "--set", "x_pre=8e-4", *common]) == 0
    a = json.loads(capsys.readouterr().out)
    assert main(["dyno", "--model", "quasi-static-valve", "--set", "d=2e-3", "--set",
                 "p_gas=5e5", "--set", "A_rod=2e-4", "--set", "x_pre=8e-4", *common]) == 0
    b = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(a["force_compression"], b["force_compression"], rtol=1e-12)
    np.testing.assert_allclose(a["force_rebound"], b["force_rebound"], rtol=1e-12)
    # the gas force A_rod·p_gas = 100 N shifts both peaks up
    assert a["force_compression"][0] + a["force_rebound"][0] > 0
    assert main(["dyno", "--fit", str(path), "--params", str(path)]) == 2


def test_cli_fit_with_adjusters_moves_the_parameter_by_its_law(tmp_path, capsys):
    """`--fit fit.json --set lsc=…` (issue 18's adjuster model): the same curve as the
    parameter the law gives, set directly; a position outside the fitted range warns."""
    pytest.importorskip("jaxdamper.calibration.adjusters")
    p = jd.Params().replace(d=2e-3, x_pre=1e-3)
    fit = dict(model="quasi-static-valve", params=jd.params_as_dict(p), adjusters=dict(
        lsc=dict(parameter="d", law="exp", reference=18.0, coefficient=0.05,
                 fitted_range=[18.0, 24.0])))
    path = tmp_path / "fit.json"
    path.write_text(json.dumps(fit))
    common = ["--stroke", "0.04", "--speeds", "0.1,0.5", "--cycles", "2", "--json"]
    assert main(["dyno", "--fit", str(path), "--set", "lsc=26", *common]) == 0
    out = capsys.readouterr()
    assert "outside the fitted range" in out.err
    a = json.loads(out.out)
    assert main(["dyno", "--model", "quasi-static-valve", "--set",
                 f"d={2e-3 * math.exp(0.05 * 8)}", "--set", "x_pre=1e-3", *common]) == 0
    b = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(a["force_compression"], b["force_compression"], rtol=1e-12)
