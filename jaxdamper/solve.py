"""Solving a model over an input: the one place where diffrax is called.

`solve_ode` is the jitted, vmappable core: it takes a model object (static), its `args`
pytree (parameters and input, traced), the save times, a solver and tolerances (traced, so a
change of tolerance does not recompile) and returns the saved states, the derived output
columns and the solver statistics. `simulate` is the public entry point: it checks its
arguments, picks the model, builds the save grid and returns a `Trajectory`.
"""

from __future__ import annotations

import dataclasses
from typing import Optional

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxdamper._atomic import atomic_path
from jaxdamper.groups import DimensionlessParams, dimensionless
from jaxdamper.inputs import Drive, eq41
from jaxdamper.models import algebraic as alg
from jaxdamper.models.full import DimensionlessFullModel
from jaxdamper.models.registry import (  # noqa: F401 (the names callers import here)
    ALGEBRAIC_MODELS,
    DAMPER_MODELS,
    ODE_MODELS,
    SEPARATE_VALVE_MODELS,
    ode_model,
)
from jaxdamper.params import Params
from jaxdamper.solver import LandingController, SeatedSolver
from jaxdamper.solver.choice import (  # noqa: F401 (the names configs and the CLI import here)
    DEFAULT_SOLVER,
    SOLVER_NAMES,
    default_solver,
    solver_by_name,
    solver_for_adjoint,
)
from jaxdamper.solver.status import status_code

MODELS = DAMPER_MODELS  # every model `simulate` runs by name (`jaxdamper.models.registry`)

DEFAULT_RTOL = 1e-6
DEFAULT_ATOL = 1e-8
DEFAULT_MAX_STEPS = 200_000


def step_controller(model, rtol, atol, dtmax=None):
    """The step-size control of a solve: diffrax's PID controller on the scaled states, with
    the valve landings located by secant where the model has seats (`LandingController`)."""
    controller = diffrax.PIDController(rtol=rtol, atol=atol, dtmax=dtmax)
    return LandingController(controller, model.seats) if model.seats else controller


def solve_ode(model, args, ts, solver, rtol, atol, max_steps: int = DEFAULT_MAX_STEPS,
              adjoint: Optional[diffrax.AbstractAdjoint] = None, t0=None, y0=None,
              dtmax=None):
    """Integrate `model` with `args` from `t0` (default `ts[0]`) and save at `ts`, starting
    from the state `y0` (default: the model's initial state, at rest). `dtmax`: a largest step
    (None: unbounded), e.g. so that a vehicle at rest cannot step over a bump
    (`jaxdamper.vehicle.solve`).

    Python numbers inside `args` (a `Params` built from floats) are turned into float64
    arrays first: `eqx.filter_jit` would treat them as static and recompile for every new
    parameter value. See `_solve_ode` for the returned values.
    """
    args = as_traced(args)
    dtmax = None if dtmax is None else jnp.asarray(dtmax, dtype=jnp.float64)
    return _solve_ode(model, args, ts, solver, rtol, atol, max_steps, adjoint, t0, y0, dtmax)


def as_traced(tree):
    """Replace Python floats/ints in a pytree by float64 arrays (so jit traces, not bakes, them)."""
    return jax.tree_util.tree_map(
        lambda x: jnp.asarray(x, dtype=jnp.float64)
        if isinstance(x, (float, int)) and not isinstance(x, bool) else x, tree)


@eqx.filter_jit
def _solve_ode(model, args, ts, solver, rtol, atol, max_steps: int = DEFAULT_MAX_STEPS,
               adjoint: Optional[diffrax.AbstractAdjoint] = None, t0=None, y0=None,
               dtmax=None):
    """Integrate `model` with `args` from `t0` (default `ts[0]`) and state `y0` (default the
    model's initial state) and save at `ts` (shape `[n]`, increasing, within [t0, ts[-1]]).

    **Returns:** `(states [n, n_state], outputs dict of [n] arrays, stats dict)` where stats
    has `n_steps` (accepted), `n_rejected` and `result` (a `jaxdamper.solver.Status` code,
    0 = success).
    Never raises on solver failure (`throw=False`): check `stats["result"]`.
    """
    solver, adjoint = solver_for_adjoint(solver, adjoint)
    solver = SeatedSolver(solver, seats=model.seats) if model.seats else solver
    controller = step_controller(model, rtol, atol, dtmax)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(model.rhs), solver, t0=ts[0] if t0 is None else t0, t1=ts[-1],
        dt0=None if dtmax is None else jnp.minimum(dtmax, 1e-4),
        y0=model.initial_state(args) if y0 is None else y0, args=args,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=controller, max_steps=max_steps, throw=False, adjoint=adjoint,
    )
    states = sol.ys
    outputs = jax.vmap(model.outputs, in_axes=(0, 0, None))(ts, states, args)
    stats = dict(n_steps=sol.stats["num_accepted_steps"],
                 n_rejected=sol.stats["num_rejected_steps"],
                 result=status_code(sol.result))
    return states, outputs, stats


@dataclasses.dataclass
class Trajectory:
    """A simulated run: output columns (SI, or dimensionless for eq 39/40) and solver stats.

    **Attributes:** `model` name; `data` dict of 1-D numpy arrays keyed by the CSV column
    names of docs/cli.md (plus `work`, the cumulative work done by the input [J], for ODE
    models); `n_steps`, `n_rejected`, `status` (0 = success).
    """

    model: str
    data: dict
    columns: tuple
    n_steps: int = 0
    n_rejected: int = 0
    status: int = 0

    def __getitem__(self, key):
        return self.data[key]

    def to_csv(self, path: str, meta: Optional[dict] = None) -> None:
        """Write the contract's columns, header row first (atomically: temp file + rename).
        With `meta` (e.g. `jaxdamper.provenance.provenance(config)`), also write it as JSON to
        the sidecar `PATH.meta.json`, so the CSV itself stays a plain header-and-rows file."""
        arr = np.column_stack([np.asarray(self.data[c], dtype=float) for c in self.columns])
        with atomic_path(path) as tmp:
            np.savetxt(tmp, arr, delimiter=",", header=",".join(self.columns), comments="",
                       fmt="%.10g")
        if meta is not None:
            import json

            with atomic_path(path + ".meta.json") as tmp:
                with open(tmp, "w") as fh:
                    json.dump(meta, fh, indent=1, default=str)


def padded_length(n: int) -> int:
    """The length a recording's knots, save instants and residuals are padded to in a fit or
    prediction (`jaxdamper.calibration.fit`), with the last instant repeated: the next power
    of two from 256 to 4,096, above it the next multiple of an eighth of the power of two
    below (at most 12.5 % more points). Recordings of similar length then share a compiled
    kernel — in the process and from the persistent compilation cache — instead of compiling
    their own (issue 21: 3–7 s each). The solve ends at the last sample as before; each added
    instant costs an interpolation. (`simulate` does not pad: across the test suite's
    simulate grids, measured, it saved 1 compile of 45.)"""
    n = int(n)
    if n <= 4096:
        return max(256, 1 << (n - 1).bit_length())
    step = 1 << (n.bit_length() - 4)
    return -(-n // step) * step


def padded_times(ts, n: int):
    """`ts` (a concrete 1-D array) extended to `n` instants by repeating its last."""
    ts = np.asarray(ts, float)
    return np.concatenate([ts, np.full(n - ts.size, ts[-1])])


def save_times(t_end: float, n_save: int, t0: float = 0.0) -> jax.Array:
    """`n_save` times evenly spaced from t0 to t_end inclusive."""
    if not (np.isfinite(t_end) and t_end > t0):
        raise ValueError(f"t_end={t_end!r} is invalid: must be a finite time > {t0} s")
    if int(n_save) != n_save or n_save < 2:
        raise ValueError(f"n_save={n_save!r} is invalid: must be an integer >= 2")
    return jnp.linspace(t0, t_end, int(n_save))


def _input_save_times(drive, t_end, periods, n_save):
    """Save grid for an input: harmonic inputs start at 0 and default to two periods; sampled
    (test-rig) inputs start at their first sample and default to the whole record."""
    if t_end is not None and periods is not None:
        raise ValueError("give t_end or periods, not both")
    if periods is not None and not (np.isfinite(periods) and periods > 0):
        raise ValueError(f"periods={periods!r} is invalid: must be a number > 0")
    sampled = hasattr(drive, "coef")
    t0 = float(drive.t[0]) if sampled else 0.0
    if t_end is None:
        n_per = periods if periods is not None else (1.0 if sampled else 2.0)
        t_end = t0 + n_per * drive.period
    return save_times(float(t_end), n_save, t0)


def _check_tolerances(rtol, atol):
    for name, v in (("rtol", rtol), ("atol", atol)):
        if not (np.isfinite(v) and 0 < v < 1):
            raise ValueError(f"{name}={v!r} is invalid: must be a number in (0, 1)")


def simulate(params: Optional[Params] = None, drive: Optional[Drive] = None, *,
             model: str = "full", t_end: Optional[float] = None, periods: Optional[float] = None,
             n_save: int = 2001, solver: Optional[diffrax.AbstractSolver] = None,
             rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
             max_steps: int = DEFAULT_MAX_STEPS, separate_valves: Optional[bool] = None
             ) -> Trajectory:
    """Simulate one damper over an input.

    **Arguments:**
    - `params`: physical parameters (default: the reference set).
    - `drive`: displacement input (default: eq 41).
    - `model`: a name of `jaxdamper.models.registry`: `full`, `compressible`, `valve-flow`,
      `quasi-static-valve`, `algebraic`, `constant-pressure`, `equivalent-velocity`,
      `backlash`.
    - `t_end` [s] or `periods` of the input (default: two periods).
    - `n_save`: samples from 0 to t_end inclusive.
    - `solver`: a diffrax solver (default Tsit5; pass `diffrax.Kvaerno5()` for stiff points).
    - `rtol`, `atol`: tolerances on the scaled states (see `models/full.py`).
    - `separate_valves`: separate compression/rebound valves (`full`, `quasi-static-valve`;
      default: when `params.rebound` is set).

    **Returns:** a `Trajectory`.
    """
    p = params if params is not None else Params()
    drive = drive if drive is not None else eq41()
    if model not in MODELS:
        raise ValueError(f"unknown model {model!r}: allowed are {', '.join(MODELS)}")
    ts = _input_save_times(drive, t_end, periods, n_save)
    _check_tolerances(rtol, atol)

    if model in ALGEBRAIC_MODELS:
        data, cols = algebraic_trajectory(model, p, drive, ts)
        return Trajectory(model=model, data=data, columns=cols)

    sep = (p.rebound is not None) if separate_valves is None else bool(separate_valves)
    m = ode_model(model, separate_valves=sep)
    return _trajectory(model, m, m.make_args(p, drive), ts, solver, rtol, atol, max_steps)


def _trajectory(name, m, args, ts, solver, rtol, atol, max_steps) -> Trajectory:
    """Solve ODE model `m` on the save grid `ts` and wrap the result as a `Trajectory`."""
    solver = solver if solver is not None else default_solver()
    _, out, stats = solve_ode(m, args, ts, solver, jnp.asarray(rtol), jnp.asarray(atol),
                              int(max_steps))
    data = {k: np.asarray(v) for k, v in out.items()}
    # the §10 terms' extra columns (docs/models.md §10), when they are on
    columns = m.columns_for(args) if hasattr(m, "columns_for") else m.columns
    return Trajectory(model=name, data=data, columns=columns, n_steps=int(stats["n_steps"]),
                      n_rejected=int(stats["n_rejected"]), status=int(stats["result"]))


@jax.jit
def _algebraic_columns(p: Params, drive, ts, which: int):
    y, v, a = jax.vmap(drive)(ts)
    c = alg.m1_coefficients(p)
    m1 = alg.algebraic_force(v, a, **c)
    m2 = alg.constant_pressure_force(v, a, **c, d1_bypass=p.d1_bypass, f_crit=p.critical_force)
    bypass = dict(d1_bypass=p.d1_bypass, d2_bypass=p.d2_bypass, f_crit=p.critical_force)
    ve = alg.equivalent_velocity(v, d1=p.d1, d2=p.d2, d3=p.d3, **bypass)
    m3 = alg.equivalent_velocity_force(v, a, **c, **bypass)
    m4, x, xdot = alg.backlash_force(y, v, a, half_width=p.backlash, **c)
    force = jnp.stack([m1, m2, m3, m4])[which]
    return dict(t=ts, y=y, ydot=v, force=force, v_e=ve, q_bypass=p.A * (v - ve), x=x, xdot=xdot)


def algebraic_trajectory(model: str, p: Params, drive, ts):
    """Columns of the algebraic models M1–M4 on the save grid `ts`."""
    which = ALGEBRAIC_MODELS.index(model)
    out = {k: np.asarray(v) for k, v in _algebraic_columns(p, drive, ts, which).items()}
    cols = {"algebraic": ("t", "y", "ydot", "force"),
            "constant-pressure": ("t", "y", "ydot", "force"),
            "equivalent-velocity": ("t", "y", "ydot", "force", "v_e", "q_bypass"),
            "backlash": ("t", "y", "ydot", "force", "x", "xdot")}[model]
    return out, cols


def simulate_dimensionless(groups: Optional[DimensionlessParams] = None,
                           drive: Optional[Drive] = None, *, tau_end: Optional[float] = None,
                           periods: Optional[float] = None, n_save: int = 2001,
                           solver: Optional[diffrax.AbstractSolver] = None,
                           rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
                           max_steps: int = DEFAULT_MAX_STEPS) -> Trajectory:
    """Run eq 39/40 directly on the groups c1…c5; the physical input is scaled by T and ν.

    Columns `tau, Y, dY, G, Z, H, dH` (dimensionless). Default groups: the reference set's.
    """
    g = groups if groups is not None else dimensionless(Params())
    drive = drive if drive is not None else eq41()
    if tau_end is None:
        n_per = 2.0 if periods is None else periods
        tau_end = n_per * drive.period / float(g.T)
    ts = save_times(float(tau_end), n_save)
    _check_tolerances(rtol, atol)
    m = DimensionlessFullModel()
    return _trajectory("full-dimensionless", m, m.make_args(g, drive), ts, solver, rtol, atol,
                       max_steps)
