"""jaxdamper: differentiable simulation of hydraulic dampers with a blow-off valve.

The physics runs in float64: importing jaxdamper enables `jax_enable_x64`.
"""

from jaxdamper import _startup_signals

_startup_signals.install()  # before JAX's seconds of import: the program's Ctrl-C is one line
if _startup_signals.is_program():
    # the program keeps its kernels on disk (`jaxdamper.cli._persistent_caches`): equinox's
    # runtime checks must be NaN, not host callbacks (which no cache keeps), and equinox reads
    # this when it is imported
    import os as _os

    _os.environ.setdefault("EQX_ON_ERROR", "nan")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from jaxdamper.derivatives import SolveOptions as SolveOptions  # noqa: E402
from jaxdamper.derivatives import sensitivity as sensitivity
from jaxdamper.derivatives import sensitivity_batch as sensitivity_batch
from jaxdamper.design import optimum as optimum  # noqa: E402
from jaxdamper.design import work_per_cycle as work_per_cycle
from jaxdamper.dyno import DynoCurve as DynoCurve  # noqa: E402
from jaxdamper.dyno import dyno_curve as dyno_curve
from jaxdamper.extensions import register_hosts as _register_hosts  # noqa: E402
from jaxdamper.figures import figure_data as figure_data  # noqa: E402
from jaxdamper.figures import make_figures as make_figures
from jaxdamper.groups import DimensionlessParams as DimensionlessParams  # noqa: E402
from jaxdamper.groups import Scales as Scales
from jaxdamper.groups import dimensionless as dimensionless
from jaxdamper.groups import groups_dict as groups_dict
from jaxdamper.groups import scales as scales
from jaxdamper.inputs import Harmonic as Harmonic  # noqa: E402
from jaxdamper.inputs import Sampled as Sampled
from jaxdamper.inputs import eq41 as eq41
from jaxdamper.inputs import parse_input as parse_input
from jaxdamper.inputs import read_csv as read_csv
from jaxdamper.inputs import sine as sine
from jaxdamper.metrics import METRICS as METRICS  # noqa: E402
from jaxdamper.metrics import PeriodMetrics as PeriodMetrics
from jaxdamper.metrics import period_metrics as period_metrics
from jaxdamper.models.algebraic import algebraic_force as algebraic_force  # noqa: E402
from jaxdamper.models.algebraic import backlash_force as backlash_force
from jaxdamper.models.algebraic import constant_pressure_force as constant_pressure_force
from jaxdamper.models.algebraic import critical_velocity as critical_velocity
from jaxdamper.models.algebraic import equivalent_velocity as equivalent_velocity
from jaxdamper.models.algebraic import equivalent_velocity_force as equivalent_velocity_force
from jaxdamper.models.algebraic import play_operator as play_operator
from jaxdamper.models.base import AbstractDamperModel as AbstractDamperModel  # noqa: E402
from jaxdamper.models.base import AbstractModel as AbstractModel
from jaxdamper.models.base import AbstractPrescribedDamper as AbstractPrescribedDamper
from jaxdamper.models.compressible import CompressibleModel as CompressibleModel  # noqa: E402
from jaxdamper.models.flow import orifice_flow as orifice_flow  # noqa: E402
from jaxdamper.models.flow import valve_flow as valve_flow
from jaxdamper.models.full import DimensionlessFullModel as DimensionlessFullModel  # noqa: E402
from jaxdamper.models.full import FullModel as FullModel
from jaxdamper.models.qs_valve import QuasiStaticValveModel as QuasiStaticValveModel  # noqa: E402
from jaxdamper.models.registry import damper_model as damper_model  # noqa: E402
from jaxdamper.models.valve_flow import ValveFlowModel as ValveFlowModel  # noqa: E402
from jaxdamper.params import ALL_NAMES as ALL_NAMES  # noqa: E402
from jaxdamper.params import Params as Params
from jaxdamper.params import ValveParams as ValveParams
from jaxdamper.params import params_as_dict as params_as_dict
from jaxdamper.params import params_from_mapping as params_from_mapping
from jaxdamper.solve import MODELS as MODELS  # noqa: E402
from jaxdamper.solve import Trajectory as Trajectory
from jaxdamper.solve import simulate as simulate
from jaxdamper.solve import simulate_dimensionless as simulate_dimensionless
from jaxdamper.solve import solve_ode as solve_ode
from jaxdamper.solver import SeatedSolver as SeatedSolver  # noqa: E402
from jaxdamper.solver import Status as Status
from jaxdamper.sweep import SweepConfig as SweepConfig  # noqa: E402
from jaxdamper.sweep import SweepSummary as SweepSummary
from jaxdamper.sweep import load_config as load_config
from jaxdamper.sweep import open_dataset as open_dataset
from jaxdamper.sweep import run_chunk as run_chunk
from jaxdamper.sweep import run_sweep as run_sweep
from jaxdamper.sweep import run_sweep_distributed as run_sweep_distributed
from jaxdamper.vehicle import VehicleParams as VehicleParams  # noqa: E402
from jaxdamper.vehicle import simulate_vehicle as simulate_vehicle
from jaxdamper.vehicle import vehicle_metrics as vehicle_metrics

_register_hosts()  # the quarter-car with the sweep, sensitivity and Sobol engines

try:  # the installed distribution's version (pyproject.toml is the one source)
    from importlib.metadata import PackageNotFoundError as _PNF
    from importlib.metadata import version as _version

    __version__ = _version("jaxdamper")
except _PNF:  # pragma: no cover - running from a source tree that was never installed
    __version__ = "0.0.0+unknown"
