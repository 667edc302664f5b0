"""The one batching engine: metrics of many parameter points in one vmapped, jitted solve per
chunk of a fixed size (the last chunk padded by repeating a point, so every call has one shape
and compiles once).

Everything that evaluates points in batches goes through it: the damper's `batch_metrics`
(Sobol indices, design checks, the figures' maps, the dyno's checks), the sweep's chunk
kernel (`jaxdamper.sweep.chunk`) and the quarter-car's (`jaxdamper.vehicle.sweep`: its sweeps,
`vehicle_batch`, Sobol, design). The engine's parts:

* `vmap_points(point)`: the kernel, `jit(vmap(point))` over per-point values, with the base
  values and the tolerances shared (traced: a new tolerance does not recompile);
* `point_outputs`: one point's stored variables from its metric function: the metrics, their
  forward-mode derivatives `d_<metric>_d_<param>` (`sens_name`) from the same pass, `n_steps`,
  `status`; non-finite values of a successful solve flag `Status.NONFINITE_VALUES` and every
  value of a failed point is NaN;
* `pad_rows`, `run_chunked`, `stored`: padding a chunk to its compiled size, running a batch
  chunk by chunk and collecting it, and the variables' stored types.

A batch reproduces single solves to about 1e-7 relative, not bitwise: vmapped kernels
reassociate floating-point sums, which can move a step acceptance at the margin.
"""

from __future__ import annotations

import dataclasses
from typing import Optional, Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxdamper.inputs import eq41
from jaxdamper.metrics import PeriodMetrics, period_metrics
from jaxdamper.params import ALL_NAMES, REBOUND_FIELDS, Params
from jaxdamper.solve import (
    DEFAULT_ATOL,
    DEFAULT_MAX_STEPS,
    DEFAULT_RTOL,
    ODE_MODELS,
    SEPARATE_VALVE_MODELS,
    as_traced,
    ode_model,
)
from jaxdamper.solver.status import Status

__all__ = ["SolveOptions", "batch_metrics", "point_metrics", "check_names", "with_values",
           "model_for", "vmap_points", "point_outputs", "named_point", "pad_rows",
           "run_chunked", "stored", "sens_name", "STATUS_NONFINITE"]

# the status of a point whose solver succeeded but whose values are not finite
STATUS_NONFINITE = int(Status.NONFINITE_VALUES)


def sens_name(metric: str, param: str) -> str:
    """The variable of ∂metric/∂param: `d_<metric>_d_<param>`."""
    return f"d_{metric}_d_{param}"


# ---- the engine -------------------------------------------------------------------------------


def vmap_points(point):
    """`jit(vmap(point))` for `point(base, values, rtol, atol)`: `values` batched (a pytree of
    `[B]` or `[B, n]` arrays), the base values and tolerances shared."""
    return jax.jit(jax.vmap(point, in_axes=(None, 0, None, None)))


def pad_rows(a, size: int):
    """`a` (first axis: points) padded to `size` points by repeating its last point."""
    a = np.asarray(a)
    return np.concatenate([a, np.repeat(a[-1:], size - a.shape[0], axis=0)])


def run_chunked(call, columns, chunk: int) -> dict:
    """Run `call(chunk_columns) -> {name: [chunk] array}` over `columns` (a dict of arrays, or
    one array, whose first axis is the points) in chunks of `chunk` points, each padded to
    `chunk` (one compiled shape), and collect the results of the real points as numpy
    arrays."""
    cols = columns if isinstance(columns, dict) else {None: columns}
    n = len(next(iter(cols.values())))
    chunk = max(1, min(int(chunk), n))
    parts: dict = {}
    for start in range(0, n, chunk):
        m = min(chunk, n - start)
        part = {k: jnp.asarray(pad_rows(v[start:start + chunk], chunk)) for k, v in cols.items()}
        res = call(part if None not in part else part[None])
        for k, v in res.items():
            parts.setdefault(k, []).append(np.asarray(v)[:m])
    return {k: np.concatenate(v) for k, v in parts.items()}


def stored(out, n: int, variables) -> dict:
    """The first `n` points of the kernel's `out`, as the store keeps them: `n_steps` and
    `status` int64, everything else float64."""
    res = {}
    for k in variables:
        v = np.asarray(out[k])[:n]
        res[k] = v.astype(np.int64) if k in ("n_steps", "status") else v.astype(np.float64)
    return res


def point_outputs(metrics_of, metrics: tuple, sens: tuple, theta0) -> dict:
    """One point's stored variables from `metrics_of(theta) -> ({metric: value}, (n_steps,
    status))`: the metrics, their forward-mode derivatives `d_<metric>_d_<param>` at `theta0`
    when `sens` is given (values from the same pass), `n_steps` and `status`; a point whose
    solver succeeded but whose values are not finite gets `STATUS_NONFINITE`, and every value of
    a failed point is NaN. The damper's and the quarter-car's chunk kernels use it."""
    if sens:
        jac, (main, (n_steps, status)) = _jac_with_value(metrics_of, theta0)
        out = dict(main)
        for i, s in enumerate(sens):
            for m in metrics:
                out[sens_name(m, s)] = jac[m][i]
    else:
        main, (n_steps, status) = metrics_of(())
        out = dict(main)
    finite = jnp.all(jnp.stack([jnp.isfinite(v) for v in out.values()]))
    status = jnp.where((status == 0) & ~finite, STATUS_NONFINITE, status)
    ok = status == 0
    out = {k: jnp.where(ok, v, jnp.nan) for k, v in out.items()}
    out["n_steps"] = n_steps
    out["status"] = status
    return out


def named_point(run, metrics: tuple, sens: tuple):
    """A host kernel's point function (the quarter-car's, the drop test's, the storey's):
    `point(base_vals, grid_vals, rtol, atol)` merges the shared and the batched values by name
    (the parameters of `sens` differentiated), calls `run(vals, rtol, atol)` → a metrics
    dict with `n_steps` and `status`, and returns `point_outputs` of it."""

    def point(base_vals, grid_vals, rtol, atol):
        def metrics_of(theta):
            vals = dict(base_vals)
            vals.update(grid_vals)
            vals.update(zip(sens, theta))
            r = run(vals, rtol, atol)
            return {m: r[m] for m in metrics}, (r["n_steps"], r["status"])

        theta0 = jnp.stack([grid_vals[s] if s in grid_vals
                            else jnp.asarray(base_vals[s], float) for s in sens]) if sens else None
        return point_outputs(metrics_of, metrics, sens, theta0)

    return point


def _jac_with_value(f, theta0):
    """Jacobian of f's first output by forward mode (one jvp per parameter, vmapped), plus the
    primal outputs, in one traced pass."""
    n = theta0.shape[0]
    basis = jnp.eye(n, dtype=theta0.dtype)

    def one_dir(v):
        primal, tangent, aux = jax.jvp(lambda th: f(th), (theta0,), (v,), has_aux=True)
        return primal, tangent, aux

    primal, tangents, aux = jax.vmap(one_dir, out_axes=(None, 0, None))(basis)
    return tangents, (primal, aux)


# ---- the damper's period metrics at a batch of points --------------------------------------


def check_names(wrt: Sequence[str]) -> tuple:
    """Validate parameter names (docs/models.md §1, `ALL_NAMES`); return them as a tuple."""
    names = tuple(wrt)
    if not names:
        raise ValueError("no parameters given: name at least one of " + ", ".join(ALL_NAMES))
    for n in names:
        if n not in ALL_NAMES:
            raise ValueError(f"unknown parameter {n!r}: allowed names are {', '.join(ALL_NAMES)}")
    dup = [n for n in names if names.count(n) > 1]
    if dup:
        raise ValueError(f"parameter {dup[0]!r} is given twice: name each parameter once")
    return names


def with_values(p: Params, names: tuple, values) -> Params:
    """`p` with `names` set to the entries of `values` (shape `[n]`, may be traced)."""
    return p.replace(**{n: values[i] for i, n in enumerate(names)})


# Every numeric field of a Params as a float64 array leaf, so jit traces (not bakes) it.
as_arrays = as_traced


def model_for(model: str, p: Params, names: Sequence[str] = ()):
    """The ODE model object; separate valves when `p.rebound` is set or a `reb_*` is named."""
    if model not in ODE_MODELS:
        raise ValueError(f"model {model!r} has no ODE to differentiate: allowed are "
                         f"{', '.join(ODE_MODELS)}")
    sep = model in SEPARATE_VALVE_MODELS and (p.rebound is not None
                                              or any(n in REBOUND_FIELDS for n in names))
    return ode_model(model, separate_valves=sep)


def _rebound_base(p: Params, names) -> Params:
    # A named rebound-valve field needs a `rebound` valve to exist before tracing.
    return p.with_rebound_valve() if any(n in REBOUND_FIELDS for n in names) else p


@dataclasses.dataclass(frozen=True)
class SolveOptions:
    """How each point is solved: `periods` of the input from rest (the last one is measured),
    diffrax `solver` (None = Tsit5), tolerances, `max_steps`. `n_per_period` is deprecated
    (the metrics are taken by the integration itself, on no output grid): accepted with a
    warning and ignored."""

    periods: float = 2.0
    n_per_period: Optional[int] = None
    solver: Optional[diffrax.AbstractSolver] = None
    rtol: float = DEFAULT_RTOL
    atol: float = DEFAULT_ATOL
    max_steps: int = DEFAULT_MAX_STEPS

    def __post_init__(self):
        if self.n_per_period is not None:
            import warnings

            warnings.warn("SolveOptions: n_per_period is deprecated and ignored (the metrics are "
                          "taken by the integration itself)", DeprecationWarning, stacklevel=3)
            object.__setattr__(self, "n_per_period", None)


def static_options(opts: "SolveOptions") -> "SolveOptions":
    """The part of `opts` that is a compile-time constant (tolerances travel traced)."""
    return dataclasses.replace(opts, rtol=None, atol=None)


def point_metrics(model, base, names, v, drive, opts, adjoint, rtol, atol) -> PeriodMetrics:
    """`period_metrics` at the point `base` with `names` set to `v`."""
    p = with_values(base, names, v)
    return period_metrics(model, p, drive, periods=opts.periods, solver=opts.solver, rtol=rtol,
                          atol=atol, max_steps=opts.max_steps, adjoint=adjoint)


@eqx.filter_jit
def _batch_metrics(model, base, names, values, drive, opts, rtol, atol):
    """Metrics at a batch of points: `values` shape `[B, n]`, one vmapped solve."""
    fn = lambda v: point_metrics(model, base, names, v, drive, opts, None, rtol, atol)
    return jax.vmap(fn)(values)


def batch_metrics(names, values, params: Optional[Params] = None, drive=None, *,
                  model: str = "full", options: Optional[SolveOptions] = None,
                  chunk: int = 64) -> dict:
    """Period metrics at a batch of parameter points (one vmapped, jitted solve per chunk).

    **Arguments:** `names` of the parameters set at each point; `values` shape `[B, n]` (SI);
    `params` the base set (default reference); `chunk` points per vmapped call (the last chunk
    is padded by repeating a point, so every call has the same shape and compiles once).

    **Returns:** dict of numpy arrays of shape `[B]` (the keys of `PeriodMetrics`).
    """
    names = check_names(names)
    opts = options or SolveOptions()
    base = as_arrays(_rebound_base(params if params is not None else Params(), names))
    m = model_for(model, base, names)
    drive = drive if drive is not None else eq41()
    vals = np.asarray(values, dtype=float)
    if vals.ndim != 2 or vals.shape[1] != len(names):
        raise ValueError(f"values must have shape [B, {len(names)}], got {vals.shape}")
    _check_points(names, vals)
    sopts, rtol, atol = static_options(opts), jnp.asarray(opts.rtol), jnp.asarray(opts.atol)
    return run_chunked(lambda part: _batch_metrics(m, base, names, part, drive, sopts, rtol,
                                                   atol), vals, chunk)


def _check_points(names, vals):
    from jaxdamper.params import _RULES, check_value

    for j, n in enumerate(names):
        key = n[4:] if n in REBOUND_FIELDS else n
        check_value(n, vals[:, j], _RULES.get(key, "pos"))
