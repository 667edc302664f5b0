"""A check before the quarter-car's solve: can an explicit solver cross `t_end` in `max_steps`?

Values inside the physical ranges can still make the quarter-car absurdly stiff (a 1 mg wheel
on a truck tyre, m_u = 1e-6 kg: the wheel-hop mode at 1.4e6 rad/s). An explicit Runge-Kutta
method is stable only while every eigenvalue λ of the linearised system times the step h lies in
its stability region, so it needs at least `t_end·ρ/r` steps, ρ = max|λ| and r the region's
largest radius. Issue 23's probe saw such a run take 40 s before failing with "raise
max_steps"; this check says the same in a millisecond, before any work.

Only the linear part is used (springs k_s and k_t, tyre damping c_t, the two masses): the
damper's own terms are nonlinear and are left out, which keeps the check an estimate from below
for the usual dampers that add damping, never a refusal of a run that the springs alone allow.
"""

from __future__ import annotations

import numpy as np

# Largest |z| of Tsit5's stability region {z : |R(z)| <= 1} in the left half-plane, computed
# from diffrax's Tsit5 tableau (R(z) = 1 + z·bᵀ(I − zA)⁻¹·1) on rays from π/2 to π; the test
# recomputes it (tests/test_hardening_probe.py::test_tsit5_stability_radius).
TSIT5_STABILITY_RADIUS = 3.55


def linear_spectral_radius(vehicle) -> float:
    """max |λ| [1/s] of the quarter-car's linear part: body m_s on k_s over wheel m_u on the
    tyre (k_t, c_t); the damper is left out."""
    m_s, m_u = float(vehicle.m_s), float(vehicle.m_u)
    k_s, k_t, c_t = float(vehicle.k_s), float(vehicle.k_t), float(vehicle.c_t)
    minv = np.diag([1.0 / m_s, 1.0 / m_u])
    K = np.array([[k_s, -k_s], [-k_s, k_s + k_t]])
    C = np.array([[0.0, 0.0], [0.0, c_t]])
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-minv @ K, -minv @ C]])
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def check_step_budget(vehicle, t_end: float, max_steps: int, solver=None) -> None:
    """Raise ValueError (exit 2 in the CLI) when an explicit `solver` needs more than
    `max_steps` steps to reach `t_end` by the stability bound above. Implicit solvers
    (kvaerno5) have no such bound and pass."""
    import diffrax

    if isinstance(solver, diffrax.AbstractImplicitSolver):
        return
    rho = linear_spectral_radius(vehicle)
    need = float(t_end) * rho / TSIT5_STABILITY_RADIUS
    if need > max_steps:
        raise ValueError(
            f"the quarter-car's fastest mode is |λ| = {rho:.3g} 1/s (m_s={float(vehicle.m_s):g}"
            f" kg, m_u={float(vehicle.m_u):g} kg, k_s={float(vehicle.k_s):g} N/m, "
            f"k_t={float(vehicle.k_t):g} N/m, c_t={float(vehicle.c_t):g} N s/m): an explicit "
            f"solver needs at least {need:.3g} steps for t_end={float(t_end):g} s, over "
            f"max_steps={max_steps}: check those values, or raise max_steps or use kvaerno5")
