"""What the designs of a damper inside a host share (the quarter-car's `vehicle.design`, the
drop test's and the storey's `hosts.design`): the multi-start run's result, the check of an
optimum by a local factorial sweep and a re-run, the multi-start starting points, and the
report `optimize` writes (`result.json`, `history.csv`).

The optimizer (`design.auglag.Optimizer`) maximises; a host design states whether its metric
is maximised (`sign` +1) or minimised (`sign` −1), and the history's objective column is the
metric, `sign`·objective.
"""

from __future__ import annotations

import dataclasses
from typing import Mapping, Optional, Sequence

import numpy as np

from jaxdamper.results import MappingResult

__all__ = ["HostedDesignResult", "HostedDesignCheck", "multistart_points",
           "write_design_report"]


@dataclasses.dataclass(frozen=True)
class HostedDesignResult(MappingResult):
    """An optimized design with a host: the multi-start optimizer's run (`x` `[S, n]` final
    points in ln p, `objective` `[S]` (maximised), `constraints` `[S, m]`, `aux` per-start
    metrics, `history`, `iterations`, `converged`, `best` start, `feasible` `[S]`,
    `wall_time_s`) and the best start's `names`, `params` (SI), `metrics` and
    `objective_value` (the metric); `optimizer` counts its compilations (`n_traces`). Mapping
    access as the dict it replaces."""

    x: object
    objective: object
    constraints: object
    aux: dict
    history: list
    iterations: int
    converged: bool
    best: int
    feasible: object
    wall_time_s: float
    names: tuple
    params: dict
    metrics: dict
    objective_value: float
    optimizer: object


@dataclasses.dataclass(frozen=True)
class HostedDesignCheck(MappingResult):
    """The check of an optimum with a host: the local factorial sweep (`sweep_points`,
    `sweep_feasible`, `sweep_better`: feasible neighbours better by more than `tolerance`,
    `sweep_best`), the optimum's value (`optimum`), the re-run's metrics (`resim`),
    `constraint_holds` (within `constraint_tol`), `no_better_neighbour`, `passed`."""

    sweep_points: int
    sweep_feasible: int
    sweep_better: int
    sweep_best: Optional[float]
    optimum: float
    resim: dict
    constraint_holds: bool
    no_better_neighbour: bool
    tolerance: float
    constraint_tol: float
    passed: bool


def multistart_points(x0, lower, upper, starts: int, seed: int = 0) -> np.ndarray:
    """The starts `[S, n]` in ln p: the base point `x0` clipped into the box, then `starts − 1`
    uniform draws in it (`seed`)."""
    if isinstance(starts, bool) or int(starts) < 1:
        raise ValueError(f"starts={starts!r} is invalid: must be an integer >= 1")
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    rng = np.random.default_rng(seed)
    return np.vstack([np.clip(x0, lo, hi)] + [lo + rng.random(len(lo)) * (hi - lo)
                                              for _ in range(int(starts) - 1)])


def write_design_report(out_dir: str, out: Mapping, names: Sequence[str], objective: str,
                        constraints: Sequence[str], history: list, sign: float) -> dict:
    """Write `out_dir/history.csv` (every start's iterate: design values, the objective
    metric (`sign`·objective), the constraint metrics) and `out_dir/result.json` (`out`),
    each atomically. **Returns:** `out`."""
    import csv
    import json
    import os

    from jaxdamper._atomic import atomic_path

    os.makedirs(out_dir, exist_ok=True)
    cons = list(constraints)
    with atomic_path(os.path.join(out_dir, "history.csv")) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["iteration", "start"] + list(names) + [objective] + cons)
            for rec in history:
                for s in range(rec["x"].shape[0]):
                    row = [rec["iteration"], s] + [float(np.exp(v)) for v in rec["x"][s]]
                    row += [sign * float(rec["objective"][s])]
                    row += [float(rec["aux"][c][s]) for c in cons]
                    w.writerow(row)
    with atomic_path(os.path.join(out_dir, "result.json")) as tmp:
        with open(tmp, "w") as fh:
            json.dump(dict(out), fh, indent=1, allow_nan=False, default=float)
    return dict(out)
