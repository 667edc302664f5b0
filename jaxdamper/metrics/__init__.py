"""Metrics of one damper over the last input period, taken by the integration itself.

- `monitor`: `PeriodMonitor`, which rides inside the solver (`jaxdamper.solver.SeatedSolver`)
  and keeps running extremes, counts and durations of the measured period.
- `period`: `period_metrics` (and `solve_period`, the split solve it measures with), the
  metric names `METRICS` (and `THERMAL_METRICS`, with self-heating) and their `UNITS`.
"""

from jaxdamper.metrics.monitor import THETAS, PeriodMonitor, refined_max
from jaxdamper.metrics.period import (
    METRICS,
    THERMAL_METRICS,
    UNITS,
    PeriodMetrics,
    check_heated,
    last_period_times,
    period_metrics,
    solve_period,
)

__all__ = ["THETAS", "PeriodMonitor", "refined_max", "METRICS", "THERMAL_METRICS", "UNITS",
           "check_heated",
           "PeriodMetrics",
           "last_period_times",
           "period_metrics", "solve_period"]
