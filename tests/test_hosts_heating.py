"""Self-heating through the force-driven hosts' engines (docs/models.md §10.3, §10.5): the
temperature metrics are selectable in a host sweep, sensitivity and design when the damper has
C_th, and refused with one line (exit 2) when it has not."""

from __future__ import annotations

import numpy as np
import pytest

import jaxdamper as jd
from jaxdamper.cli import main
from jaxdamper.hosts import drop_test
from jaxdamper.hosts.engine import check_host_metrics, host_batch
from jaxdamper.sweep.config import SweepConfig

HEAT = dict(C_th=50.0, hA_th=2.0)
T_END = 0.3


def test_a_temperature_metric_without_c_th_is_refused_in_every_engine(tmp_path, capsys):
    cfg = dict(model="drop-test", t_end=T_END, metrics=["temperature_max"],
               grid={"d": {"values": [1.4e-3, 1.6e-3]}})
    with pytest.raises(ValueError, match="needs self-heating: give C_th"):
        SweepConfig.from_dict(cfg)
    with pytest.raises(ValueError, match="needs self-heating"):
        check_host_metrics("storey", ("temperature_rise",), heated=False)
    with pytest.raises(ValueError, match="allowed are .*temperature_max"):
        check_host_metrics("drop-test", ("temperature_peak",), heated=True)
    # with C_th in the grid or the base it is accepted, before any solve
    SweepConfig.from_dict(dict(cfg, grid={"C_th": {"values": [20.0, 50.0]}}))
    ok = SweepConfig.from_dict(dict(cfg, base=HEAT))
    assert ok.variables[0] == "temperature_max"
    assert ok.metric_units["temperature_max"] == "K"
    path = tmp_path / "h.toml"
    path.write_text('model = "drop-test"\nmetrics = ["temperature_rise"]\n'
                    '[grid]\nd = { values = [1.4e-3, 1.6e-3] }\n')
    rc = main(["sweep", str(path), "--out", str(tmp_path / "h.zarr")])
    err = capsys.readouterr().err
    assert rc == 2 and "needs self-heating" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "h.zarr").exists()


@pytest.mark.slow
def test_host_batch_temperature_metrics_equal_single_runs():
    """The engine's vmapped kernel reports the same temperature metrics as `drop_test`'s own
    solve (docs/models.md §10.3 checks those against the energy balance and SciPy)."""
    ds = [1.4e-3, 1.8e-3]
    out = host_batch("drop-test", {"d": ds}, HEAT, t_end=T_END, rtol=1e-9, atol=1e-11,
                     metrics=("temperature_max", "temperature_rise", "acceleration_max_g"))
    for i, d in enumerate(ds):
        _, met, st = drop_test(jd.Params(d=d, **HEAT), t_end=T_END, n_save=2, rtol=1e-9,
                               atol=1e-11)
        assert st["result"] == 0 and out["status"][i] == 0
        for m in ("temperature_max", "temperature_rise"):
            assert out[m][i] == pytest.approx(met[m], rel=1e-6, abs=1e-9)
        assert met["temperature_rise"] > 0
    assert np.all(np.isfinite(out["temperature_max"]))


@pytest.mark.slow
def test_host_temperature_sensitivity_matches_central_differences():
    from jaxdamper.hosts.sensitivity import host_sensitivity

    s = host_sensitivity("drop-test", "temperature_rise", wrt=("hA_th", "C_th"),
                         values=dict(HEAT, d=1.6e-3), t_end=T_END, fd_step=1e-3, fd_tol=1e-3)
    assert all(np.isfinite(v) for v in s.gradient.values())
    assert max(s.fd_error.values()) < 1e-3 and not s.flags
    # more heat capacity, a smaller rise (rise ∝ 1/C_th while the losses to ambient are small)
    assert s.gradient["C_th"] < 0


# ---- the quarter-car --------------------------------------------------------------------
BUMP = "bump:0.05:1.0:10"


def test_quarter_car_temperature_metrics_need_c_th_in_its_engines():
    from jaxdamper.vehicle.design import VehicleDesignProblem
    from jaxdamper.vehicle.sensitivity import vehicle_sensitivity
    from jaxdamper.vehicle.sweep import vehicle_batch

    with pytest.raises(ValueError, match="needs self-heating"):
        VehicleDesignProblem(names=("d",), lower=(5e-4,), upper=(3e-3,),
                             limits=(("temperature_max", 330.0),), road=BUMP, t_end=1.0,
                             t_start=0.0)
    with pytest.raises(ValueError, match="needs self-heating"):
        vehicle_batch({"d": [1e-3]}, {}, road=BUMP, metrics=("temperature_end",), t_end=1.0,
                      t_start=0.0)
    with pytest.raises(ValueError, match="needs self-heating"):
        vehicle_sensitivity("temperature_rise", ("d",), {}, BUMP, t_end=1.0, t_start=0.0)
    # with C_th the design problem is accepted and computes the metric it constrains
    ok = VehicleDesignProblem(names=("d",), lower=(5e-4,), upper=(3e-3,),
                              limits=(("temperature_max", 330.0),), road=BUMP, t_end=1.0,
                              t_start=0.0, base=tuple(HEAT.items()))
    assert "temperature_max" in ok.used_metrics


@pytest.mark.slow
def test_quarter_car_temperature_sensitivity_matches_central_differences():
    from jaxdamper.vehicle.sensitivity import vehicle_sensitivity

    s = vehicle_sensitivity("temperature_end", ("hA_th", "C_th"), dict(HEAT), BUMP, t_end=1.0,
                            t_start=0.0, rtol=1e-9, atol=1e-11, fd_tol=1e-3)
    assert all(np.isfinite(v) for v in s.gradient.values())
    assert max(s.fd_error.values()) < 1e-3 and not s.flags
    assert s.gradient["hA_th"] < 0 and s.gradient["C_th"] < 0   # cooler with either


def test_simulate_host_refuses_an_algebraic_damper_naming_the_ode_ones(capsys):
    rc = main(["simulate", "--host", "drop-test", "--model", "algebraic", "--json"])
    err = capsys.readouterr().err
    assert rc == 2 and "valve-flow, quasi-static-valve" in err
    assert len(err.strip().splitlines()) == 1
