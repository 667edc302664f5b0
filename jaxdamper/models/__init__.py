"""The paper's models, one file per paper section (docs/models.md states the equations), and
the protocol they implement (`base`, docs/architecture.md).

- `base`: `AbstractModel`, `AbstractDamperModel`, `AbstractPrescribedDamper`: what a model
  must provide.
- `registry`: every damper model by name (`damper_model`, `ode_model`, `DAMPER_MODELS`).
- `algebraic`: M1–M4, section 2–4.1 (eq 7–12), force laws of the input velocity (and as
  damper models of a host's kinematics, `AlgebraicDamper`, `BacklashDamper`).
- `flow`: the orifice and valve flow laws (eq 14, 16–17, 29–33).
- `terms`: what every model shares: the orifice by flow direction, the §8 rig terms, the §10
  casing, cavitation and self-heating.
- `valve_flow`: M5, quasi-static valve flow, incompressible oil (section 4.2, eq 13–22).
- `compressible`: M6, compressible oil, no valve (section 4.3, eq 23–35).
- `full`: M7, compressible oil with valve dynamics (section 4.4, eq 36–40).
- `qs_valve`: M7 with a quasi-static valve (eq 22 with m_v, δ → 0), for slow dyno inputs.
- `seat`: the valve seat in the right-hand side (the landings are the solver's,
  `jaxdamper.solver`).
- `coupling`: a damper inside a host (`AbstractHost`, the force split, a tyre's contact).
"""

from jaxdamper.models.algebraic import (
    AlgebraicDamper,
    BacklashDamper,
    algebraic_force,
    backlash_force,
    constant_pressure_force,
    critical_velocity,
    equivalent_velocity,
    equivalent_velocity_force,
    play_operator,
)
from jaxdamper.models.base import AbstractDamperModel, AbstractModel, AbstractPrescribedDamper
from jaxdamper.models.compressible import CompressibleModel
from jaxdamper.models.coupling import AbstractHost
from jaxdamper.models.flow import orifice_flow, valve_flow
from jaxdamper.models.full import DimensionlessFullModel, FullModel
from jaxdamper.models.qs_valve import QuasiStaticValveModel
from jaxdamper.models.registry import (
    ALGEBRAIC_MODELS,
    DAMPER_MODELS,
    ODE_MODELS,
    damper_model,
    ode_model,
)
from jaxdamper.models.valve_flow import ValveFlowModel

__all__ = [
    "AlgebraicDamper", "BacklashDamper", "algebraic_force", "backlash_force",
    "constant_pressure_force", "critical_velocity", "equivalent_velocity",
    "equivalent_velocity_force", "play_operator", "AbstractDamperModel", "AbstractModel",
    "AbstractPrescribedDamper", "AbstractHost", "CompressibleModel", "orifice_flow",
    "valve_flow", "DimensionlessFullModel", "FullModel", "QuasiStaticValveModel",
    "ALGEBRAIC_MODELS", "DAMPER_MODELS", "ODE_MODELS", "damper_model", "ode_model",
    "ValveFlowModel",
]
