"""Least-squares calibration of a damper model to dyno recordings (issue 10).

The residual is the force the model makes over the recording's own (smoothed) displacement
minus the measured force, over the fitted samples of every recording, concatenated. Free
parameters are fitted on log scales θ = log(value), clipped to their bounds, so every step of
the solver is a relative change and positivity is automatic.

**Solver: our own Levenberg–Marquardt loop** (Marquardt's diagonal scaling, a projected step
onto the box of bounds) on two jitted functions per recording: the residual, and the residual
with its Jacobian by forward mode (`jax.jacfwd`, diffrax `ForwardMode`: a few parameters, 10⁴
residuals, so one forward pass with P tangents beats P reverse passes). Chosen over
`optimistix.LevenbergMarquardt` because the loop needs, per iteration, things optimistix keeps
inside: the Jacobian at the optimum for the Gauss–Newton covariance, progress lines on stderr, a
solver failure (diffrax result ≠ 0, NaN) treated as a rejected step rather than an exception,
and box bounds. Parameters and per-recording settings (`p_gas`) are traced arguments: the two
functions compile once per recording shape and never inside the iterations.

**Statistics.** With r, J at the optimum, N residuals and P parameters, s² = rᵀr/(N − P),
Cov(θ) = s²(JᵀJ)⁻¹, standard error of a value v = v·sqrt(Cov θᵢᵢ) (delta method), correlation
matrix from Cov(θ). These assume independent residuals. Residuals of a fit at 300 Hz are not:
model error is smooth in time. `stderr_corrected` multiplies them by sqrt(τ), τ = 1 + 2Σρₖ the
integrated autocorrelation time of the residuals (initial positive sequence), i.e. the
variance of an effective sample of N/τ independent points.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
import time
from typing import Callable, Optional, Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxdamper.models.qs_valve import DAHL_LAWS
from jaxdamper.params import (
    ALL_NAMES,
    REBOUND_FIELDS,
    VALVE_FIELDS,
    Params,
    params_as_dict,
)
from jaxdamper.solve import padded_length, padded_times

__all__ = ["FIT_MODELS", "DEFAULT_FREE", "DEFAULT_BOUNDS", "fit_model", "FitResult",
           "simulate_recording", "model_by_name", "fit_statistics", "Problem"]

FIT_MODELS = ("quasi-static-valve", "full", "compressible", "valve-flow")

# What a dyno at ~1 Hz can see of each model (docs/calibration.md): the low-speed orifice,
# the oil-column stiffness (hysteresis loop), the blow-off knees and their post-knee slope, the
# gas force and the seal friction.
DEFAULT_FREE = {
    "quasi-static-valve": ("d", "d_reb", "beta", "x_pre", "reb_x_pre", "d_v", "reb_d_v",
                           "A_rod", "f_c"),
    "full": ("d", "beta", "x_pre", "d_v", "A_rod", "f_c"),
    "compressible": ("d", "d_reb", "beta", "A_rod", "f_c"),
    "valve-flow": ("d", "x_pre", "d_v", "A_rod", "f_c"),
}

# Physical boxes, wide enough for dampers from a bicycle to a truck (SI). Dahl's presliding
# stiffness k_f >= 1e4 N/m: its presliding length f_c/k_f stays <= 1 mm at f_c = 10 N; below
# it a fit can make the "seal" a linear spring over the whole stroke and trade it against the
# gas spring (a log without its 150 psi runs did, k_f -> 1e2 with f_c -> 1e5 N:
# docs/calibration.md §19)
DEFAULT_BOUNDS = {
    "d": (5e-5, 1e-2), "d_reb": (5e-5, 1e-2), "l": (1e-4, 0.2), "l_reb": (1e-4, 0.2),
    "beta": (1e-11, 1e-5), "V": (1e-7, 1e-2), "eta": (1e-4, 10.0), "A": (1e-5, 1e-1),
    "x_pre": (1e-6, 0.1), "reb_x_pre": (1e-6, 0.1), "k": (10.0, 1e9), "reb_k": (10.0, 1e9),
    "d_v": (1e-4, 0.2), "reb_d_v": (1e-4, 0.2), "gamma": (1.0, 1e10), "reb_gamma": (1.0, 1e10),
    "C_v": (1e-3, 10.0), "reb_C_v": (1e-3, 10.0), "A_v": (1e-8, 1e-1), "reb_A_v": (1e-8, 1e-1),
    "m_v": (1e-5, 10.0), "delta": (1e-3, 1e5),
    "reb_delta": (1e-3, 1e5), "A_rod": (1e-7, 1e-2), "p_gas": (1e3, 1e8),
    "V_gas": (1e-7, 1e-1), "n_gas": (1.0, 1.67), "f_c": (1e-2, 1e5), "v_f": (1e-5, 1.0),
    "m": (1e-4, 100.0), "E_eta": (100.0, 1e4), "d_b": (1e-5, 0.05), "l_b": (1e-4, 1.0),
    "k_f": (1e4, 1e9), "T_ref": (200.0, 500.0), "p_hys": (1e4, 1e7), "p_knee": (1e3, 1e7),
    "mu_p": (1e-4, 1e2), "f_c_reb": (1e-2, 1e5), "m_air": (0.1, 8.0), "r_f": (1e-2, 1e4),
}

DEFAULT_RTOL = 1e-6
DEFAULT_ATOL = 1e-8
FIT_MAX_STEPS = 400_000


def model_by_name(name: str, separate_valves: bool = False, friction: str = "tanh",
                  compliance: str = "constant", valve: str = "static"):
    """The ODE model a fit uses (`FIT_MODELS`), from the one registry
    (`jaxdamper.models.registry`): the quasi-static-valve model (calibration default; seal
    friction `"tanh"`, Dahl's presliding `"dahl"` or `"dahl_p"`, Dahl with a pressure-loaded
    rod seal, §16, or `"dahl_r"`, Dahl with a relaxing lip, §20; `compliance` `"constant"`,
    `"air"`, entrained air, or `"air_m"`, its exponent free, §16) or one of the paper's
    M5–M7 (`full`, `compressible`, `valve-flow`: tanh friction, constant compliance).
    `valve`: `"static"`, `"lag"` (the quasi-static valve's lift lagging its static value by
    τ = δ/k, docs/calibration.md §14) or `"hysteresis"` (opening/closing crack pressures
    ±p_hys apart, §15) or `"progressive"` (a knee of width 2·p_knee, §15)."""
    import dataclasses as _dc

    from jaxdamper.models.qs_valve import VALVE_LAWS
    from jaxdamper.models.registry import damper_model

    if name not in FIT_MODELS:
        raise ValueError(f"model {name!r} cannot be fitted: allowed are {', '.join(FIT_MODELS)}")
    if valve not in VALVE_LAWS:
        raise ValueError(f"valve {valve!r}: allowed are {', '.join(VALVE_LAWS)}")
    if valve != "static" and name != "quasi-static-valve":
        raise ValueError(f"valve {valve!r} is available for the quasi-static-valve model only, "
                         f"not {name}")
    mdl = damper_model(name, separate_valves=separate_valves, friction=friction,
                       compliance=compliance)
    return _dc.replace(mdl, valve=valve) if valve != "static" else mdl


def _forces(model, p: Params, drive, ts, rtol, atol, max_steps, adjoint):
    """Model force [N] at `ts` and the diffrax result code (0 = success)."""
    from jaxdamper.solve import _solve_ode, default_solver

    args = model.make_args(p, drive)
    _, out, stats = _solve_ode(model, args, ts, default_solver(), rtol, atol, max_steps, adjoint)
    return out["force"], out, stats["result"]


def simulate_recording(model, p: Params, rec, rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL,
                       max_steps=FIT_MAX_STEPS):
    """Run `model` with `p` over a recording's displacement: (outputs dict of numpy arrays at
    the recording's samples, diffrax result code)."""
    from jaxdamper.solve import as_traced

    p = as_traced(p)
    n = len(rec.t)
    m = padded_length(n)  # recordings of a similar length share the kernel
    drive = rec.drive()
    if hasattr(drive, "padded"):
        drive = drive.padded(m)
    f, out, res = _sim_jit(model, p, drive, jnp.asarray(padded_times(rec.t, m)), rtol, atol,
                           max_steps)
    return {k: np.asarray(v)[:n] for k, v in out.items()}, int(res)


@eqx.filter_jit
def _sim_jit(model, p, drive, ts, rtol, atol, max_steps):
    return _forces(model, p, drive, ts, rtol, atol, max_steps, None)


def _with_free(base: Params, names, values) -> Params:
    return base.replace(**dict(zip(names, values)))


class Problem:
    """Residuals and Jacobians of one fit: `model`, base parameters per recording (the
    config's per-recording settings applied), free names, recordings. Compiled once.

    With an `AdjusterModel` (`adjusters`) and one `positions` sequence per recording (in the
    order of `adjusters.names`), θ is the log free values followed by the adjuster
    coefficients, and each recording's parameters are the free ones moved to its positions.
    `sample_every` (k) and `max_cycles` fit every k-th fitted sample of at most the first
    `max_cycles` cycles (the solve ends there); metrics over all samples are the caller's."""

    def __init__(self, model, bases: Sequence[Params], free: Sequence[str], recordings,
                 rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL, max_steps=FIT_MAX_STEPS,
                 adjusters=None, positions=None, sample_every: int = 1,
                 max_cycles: Optional[float] = None, weights: Optional[Sequence[float]] = None,
                 zeros: bool = False):
        from jaxdamper.solve import as_traced

        self.model = model
        self.free = tuple(free)
        self.adjusters = adjusters
        self.zeros = bool(zeros)
        self.recordings = list(recordings)
        self.bases = [as_traced(b) for b in bases]
        self.tol = (jnp.asarray(rtol), jnp.asarray(atol))
        self.max_steps = int(max_steps)
        n_adj = len(adjusters.names) if adjusters is not None else 0
        if positions is None:
            positions = [()] * len(self.recordings)
        self.positions = [jnp.asarray(np.asarray(pos, float).reshape(n_adj)) for pos in positions]
        self.items = []
        self.subsampled = False
        raw = []
        for rec in self.recordings:
            idx = np.flatnonzero(rec.mask)
            if max_cycles is not None:
                t_end = rec.t[idx[0]] + float(max_cycles) * rec.period
                idx = idx[rec.t[idx] <= t_end]
            if sample_every > 1:
                idx = idx[::int(sample_every)]
            self.subsampled |= idx.size < rec.n_samples
            sel = np.union1d([0], idx)  # the solve starts at the first sample, from rest
            raw.append((rec, idx, sel))
        # One shape for every recording (knots, save points, residuals padded to the longest,
        # rounded up by `padded_length`), so the residual and Jacobian compile once, not once
        # per recording, and fits of recordings of similar length share them: the padding
        # repeats the last save instant (the solve ends there) and has weight 0.
        nk = padded_length(max(r.t.size for r, _, _ in raw))
        nt = padded_length(max(sel.size for _, _, sel in raw))
        nr = padded_length(max(idx.size for _, idx, _ in raw))
        self.n_valid = []
        self.weights = [1.0] * len(raw) if weights is None else [float(c) for c in weights]
        self.weighted = weights is not None
        for (rec, idx, sel), c in zip(raw, self.weights):
            loc = np.searchsorted(sel, idx)
            ts = padded_times(rec.t[sel], nt)
            loc = np.concatenate([loc, np.full(nr - idx.size, loc[-1])])
            meas = np.concatenate([rec.force[idx], np.zeros(nr - idx.size)])
            w = np.concatenate([np.full(idx.size, c), np.zeros(nr - idx.size)])
            self.items.append((_padded_drive(rec, nk), jnp.asarray(ts), jnp.asarray(loc),
                               jnp.asarray(meas), jnp.asarray(w)))
            self.n_valid.append(int(idx.size))
        self._res, self._rj = (_compiled(model, self.free, self.max_steps) if adjusters is None
                               else _compiled(model, self.free, self.max_steps, adjusters))
        self.n_evals = 0
        self.n_jacs = 0

    @property
    def n_samples(self) -> int:
        return int(sum(self.n_valid))

    def zeros_at(self, theta) -> list:
        """Each recording's load-cell zero at θ [N]: the mean of measured − model over its
        fitted samples, the value that minimises its residual (`zeros`); 0 for each without
        `zeros`."""
        if not self.zeros:
            return [0.0] * len(self.items)
        r, _ = self.residual(theta, profiled=False)
        out, a = [], 0
        for n, c in zip(self.n_valid, self.weights):
            out.append(-float(np.mean(r[a:a + n])) / c)
            a += n
        return out

    def residual(self, theta, profiled: bool = True):
        """(r concatenated over recordings, ok) at log-parameters θ; with `zeros`, each
        recording's mean taken out unless `profiled` is false (`zeros_at`)."""
        self.n_evals += 1
        rs, ok = [], True
        for base, pos, n, (drive, ts, idx, meas, w) in zip(self.bases, self.positions,
                                                           self.n_valid, self.items):
            r, res = self._res(jnp.asarray(theta), base, pos, drive, ts, idx, meas, w, *self.tol)
            r = np.asarray(r)[:n]
            ok = ok and int(res) == 0 and bool(np.all(np.isfinite(r)))
            rs.append(r - r.mean() if self.zeros and profiled else r)
        return np.concatenate(rs), ok

    def residual_jac(self, theta):
        """(r, J = ∂r/∂θ, ok) at θ: J from the tangents carried as states (`Tangents`) for a
        model without valve seats, else forward mode through the solve (`_compiled`); r from
        that same solve (the LM takes its residual from `residual`)."""
        self.n_jacs += 1
        rs, Js, ok = [], [], True
        for base, pos, n, (drive, ts, idx, meas, w) in zip(self.bases, self.positions,
                                                           self.n_valid, self.items):
            r, J, res = self._rj(jnp.asarray(theta), base, pos, drive, ts, idx, meas, w,
                                 *self.tol)
            r, J = np.asarray(r)[:n], np.asarray(J)[:n]
            ok = ok and int(res) == 0 and bool(np.all(np.isfinite(r)) and np.all(np.isfinite(J)))
            if self.zeros:  # the zero profiled out: P r and P J, P = I - 1 1ᵀ/n (exact)
                r, J = r - r.mean(), J - J.mean(axis=0)
            rs.append(r)
            Js.append(J)
        return np.concatenate(rs), np.concatenate(Js), ok

    def params_at(self, theta, i: int = 0, at_positions: bool = False) -> Params:
        """Recording `i`'s parameters at θ: at the adjusters' reference positions, or at the
        recording's own positions (`at_positions`)."""
        nf = len(self.free)
        p = _with_free(self.bases[i], self.free, [float(v) for v in np.exp(theta[:nf])])
        if at_positions and self.adjusters is not None:
            p = self.adjusters.apply(p, [float(c) for c in theta[nf:]],
                                     [float(x) for x in np.asarray(self.positions[i])])
            p = _concrete(p)
        return p


def _padded_drive(rec, n_knots: int):
    """The recording's drive with its knots extended to `n_knots` and a common period
    (`RecordingDrive.padded`), so every recording's drive has one shape."""
    from jaxdamper.calibration.recording import make_drive

    return make_drive(rec.t, rec.y_smooth, 1.0, rec.temperature).padded(n_knots)


def _concrete(p: Params) -> Params:
    return jax.tree_util.tree_map(lambda x: float(x) if isinstance(x, jax.Array) and x.ndim == 0
                                  else x, p)


def params_for(theta, base: Params, free: tuple, adjusters, pos) -> Params:
    """Parameters of one recording at θ (log free values, then adjuster coefficients)."""
    nf = len(free)
    p = _with_free(base, free, jnp.exp(theta[:nf]))
    if adjusters is not None:
        p = adjusters.apply(p, theta[nf:], pos)
    return p


class Tangents(eqx.Module):
    """A model's states s and their tangents S = ∂s/∂θ (forward sensitivities) as one ODE
    state [s, S.ravel()], so that the step-size control sees the tangents too
    (docs/calibration.md §18).

    Why: `jax.jacfwd` through an adaptive solve integrates the tangents with the steps the
    primal's error estimate chose (diffrax stops the gradient of the step size). Dahl's
    friction state relaxes to ±f_c at the rate λ = k_f·|ẏ|/f_c (10³–10⁴ /s on the dyno runs);
    while the seal slides the primal sits on that fixed point, its local error is ~0 and the
    controller lets the step grow past Tsit5's stability limit for λ, which the primal does not
    notice for many steps; the tangent, off its own fixed point, is amplified every one of
    them (the columns of d, f_c, k_f > 10⁶ × the median at the stalled full-data fits of §17).
    Carried as states under the same error control (CVODES' `errconS`), the tangents force the
    step to stay stable wherever they need it, and only there.

    `args` = (θ, base, positions, drive); the model's parameters are `params_for(θ, …)`."""

    model: object
    free: tuple = eqx.field(static=True)
    adjusters: object = eqx.field(static=True)
    seats = ()

    def _model_args(self, theta, base, pos, drive):
        return self.model.make_args(params_for(theta, base, self.free, self.adjusters, pos),
                                    drive)

    def initial_state(self, args):
        theta, base, pos, drive = args
        s0 = self.model.initial_state(self._model_args(theta, base, pos, drive))
        S0 = jax.jacfwd(lambda th: self.model.initial_state(
            self._model_args(th, base, pos, drive)))(theta)
        return jnp.concatenate([s0, S0.reshape(-1)])

    def _split(self, y, theta):
        n = y.size // (1 + theta.size)
        return y[:n], y[n:].reshape(n, theta.size)

    def _tangent(self, fun, y, args):
        """(fun(s, θ), ∂fun/∂s·S + ∂fun/∂θ) at state y (columns: the parameters)."""
        theta, base, pos, drive = args
        s, S = self._split(y, theta)
        val, lin = jax.linearize(lambda s_, th_: fun(s_, self._model_args(th_, base, pos,
                                                                          drive)), s, theta)
        dval = jax.vmap(lin, in_axes=(1, 0), out_axes=-1)(S, jnp.eye(theta.size))
        return val, dval

    def rhs(self, t, y, args):
        ds, dS = self._tangent(lambda s, a: self.model.rhs(t, s, a), y, args)
        return jnp.concatenate([ds, dS.reshape(-1)])

    def outputs(self, t, y, args):
        f, df = self._tangent(lambda s, a: self.model.outputs(t, s, a)["force"], y, args)
        return dict(force=f, dforce=df)


def _forces_with_tangents(model, free, adjusters, theta, base, pos, drive, ts, rtol, atol,
                          max_steps):
    """The model's force at `ts`, its derivative ∂F/∂θ [n, P] and the diffrax result code:
    one solve of `Tangents`, the error norm the larger of the states' and the tangents' RMS
    (each block as accurate as rtol/atol ask; one RMS over both would let the P·n tangent
    components dilute the n states' error)."""
    from jaxdamper.solve import default_solver, solver_for_adjoint
    from jaxdamper.solver.status import status_code

    tm = Tangents(model, free, adjusters)
    args = (theta, base, pos, drive)
    y0 = tm.initial_state(args)
    n = y0.size // (1 + theta.size)

    def norm(e):
        return jnp.maximum(jnp.sqrt(jnp.mean(e[:n] ** 2)), jnp.sqrt(jnp.mean(e[n:] ** 2)))

    solver, adjoint = solver_for_adjoint(default_solver(), None)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(tm.rhs), solver, t0=ts[0], t1=ts[-1], dt0=None, y0=y0, args=args,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol, norm=norm),
        max_steps=max_steps, throw=False, adjoint=adjoint)
    out = jax.vmap(tm.outputs, in_axes=(0, 0, None))(ts, sol.ys, args)
    return out["force"], out["dforce"], status_code(sol.result)


@functools.lru_cache(maxsize=32)
def _compiled(model, free: tuple, max_steps: int, adjusters=None):
    """The jitted residual and residual+Jacobian for one model, free set and adjuster model,
    shared by every fit in the process (recordings, bases, positions and tolerances are traced
    arguments). The Jacobian: a model without valve seats (the quasi-static-valve model) by
    its tangents integrated as states under error control (`Tangents`), a model with seats
    (M5–M7, whose solver lands the valves) by `jax.jacfwd` through the solve."""

    def residual(theta, base, pos, drive, ts, idx, meas, w, rtol, atol):
        p = params_for(theta, base, free, adjusters, pos)
        f, _, res = _forces(model, p, drive, ts, rtol, atol, max_steps, diffrax.ForwardMode())
        return w * (f[idx] - meas), res

    def residual_jac_fwd(theta, *a):
        J, (r, res) = jax.jacfwd(lambda th: _aux(residual(th, *a)), has_aux=True)(theta)
        return r, J, res

    def residual_jac(theta, base, pos, drive, ts, idx, meas, w, rtol, atol):
        f, df, res = _forces_with_tangents(model, free, adjusters, theta, base, pos, drive, ts,
                                           rtol, atol, max_steps)
        return w * (f[idx] - meas), w[:, None] * df[idx], res

    return jax.jit(residual), jax.jit(residual_jac if not model.seats else residual_jac_fwd)


def _aux(out):
    r, res = out
    return r, (r, res)


# ---- Levenberg–Marquardt ---------------------------------------------------------------------
@dataclasses.dataclass
class LMResult:
    theta: np.ndarray
    cost: float
    converged: bool
    iterations: int
    message: str
    r: Optional[np.ndarray] = None
    J: Optional[np.ndarray] = None


def levenberg_marquardt(problem: Problem, theta0, lo, hi, *, max_iter=40, ftol=1e-9,
                        xtol=1e-9, gtol=1e-9, log: Optional[Callable[[str], None]] = None,
                        label="", clock: Optional[float] = None) -> LMResult:
    """Projected LM on 0.5‖r(θ)‖² within [lo, hi] (log-parameters). Never raises on solver
    failure: a failed trial is a rejected step; a failed start returns `converged=False`."""
    theta = np.clip(np.asarray(theta0, float), lo, hi)
    # r: always the plain solve's residual (`problem.residual`), the one the fit reports and
    # `predict` recomputes; the Jacobian's solve may step differently (`Tangents`: its step
    # control also watches the tangents), so its own residual differs at the tolerance's level
    _, J, ok = problem.residual_jac(theta)
    r, ok_r = problem.residual(theta) if ok else (None, False)
    ok = ok and ok_r
    if not ok:
        return LMResult(theta, math.inf, False, 0, "the solver failed at the starting point")
    cost = float(r @ r)
    lam = 1e-3
    msg = "iteration limit reached"
    converged = False
    it = 0
    for it in range(1, max_iter + 1):
        g = J.T @ r
        H = J.T @ J
        dg = np.maximum(np.diag(H), 1e-12 * max(np.max(np.diag(H)), 1e-300))
        # projected gradient test: bounds that are active and push outwards do not count
        free_dir = ~(((theta <= lo) & (g > 0)) | ((theta >= hi) & (g < 0)))
        if np.max(np.abs(g[free_dir]) / np.sqrt(dg[free_dir]), initial=0.0) < gtol * math.sqrt(
                max(cost, 1e-300)):
            converged, msg = True, "gradient below gtol"
            break
        accepted = False
        trials = 0
        # the step of the free directions only: a parameter on its bound whose gradient
        # pushes outwards is held (its clipped share would otherwise bend the others' step,
        # and the fit crawl along the bound)
        k = np.flatnonzero(free_dir)
        Hk, gk, dk = H[np.ix_(k, k)], g[k], np.diag(dg[k])

        def reduction(v):  # the linear model's cost reduction of a step v
            return -(2 * g @ v + v @ H @ v)

        while lam < 1e12:
            try:
                step = np.zeros_like(g)
                step[k] = np.linalg.solve(Hk + lam * dk, -gk)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            new = np.clip(theta + step, lo, hi)
            s = new - theta
            # after a rejected trial: the LM step and the linear model's reduction of it fall
            # as lambda grows, and once the step is below xtol or its reduction below ftol of
            # the cost, no larger lambda gives a step that counts (an accepted one would end
            # the loop on `dtheta < xtol` or `rel < ftol`), so stop instead of solving the ~25
            # trials of the climb to 1e12 (each a solve of every recording). Both are taken
            # of the step before it is clipped to the box: clipping only shortens it, and the
            # LM step is the linear model's best within its own length, so they bound the
            # clipped step's too (the clipped step's own reduction can be negative at a bound
            # while a larger lambda still goes downhill). The first trial of an iteration
            # always runs: near the optimum the tangents' solve and the residual's differ at
            # the tolerance's level, and the model can undersell a step the residual takes.
            if trials and (float(np.max(np.abs(step))) < xtol
                           or reduction(step) <= ftol * cost):
                break
            trials += 1
            r_new, ok_new = problem.residual(new)
            cost_new = float(r_new @ r_new) if ok_new else math.inf
            if ok_new and cost_new < cost:
                _, J_new, ok_new = problem.residual_jac(new)  # r_new: the plain solve's
                if not ok_new:  # pragma: no cover - the primal ran, its tangents did not
                    lam *= 4.0
                    continue
                pred = reduction(s)
                rho = (cost - cost_new) / pred if pred > 0 else 1.0
                lam = lam * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3) if rho > 0 else lam * 2
                dtheta = float(np.max(np.abs(s)))
                rel = (cost - cost_new) / cost
                theta, r, J, cost = new, r_new, J_new, cost_new
                accepted = True
                break
            lam *= 4.0
        if log:
            unit = " (weighted)" if getattr(problem, "weighted", False) else " N"
            log(f"{label}iteration {it}/{max_iter}: rms {math.sqrt(cost / r.size):.4g}{unit}, "
                f"lambda {lam:.2g}" + ("" if accepted else " (no downhill step)")
                + (f" ({time.time() - clock:.0f} s)" if clock is not None else ""))
        if not accepted:
            converged, msg = True, ("no downhill step (at a minimum to solver accuracy)"
                                    if lam >= 1e12 else "no step left above xtol or ftol")
            break
        if rel < ftol:
            converged, msg = True, "relative cost change below ftol"
            break
        if dtheta < xtol:
            converged, msg = True, "relative parameter step below xtol"
            break
    return LMResult(theta, cost, converged, it, msg, r, J)


# ---- statistics ------------------------------------------------------------------------------
def integrated_autocorrelation(r: np.ndarray, max_lag: int = 2000) -> float:
    """τ = 1 + 2Σρₖ over Geyer's initial positive sequence (pairs ρ₂ₘ + ρ₂ₘ₊₁ > 0)."""
    e = np.asarray(r, float) - np.mean(r)
    n = e.size
    if n < 4 or not np.any(e):
        return 1.0
    m = min(max_lag, n - 2)
    f = np.fft.rfft(e, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[: m + 2] / (e @ e)
    tau = 1.0
    for k in range(1, m, 2):
        pair = acf[k] + acf[k + 1]
        if pair <= 0:
            break
        tau += 2.0 * pair
    return float(max(tau, 1.0))


def jacobian_outliers(J, names, ratio: float = 1e6) -> list:
    """Names whose Jacobian column norm exceeds `ratio` × the median column norm: a derivative
    of that size is no physics but a tangent that blew up in the solve (seen with friction =
    "dahl_p" on one run: 4e12 against 3e2 by central differences, §16)."""
    if J is None or J.size == 0:
        return []
    c = np.linalg.norm(np.asarray(J), axis=0)
    ok = np.isfinite(c)
    med = float(np.median(c[ok])) if ok.any() else 0.0
    return [n for n, v in zip(names, c) if not np.isfinite(v) or (med > 0 and v > ratio * med)]


def fit_statistics(r, J, values, n_params: int, segments=None, is_log=None) -> dict:
    """Gauss–Newton covariance, standard errors, correlation, τ-corrected errors (module doc).
    `is_log[i]` False: θᵢ is the value itself (an adjuster coefficient), its error is sd."""
    n = r.size
    dof = max(n - n_params, 1)
    s2 = float(r @ r) / dof
    JTJ = J.T @ J
    cov = s2 * np.linalg.pinv(JTJ, rcond=1e-12, hermitian=True)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    if segments is None:
        tau = integrated_autocorrelation(r)
    else:  # per recording, weighted by its length
        taus = [integrated_autocorrelation(r[a:b]) for a, b in segments]
        tau = float(np.average(taus, weights=[b - a for a, b in segments]))
    values = np.asarray(values, float)
    scale = values if is_log is None else np.where(np.asarray(is_log, bool), values, 1.0)
    return dict(sigma=math.sqrt(s2), cov_log=cov, stderr=scale * sd,
                stderr_corrected=scale * sd * math.sqrt(tau), correlation=corr, tau=tau,
                n_effective=n / tau, cond=float(np.linalg.cond(JTJ)))


# ---- the fit ---------------------------------------------------------------------------------
@dataclasses.dataclass
class FitResult:
    """A finished fit: fitted parameters (`params`, the first recording's with its own
    settings), statistics and per-start reports. `as_json()` gives docs/cli.md's `fit.json`."""

    model: str
    params: Params
    free: tuple
    values: np.ndarray
    stats: dict
    rms: float
    rms_relative: float
    r2: float
    baseline_rms: float
    n_samples: int
    converged: bool
    recordings: list
    starts: list
    per_recording: list
    seconds: float
    warnings: list
    separate_valves: bool
    rtol: float
    atol: float
    adjusters: Optional[dict] = None
    at_bound: list = dataclasses.field(default_factory=list)
    n_fitted: Optional[int] = None
    friction: str = "tanh"
    weighting: str = "samples"
    compliance: str = "constant"
    valve: str = "static"
    zeros: bool = False

    def params_for_recording(self, i: int, rec, positions: Optional[dict] = None) -> Params:
        """The fitted damper as it ran recording `rec` (its overrides, e.g. p_gas, and its
        adjuster `positions`)."""
        p = self.params.replace(**rec.overrides) if rec.overrides else self.params
        if self.adjusters and positions:
            from jaxdamper.calibration.adjusters import adjusted_params

            p = adjusted_params({"adjusters": self.adjusters, "params": {}}, positions,
                                params=p)
            p = _concrete(p)
        return p

    def as_json(self, provenance: Optional[dict] = None) -> dict:
        st = self.stats
        out = {
            "model": self.model,
            "params": params_as_dict(self.params),
            "free": list(self.free),
            "stderr": {n: float(v) for n, v in zip(self.free, st["stderr"])},
            "stderr_corrected": {n: float(v) for n, v in zip(self.free, st["stderr_corrected"])},
            "correlation": [[float(c) for c in row] for row in st["correlation"]],
            "rms": self.rms,
            "rms_relative": self.rms_relative,
            "r2": self.r2,
            "baseline_rms": self.baseline_rms,
            "n_samples": self.n_samples,
            "converged": self.converged,
            "recordings": self.recordings,
            "residual_tau": st["tau"],
            "n_effective": st["n_effective"],
            "residual_sigma": st["sigma"],
            "warnings": self.warnings,
            "starts": self.starts,
            "per_recording": self.per_recording,
            "separate_valves": self.separate_valves,
            "rtol": self.rtol,
            "atol": self.atol,
            "seconds": self.seconds,
        }
        if self.adjusters is not None:
            out["adjusters"] = self.adjusters
            out["recordings"] = [dict(file=e["name"], rms=e["rms"],
                                      rms_relative=e["rms_relative"], r2=e["r2"],
                                      baseline_rms=e["baseline_rms"], n_samples=e["n_samples"],
                                      set=dict(e["overrides"], **e.get("positions", {})),
                                      **({"zero": e["zero"]} if self.zeros else {}))
                                 for e in self.per_recording]
        out["at_bound"] = list(self.at_bound)
        out["friction"] = self.friction
        out["weighting"] = self.weighting
        out["compliance"] = self.compliance
        if self.valve != "static":
            out["valve"] = self.valve
        if self.zeros:
            out["load_cell_zero"] = "fitted"
        if self.n_fitted is not None and self.n_fitted != self.n_samples:
            out["n_fitted"] = self.n_fitted
        if provenance is not None:
            out["provenance"] = provenance
        return _finite(out)


def _finite(obj):
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


# Parameters a model never reads (a free one would leave a zero Jacobian column).
_NOT_READ = {"f_crit", "backlash"}
UNUSED = {
    "quasi-static-valve": _NOT_READ | {"d_b", "l_b", "m_v", "delta", "reb_m_v", "reb_delta"},
    "full": _NOT_READ | {"d_b", "l_b"},
    "compressible": _NOT_READ | {"d_b", "l_b"} | set(VALVE_FIELDS) | set(REBOUND_FIELDS),
    "valve-flow": _NOT_READ,
}
MAX_STARTS = 1000
WEIGHTINGS = ("samples", "recordings")
MAX_SAMPLE_EVERY = 1000


def check_fit_options(starts: int, sample_every: int = 1, max_cycles=None) -> None:
    """Refuse a start count or subsampling outside what a fit can do, before any solve."""
    if isinstance(starts, bool) or not isinstance(starts, int) or not 1 <= starts <= MAX_STARTS:
        raise ValueError(f"starts={starts!r}: must be an integer from 1 to {MAX_STARTS}")
    if isinstance(sample_every, bool) or not isinstance(sample_every, int) or not (
            1 <= sample_every <= MAX_SAMPLE_EVERY):
        raise ValueError(f"sample_every={sample_every!r}: must be an integer from 1 to "
                         f"{MAX_SAMPLE_EVERY}")
    if max_cycles is not None and (isinstance(max_cycles, bool) or not isinstance(
            max_cycles, (int, float)) or not (0 < max_cycles < 1e6)):
        raise ValueError(f"max_cycles={max_cycles!r}: must be a number > 0")


def check_free(free: Sequence[str], base: Params, bounds: dict,
               model: Optional[str] = None, friction: str = "tanh",
               valve: str = "static", compliance: Optional[str] = None) -> None:
    """Refuse unknown, unused (by `model`) or non-positive free parameters before any
    solve."""
    if not free:
        raise ValueError("no free parameters: give --free a,b,… or [fit] free = [...]")
    seen = set()
    for n in free:
        if n not in ALL_NAMES:
            raise ValueError(f"free parameter {n!r} is unknown: allowed are {', '.join(ALL_NAMES)}")
        if n in seen:
            raise ValueError(f"free parameter {n!r} is given twice")
        lagged = valve == "lag" and n in ("delta", "reb_delta")  # τ = δ/k of the lag
        if model is not None and n in UNUSED.get(model, ()) and not lagged:
            raise ValueError(f"free parameter {n!r}: {n} does not affect this model ({model}); "
                             "leave it fixed")
        if model is not None and n == "p_hys" and valve != "hysteresis":
            raise ValueError("free parameter 'p_hys': p_hys does not affect this model (its "
                             "valve has no hysteresis; valve = \"hysteresis\" reads it)")
        if model is not None and n == "p_knee" and valve != "progressive":
            raise ValueError("free parameter 'p_knee': p_knee does not affect this model (its "
                             "valve cracks sharply; valve = \"progressive\" reads it)")
        if model is not None and n == "k_f" and friction not in DAHL_LAWS:
            raise ValueError("free parameter 'k_f': k_f does not affect this model (its seal "
                             "friction is tanh; friction = \"dahl\" reads it)")
        if model is not None and n in ("mu_p", "f_c_reb") and friction != "dahl_p":
            raise ValueError(f"free parameter {n!r}: {n} does not affect this model (its seal "
                             "level is fixed; friction = \"dahl_p\" reads it)")
        if model is not None and n == "r_f" and friction != "dahl_r":
            raise ValueError("free parameter 'r_f': r_f does not affect this model (its seal "
                             "does not relax; friction = \"dahl_r\" reads it)")
        if model is not None and n == "m_air" and compliance not in (None, "air_m"):
            raise ValueError("free parameter 'm_air': m_air does not affect this model (its "
                             "compressibility law has no free exponent; compliance = "
                             "\"air_m\" reads it)")
        seen.add(n)
        if n not in bounds:
            raise ValueError(f"free parameter {n!r} has no bounds: give [bounds] {n} = [lo, hi] "
                             "in the config")
        lo, hi = bounds[n]
        if not (0 < lo < hi and math.isfinite(hi)):
            raise ValueError(f"bounds of {n!r} = [{lo}, {hi}] are invalid: need 0 < lo < hi")


def check_coef_start(coef_start, adjusters) -> None:
    """Start values of adjuster coefficients (`fit_model(coef_start=…)`, the config's
    `[adjuster_starts]`): each name one of the adjuster model's `coef_names()`, each value
    finite and inside its law's bounds. Raises ValueError (one line)."""
    if not coef_start:
        return
    names = adjusters.coef_names() if adjusters is not None else ()
    for n, v in coef_start.items():
        if n not in names:
            raise ValueError(f"{n!r}: not a coefficient of this fit" + (
                f" (its coefficients: {', '.join(names)})" if names else
                " (it fits no adjusters: they need a test log, --recordings LOG.toml)"))
        v = float(v)
        lo, hi = adjusters.coef_bounds()[names.index(n)]
        if not (math.isfinite(v) and lo <= v <= hi):
            raise ValueError(f"{n}={v!r}: must be a finite number in "
                             f"[{lo:g}, {hi:g}]")


_INSIDE = ("d", "d_reb", "d_b", "d_v", "reb_d_v")
# where a free parameter whose value 0 switches its term off starts its log-scale fit (§16):
# close to the smaller model, mu_p = 0.01 is a 0.7 % heavier seal at 100 psi
_ZERO_START = {"mu_p": 0.01, "r_f": 1.0}


def inside_piston_bounds(bounds: dict, base: Params, free) -> dict:
    """`bounds` with the upper bound of every orifice and valve diameter cut to 0.99 of the
    piston's, sqrt(4A/π), when A is not free: `Params` refuses a wider one, and a fit that
    walked there (a full-data log fit did, reb_d_v → 54 mm on a 25 mm piston) failed at its
    end instead of staying inside."""
    out = dict(bounds)
    if "A" in free:
        return out
    piston = 0.99 * math.sqrt(4.0 * float(base.A) / math.pi)
    for n in _INSIDE:
        if n in out and out[n][0] < piston < out[n][1]:
            out[n] = (out[n][0], piston)
    return out


def _value(p: Params, name: str) -> float:
    if name.startswith("reb_"):
        return float(getattr(p.rebound_valve, name[4:]))
    v = getattr(p, name)
    if v is None and name in ("d_reb", "l_reb", "f_c_reb"):  # unset rebound = the main one
        v = getattr(p, name[:-4])
    if v is None and name == "f_crit":
        v = p.critical_force
    return float(v)


def fit_model(recordings, *, model: str = "quasi-static-valve", base: Optional[Params] = None,
              free: Optional[Sequence[str]] = None, bounds: Optional[dict] = None,
              starts: int = 4, refine: int = 2, seed: int = 0, max_iter: int = 40,
              separate_valves: Optional[bool] = None, rtol: float = DEFAULT_RTOL,
              atol: float = DEFAULT_ATOL, progress: bool = True,
              log: Optional[Callable[[str], None]] = None,
              extra_starts: Sequence[dict] = (), adjusters=None,
              positions: Optional[Sequence[dict]] = None, coef_start: Optional[dict] = None,
              sample_every: int = 1, max_cycles: Optional[float] = None,
              friction: str = "tanh", weighting: str = "samples",
              ftol: float = 1e-9, compliance: str = "constant",
              valve: str = "static", zeros: bool = False) -> FitResult:
    """Fit `free` parameters of `model` to `recordings` (list of `Recording`).

    `base` holds the fixed parameters and the starting values of the free ones; each
    recording's `overrides` (e.g. its `p_gas`) are applied to its own copy. `starts` points
    are tried (the given start and log-normal perturbations of it, σ = 0.5), the `refine` best
    by cost are iterated by LM; a start that fails is reported in `starts`, not raised.
    `extra_starts`: more start points, each a dict of free-parameter values (the rest from
    `base`), tried after those.

    A test log: `adjusters` (an `AdjusterModel`) and `positions` (one dict name → position
    per recording) fit the adjuster coefficients (start `coef_start`, default 0) jointly with
    the free parameters, which are then the damper at the reference positions.
    `sample_every`/`max_cycles` subsample the fitted residual (`Problem`); the reported RMS,
    R² and per-recording numbers are always over every fitted sample.
    `weighting`: `"samples"` (every sample alike: least squares in newtons) or `"recordings"`
    (recording i's residuals divided by b_i·sqrt(n_i/n̄), b_i its own algebraic baseline RMS,
    n_i its fitted samples: each recording's (RMS/baseline)² counts once, so a soft 100 N run
    is not drowned by a stiff 1 kN one, nor a 10-cycle run by a 100-cycle one).
    `zeros`: each recording's load-cell zero is fitted too (a constant force added to the
    model's on that recording, profiled out of the least squares: docs/calibration.md §21);
    the damper's parameters are then fitted to the force's changes only, and each recording's
    zero is reported (`per_recording[i]["zero"]`, N). A prediction of another run has no zero.
    """
    from jaxdamper.calibration.baseline import fit_baseline

    t_start = time.time()
    base = base if base is not None else Params()
    free = tuple(free) if free is not None else DEFAULT_FREE[model]
    if separate_valves is None:
        separate_valves = base.rebound is not None or any(n.startswith("reb_") for n in free) \
            or (adjusters is not None and any(t.startswith("reb_") for t in adjusters.targets))
    if separate_valves:
        base = base.with_rebound_valve()
    bounds = inside_piston_bounds(dict(DEFAULT_BOUNDS, **(bounds or {})), base, free)
    check_free(free, base, bounds, model, friction, valve, compliance)
    if not separate_valves and any(n.startswith("reb_") for n in free):
        raise ValueError("free rebound-valve parameters (reb_*) need separate_valves = true")
    check_fit_options(starts, sample_every, max_cycles)
    if log is None:
        log = (lambda s: print(f"jaxdamper fit: {s}", file=sys.stderr, flush=True)) if progress \
            else None
    n_adj = 0
    pos_arrays = None
    coef_names = ()
    if adjusters is not None:
        n_adj = len(adjusters.names)
        if positions is None or len(positions) != len(recordings):
            raise ValueError("a fit with adjusters needs one positions table per recording")
        pos_arrays = []
        for rec, pos in zip(recordings, positions):
            missing = [n for n in adjusters.names if n not in pos]
            if missing:
                raise ValueError(f"recording {rec.name!r} has no position for adjuster "
                                 f"{missing[0]!r}")
            pos_arrays.append([float(pos[n]) for n in adjusters.names])
        coef_names = adjusters.coef_names()
    mdl = model_by_name(model, separate_valves, friction, compliance, valve)
    bases = [base.replace(**rec.overrides) if rec.overrides else base for rec in recordings]
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting={weighting!r}: allowed are {', '.join(WEIGHTINGS)}")
    baselines = [fit_baseline(rec) for rec in recordings]
    weights = None
    if weighting == "recordings":
        n_mean = np.mean([rec.n_samples for rec in recordings])
        weights = [1.0 / (max(b.rms, 1e-9) * math.sqrt(rec.n_samples / n_mean))
                   for b, rec in zip(baselines, recordings)]
    prob = Problem(mdl, bases, free, recordings, rtol, atol, adjusters=adjusters,
                   positions=pos_arrays, sample_every=sample_every, max_cycles=max_cycles,
                   weights=weights, zeros=zeros)
    if log and prob.subsampled:
        log(f"fitting {prob.n_samples} of {sum(r.n_samples for r in recordings)} samples "
            f"(every {sample_every}th" + (f", first {max_cycles:g} cycles" if max_cycles else "")
            + "); the reported RMS is over all of them")
    cb = adjusters.coef_bounds() if adjusters is not None else []
    lo = np.concatenate([np.log([bounds[n][0] for n in free]), [c[0] for c in cb]])
    hi = np.concatenate([np.log([bounds[n][1] for n in free]), [c[1] for c in cb]])
    theta0 = np.log([_value(base, n) or _ZERO_START.get(n, 0.0) for n in free])
    if np.any(theta0 < lo[:len(free)]) or np.any(theta0 > hi[:len(free)]):
        i = int(np.argmax((theta0 < lo[:len(free)]) | (theta0 > hi[:len(free)])))
        raise ValueError(f"start value {free[i]}={math.exp(theta0[i])!r} is outside its bounds "
                         f"[{bounds[free[i]][0]}, {bounds[free[i]][1]}]")
    try:
        check_coef_start(coef_start, adjusters)
    except ValueError as e:
        raise ValueError(f"coef_start {e}") from None
    c0 = np.array([float((coef_start or {}).get(n, 0.0)) for n in coef_names])
    theta0 = np.concatenate([theta0, np.clip(c0, lo[len(free):], hi[len(free):])])
    is_log = np.array([True] * len(free) + [False] * n_adj)
    names_all = free + coef_names
    rng = np.random.default_rng(seed)
    sig = np.where(is_log, 0.5, 0.05)
    points = [theta0] + [np.clip(theta0 + sig * rng.standard_normal(theta0.size), lo, hi)
                         for _ in range(max(starts, 1) - 1)]
    for extra in extra_starts:
        bad = set(extra) - set(free)
        if bad:
            raise ValueError(f"extra start names {sorted(bad)[0]!r}, not a free parameter: "
                             f"free are {', '.join(free)}")
        th = theta0.copy()
        for i, n in enumerate(free):
            if n in extra:
                th[i] = math.log(float(extra[n]))
        points.append(np.clip(th, lo, hi))
    report = []
    screened = []
    for i, th in enumerate(points):
        r, ok = prob.residual(th)
        c = float(r @ r) if ok else math.inf
        vals = np.where(is_log, np.exp(th), th)
        report.append(dict(start=i, values={n: float(v) for n, v in zip(names_all, vals)},
                           initial_rms=math.sqrt(c / r.size) if ok else None,
                           status="ok" if ok else "solver failed at the start"))
        if log:
            log(f"start {i}/{len(points)}: rms {math.sqrt(c / r.size):.4g}"
                f"{' (weighted)' if prob.weighted else ' N'} "
                f"({time.time() - t_start:.0f} s)" if ok else
                f"start {i}: the solver failed (reported, skipped)")
        if ok:
            screened.append((c, i))
    if not screened:
        raise ValueError("every start failed: the solver could not run the model at any start "
                         "(check the start values and bounds)")
    best = None
    for _, i in sorted(screened)[: max(refine, 1)]:
        res = levenberg_marquardt(prob, points[i], lo, hi, max_iter=max_iter, log=log,
                                  label=f"start {i} ", clock=t_start, ftol=ftol)
        report[i].update(final_rms=math.sqrt(res.cost / prob.n_samples) if res.r is not None
                         else None, converged=res.converged, iterations=res.iterations,
                         message=res.message)
        if res.r is None:
            report[i]["status"] = "failed: " + res.message
            continue
        if best is None or res.cost < best.cost:
            best = res
    if best is None:
        raise ValueError("every start failed during the iterations")
    values = np.where(is_log, np.exp(best.theta), best.theta)
    # the zeros are parameters too (len(recordings) more for the degrees of freedom)
    st = fit_statistics(best.r, best.J, values,
                        len(names_all) + (len(recordings) if zeros else 0), _segments(prob),
                        is_log)
    zero = prob.zeros_at(best.theta)
    warnings = []
    wild = jacobian_outliers(best.J, names_all)
    if wild:
        warnings.append(f"the Jacobian's column of {', '.join(wild)} is > 1e6 times the median "
                        "column: the standard errors and correlations are not meaningful (a "
                        "forward-mode derivative through the solve that central differences do "
                        "not confirm, docs/calibration.md §16); the fitted values are")
    for a in range(len(names_all)):
        for b in range(a + 1, len(names_all)):
            if abs(st["correlation"][a, b]) > 0.95 and not wild:
                warnings.append(f"{names_all[a]} and {names_all[b]} are correlated (rho = "
                                f"{st['correlation'][a, b]:+.3f}): the data cannot separate them")
    at_bound = [n for n, th, l, h in zip(names_all, best.theta, lo, hi)
                if th <= l + 1e-9 or th >= h - 1e-9]
    for n in at_bound:
        warnings.append(f"{n} ended on its bound: its standard error is not meaningful")
    # summary over the fitted samples of all recordings, and each recording's own
    per, meas_all, r_all = [], [], []
    off = 0
    for i, rec in enumerate(recordings):
        meas = rec.force[rec.mask]
        if prob.subsampled:  # every fitted sample, from a solve over the whole recording
            p_i = prob.params_at(best.theta, i, at_positions=True)
            out, code = simulate_recording(mdl, p_i, rec, rtol, atol)
            rr = (out["force"][rec.mask] + zero[i] - meas if code == 0
                  else np.full(meas.size, np.nan))
        else:
            n = prob.n_valid[i]
            rr = best.r[off:off + n] / prob.weights[i]
            off += n
        meas_all.append(meas)
        r_all.append(rr)
        b = baselines[i]
        rms_i = float(np.sqrt(np.mean(rr**2)))
        entry = dict(name=rec.name, rms=rms_i, rms_relative=rms_i / float(np.ptp(meas)),
                     r2=float(1 - np.sum(rr**2) / np.sum((meas - meas.mean())**2)),
                     baseline_rms=b.rms, n_samples=int(rec.n_samples), overrides=rec.overrides,
                     info={k: v for k, v in rec.info.items() if k != "source"})
        if adjusters is not None:
            entry["positions"] = {n: float(positions[i][n]) for n in adjusters.adjusters}
        if zeros:
            entry["zero"] = zero[i]
        per.append(entry)
    meas_all = np.concatenate(meas_all)
    r_all = np.concatenate(r_all)
    rms = float(np.sqrt(np.mean(r_all**2)))
    r2 = float(1 - np.sum(r_all**2) / np.sum((meas_all - meas_all.mean())**2))
    baseline_rms = float(np.sqrt(np.sum([p["baseline_rms"]**2 * p["n_samples"] for p in per])
                                 / sum(p["n_samples"] for p in per)))
    converged = bool(best.converged)
    if not math.isfinite(rms):
        warnings.append("the model's force is not finite on some recording: this fit is not "
                        "usable")
        converged = False
    elif not r2 > 0:
        warnings.append(f"R² = {r2:.3g} <= 0: the model explains less than the mean force")
        converged = False
    for e in per:
        if not e["r2"] > 0:
            warnings.append(f"recording {e['name']}: R² = {e['r2']:.3g} <= 0")
    if log:
        for w in warnings:
            log("warning: " + w)
    fitted = prob.params_at(best.theta, 0)
    adj_json = None
    if adjusters is not None:
        adj_json = adjusters.as_json(best.theta[len(free):], st["stderr"][len(free):])
    return FitResult(model=model, params=fitted, free=names_all, values=values, stats=st,
                     rms=rms, rms_relative=rms / float(np.ptp(meas_all)), r2=r2,
                     baseline_rms=baseline_rms, n_samples=int(meas_all.size),
                     converged=converged, recordings=[r.name for r in recordings],
                     starts=report, per_recording=per, seconds=time.time() - t_start,
                     warnings=warnings, separate_valves=bool(separate_valves), rtol=rtol,
                     atol=atol, adjusters=adj_json, at_bound=at_bound,
                     n_fitted=prob.n_samples, friction=friction, weighting=weighting,
                     compliance=compliance, valve=valve, zeros=bool(zeros))


def _segments(prob: Problem):
    out, a = [], 0
    for n in prob.n_valid:
        out.append((a, a + n))
        a += n
    return out
