"""The paper's models, one file per paper section (docs/models.md states the equations).

- `algebraic`: M1–M4, section 2–4.1 (eq 7–12), force laws of the input velocity.
- `flow`: the orifice and valve flow laws (eq 14, 16–17, 29–33).
- `valve_flow`: M5, quasi-static valve flow, incompressible oil (section 4.2, eq 13–22).
- `compressible`: M6, compressible oil, no valve (section 4.3, eq 23–35).
- `full`: M7, compressible oil with valve dynamics (section 4.4, eq 36–40).
- `seat`: the valve seat in the right-hand side (the landings are the solver's,
  `jaxdamper.solver`).
"""

from jaxdamper.models.algebraic import (
    algebraic_force,
    backlash_force,
    constant_pressure_force,
    critical_velocity,
    equivalent_velocity,
    equivalent_velocity_force,
    play_operator,
)
from jaxdamper.models.compressible import CompressibleModel
from jaxdamper.models.flow import orifice_flow, valve_flow
from jaxdamper.models.full import DimensionlessFullModel, FullModel
from jaxdamper.models.valve_flow import ValveFlowModel

__all__ = [
    "algebraic_force", "backlash_force", "constant_pressure_force", "critical_velocity",
    "equivalent_velocity", "equivalent_velocity_force", "play_operator", "CompressibleModel",
    "orifice_flow", "valve_flow", "DimensionlessFullModel", "FullModel", "ValveFlowModel",
]
