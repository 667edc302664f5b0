"""The fit's Levenberg–Marquardt loop at the end of a fit (jaxdamper/calibration/fit.py).

Near the optimum the residual the fit reports (the plain solve) and the Jacobian (the tangents'
solve, which steps differently) disagree at the solver's tolerance, so the last iteration finds
no downhill step. Before the stop on the trial step's own size and predicted reduction it
climbed lambda from ~1e-6 to 1e12 in steps of ×4, ~25 trial solves of every recording (20 s
of the shared log's 110 s fit). The
problem here is a NumPy one with a known minimum, so that the count of residual evaluations
is exact and the test needs no solver: y = a·exp(−b·t) + c on exact data, its residual
perturbed by a deterministic ~1e-9 N "solver noise" that the Jacobian does not see.
"""

import numpy as np
import pytest

from jaxdamper.calibration.fit import levenberg_marquardt

T = np.linspace(0.0, 2.0, 400)
TRUTH = np.log([3.0, 1.7, 0.4])  # log a, log b, log c: the fit's log-parameters


class Decay:
    weighted = False

    def __init__(self, noise):
        self.noise, self.n_residual = noise, 0

    def _model(self, theta):
        a, b, c = np.exp(theta)
        return a * np.exp(-b * T) + c

    def residual(self, theta):
        self.n_residual += 1
        # the noise depends on theta, as a solve's error does on its parameters, and its
        # size is the solve's tolerance: not a smooth function the Jacobian could follow
        seed = int.from_bytes(np.asarray(theta).tobytes()[:8], "little") % (2 ** 32)
        jitter = self.noise * np.random.default_rng(seed).standard_normal(T.size)
        return self._model(theta) - self._model(TRUTH) + jitter, True

    def residual_jac(self, theta):
        a, b, c = np.exp(theta)
        e = np.exp(-b * T)
        J = np.column_stack([a * e, -a * b * T * e, np.full(T.size, c)])  # d/d log(.)
        return self._model(theta) - self._model(TRUTH), J, True


def _counting_lm(problem, theta0):
    """LM, and how many residual evaluations each iteration took (from its log lines)."""
    counts, last = [], [0]

    def log(_msg):
        counts.append(problem.n_residual - last[0])
        last[0] = problem.n_residual

    lo, hi = np.full(3, -10.0), np.full(3, 10.0)
    return levenberg_marquardt(problem, theta0, lo, hi, log=log), counts


def test_the_last_iteration_stops_without_climbing_lambda_and_keeps_the_optimum():
    noise = 1e-7
    prob = Decay(noise)
    res, counts = _counting_lm(prob, TRUTH + np.array([0.3, -0.2, 0.25]))
    assert res.converged
    # the optimum of exact data is the truth, to the noise's reach (~noise / sqrt(n) / a)
    np.testing.assert_allclose(res.theta, TRUTH, atol=100 * noise)
    # it ended on a rejected last iteration (the noise floor), and that iteration took 9
    # trials: the climb of lambda from 1e-6 to 1e12 (×4 a trial) that it replaces took 28
    # (measured on the code before: "no downhill step", counts [2, 1, 1, 1, 1, 2, 28])
    assert res.message == "no step left above xtol or ftol", res.message
    assert counts[-1] <= 12, counts


@pytest.mark.parametrize("noise", [0.0, 1e-9, 1e-5])
def test_every_iteration_tries_a_step_and_the_fit_ends_at_the_optimum(noise):
    # at the noise floor the linear model may predict less than ftol for a step that the
    # residual still takes (the two solves differ): the first trial of every iteration runs,
    # so no downhill step is skipped. Without noise every iteration is downhill until a
    # tolerance ends it
    prob = Decay(noise)
    res, counts = _counting_lm(prob, TRUTH + np.array([0.3, -0.2, 0.25]))
    assert res.converged
    np.testing.assert_allclose(res.theta, TRUTH, atol=max(1e-9, 100 * noise))
    assert all(c >= 1 for c in counts)  # every logged iteration tried at least one step


def test_a_bound_that_cuts_the_step_does_not_end_the_fit_early():
    # c held below its true value by its upper bound, the start on that bound: the step,
    # clipped to the box, can be uphill in the linear model while a larger lambda still goes
    # down. A first version of the stop judged the clipped step and ended at the start (the
    # slow test_calibration_flow fit stayed at its start values); and while the step was
    # solved for every direction and then clipped, this fit crawled along the bound (40
    # iterations, the limit: cost 1.4 % above the optimum). Reference: SciPy's bounded
    # trust-region least squares on the same residual, noise-free
    from scipy.optimize import least_squares

    prob = Decay(0.0)
    lo = np.full(3, -10.0)
    hi = np.array([10.0, 10.0, np.log(0.3)])  # c <= 0.3 < 0.4
    start = np.array([TRUTH[0] - 0.5, TRUTH[1] + 0.4, np.log(0.3)])
    res = levenberg_marquardt(prob, start, lo, hi)
    ref = least_squares(lambda th: prob.residual_jac(th)[0], start,
                        jac=lambda th: prob.residual_jac(th)[1], bounds=(lo, hi),
                        xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert res.converged
    assert res.theta[2] == pytest.approx(np.log(0.3), abs=1e-12)  # on its bound
    np.testing.assert_allclose(res.theta, ref.x, atol=1e-7)
    assert res.cost == pytest.approx(2 * ref.cost, rel=1e-9)  # SciPy's cost is ½‖r‖²
