"""Derivatives through the solve: local sensitivities (forward or reverse mode) and global
Sobol indices (SALib)."""

from jaxdamper.derivatives.sensitivity import (
    Sensitivity,
    SolveOptions,
    batch_metrics,
    sensitivity,
    sensitivity_batch,
)
from jaxdamper.derivatives.sobol import SobolResult, damper_sobol, sobol_from_config, sobol_indices

__all__ = [
    "Sensitivity", "SolveOptions", "batch_metrics", "sensitivity", "sensitivity_batch",
    "SobolResult", "damper_sobol", "sobol_from_config", "sobol_indices",
]
