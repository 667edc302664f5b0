"""`model = "quarter-car"` in sweep configs: validation, a small sweep through the engine and
its store, values against an independent single run."""

import make_references as mr
import numpy as np
import pytest

import jaxdamper  # noqa: F401
from jaxdamper.params import Params
from jaxdamper.sweep.config import SweepConfig, load_config
from jaxdamper.sweep.pool import run_sweep
from jaxdamper.sweep.storage import open_dataset
from jaxdamper.vehicle import simulate_vehicle
from jaxdamper.vehicle.quarter_car import VehicleParams
from jaxdamper.vehicle.sweep import VehicleSweepConfig

SMALL = dict(model="quarter-car", input="iso8608:C:20:1", t_end=2.0, t_start=1.0,
             metrics=["rms_body_acc_wk", "rms_tyre_load_ratio", "max_travel", "tyre_lift_off"],
             grid={"d": {"values": [1.5e-3, 2.5e-3]}, "m_s": {"values": [4000.0]}},
             base={"k": 1.0e5}, chunk_size=2, rtol=1e-6, atol=1e-8)


def test_example_map_config_loads():
    cfg = load_config("sweeps/quarter_car_map.toml")
    assert isinstance(cfg, VehicleSweepConfig) and cfg.n_points == 1000
    assert cfg.damper_model == "full" and cfg.input.startswith("iso8608:C:20")
    assert cfg.dims == ("d", "k") and "rms_body_acc_wk" in cfg.variables
    again = SweepConfig.from_dict(cfg.to_dict())
    assert again.digest == cfg.digest


@pytest.mark.parametrize("change, fragment", [
    (dict(metrics=["energy"]), "unknown quarter-car metric 'energy'"),
    (dict(grid={"wheelbase": {"values": [1.0]}}), "unknown parameter 'wheelbase'"),
    (dict(input="eq41"), "unknown road 'eq41'"),
    (dict(damper_model="hysteresis"), "damper_model='hysteresis'"),
    (dict(t_start=3.0), "t_start=3.0"),
    (dict(grid={"m_s": {"values": [-1.0]}}), "m_s=-1.0 is invalid"),
    (dict(periodz=2), "unknown quarter-car sweep key 'periodz'"),
])
def test_bad_quarter_car_configs(change, fragment):
    with pytest.raises(ValueError) as e:
        SweepConfig.from_dict({**SMALL, **change})
    assert fragment in str(e.value) and "\n" not in str(e.value)


def single_vehicle_run(d, ms):
    """The metrics of one point from a plain `simulate_vehicle` run (not the sweep engine)."""
    r = simulate_vehicle(VehicleParams(m_s=ms), Params(d=d, k=1.0e5), "iso8608:C:20:1",
                         t_end=2.0, t_start=1.0, n_save=3, rtol=1e-7, atol=1e-9)
    return {m: float(r.metrics[m]) for m in ("rms_body_acc_wk", "rms_tyre_load_ratio",
                                              "max_travel")}


# The single runs, computed once by tests/make_references.py into tests/data/sweep_refs.json
# (their kernel, ~10 CPU-s of compile, no other default test needs); recomputed and compared
# under -m slow (tests/test_sweep.py::test_stored_references_are_current).
REFERENCES = {mr.sweep_key("vehicle_run", d, ms): (single_vehicle_run, (d, ms))
              for d in (1.5e-3, 2.5e-3) for ms in (4000.0,)}


def test_small_sweep_through_the_engine_matches_single_runs(tmp_path):
    cfg = SweepConfig.from_dict(SMALL)
    out = str(tmp_path / "qc.zarr")
    summary = run_sweep(cfg, out, progress=False, jobs=1)
    assert summary["complete"] and summary["failures"] == 0
    ds = open_dataset(out)
    assert ds["rms_body_acc_wk"].dims == ("d", "m_s")
    for d in (1.5e-3, 2.5e-3):
        for ms in (4000.0,):
            r = mr.stored_sweep_reference(mr.sweep_key("vehicle_run", d, ms))
            got = ds.sel(d=d, m_s=ms)
            for m in ("rms_body_acc_wk", "rms_tyre_load_ratio", "max_travel"):
                assert float(got[m]) == pytest.approx(r[m], rel=1e-4), m


@pytest.mark.slow
def test_sweep_sensitivities_over_vehicle_names(tmp_path):
    cfg = SweepConfig.from_dict({**SMALL, "sensitivities": ["k_s", "d"]})
    out = str(tmp_path / "qc.zarr")
    assert run_sweep(cfg, out, progress=False, jobs=1)["failures"] == 0
    ds = open_dataset(out)
    assert np.all(np.isfinite(ds["d_rms_body_acc_wk_d_k_s"].values))
    assert np.all(ds["d_rms_body_acc_wk_d_d"].values < 0)   # a wider orifice: softer, calmer
