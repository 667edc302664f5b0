"""The jitted chunk kernel: chunk `i` of a sweep, solved by one vmapped, jitted call.

`run_chunk(config, i)` solves the points `config.chunk_points(i)` with one vmapped, jitted call
of `period_metrics` (compiled once per process and chunk shape/solver), built from the
batching engine's parts (`jaxdamper.batch`: `vmap_points`, `point_outputs`, `pad_rows`).
The grid's parameters, the sensitivities' parameters and the tolerances are traced
arguments; the sweep's fixed parameters (`[base]` over the reference set) are compiled in as
constants, which XLA folds into the right-hand side: measured 2.1x less CPU per chunk than
passing them traced (benchmarks/results/sweep.md), at the price of one compile per base set
(one per sweep).
A chunk is an independent unit of work: a pure function of (config, chunk index) whose
values go to one region of the store (`jaxdamper.sweep.storage`).
`jaxdamper.sweep.pool` runs the chunks in local worker processes, `jaxdamper.sweep.distributed`
on a Dask cluster; both point JAX's persistent compilation cache at `default_cache_dir()`.
"""

from __future__ import annotations

import functools
import os
from typing import Optional

import numpy as np

from jaxdamper._kernel_store import spec_digest, stored_kernel
from jaxdamper.batch import pad_rows, point_outputs, stored, vmap_points
from jaxdamper.solve import solver_by_name
from jaxdamper.sweep.config import HOST_MODELS, SweepConfig

CACHE_ENV = "JAXDAMPER_JAX_CACHE"


def default_cache_dir() -> Optional[str]:
    """The persistent compilation cache directory workers use (None: disabled)."""
    if CACHE_ENV in os.environ:
        return os.environ[CACHE_ENV] or None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "jaxdamper", "jax")


def enable_compile_cache(cache_dir: Optional[str]) -> None:
    """Enable JAX's persistent compilation cache in this process, before its first compile
    (None: leave it off)."""
    if cache_dir is None:
        return
    import jax

    os.makedirs(cache_dir, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", cache_dir)
    # The sweep's executables take seconds to compile; cache everything that took over 0.1 s.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.1)


def _frozen(base) -> tuple:
    """A hashable, exact image of a `Params` pytree (its structure and the bytes of its leaves),
    so that the fixed parameters can key the kernel cache; `_thawed` inverts it."""
    import jax

    leaves, treedef = jax.tree_util.tree_flatten(base)
    arrays = [np.asarray(x) for x in leaves]
    return treedef, tuple((a.dtype.str, a.shape, a.tobytes()) for a in arrays)


def _thawed(frozen):
    import jax

    treedef, leaves = frozen
    return jax.tree_util.tree_unflatten(
        treedef, [np.frombuffer(b, dtype=dt).reshape(shape)[()] for dt, shape, b in leaves])


@functools.lru_cache(maxsize=None)
def _kernel(model_name: str, separate: bool, input_spec: str, metrics: tuple, sens: tuple,
            solver: str, periods: float, max_steps: int, frozen_base: Optional[tuple] = None):
    """One jitted, vmapped function per static setting; parameters and tolerances are traced
    arguments, so a worker compiles once per chunk shape and solver. The input is part of the
    static setting (its period fixes the measured period [t_s, t_end]). The metrics are taken
    by the integration itself (`jaxdamper.metrics`): nothing but the end state is saved."""
    import diffrax
    import jax.numpy as jnp

    from jaxdamper.inputs import parse_input
    from jaxdamper.metrics import period_metrics
    from jaxdamper.params import replace_params
    from jaxdamper.solve import ode_model

    model = ode_model(model_name, separate_valves=separate)
    solver_obj = solver_by_name(solver)
    drive = parse_input(input_spec)
    # forward-mode derivatives through the solve need diffrax's ForwardMode adjoint
    adjoint = diffrax.ForwardMode() if sens else None

    const_base = None if frozen_base is None else _thawed(frozen_base)

    def point(base, grid_vals, rtol, atol):
        if const_base is not None:
            base = const_base  # compiled in (module docstring)

        def metrics_of(theta):
            vals = dict(grid_vals)
            vals.update(zip(sens, theta))
            p = replace_params(base, vals)
            r = period_metrics(model, p, drive, periods=periods, solver=solver_obj,
                               rtol=rtol, atol=atol, max_steps=max_steps, adjoint=adjoint)
            main = {m: r[m] for m in metrics}
            return main, (r["n_steps"], r["status"])

        theta0 = None
        if sens:
            theta0 = jnp.stack([grid_vals[s] if s in grid_vals
                                else jnp.asarray(getattr(base, s), float) for s in sens])
        return point_outputs(metrics_of, metrics, sens, theta0)

    # the traced kernel kept on disk for the next worker and sweep (jaxdamper._kernel_store)
    return stored_kernel(vmap_points(point), ("sweep.chunk", model_name, separate,
                                              spec_digest(input_spec), metrics, sens, solver,
                                              periods, max_steps, frozen_base))


def run_chunk(config: SweepConfig, chunk_index: int) -> dict:
    """Compute the points of chunk `chunk_index` (order: `config.chunk_points(chunk_index)`).

    A pure, deterministic function of (config, chunk_index): the chunk is padded to
    `chunk_size` points (repeating its last point) so every chunk has the same compiled shape.

    **Returns:** {variable: np.ndarray of the chunk's point count}, variables as
    `config.variables` (metrics float64 with NaN at failed points, `n_steps`/`status` int).
    """
    if config.model in HOST_MODELS:
        return HOST_MODELS[config.model][1](config, chunk_index)
    flat = config.chunk_points(chunk_index)
    return solve_rows(config, pad_rows(flat, config.chunk_size),
                      config.chunk_solver(chunk_index), n=len(flat))


def solve_rows(config: SweepConfig, rows, solver: str, n: Optional[int] = None) -> dict:
    """Solve the grid points `rows` (rows of `config.chunk_points`' kind) in one call of the
    chunk kernel for their count and `solver`. **Returns:** the first `n` rows' values (default
    all), as `run_chunk`."""
    import jax.numpy as jnp

    rows = np.asarray(rows)
    cols = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in config.flat_columns(rows).items()}
    base = config.base_params()
    separate = base.rebound is not None or any(d.startswith("reb_") for d in config.dims)
    if separate:
        # a rebound valve swept from the grid starts from the compression valve's values
        base = base.with_rebound_valve()
    fn = _kernel(config.model, separate, config.input, config.metrics, config.sensitivities,
                 solver, config.periods, config.max_steps, _frozen(base))
    out = fn(None, cols, jnp.asarray(config.rtol), jnp.asarray(config.atol))
    return stored(out, len(rows) if n is None else n, config.variables)

