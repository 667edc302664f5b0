"""One registry of the damper models by name: what `simulate`, sweeps, the dyno, fits,
designs and the hosts (vehicle, drop test, storey) accept as `model` (docs/models.md).

- `ODE_MODELS`: dampers under a prescribed input (`AbstractPrescribedDamper`): `full` (M7),
  `compressible` (M6), `valve-flow` (M5), `quasi-static-valve` (M7 with the valve at its
  static lift, for slow dyno inputs; the default of fits).
- `ALGEBRAIC_MODELS`: the force laws M1–M4 (`AbstractDamperModel` only: `simulate` evaluates
  them in closed form, a host integrates them with its own states).

Adding a model: write its class (docs/architecture.md), add one line to `_FACTORIES`.
"""

from __future__ import annotations

from jaxdamper.models.algebraic import AlgebraicDamper, BacklashDamper
from jaxdamper.models.compressible import CompressibleModel
from jaxdamper.models.full import FullModel
from jaxdamper.models.qs_valve import COMPLIANCE_LAWS, QuasiStaticValveModel
from jaxdamper.models.qs_valve import QS_FRICTION_LAWS as FRICTION_LAWS
from jaxdamper.models.valve_flow import ValveFlowModel

ODE_MODELS = ("full", "compressible", "valve-flow", "quasi-static-valve")
ALGEBRAIC_MODELS = ("algebraic", "constant-pressure", "equivalent-velocity", "backlash")
DAMPER_MODELS = ODE_MODELS + ALGEBRAIC_MODELS
# models with a separate rebound valve when `Params.rebound` is set
SEPARATE_VALVE_MODELS = ("full", "quasi-static-valve")
# FRICTION_LAWS: the quasi-static valve's seal friction (issue 18), its own list

_FACTORIES = {  # name -> (separate_valves, friction, compliance) -> model
    "full": lambda sep, *_: FullModel(separate_valves=sep),
    "compressible": lambda *_: CompressibleModel(),
    "valve-flow": lambda *_: ValveFlowModel(),
    "quasi-static-valve": lambda sep, friction, compliance: QuasiStaticValveModel(
        separate_valves=sep, friction=friction, compliance=compliance),
    "algebraic": lambda *_: AlgebraicDamper(law="algebraic"),
    "constant-pressure": lambda *_: AlgebraicDamper(law="constant-pressure"),
    "equivalent-velocity": lambda *_: AlgebraicDamper(law="equivalent-velocity"),
    "backlash": lambda *_: BacklashDamper(),
}
assert tuple(_FACTORIES) == DAMPER_MODELS


def damper_model(name: str, separate_valves: bool = False, friction: str = "tanh",
                 compliance: str = "constant"):
    """The damper model object for `name` (`DAMPER_MODELS`); `separate_valves` for the
    models in `SEPARATE_VALVE_MODELS`, `friction` (`FRICTION_LAWS`: `tanh`, `dahl`,
    `dahl_p`, `dahl_r`) and `compliance` (`COMPLIANCE_LAWS`: `constant`, `air`, `air_m`:
    entrained air, issue 18) for the quasi-static valve.
    Raises `ValueError` naming the allowed values."""
    if name not in _FACTORIES:
        raise ValueError(f"damper model {name!r} is invalid: allowed are "
                         f"{', '.join(DAMPER_MODELS)}")
    if friction not in FRICTION_LAWS:
        raise ValueError(f"friction {friction!r}: allowed are {', '.join(FRICTION_LAWS)}")
    if friction != "tanh" and name != "quasi-static-valve":
        raise ValueError(f"friction {friction!r} is available for the quasi-static-valve model "
                         f"only, not {name}")
    if compliance not in COMPLIANCE_LAWS:
        raise ValueError(f"compliance {compliance!r}: allowed are {', '.join(COMPLIANCE_LAWS)}")
    if compliance != "constant" and name != "quasi-static-valve":
        raise ValueError(f"compliance {compliance!r} is available for the quasi-static-valve "
                         f"model only, not {name}")
    return _FACTORIES[name](bool(separate_valves), friction, compliance)


def ode_model(name: str, separate_valves: bool = False, friction: str = "tanh",
              compliance: str = "constant"):
    """The ODE model object for a model name of the CLI contract (`ODE_MODELS`)."""
    if name not in ODE_MODELS:
        raise ValueError(f"unknown ODE model {name!r}: allowed are {', '.join(ODE_MODELS)}")
    return damper_model(name, separate_valves, friction, compliance)
