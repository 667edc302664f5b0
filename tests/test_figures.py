"""Tests of what the paper's figures show, on the data behind each figure (issue 6).

Each test states the paper's claim (section 5 text, figure captions) and checks it on
`figure_data`, not against earlier output of the code. Independent references are computed
here where the claim has a number: the peak acceleration of eq 41 from its coefficients, the
critical velocity of figure 8 from the quadratic formula, finite differences for the
sensitivities.
"""

import math
import os

import numpy as np
import pytest

import jaxdamper as jd
from jaxdamper.cli import main
from jaxdamper.figures import data as F


@pytest.fixture(scope="module")
def full():
    """Figures 12–17 data (one compilation, shared by the tests below)."""
    return {k: F.figure_data(k) for k in ("12", "13", "14", "15", "16", "17")}


# ---- figures 11–14: compressibility --------------------------------------------------------


def test_hysteresis_grows_with_beta_full_model(full):
    """Figures 12–14 (section 5.2.1): "the higher the value of β, the higher the hysteretic
    effect"; little hysteresis at β = 0.1e-9 (figure 14), considerable at 10e-9 (figure 13)."""
    b01, b19, b10 = full["14"], full["12"], full["13"]
    for key in ("loop_area", "hysteresis"):
        assert b01[key] < b19[key] < b10[key], key
    assert b01["hysteresis"] < 0.05  # "little hysteresis"
    assert b10["hysteresis"] > 2 * b19["hysteresis"]


def test_hysteresis_grows_with_beta_compressible_model():
    """Figure 11 (section 5.2.1, M6): hysteresis grows with β, from nearly velocity-like at low β
    towards an ellipse (force ∝ displacement, index π/4) at high β."""
    d = F.figure_data("11")
    h = [d[f"hysteresis[{b:g}]"] for b in d["betas"]]
    assert np.all(np.diff(h) > 0), h
    assert h[0] < 0.5 and h[-1] > 0.7
    assert h[-1] < math.pi / 4 + 1e-3  # cannot exceed the 90°-lag ellipse


def test_asymmetric_coefficients_give_asymmetric_loops():
    """Figure 11: lower coefficients on the negative-velocity side (z < 0) make that side of
    the loop shallower; with equal coefficients the loop is symmetric."""
    d = F.figure_data("11")
    for b in d["betas"]:
        assert d[f"asymmetry[{b:g}]"] > 1.5, b  # max G / |min G|
    assert abs(d["asymmetry_symmetric"] - 1.0) < 0.02


def test_loop_area_measure():
    """The hysteresis measure itself: 0 for a single-valued F(v), π/4·sin φ for a lagged sine."""
    th = np.linspace(0, 2 * np.pi, 20001)[:-1]
    v = np.sin(th)
    assert F.hysteresis_index(v, 3 * v + v * np.abs(v)) < 1e-12
    for phi in (0.2, 0.7, math.pi / 2):
        assert F.hysteresis_index(v, np.sin(th - phi)) == pytest.approx(
            math.pi / 4 * math.sin(phi), rel=1e-6)


def test_valve_open_longer_at_low_beta(full):
    """Figures 13/14: at β = 0.1e-9 "the valve is open for most of the period"; at 10e-9 the
    system "spends less time in the blow-off region"."""
    assert full["14"]["open_fraction"] > 0.9
    assert full["14"]["open_fraction"] > full["13"]["open_fraction"] + 0.1


def test_algebraic_model_has_no_hysteresis(full):
    """Figure 10 (section 5.1): the algebraic model "does not show any hysteresis"."""
    d = F.figure_data("10")
    assert F.hysteresis_index(d["dY"], d["G"]) < 1e-3
    assert full["12"]["hysteresis"] > 100 * F.hysteresis_index(d["dY"], d["G"])


# ---- figures 15, 16: orifice diameter --------------------------------------------------------


def test_larger_orifice_lowers_force_and_open_share(full):
    """Figure 15 (section 5.2.2): d × 5 gives a shallower force–velocity curve, the valve open
    for a shorter part of the cycle, and less hysteresis."""
    ref, big = full["12"], full["15"]
    assert big["force_max"] < 0.95 * ref["force_max"]
    assert -big["force_min"] < 0.95 * -ref["force_min"]
    assert big["open_fraction"] < ref["open_fraction"] - 0.05
    assert big["hysteresis"] < ref["hysteresis"]


def test_smaller_orifice_changes_little(full):
    """Figure 16: d × 0.2 "does not have such a large effect" because the valve dominates:
    peak force and open share change by under 2 %."""
    ref, small = full["12"], full["16"]
    assert abs(small["force_max"] / ref["force_max"] - 1) < 0.02
    assert abs(small["force_min"] / ref["force_min"] - 1) < 0.02
    assert abs(small["open_fraction"] / ref["open_fraction"] - 1) < 0.02


def test_smaller_orifice_reaches_critical_force_no_later():
    """Figure 16: "the only noticeable difference ... will be to reach the critical force
    sooner". Checked on a dense run of the first 2 ms (1 µs sampling)."""
    ref = jd.Params()
    times = []
    for p in (ref, ref.replace(d=0.2 * ref.d)):
        tr = jd.simulate(p, jd.eq41(), t_end=2e-3, n_save=2001)
        assert tr.status == 0
        times.append(F.first_crossing_time(tr["t"], tr["force"], float(p.critical_force)))
    assert np.isfinite(times).all()
    assert times[1] <= times[0]


# ---- figure 17: valve instability ---------------------------------------------------------


def test_low_valve_damping_sustains_oscillation(full):
    """Figure 17 (section 5.2.3): with δ cut by 60 % the valve oscillates at high frequency
    through blow-off; with the reference δ its overshoot dies out (criterion:
    `valve_oscillation`, share of the open time spent oscillating at the valve frequency)."""
    d = full["17"]
    assert d["osc_share"] > 0.5
    assert d["ref_osc_share"] < 0.1
    assert d["n_swings"] > 20 * max(d["ref_n_swings"], 1)


def test_valve_oscillation_criterion():
    """The figure 17 criterion on synthetic travel: a lift with a decaying overshoot scores ≈ 0,
    a lift with a sustained oscillation at f_v scores ≈ 1."""
    k, m_v = 2.0e5, 0.01
    fv = math.sqrt(k / m_v) / (2 * math.pi)
    t = np.linspace(0.0, 0.1, 100001)
    lift = 1e-4 * np.sin(np.pi * t / 0.1) + 1e-9  # open throughout
    decay = lift + 2e-5 * np.exp(-t / 1e-3) * np.sin(2 * np.pi * fv * t)
    sustained = lift + 2e-5 * np.sin(2 * np.pi * fv * t)
    s_decay, _ = F.valve_oscillation(decay, np.gradient(decay, t), t, k, m_v)
    s_sust, _ = F.valve_oscillation(sustained, np.gradient(sustained, t), t, k, m_v)
    assert s_decay < 0.05
    assert 0.9 < s_sust < 1.1


# ---- figure 7: inertia ------------------------------------------------------------------------


def test_piston_inertia_is_small():
    """Figure 7 (section 4.4): a 10 kg piston changes the force by under 2 % of its peak (the
    paper reports 0.8 % for its data; the reference set gives 1.85 %). The difference of the two
    runs must be m·ÿ, whose peak is computed here from the coefficients of eq 41."""
    d = F.figure_data("07")
    assert d["status"] == 0
    t = np.linspace(0.0, 2 * np.pi / 30.0, 200001)
    n = np.arange(1, 6)[:, None]
    a = np.array([2.5, 0.25, 0.9, 0.4, 0.05])[:, None] * 1e-3
    b = np.array([4.0, 5.0, -0.3, 0.2, -0.3])[:, None] * 1e-3
    w = 30.0 * n
    acc = -(w**2 * (a * np.cos(w * t) + b * np.sin(w * t))).sum(axis=0)
    peak_acc = np.abs(acc).max()
    assert peak_acc == pytest.approx(d["peak_accel"], rel=1e-4)
    assert 0.01 < d["rel_diff"] < 0.02
    peak_f = np.abs(d["force_m0"]).max()
    # equal up to the solver tolerance (the runs take slightly different steps)
    assert d["rel_diff"] <= 10.0 * peak_acc / peak_f * (1 + 1e-3)
    assert d["rel_diff"] == pytest.approx(10.0 * peak_acc / peak_f, rel=0.01)


# ---- figures 8, 9, 19 -------------------------------------------------------------------------


def test_figure8_force_velocity_variants():
    """Figure 8 (section 5.1): reference blows off at 0.5 N and v_crit solving v + v² = 0.5;
    d2 = 0 is linear in both regions; F_crit = 0.2 dissipates less energy, d1 = 2 reaches the
    critical force at a lower velocity and dissipates more."""
    d = F.figure_data("08")
    v = d["v"]
    vc = (-1 + math.sqrt(3.0)) / 2
    assert d["v_crit[reference]"] == pytest.approx(vc, rel=1e-10)
    f = d["force[reference]"]
    above = v > vc + 1e-3
    np.testing.assert_allclose(f[above], 0.5 + 0.2 * (v[above] - vc), rtol=1e-9)
    lin = d["force[d2 = 0]"]
    below = np.abs(v) < 0.5 - 1e-3
    np.testing.assert_allclose(lin[below], v[below], rtol=1e-12, atol=1e-12)
    assert d["energy[F_crit = 0.2]"] < d["energy[reference]"] < d["energy[d1 = 2]"]
    assert d["v_crit[d1 = 2]"] < d["v_crit[reference]"]


def test_figure9_input_range():
    """Figure 9 / docs/models.md §4: eq 41 in τ has a period of 6.4 τ and dY/dτ spans about ±100."""
    d = F.figure_data("09")
    assert d["tau"][-1] == pytest.approx(2 * 2 * math.pi / 30 / 0.03285, rel=1e-3)
    assert 80 < np.abs(d["dY"]).max() < 150
    assert d["dY"].min() < -60 and d["dY"].max() > 100


def test_figure19_curve_peaks_at_the_paper_optimum():
    """Figure 19 (section 6): the plotted work–stroke curve peaks at the paper's 1.228 m and
    0.9550 N·m (the quarter-cycle integral)."""
    d = F.figure_data("19")
    i = int(np.nanargmax(d["energy_quarter"]))
    assert abs(d["stroke"][i] - 1.228) < 2 * np.diff(d["stroke"])[0]
    assert d["energy_quarter"][i] == pytest.approx(0.9550, abs=5e-4)
    assert d["opt_energy_quarter"] >= np.nanmax(d["energy_quarter"]) - 1e-12


# ---- new capabilities ----------------------------------------------------------------------


def test_beta_d_map_small_grid():
    """Figure A on a 3 × 3 grid: every point solves, energies are finite and positive, and
    the energy per cycle falls with β at fixed d (more compliance, less pressure)."""
    d = F.data_A(n=3)
    assert np.all(d["status"] == 0)
    assert np.all(np.isfinite(d["energy"])) and np.all(d["energy"] > 0)
    assert np.all(np.diff(d["energy"], axis=0) < 0)


def test_chatter_map_corners():
    """Figure B on a 3 × 3 grid (figure A's size: one kernel for both maps): soft, weakly
    damped valves chatter (many openings per period), stiff, well damped ones open once per
    force pulse (eq 41 has 4 pulses per period)."""
    d = F.data_B(n=3)
    assert np.all(d["status"] == 0)
    soft, stiff = d["valve_openings"][0, 0], d["valve_openings"][-1, -1]
    assert stiff <= 4
    assert soft > 3 * stiff


@pytest.mark.slow
def test_sensitivity_bars_match_finite_differences():
    """Figure C: the forward-mode elasticities of the energy equal central finite differences of
    period_metrics in log-parameters."""
    import jax.numpy as jnp

    from jaxdamper.metrics import period_metrics

    d = F.data_C()
    model = jd.FullModel()
    h = 1e-3
    for j, name in enumerate(F.SENS_NAMES):
        e = []
        for sgn in (1, -1):
            p = F.REFERENCE.replace(**{name: float(getattr(F.REFERENCE, name)) * math.exp(sgn * h)})
            r = period_metrics(model, p, jd.eq41(), periods=2.0, rtol=1e-8,
                               atol=1e-10)
            e.append(float(jnp.asarray(r["energy"])))
        fd = (math.log(e[0]) - math.log(e[1])) / (2 * h)
        assert d["elasticity"][0, j] == pytest.approx(fd, abs=2e-3), name


# ---- command line -----------------------------------------------------------------------------


def test_cli_writes_selected_figures(tmp_path, capsys):
    out = tmp_path / "figs"
    assert main(["figures", "--out", str(out), "--only", "8,9,19", "--json"]) == 0
    files = sorted(os.listdir(out))
    assert files == ["fig08_force_velocity.png", "fig09_input.png", "fig19_work_vs_stroke.png"]
    for f in files:
        size = (out / f).stat().st_size
        assert 5_000 < size < 150_000
        assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import json

    rep = json.loads(capsys.readouterr().out)
    assert [r["key"] for r in rep["figures"]] == ["08", "09", "19"]


def test_cli_rejects_unknown_figure(tmp_path, capsys):
    assert main(["figures", "--out", str(tmp_path), "--only", "12,18"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'18'" in err[0] and "allowed are" in err[0]
    assert os.listdir(tmp_path) == []


def test_cli_creates_nested_folder_and_rejects_a_file(tmp_path, capsys):
    assert main(["figures", "--out", str(tmp_path / "docs" / "figures"), "--only", "9"]) == 0
    assert os.listdir(tmp_path / "docs" / "figures") == ["fig09_input.png"]
    target = tmp_path / "a_file"
    target.write_text("x")
    capsys.readouterr()
    assert main(["figures", "--out", str(target), "--only", "9"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a folder" in err[0]


def test_parse_only():
    assert F.parse_only("7, 12,a,12") == ("07", "12", "A")
    assert F.parse_only(None) == F.KEYS
    assert set(F.FILE_NAMES) == set(F.KEYS)
    with pytest.raises(ValueError, match="unknown figure '18'"):
        F.parse_only("18")
