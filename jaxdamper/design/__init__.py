"""Design: gradient-based damper design (optax, constraints by augmented Lagrangian), design to
a target damper curve (`target`: least squares through the dyno batch) and the best click
setting of an adjustable damper (`clicks`), and the closed-form optimum of the paper's
section 6 (eq 43–47)."""

from jaxdamper.design.auglag import Optimizer, OptimizerSettings
from jaxdamper.design.clicks import click_grid, grid_size, search_clicks
from jaxdamper.design.config import load_config
from jaxdamper.design.energy import (
    DesignCheck,
    DesignProblem,
    DesignResult,
    check_design,
    optimize_design,
)
from jaxdamper.design.energy import optimise_design as optimise_design  # deprecated alias
from jaxdamper.design.optimum_linear import (
    PAPER_D1_HIGH,
    PAPER_D1_LOW,
    PAPER_OPTIMUM,
    gradient_ascent,
    optimum,
    work_per_cycle,
    work_per_quarter,
)
from jaxdamper.design.report import final_json, history_rows, plot_history
from jaxdamper.design.target import (
    CurveEvaluator,
    CurveProblem,
    TargetCurve,
    Variable,
    curve_report,
    fit_curve,
)

__all__ = [
    "DesignCheck", "DesignProblem", "DesignResult", "Optimizer", "OptimizerSettings",
    "check_design", "load_config",
    "optimize_design", "final_json", "history_rows", "plot_history", "PAPER_D1_HIGH",
    "PAPER_D1_LOW", "PAPER_OPTIMUM", "gradient_ascent", "optimum", "work_per_cycle",
    "work_per_quarter", "CurveEvaluator", "CurveProblem", "TargetCurve", "Variable",
    "curve_report", "fit_curve", "click_grid", "grid_size", "search_clicks",
]
