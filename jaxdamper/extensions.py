"""The hosts, registered with the engines explicitly and in one place.

The engines of the lower layers (the sweep, the sensitivities, Sobol indices) cannot import
the hosts above them, so they dispatch a `model` name they do not know to a table of host
models (`sweep.config.HOST_MODELS`, `derivatives.sensitivity.HOST_MODELS`,
`derivatives.sobol.HOST_MODELS`). No module fills those tables as a side effect of being
imported: `register_hosts` does, here, where the imports that tie an engine to a host are
visible to the layering test (tests/test_architecture.py), and `jaxdamper/__init__.py` calls it
once (so a sweep's worker processes, which import `jaxdamper`, see the same tables).

`HOSTS` names every host model (a damper inside something that moves it, docs/models.md
§8, §10): the quarter-car (`jaxdamper.vehicle`) and the force-driven hosts
(`jaxdamper.hosts`: the drop test, the storey). Adding a host: write it as a
`jaxdamper.models.coupling.AbstractHost`, add it to `HOSTS`, and register what of the engines
it serves in `register_hosts` (docs/architecture.md).
"""

from __future__ import annotations

import functools

from jaxdamper.derivatives.sensitivity import register_host_model as _register_sensitivity
from jaxdamper.derivatives.sobol import register_host_model as _register_sobol
from jaxdamper.hosts.drop import DropTest
from jaxdamper.hosts.sensitivity import host_sensitivity_as_damper, host_sobol_from_config
from jaxdamper.hosts.storey import Storey
from jaxdamper.hosts.sweep import HostSweepConfig, run_host_chunk
from jaxdamper.sweep.config import register_host_model as _register_sweep
from jaxdamper.vehicle.quarter_car import QuarterCar
from jaxdamper.vehicle.sensitivity import sensitivity_as_damper
from jaxdamper.vehicle.sobol import vehicle_sobol_from_config
from jaxdamper.vehicle.sweep import VehicleSweepConfig, run_vehicle_chunk

__all__ = ["HOSTS", "register_hosts"]

# name -> host class (each an `AbstractHost` around any damper model of the registry)
HOSTS = {"quarter-car": QuarterCar, "drop-test": DropTest, "storey": Storey}


def register_hosts() -> None:
    """Register the hosts with the engines that serve them (idempotent): the quarter-car, the
    drop test and the storey with the sweep (`model = NAME` configs and chunks), the
    sensitivities and Sobol indices. The drop test and the storey share one module per
    engine (`jaxdamper.hosts.sweep`, `.sensitivity`), parametrised by the host."""
    _register_sweep("quarter-car", VehicleSweepConfig.from_dict, run_vehicle_chunk)
    _register_sensitivity("quarter-car", sensitivity_as_damper)
    _register_sobol("quarter-car", vehicle_sobol_from_config)
    for name in ("drop-test", "storey"):
        _register_sweep(name, HostSweepConfig.from_dict, run_host_chunk)
        _register_sensitivity(name, functools.partial(host_sensitivity_as_damper, name))
        _register_sobol(name, host_sobol_from_config)
