"""Force-driven hosts (docs/models.md §10) against SciPy solutions written here from the
equations of jaxdamper/hosts/*.py's docstrings with the M6 damper (eq 27/33/35), and the
landing-gear figures of merit against their definitions on the reference's dense solution."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy_reference import REF, orifice

import jaxdamper as jd
from jaxdamper.hosts import (
    GRAVITY,
    DropParams,
    SineForce,
    StoreyParams,
    drop_test,
    kanai_tajimi,
    parse_record,
    storey_run,
)


def _m6(p):
    _, _, Qo = orifice(p)
    K = (1.0 + p["zeta"]) / (p["beta"] * p["V"])
    return Qo, K


def drop_reference(p, hp, ts):
    """States u_M, v_M, u_w, v_w, z, E = ∫F_s dy: the drop test with an M6 strut (m = 0)."""
    Qo, K = _m6(p)
    A = p["A"]

    def f(t, s):
        uM, vM, uw, vw, z, _ = s
        y, yd = uM - uw, vM - vw
        Fs = A * z + hp["k_h"] * y + hp["F_h0"]
        Ft = max(hp["k_t"] * uw + hp["c_t"] * vw, 0.0)
        return [vM, GRAVITY * (1 - hp["L"]) - Fs / hp["M"], vw, GRAVITY + (Fs - Ft) / hp["m_w"],
                K * (A * yd - Qo(z)), Fs * yd]

    v = hp["v_sink"]
    sol = solve_ivp(f, (ts[0], ts[-1]), [0, v, 0, v, 0, 0], method="DOP853", rtol=1e-11,
                    atol=1e-12, t_eval=ts, dense_output=True)
    assert sol.status == 0
    return sol


HP = dict(M=400.0, m_w=30.0, v_sink=3.05, k_h=2.0e4, F_h0=0.0, k_t=4.0e5, c_t=500.0, L=0.0)


def test_drop_test_against_reference_and_figures_of_merit():
    ts = np.linspace(0.0, 0.3, 3001)
    out, met, st = drop_test(jd.Params(), DropParams(**HP), model="compressible", t_end=0.3,
                             n_save=len(ts), rtol=1e-9, atol=1e-11)
    assert st["result"] == 0
    sol = drop_reference(REF, HP, ts)
    stroke = sol.y[0] - sol.y[2]
    np.testing.assert_allclose(out["stroke"], stroke, rtol=0, atol=1e-6 * np.max(stroke))
    # figures of merit from the reference's dense solution
    fine = np.linspace(0.0, 0.3, 300_001)
    s = sol.sol(fine)
    y = s[0] - s[2]
    Fs = REF["A"] * s[4] + HP["k_h"] * y
    i = np.argmax(y)
    acc = (Fs / HP["M"] - GRAVITY) / GRAVITY
    assert met["stroke_max"] == pytest.approx(y[i], rel=1e-6)
    assert met["strut_force_max"] == pytest.approx(np.max(Fs), rel=1e-5)
    assert met["acceleration_max_g"] == pytest.approx(np.max(acc), rel=1e-5)
    assert met["energy_absorbed"] == pytest.approx(s[5][i], rel=1e-5)
    assert met["efficiency"] == pytest.approx(s[5][i] / (np.max(Fs) * y[i]), rel=1e-5)
    assert 0.3 < met["efficiency"] < 1.0


def storey_reference(p, hp, ts, ground=None, force=None):
    Qo, K = _m6(p)
    A = p["A"]

    def f(t, s):
        x, v, z = s
        Fin = -hp["m_st"] * ground(t) if ground is not None else force(t)
        return [v, (Fin - hp["k_st"] * x - hp["c_st"] * v - A * z) / hp["m_st"],
                K * (A * v - Qo(z))]

    sol = solve_ivp(f, (ts[0], ts[-1]), [0, 0, 0], method="DOP853", rtol=1e-11, atol=1e-13,
                    t_eval=ts, max_step=0.005)
    assert sol.status == 0
    return sol.y


STOREY = dict(m_st=2.0e4, k_st=2.0e4 * (2 * np.pi) ** 2, c_st=2 * 0.02 * 2.0e4 * 2 * np.pi)


KT_SAMPLES = 2001


def storey_kanai_tajimi_drift() -> np.ndarray:
    """The SciPy reference drift of the storey under the seeded Kanai–Tajimi record (~3 CPU-s
    of `solve_ivp` with an interpolated ground): stored by tests/make_references.py in
    tests/data/storey_traces.json, recomputed under -m slow
    (tests/test_references.py::test_stored_references_are_current)."""
    rec = kanai_tajimi(duration=4.0, pga=2.0, seed=3)
    t_r, a_r = np.asarray(rec.t), np.asarray(rec.a)
    ts = np.linspace(0.0, 4.0, KT_SAMPLES)
    return storey_reference(REF, STOREY, ts, ground=lambda t: np.interp(t, t_r, a_r))[0]


def test_storey_under_a_kanai_tajimi_record_against_reference():
    import make_references as mr

    rec = kanai_tajimi(duration=4.0, pga=2.0, seed=3)
    ts = np.linspace(0.0, 4.0, KT_SAMPLES)
    out, met, st = storey_run(jd.Params(), StoreyParams(**STOREY), record=rec,
                              model="compressible", t_end=4.0, n_save=len(ts), rtol=1e-9,
                              atol=1e-11)
    assert st["result"] == 0
    ref = [mr.stored_trace("storey", "kanai-tajimi")["drift"]]  # storey_kanai_tajimi_drift()
    np.testing.assert_allclose(out["drift"], ref[0], rtol=0, atol=1e-5 * np.max(np.abs(ref[0])))
    assert met["drift_max"] >= np.max(np.abs(ref[0])) * (1 - 1e-5)
    # energy: what the record put in = the damper's work (its oil's elastic energy included)
    # + the structure's damping + what the storey still holds
    x, v = out["drift"][-1], out["drift_rate"][-1]
    held = 0.5 * STOREY["m_st"] * v**2 + 0.5 * STOREY["k_st"] * x**2
    balance = out["work_damper"][-1] + out["work_structure"][-1] + held
    assert balance == pytest.approx(out["work_input"][-1], rel=1e-6)


def test_forced_mass_against_reference():
    ts = np.linspace(0.0, 3.0, 1501)
    F = SineForce(F0=3.0e4, omega=2 * np.pi * 1.2)
    out, _, st = storey_run(jd.Params(), StoreyParams(**STOREY), force=F, model="compressible",
                            t_end=3.0, n_save=len(ts), rtol=1e-9, atol=1e-11)
    assert st["result"] == 0
    ref = storey_reference(REF, STOREY, ts, force=lambda t: 3.0e4 * np.sin(2 * np.pi * 1.2 * t))
    np.testing.assert_allclose(out["drift"], ref[0], rtol=0, atol=1e-5 * np.max(np.abs(ref[0])))


def test_record_csv_round_trip_and_bad_specs(tmp_path):
    from jaxdamper.hosts.records import write_record

    rec = kanai_tajimi(duration=2.0, pga=1.5, seed=1)
    assert np.max(np.abs(np.asarray(rec.a))) == pytest.approx(1.5)
    path = tmp_path / "r.csv"
    write_record(rec, str(path))
    back = parse_record(f"csv:{path}")
    np.testing.assert_allclose(np.asarray(back.a), np.asarray(rec.a), rtol=1e-9, atol=1e-12)
    for bad in ("kanai-tajimi:x", "csv:/nonexistent.csv", "quake"):
        with pytest.raises(ValueError, match="record"):
            parse_record(bad)


def test_cli_host_drop_test(tmp_path, capsys):
    import json

    from jaxdamper.cli import main

    out = tmp_path / "drop.csv"
    rc = main(["simulate", "--host", "drop-test", "--model", "compressible", "--t-end", "0.05",
               "--n-save", "51", "--set", "M=300", "--json", "--out", str(out)])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["host"] == "drop-test" and summary["stroke_max"] > 0
    head = out.read_text().splitlines()[0]
    assert head.startswith("t,stroke,stroke_rate,strut_force")
    assert main(["simulate", "--host", "drop-test", "--set", "M=-1"]) == 2
    assert "parameter M=-1.0 is invalid" in capsys.readouterr().err
