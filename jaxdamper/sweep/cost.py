"""The sweep's cost model: which grid points are expensive, and which are stiff.

`predicted_cost` is the sort key of `SweepConfig.order_index` (`jaxdamper.sweep.config`): under
`vmap` an adaptive solver steps every point of a batch until the slowest is done, so a chunk
that mixes a 1k-step point with a 20k-step point pays 20k steps for both. Sorting the points
by predicted cost puts similar points in the same chunk (benchmarks/results/sweep.md measures
the gain). `stiffness_ratio` picks the solver of a chunk for `solver = "auto"`.

Pure host-side functions of a `Params` and grid columns (numpy); no config, no JAX.
"""

from __future__ import annotations

import numpy as np


def _with_columns(base, cols):
    """Host-side Params with grid columns (numpy arrays) substituted; no validation needed."""
    from jaxdamper.params import replace_params

    return replace_params(base, {k: np.asarray(v, dtype=float) for k, v in cols.items()})


def stiffness_ratio(base, cols, periods, period) -> np.ndarray:
    """t_end / T: the run's length in pressure time scales T (eq 39), the stiffness measure."""
    from jaxdamper.groups import scales

    s = scales(_with_columns(base, cols))
    return np.asarray(periods * period / np.asarray(s.T), dtype=float)


def predicted_cost(base, cols, periods, period) -> np.ndarray:
    """Predicted explicit-solver work of each point (a sort key, arbitrary units).

    The step count of an explicit solver is set by the fastest motion it must follow: the valve
    on its spring and on the oil column, ω² = (k + (1+ζ)A_v²/(βV))/m_v (in the groups of
    eq 39/40: the valve's c2 plus the oil stiffness seen by the valve; at low β the oil spring
    dominates and the valve chatters). Cost ∝ t_end·ω. Only the order matters; the benchmark
    measures how well it ranks measured step counts (the pressure time scale T and the
    predicted valve-open share were tried as extra factors and ranked worse).
    """
    p = _with_columns(base, cols)
    k_oil = (1.0 + p.zeta) * p.A_v**2 / (p.beta * p.V)
    omega = np.sqrt((p.k + k_oil) / p.m_v)
    cost = periods * period * omega
    return np.broadcast_to(np.asarray(cost, dtype=float), np.shape(next(iter(cols.values()))))

