"""The damper in a vehicle: a quarter-car with any damper model inside (docs/models.md §8), ISO 8608
roads, the ISO 2631-1 Wk weighting and ride/road-holding metrics (docs/vehicle.md).

- `quarter_car`: `VehicleParams`, the coupled model `QuarterCar`, damper adapters.
- `roads`: ISO 8608 random profiles, bump, sine, measured (CSV) roads; `parse_road`.
- `iso2631`: the Wk frequency weighting as ODE states, its analogue gain.
- `metrics`: `vehicle_metrics` (pure, differentiable), `VEHICLE_METRICS`.
- `simulate`: `simulate_vehicle`, one run with columns and metrics.
- `sweep`: `model = "quarter-car"` sweep configs, `vehicle_batch` (a batch of points).
- `sensitivity`: `vehicle_sensitivity` (forward mode + finite-difference check).
- `sobol`: `vehicle_sobol`, Sobol indices (`model = "quarter-car"` in Sobol configs).
- `design`: gradient design for comfort under road-holding and travel limits.
"""

from jaxdamper.vehicle.design import VehicleDesignProblem as VehicleDesignProblem
from jaxdamper.vehicle.design import optimise_vehicle_design as optimise_vehicle_design
from jaxdamper.vehicle.design import optimize_vehicle_design as optimize_vehicle_design
from jaxdamper.vehicle.iso2631 import WK_TABLE as WK_TABLE
from jaxdamper.vehicle.iso2631 import wk_gain as wk_gain
from jaxdamper.vehicle.metrics import VEHICLE_METRICS as VEHICLE_METRICS
from jaxdamper.vehicle.metrics import vehicle_metrics as vehicle_metrics
from jaxdamper.vehicle.quarter_car import DAMPER_MODELS as DAMPER_MODELS
from jaxdamper.vehicle.quarter_car import VEHICLE_FIELDS as VEHICLE_FIELDS
from jaxdamper.vehicle.quarter_car import QuarterCar as QuarterCar
from jaxdamper.vehicle.quarter_car import VehicleParams as VehicleParams
from jaxdamper.vehicle.quarter_car import quarter_car as quarter_car
from jaxdamper.vehicle.roads import iso8608_road as iso8608_road
from jaxdamper.vehicle.roads import parse_road as parse_road
from jaxdamper.vehicle.sensitivity import vehicle_sensitivity as vehicle_sensitivity
from jaxdamper.vehicle.simulate import VehicleRun as VehicleRun
from jaxdamper.vehicle.simulate import simulate_vehicle as simulate_vehicle
from jaxdamper.vehicle.sobol import vehicle_sobol as vehicle_sobol
from jaxdamper.vehicle.sweep import VehicleSweepConfig as VehicleSweepConfig
from jaxdamper.vehicle.sweep import vehicle_batch as vehicle_batch

__all__ = ["WK_TABLE", "wk_gain", "VEHICLE_METRICS", "vehicle_metrics", "DAMPER_MODELS",
           "VEHICLE_FIELDS", "QuarterCar", "VehicleParams", "quarter_car", "iso8608_road",
           "parse_road", "VehicleRun", "simulate_vehicle", "VehicleSweepConfig", "vehicle_batch",
           "vehicle_sensitivity", "vehicle_sobol", "VehicleDesignProblem",
           "optimize_vehicle_design"]
