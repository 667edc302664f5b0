"""The one batching engine: period metrics (`jaxdamper.metrics.period_metrics`) of many
parameter points in one vmapped, jitted solve per chunk. Sweeps (`jaxdamper.sweep`), Sobol indices,
design checks and the figures' maps all evaluate batches through `point_metrics` /
`batch_metrics`; the sweep adds forward-mode sensitivities and NaN-masking of failed points on
top of the same per-point function.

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
from jaxdamper.metrics import period_metrics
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

__all__ = ["SolveOptions", "batch_metrics", "point_metrics", "check_names", "with_values",
           "model_for"]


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


def point_metrics(model, base, names, v, drive, opts, adjoint, rtol, atol):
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

    **Returns:** dict of numpy arrays of shape `[B]` (the keys of `period_metrics`).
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
    out = {}
    chunk = max(1, min(int(chunk), vals.shape[0]))
    for start in range(0, vals.shape[0], chunk):
        part = vals[start:start + chunk]
        pad = chunk - part.shape[0]
        if pad:
            part = np.concatenate([part, np.repeat(part[-1:], pad, axis=0)])
        res = _batch_metrics(m, base, names, jnp.asarray(part), drive, static_options(opts),
                             jnp.asarray(opts.rtol), jnp.asarray(opts.atol))
        for k, v in res.items():
            out.setdefault(k, []).append(np.asarray(v)[:chunk - pad])
    return {k: np.concatenate(v) for k, v in out.items()}


def _check_points(names, vals):
    from jaxdamper.params import _RULES, check_value

    for j, n in enumerate(names):
        key = n[4:] if n in REBOUND_FIELDS else n
        check_value(n, vals[:, j], _RULES.get(key, "pos"))
