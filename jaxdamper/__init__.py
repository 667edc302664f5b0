"""jaxdamper: differentiable simulation of hydraulic dampers with a blow-off valve.

The physics runs in float64: importing jaxdamper enables `jax_enable_x64`.
"""

import jax

jax.config.update("jax_enable_x64", True)

from ._algebraic import algebraic_force as algebraic_force  # noqa: E402
from ._algebraic import backlash_force as backlash_force
from ._algebraic import constant_pressure_force as constant_pressure_force
from ._algebraic import critical_velocity as critical_velocity
from ._algebraic import equivalent_velocity as equivalent_velocity
from ._algebraic import equivalent_velocity_force as equivalent_velocity_force
from ._algebraic import play_operator as play_operator
from ._compressible import CompressibleModel as CompressibleModel  # noqa: E402
from ._flow import orifice_flow as orifice_flow  # noqa: E402
from ._flow import valve_flow as valve_flow
from ._full import DimensionlessFullModel as DimensionlessFullModel  # noqa: E402
from ._full import FullModel as FullModel
from ._groups import DimensionlessParams as DimensionlessParams  # noqa: E402
from ._groups import Scales as Scales
from ._groups import dimensionless as dimensionless
from ._groups import groups_dict as groups_dict
from ._groups import scales as scales
from ._inputs import Harmonic as Harmonic  # noqa: E402
from ._inputs import Sampled as Sampled
from ._inputs import eq41 as eq41
from ._inputs import parse_input as parse_input
from ._inputs import read_csv as read_csv
from ._inputs import sine as sine
from ._metrics import METRICS as METRICS  # noqa: E402
from ._metrics import period_metrics as period_metrics
from ._params import ALL_NAMES as ALL_NAMES  # noqa: E402
from ._params import Params as Params
from ._params import ValveParams as ValveParams
from ._params import params_as_dict as params_as_dict
from ._params import params_from_mapping as params_from_mapping
from ._seat import SeatedSolver as SeatedSolver  # noqa: E402
from ._solve import MODELS as MODELS  # noqa: E402
from ._solve import Trajectory as Trajectory
from ._solve import simulate as simulate
from ._solve import simulate_dimensionless as simulate_dimensionless
from ._solve import solve_ode as solve_ode
from ._sweep import SweepConfig as SweepConfig  # noqa: E402
from ._sweep import load_config as load_config
from ._sweep import run_chunk as run_chunk
from ._sweep import run_sweep as run_sweep
from ._valve_flow import ValveFlowModel as ValveFlowModel  # noqa: E402

__version__ = "0.1.0"
