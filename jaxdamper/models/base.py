"""The model protocol, written down: what a damper model, and anything the solver integrates,
must provide (docs/architecture.md, "Adding a model").

Three abstract `equinox.Module` families, like diffrax's `AbstractSolver`/`AbstractTerm`
(an abstract attribute may be implemented by a field, a property or a class attribute;
a subclass that misses one cannot be instantiated):

* `AbstractModel`: anything `jaxdamper.solve.solve_ode` integrates — a state vector, its
  right-hand side, its output columns, and the valve seats inside it (indices of each valve's
  scaled travel and speed, for `jaxdamper.solver.SeatedSolver`). The quarter-car
  (`jaxdamper.vehicle.QuarterCar`), the force-driven hosts (`jaxdamper.hosts`) and the
  dimensionless M7 (`DimensionlessFullModel`) are models of this family.
* `AbstractDamperModel`: the damper's physics as a function of the piston kinematics
  `kin = (y, ẏ, ÿ)`, whoever supplies them: its own states' derivative `damper_rhs`, the force
  `damper_force` (affine in ÿ: the inertia term m·ÿ), the valve lifts. A host (a vehicle, a
  landing gear, a storey) embeds one and supplies `kin` from its own states. The algebraic
  laws M1–M3 and the backlash M4 (`jaxdamper.models.algebraic`) are dampers of this family
  only: `simulate` evaluates them in closed form under a prescribed input.
* `AbstractPrescribedDamper`: a damper under a prescribed input `args.drive(t)` — both of the
  above, with `rhs` written once here (`prescribed_rhs`: the damper's states, plus the work
  done by the input W = ∫F·ẏ dt in units of f·ν, docs/models.md §5, as the last state). M5
  `ValveFlowModel`, M6 `CompressibleModel`, M7 `FullModel` and the quasi-static valve
  `QuasiStaticValveModel` are of this family; `period_metrics`, sweeps, the dyno, fits and
  designs take any of them (`jaxdamper.models.registry`: one name for each).

States are scaled so that one absolute tolerance suits every component (docs/models.md). A
model's `args` (`make_args`) is a pytree of traced values: parameters travel as arguments,
never as closures, so a new parameter value does not recompile.
"""

import abc

import equinox as eqx
import jax.numpy as jnp
from equinox import AbstractVar


class AbstractModel(eqx.Module):
    """What the solver core integrates (module docstring).

    **Attributes:** `name` (the model's name), `n_state` (length of the state vector),
    `seats` (tuple of `(travel_index, speed_index)` pairs, one per valve; `()` without a
    valve), `columns` (the output columns of a trajectory, docs/cli.md)."""

    name: AbstractVar[str]
    n_state: AbstractVar[int]
    seats: AbstractVar[tuple]
    columns: AbstractVar[tuple]

    @abc.abstractmethod
    def make_args(self, *args, **kwargs):
        """The traced argument pytree of a solve (parameters, input, derived scales)."""

    @abc.abstractmethod
    def initial_state(self, args):
        """The state at t0 (at rest), shape `[n_state]`."""

    @abc.abstractmethod
    def rhs(self, t, s, args):
        """ds/dt at time t (a diffrax `ODETerm` vector field)."""

    @abc.abstractmethod
    def outputs(self, t, s, args) -> dict:
        """The output columns at one time (scalars keyed by `columns`, plus extras)."""

    def columns_for(self, args) -> tuple:
        """The columns for these `args` (a model with optional terms adds theirs)."""
        return self.columns


class AbstractDamperModel(eqx.Module):
    """A damper's physics as a function of the piston kinematics (module docstring).

    **Attributes:** `name`, `n_state` (its own states plus one: the work state of a prescribed
    input, which a host keeps itself), `seats` (indices into its own states)."""

    name: AbstractVar[str]
    n_state: AbstractVar[int]
    seats: AbstractVar[tuple]

    @abc.abstractmethod
    def make_args(self, params, drive):
        """`args` for `params` (a `jaxdamper.Params`) and the input `drive` (None in a host)."""

    def initial_state(self, args):
        """The states at rest (zeros; a model with a thermal state starts it at 1)."""
        return jnp.zeros(self.n_state)

    @abc.abstractmethod
    def damper_rhs(self, t, sd, args, kin):
        """Derivative of the damper's own states `sd` for the piston kinematics
        `kin = (y, ẏ, ÿ)` [m, m/s, m/s²]."""

    @abc.abstractmethod
    def damper_force(self, t, sd, args, kin):
        """The damper force F [N] (compression positive), affine in ÿ."""

    @abc.abstractmethod
    def valve_lifts(self, sd, args) -> tuple:
        """Each valve's lift X [m] (`()` without a valve)."""


class AbstractPrescribedDamper(AbstractDamperModel, AbstractModel):
    """A damper under a prescribed input `args.drive(t)` (module docstring): `rhs` is
    `prescribed_rhs`; a subclass writes `make_args`, `initial_state`, `damper_rhs`,
    `damper_force`, `valve_lifts`, `outputs` and `columns`. Its `args` carry `drive` and
    `work_scale` (f·ν, the unit of the work state)."""

    def rhs(self, t, s, args):
        return prescribed_rhs(self, t, s, args)


def prescribed_rhs(model, t, s, args):
    """`[damper_rhs, F·ẏ/(f·ν)]` at time `t` for the input `args.drive`: the damper's states'
    derivative and the work done by the input, in units of f·ν (docs/models.md §5)."""
    kin = args.drive(t)
    ds = model.damper_rhs(t, s, args, kin)
    force = model.damper_force(t, s, args, kin)
    return jnp.concatenate([ds, (force * kin[1] / args.work_scale)[None]])
