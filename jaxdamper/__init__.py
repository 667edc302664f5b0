"""jaxdamper: differentiable simulation of hydraulic dampers with a blow-off valve.

The physics runs in float64: importing jaxdamper enables `jax_enable_x64`.
"""

import jax

jax.config.update("jax_enable_x64", True)

from ._algebraic import (  # noqa: E402
    algebraic_force as algebraic_force,
    backlash_force as backlash_force,
    constant_pressure_force as constant_pressure_force,
    critical_velocity as critical_velocity,
    equivalent_velocity as equivalent_velocity,
    equivalent_velocity_force as equivalent_velocity_force,
    play_operator as play_operator,
)
from ._compressible import CompressibleModel as CompressibleModel  # noqa: E402
from ._flow import orifice_flow as orifice_flow, valve_flow as valve_flow  # noqa: E402
from ._full import (  # noqa: E402
    DimensionlessFullModel as DimensionlessFullModel,
    FullModel as FullModel,
)
from ._groups import (  # noqa: E402
    DimensionlessParams as DimensionlessParams,
    Scales as Scales,
    dimensionless as dimensionless,
    groups_dict as groups_dict,
    scales as scales,
)
from ._inputs import (  # noqa: E402
    Harmonic as Harmonic,
    Sampled as Sampled,
    eq41 as eq41,
    parse_input as parse_input,
    read_csv as read_csv,
    sine as sine,
)
from ._params import (  # noqa: E402
    ALL_NAMES as ALL_NAMES,
    Params as Params,
    ValveParams as ValveParams,
    params_as_dict as params_as_dict,
    params_from_mapping as params_from_mapping,
)
from ._seat import SeatedSolver as SeatedSolver  # noqa: E402
from ._solve import (  # noqa: E402
    MODELS as MODELS,
    Trajectory as Trajectory,
    simulate as simulate,
    simulate_dimensionless as simulate_dimensionless,
    solve_ode as solve_ode,
)
from ._valve_flow import ValveFlowModel as ValveFlowModel  # noqa: E402

__version__ = "0.1.0"
