"""The fit's Jacobian against central differences (issue 18, round 7, docs/calibration.md §18).

A slow synthetic dyno run with Dahl's seal friction made stiff (k_f = 2.5·10⁶ N/m on a 10 N
level: Dahl's relaxation rate k_f·|ẏ|/f_c ≈ 6·10³ /s at 0.025 m/s). While the seal slides its
state sits on the fixed point ±f_c, the primal's error estimate is ~0 and the step grows past
Tsit5's stability limit for that rate; `jax.jacfwd` through the solve (the fit's Jacobian until
round 7) integrates the tangents with those steps and blows them up (here 10¹¹ against 10²–10³).
The fit now carries the tangents as ODE states under the same step control
(`fit.Tangents`); each column must match central differences of the residual.

Tolerance: central differences with h = 10⁻³ on log θ have a truncation error ~h²/6 ≈ 2·10⁻⁷
relative and a solver-noise error ~rtol·‖F‖/(h·‖J_k‖): at rtol = 10⁻⁹ that is ≤ 2·10⁻⁴ for the
weakest column (k_f, ‖J_k‖ ≈ 24 N against ‖F‖ ≈ 3·10³ N); the tangents are integrated to
rtol 10⁻⁹ too. Each column must be within 10⁻³ (relative, 2-norm over the samples; measured:
3·10⁻⁶ … 8·10⁻⁵); the tangent of `jax.jacfwd` was off by 10²⁵–10³⁰ at this point.
"""

import numpy as np
import pytest

from jaxdamper.calibration.config import FitConfig, start_params
from jaxdamper.calibration.fit import Problem, model_by_name
from jaxdamper.calibration.recording import read_recording
from jaxdamper.calibration.synthetic import write_rig_csv

# the slow run at 150 psi of the shared log (s1: 0.025 m/s, 4.75 s) and its damper
TRUTH = start_params(FitConfig()).replace(k_f=3.05e5, f_c=18.19, V_gas=2.6e-6, p_gas=1.034e6,
                                          beta=8.6e-8, d=1.4e-3, A_rod=4.08e-5)
FREE = ("d", "f_c", "k_f", "V_gas")
AT = np.log([1.4e-3, 10.0, 2.5e6, 2.6e-6])  # a stiff seal: where the tangent blew up
RTOL, ATOL, H = 1e-9, 1e-11, 1e-3


def _problem(folder, free, cycles, friction="dahl", truth=TRUTH):
    # the stroke of the slow run; the measured force does not enter the Jacobian (r = F − F_m),
    # so the file carries a viscous stand-in and no solve is spent on making it
    period, amp, rate = 4.75, 0.0188, 150.0
    t = np.arange(int(cycles * period * rate) + 1) / rate
    y = -amp * np.cos(2 * np.pi * t / period)
    force = 4e3 * amp * (2 * np.pi / period) * np.sin(2 * np.pi * t / period)
    path = str(folder / "t1_1_1_18_18_s1_n3_150psi.csv")
    write_rig_csv(path, t, y, force, np.full(t.size, 299.15))
    rec = read_recording(path, {"smoothing": "none"})
    mdl = model_by_name("quasi-static-valve", friction=friction, compliance="air")
    return Problem(mdl, [truth], free, [rec], rtol=RTOL, atol=ATOL)


def _central(problem, theta):
    cols = []
    for e in np.eye(theta.size):
        rp, okp = problem.residual(theta + H * e)
        rm, okm = problem.residual(theta - H * e)
        assert okp and okm
        cols.append((rp - rm) / (2 * H))
    return np.stack(cols, 1)


def _check(problem, theta):
    r, J, ok = problem.residual_jac(theta)
    assert ok and np.all(np.isfinite(J))
    r0, ok0 = problem.residual(theta)
    assert ok0
    np.testing.assert_allclose(r, r0, rtol=0, atol=1e-6 * np.max(np.abs(r0)))
    fd = _central(problem, theta)
    for k, name in enumerate(problem.free):
        ref = np.linalg.norm(fd[:, k])
        assert ref > 0, name
        err = np.linalg.norm(J[:, k] - fd[:, k]) / ref
        assert err < 1e-3, (f"{name}: column off by {err:.2e} (norm "
                            f"{np.linalg.norm(J[:, k]):.3e}, central differences {ref:.3e})")


def test_fit_jacobian_matches_central_differences_stiff_seal_fast(tmp_path):
    # the seal's two columns over one cycle (the first sliding half-stroke is where the old
    # tangent blew up: off by 1e29 relative here, column norms 266 and 12)
    _check(_problem(tmp_path, ("f_c", "k_f"), 1.0), AT[1:3])


@pytest.mark.slow  # ~15-20 s on the shared cores: compiles a 4-column tangent solve
def test_fit_jacobian_matches_central_differences_with_stiff_dahl_friction(tmp_path):
    _check(_problem(tmp_path, FREE, 2.0), AT)


def test_fit_jacobian_matches_central_differences_relaxing_seal(tmp_path):
    # friction = "dahl_r" (docs/calibration.md §20): the same stiff seal relaxing at r_f =
    # 20 /s (v* = r_f·f_c/k_f = 0.08 mm/s); the seal's stiffness and relaxation columns
    p = _problem(tmp_path, ("k_f", "r_f"), 1.0, "dahl_r", TRUTH.replace(r_f=20.0))
    _check(p, np.log([2.5e6, 20.0]))
