"""The solver: diffrax solvers and step-size control for dampers whose valves land on seats.

Apart from the models (which only write right-hand sides) and from the metrics (which ride
along as a monitor), like diffrax's solvers apart from its terms:

- `tsit5`: `Tsit5Unrolled`, diffrax's Tsit5 with its stage loop written out (cheaper per step).
- `seated`: `SeatedSolver`, any diffrax solver with inelastic (or restituting) valve landings
  located by step rejection, and the monitor hook that takes metrics from the integration.
- `landing`: `LandingController`, the PID controller with landings aimed by secant.
- `status`: `Status`, jaxdamper's own codes for how a solve ended.
- `choice`: the solver and adjoint strategies a solve is configured with (by name, defaults).
"""

from jaxdamper.solver.choice import (
    ADJOINTS,
    SOLVER_NAMES,
    Adjoint,
    adjoint_by_name,
    default_solver,
    solver_by_name,
    solver_for_adjoint,
)
from jaxdamper.solver.landing import LandingController
from jaxdamper.solver.seated import BOUNCE_MIN, SeatedSolver, seat_restitution
from jaxdamper.solver.status import Status, status_code
from jaxdamper.solver.tsit5 import Tsit5Unrolled

__all__ = ["ADJOINTS", "SOLVER_NAMES", "Adjoint", "adjoint_by_name", "default_solver",
           "solver_by_name", "solver_for_adjoint", "LandingController", "BOUNCE_MIN",
           "SeatedSolver", "seat_restitution", "Status", "status_code", "Tsit5Unrolled"]
