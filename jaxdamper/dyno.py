"""A virtual damper test rig (dyno): the damper curve of a model, and the same curve picked from a
measured recording (docs/dyno.md).

**The standard sine test.** At stroke S (peak-to-peak) and peak speed v the rig runs

    y(t) = −(S/2)·cos(ωt),   ẏ(t) = (S/2)·ω·sin(ωt),   ω = 2v/S,

from rest at the fully extended end of the stroke (y = −S/2, ẏ = 0 at t = 0, as a crank dyno
starts; + = compression, docs/models.md §5), for N cycles of period T = 2π/ω. The last complete
cycle [(N−1)·T, N·T] is evaluated while the solver integrates it (`metrics.solve_period`, the
`metrics.PeriodMonitor` of the sweeps; docs/metrics.md):

* `force_compression` [N]: the largest force of the cycle, F_c = max F (it occurs while ẏ > 0,
  the compression half: F resists ẏ);
* `force_rebound` [N]: the most negative force of the cycle, F_r = min F (ẏ < 0; negative);
* `energy` [J]: the work dissipated over the cycle, W = ∮F dy = ∫F·ẏ dt (the work state the
  ODE models carry, docs/models.md §5), from the solver's own end states;
* `valve_openings` (per cycle), `valve_open_fraction`, `valve_travel_max`, `n_steps`, `status`.

Every speed of the test is one lane of one vmapped, jitted solve (`dyno_batch`): the stroke, the
speeds and the parameters are traced, so a new speed list or design does not recompile; only a
new number of speeds, of cycles or another model does.

**The continuous profile** (`continuous_profile`): one cycle of the sine at the top speed from
rest, y = −(S/2)·cos(ωt), ω = 2v_max/S: the velocity runs from 0 up to v_max and back to 0
(compression), then to −v_max and back (rebound), and the whole F–v trace is the curve of every
speed in one stroke. The forces at the listed speeds are read on its accelerating branches at the
exact instants ẏ = ±vᵢ, t = asin(vᵢ/v_max)/ω (compression) and T/2 + asin(vᵢ/v_max)/ω (rebound),
which the solver saves (diffrax's dense output at those instants, not a nearest sample).

**A measured recording** (`recording_curve`): cycles are the upward mid-stroke crossings of the
smoothed displacement; in each complete cycle the compression peak force (largest F while
ẏ > 0) and peak speed (largest ẏ), the rebound peak force (smallest F while ẏ < 0) and peak
speed, and the energy ∮F dy (trapezoid over the samples, between the crossing instants
interpolated between samples). The first cycle (start-up) is left out
and the others are averaged, in the JSON shape of the model's curve so that the two overlay.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional, Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxdamper._atomic import atomic_path
from jaxdamper.batch import model_for
from jaxdamper.inputs import Harmonic
from jaxdamper.metrics.period import _solve_period, with_loop
from jaxdamper.params import Params
from jaxdamper.solve import (
    DEFAULT_ATOL,
    DEFAULT_MAX_STEPS,
    DEFAULT_RTOL,
    _solve_ode,
    as_traced,
    default_solver,
    solver_for_adjoint,
)

__all__ = ["DEFAULT_SPEEDS", "DEFAULT_STROKE", "DEFAULT_CYCLES", "CURVE_COLUMNS", "DynoCurve",
           "dyno", "dyno_curve", "dyno_batch", "dyno_drive", "cycle_metrics", "curve_metrics",
           "dyno_loops", "continuous_profile", "recording_curve", "concat_curves", "check_test",
           "curve_rms_relative", "plot_dyno"]

# An OEM speed set (m/s) and a common dyno stroke (peak-to-peak, m).
DEFAULT_SPEEDS = (0.13, 0.26, 0.52, 1.05)
DEFAULT_STROKE = 0.05
DEFAULT_CYCLES = 3
CURVE_COLUMNS = ("speed", "frequency", "force_compression", "force_rebound", "energy")


def check_test(stroke, speeds, cycles) -> tuple:
    """Validate a sine test; returns (stroke float, speeds tuple, cycles int).
    Raises `ValueError` with one line naming the item and what is allowed."""
    if isinstance(stroke, bool) or not isinstance(stroke, (int, float)) or not (
            math.isfinite(stroke) and stroke > 0):
        raise ValueError(f"stroke {stroke!r} is invalid: must be a finite length > 0 (m, "
                         "peak-to-peak)")
    sp = tuple(speeds)
    if not sp:
        raise ValueError("speeds: give at least one peak speed (m/s)")
    for v in sp:
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not (
                math.isfinite(v) and v > 0):
            raise ValueError(f"speed {v!r} is invalid: every speed must be a finite number > 0 "
                             "(m/s)")
    if isinstance(cycles, bool) or int(cycles) != cycles or cycles < 1:
        raise ValueError(f"cycles {cycles!r} is invalid: must be an integer >= 1 (the last "
                         "complete cycle is evaluated)")
    return float(stroke), tuple(float(v) for v in sp), int(cycles)


def dyno_drive(stroke, omega) -> Harmonic:
    """y(t) = −(S/2)·cos(ωt) [m]: `stroke` S and `omega` ω may be traced."""
    a = jnp.reshape(-0.5 * jnp.asarray(stroke, jnp.float64), (1,))
    return Harmonic(a=a, b=jnp.zeros(1), omega=jnp.asarray(omega, jnp.float64))


def cycle_metrics(model, params: Params, stroke, speed, cycles: int, *, solver=None,
                  rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL, max_steps: int = DEFAULT_MAX_STEPS,
                  adjoint: Optional[diffrax.AbstractAdjoint] = None) -> dict:
    """The sine test at one peak `speed` [m/s] (module doc): pure and traceable in `params`,
    `stroke` and `speed`, so it vmaps over speeds and differentiates (forward mode).

    **Returns:** dict of scalars `force_compression`, `force_rebound` [N], `energy` [J],
    `frequency` [Hz], `valve_openings`, `valve_open_fraction`, `valve_travel_max` [m],
    `n_steps`, `status` (0 = success, else diffrax's result code)."""
    omega = 2.0 * jnp.asarray(speed, jnp.float64) / jnp.asarray(stroke, jnp.float64)
    drive = dyno_drive(stroke, omega)
    args = as_traced(model.make_args(params, drive))
    period = 2.0 * jnp.pi / omega
    t_end = cycles * period
    t_s = (cycles - 1) * period
    # the loop by the lanes of the speeds' vmap (metrics.period.with_loop)
    solver = with_loop(solver if solver is not None else default_solver(), args, t_s, t_end)
    y_end, mon, stats = _solve_period(model, args, t_s, t_end, solver, jnp.asarray(rtol),
                                      jnp.asarray(atol), int(max_steps), adjoint, 1,
                                      cycles > 1)
    return dict(force_compression=mon["f_max"], force_rebound=mon["f_min"],
                energy=(y_end[-1] - mon["w_start"]) * args.work_scale,
                frequency=omega / (2.0 * jnp.pi), valve_openings=mon["openings"],
                valve_open_fraction=mon["open_time"] / period, valve_travel_max=mon["x_max"],
                n_steps=stats["n_steps"], status=stats["result"])


def curve_metrics(model, params: Params, stroke, speeds, cycles: int, **kw) -> dict:
    """`cycle_metrics` at every speed of `speeds` (shape `[S]`), one `jax.vmap`; traceable
    (the target-curve design differentiates it). **Returns:** dict of `[S]` arrays."""
    fn = lambda v: cycle_metrics(model, params, stroke, v, cycles, **kw)
    return jax.vmap(fn)(jnp.asarray(speeds, jnp.float64))


@eqx.filter_jit
def _dyno_jit(model, params, stroke, speeds, cycles, solver, rtol, atol, max_steps):
    return curve_metrics(model, params, stroke, speeds, cycles, solver=solver, rtol=rtol,
                         atol=atol, max_steps=max_steps)


def dyno_batch(model, params: Params, stroke, speeds, cycles: int, *, solver=None,
               rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL, max_steps: int = DEFAULT_MAX_STEPS) -> dict:
    """One jitted, vmapped solve of the whole test (every speed a lane). `model` an ODE model
    object; numbers are passed traced, so a new stroke, speed list or parameter set does not
    recompile. **Returns:** dict of numpy `[S]` arrays (keys of `cycle_metrics`)."""
    solver = solver if solver is not None else default_solver()
    out = _dyno_jit(model, as_traced(params), jnp.asarray(stroke, jnp.float64),
                    jnp.asarray(speeds, jnp.float64), int(cycles), solver,
                    jnp.asarray(rtol, jnp.float64), jnp.asarray(atol, jnp.float64),
                    int(max_steps))
    return {k: np.asarray(v) for k, v in out.items()}


@dataclasses.dataclass
class DynoCurve:
    """A damper curve: `stroke` [m, peak-to-peak], per speed `speeds` [m/s], `frequency` [Hz],
    `force_compression` [N, peak force at + velocity], `force_rebound` [N, peak force at −
    velocity, negative], `energy` [J per cycle]; `extra` more per-speed columns
    (`valve_openings`, `n_steps`, `status`, …); `info` what made it (model, cycles, protocol)."""

    stroke: float
    speeds: np.ndarray
    frequency: np.ndarray
    force_compression: np.ndarray
    force_rebound: np.ndarray
    energy: np.ndarray
    extra: dict = dataclasses.field(default_factory=dict)
    info: dict = dataclasses.field(default_factory=dict)

    def to_json(self) -> dict:
        """The `jaxdamper dyno --json` object (docs/cli.md)."""
        out = dict(stroke=float(self.stroke))
        for k in ("speeds", "frequency", "force_compression", "force_rebound", "energy"):
            out[k] = [float(v) for v in getattr(self, k)]
        for k, v in self.extra.items():
            out[k] = [_num(x) for x in np.asarray(v)]
        out.update(self.info)
        return out

    def rows(self):
        cols = list(CURVE_COLUMNS) + list(self.extra)
        arrs = [self.speeds, self.frequency, self.force_compression, self.force_rebound,
                self.energy] + [np.asarray(v, float) for v in self.extra.values()]
        return cols, np.column_stack([np.asarray(a, float) for a in arrs])

    def to_csv(self, path: str) -> None:
        """`curve.csv`: header row, one row per speed (`CURVE_COLUMNS` then `extra`)."""
        cols, arr = self.rows()
        with atomic_path(path) as tmp:
            np.savetxt(tmp, arr, delimiter=",", header=",".join(cols), comments="", fmt="%.10g")


def _num(x):
    x = float(x)
    return int(x) if x.is_integer() and abs(x) < 2**53 else x


def _model_object(model, params: Params):
    return model_for(model, params) if isinstance(model, str) else model


def dyno(params: Optional[Params] = None, *, model="full", stroke: float = DEFAULT_STROKE,
         speeds: Sequence[float] = DEFAULT_SPEEDS, cycles: int = DEFAULT_CYCLES, solver=None,
         rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
         max_steps: int = DEFAULT_MAX_STEPS) -> DynoCurve:
    """The standard sine test (module doc) of one damper.

    **Arguments:** `params` (default: the reference set); `model` a name (`full`,
    `compressible`, `valve-flow`) or an ODE model object (e.g. the calibration's
    quasi-static-valve model); `stroke` [m, peak-to-peak]; `speeds` peak speeds [m/s];
    `cycles` per speed (the last is evaluated); tolerances as `simulate`.

    **Returns:** a `DynoCurve`; a speed whose solve failed has `status` ≠ 0 in `extra`.
    """
    p = params if params is not None else Params()
    stroke, speeds, cycles = check_test(stroke, speeds, cycles)
    m = _model_object(model, p)
    r = dyno_batch(m, p, stroke, speeds, cycles, solver=solver, rtol=rtol, atol=atol,
                   max_steps=max_steps)
    extra = {k: r[k] for k in ("valve_openings", "valve_open_fraction", "valve_travel_max",
                               "n_steps", "status")}
    return DynoCurve(stroke=stroke, speeds=np.array(speeds), frequency=r["frequency"],
                     force_compression=r["force_compression"], force_rebound=r["force_rebound"],
                     energy=r["energy"], extra=extra,
                     info=dict(protocol="sine", cycles=cycles,
                               model=getattr(m, "name", type(m).__name__)))


dyno_curve = dyno  # the name the package exports (`jaxdamper.dyno` is this module)


@eqx.filter_jit
def _loops_jit(model, params, stroke, speeds, cycles, n, solver, rtol, atol, max_steps):
    def one(v):
        omega = 2.0 * v / stroke
        period = 2.0 * jnp.pi / omega
        args = model.make_args(params, dyno_drive(stroke, omega))
        ts = (cycles - 1) * period + jnp.linspace(0.0, 1.0, n) * period
        _, out, stats = _solve_ode(model, args, ts, solver, rtol, atol, max_steps, None,
                                   jnp.zeros(()), None)
        return dict(t=ts, y=out["y"], ydot=out["ydot"], force=out["force"],
                    status=stats["result"])

    return jax.vmap(one)(speeds)


def dyno_loops(params: Optional[Params] = None, *, model="full", stroke: float = DEFAULT_STROKE,
               speeds: Sequence[float] = DEFAULT_SPEEDS, cycles: int = DEFAULT_CYCLES,
               n_save: int = 401, solver=None, rtol: float = DEFAULT_RTOL,
               atol: float = DEFAULT_ATOL, max_steps: int = DEFAULT_MAX_STEPS) -> dict:
    """The last cycle of every speed saved at `n_save` instants (for the F–x and F–v loops of
    the pictures; the curve's numbers come from `dyno`). **Returns:** dict of `[S, n_save]`
    numpy arrays `t`, `y`, `ydot`, `force`, and `status` `[S]`."""
    p = params if params is not None else Params()
    stroke, speeds, cycles = check_test(stroke, speeds, cycles)
    m = _model_object(model, p)
    solver, _ = solver_for_adjoint(solver if solver is not None else default_solver(), None)
    out = _loops_jit(m, as_traced(p), jnp.asarray(stroke), jnp.asarray(speeds), cycles,
                     int(n_save), solver, jnp.asarray(rtol), jnp.asarray(atol), int(max_steps))
    return {k: np.asarray(v) for k, v in out.items()}


@eqx.filter_jit
def _profile_jit(model, params, stroke, v_max, speeds, n, solver, rtol, atol, max_steps):
    omega = 2.0 * v_max / stroke
    period = 2.0 * jnp.pi / omega
    args = model.make_args(params, dyno_drive(stroke, omega))
    ph = jnp.arcsin(jnp.clip(speeds / v_max, 0.0, 1.0)) / omega
    ts = jnp.concatenate([jnp.linspace(0.0, 1.0, n) * period, ph, 0.5 * period + ph])
    order = jnp.argsort(ts)
    _, out, stats = _solve_ode(model, args, ts[order], solver, rtol, atol, max_steps)
    inv = jnp.argsort(order)  # back to the order of `ts`
    out = {k: v[inv] for k, v in out.items()}
    return out, stats["result"]


def continuous_profile(params: Optional[Params] = None, *, model="full",
                       stroke: float = DEFAULT_STROKE, speed_max: Optional[float] = None,
                       speeds: Sequence[float] = DEFAULT_SPEEDS, n_save: int = 2001,
                       solver=None, rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
                       max_steps: int = DEFAULT_MAX_STEPS) -> dict:
    """The continuous velocity profile (module doc): one cycle at `speed_max` (default the
    largest of `speeds`) from rest.

    **Returns:** dict with the curve keys (`stroke`, `speeds`, `frequency` (one value: the
    profile's), `force_compression`, `force_rebound` read at ẏ = ±vᵢ on the accelerating
    branches; `energy` is the work of the whole cycle) and `trace`: `t`, `y`, `ydot`, `force`
    at `n_save` instants over the cycle."""
    p = params if params is not None else Params()
    stroke, speeds, _ = check_test(stroke, speeds, 1)
    v_max = max(speeds) if speed_max is None else float(speed_max)
    check_test(stroke, (v_max,), 1)
    if any(v > v_max for v in speeds):
        raise ValueError(f"speeds {speeds!r}: every speed must be at most the top speed "
                         f"{v_max!r} m/s of the profile")
    m = _model_object(model, p)
    solver, _ = solver_for_adjoint(solver if solver is not None else default_solver(), None)
    out, status = _profile_jit(m, as_traced(p), jnp.asarray(stroke), jnp.asarray(v_max),
                               jnp.asarray(speeds), int(n_save), solver, jnp.asarray(rtol),
                               jnp.asarray(atol), int(max_steps))
    n, n_sp = int(n_save), len(speeds)
    f_at = np.asarray(out["force"])[n:]
    omega = 2.0 * v_max / stroke
    return dict(stroke=stroke, speeds=list(speeds), speed_max=v_max,
                frequency=[omega / (2 * math.pi)],
                force_compression=[float(v) for v in f_at[:n_sp]],
                force_rebound=[float(v) for v in f_at[n_sp:]],
                energy=[float(np.asarray(out["work"])[n - 1])], protocol="continuous",
                status=int(status),
                trace={k: np.asarray(out[k])[:n] for k in ("t", "y", "ydot", "force")})


# ---- a measured recording ------------------------------------------------------------------

def recording_curve(t, y, ydot, force, *, skip_cycles: int = 1, name: str = "recording",
                    hysteresis: float = 0.25) -> DynoCurve:
    """The damper curve of a measured recording (module doc): `t` [s], `y` [m, from mid stroke,
    + compression], `ydot` [m/s] (the smoothed displacement's derivative), `force` [N, +
    resists + ẏ] as `jaxdamper.calibration.Recording` holds them. One point (the mean over the
    complete cycles after `skip_cycles`); `extra` has the per-cycle spread and count."""
    t, y, v, f = (np.asarray(a, float) for a in (t, y, ydot, force))
    amp = 0.5 * np.ptp(y)
    up, armed = [], False
    for i in range(1, y.size):  # upward mid-stroke crossings after having been below -hyst
        if y[i] < -hysteresis * amp:
            armed = True
        if armed and y[i - 1] < 0 <= y[i]:
            up.append(i)
            armed = False
    # the crossing instants, linearly interpolated between samples, and the cumulative work
    tc = [t[i - 1] + (0.0 - y[i - 1]) / (y[i] - y[i - 1]) * (t[i] - t[i - 1]) for i in up]
    work = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] * v[1:] + f[:-1] * v[:-1])
                                            * np.diff(t))])
    cyc = []
    for (a, b), (ta, tb) in zip(zip(up[:-1], up[1:]), zip(tc[:-1], tc[1:])):
        sl = slice(a, b + 1)
        vv, ff = v[sl], f[sl]
        pos, neg = vv > 0, vv < 0
        if not (pos.any() and neg.any()):
            continue
        e = float(np.interp(tb, t, work) - np.interp(ta, t, work))
        cyc.append((float(vv.max()), float(-vv.min()), float(ff[pos].max()),
                    float(ff[neg].min()), e))
    cyc = cyc[skip_cycles:] if len(cyc) > skip_cycles else cyc
    if not cyc:
        raise ValueError(f"recording {name!r}: no complete cycle found (a cycle runs from one "
                         "upward mid-stroke crossing to the next)")
    c = np.array(cyc)
    vc, vr, fc, fr, e = c.T
    speed = 0.5 * (vc.mean() + vr.mean())
    return DynoCurve(stroke=float(np.ptp(y)), speeds=np.array([speed]),
                     frequency=np.array([1.0 / float(np.median(np.diff(t[up])))]),
                     force_compression=np.array([fc.mean()]),
                     force_rebound=np.array([fr.mean()]), energy=np.array([e.mean()]),
                     extra=dict(speed_compression=np.array([vc.mean()]),
                                speed_rebound=np.array([vr.mean()]),
                                force_compression_std=np.array([fc.std()]),
                                force_rebound_std=np.array([fr.std()]),
                                cycles_used=np.array([len(c)])),
                     info=dict(protocol="recording", recording=[name]))


def concat_curves(curves: Sequence[DynoCurve]) -> DynoCurve:
    """Several one-point curves (recordings at different speeds) as one, sorted by speed."""
    order = np.argsort(np.concatenate([c.speeds for c in curves]))
    cat = lambda k: np.concatenate([getattr(c, k) for c in curves])[order]
    extra = {k: np.concatenate([c.extra[k] for c in curves])[order] for k in curves[0].extra}
    names = [n for c in curves for n in c.info.get("recording", [])]
    return DynoCurve(stroke=float(np.mean([c.stroke for c in curves])), speeds=cat("speeds"),
                     frequency=cat("frequency"), force_compression=cat("force_compression"),
                     force_rebound=cat("force_rebound"), energy=cat("energy"), extra=extra,
                     info=dict(protocol="recording", recording=[names[i] for i in order],
                               strokes=[float(c.stroke) for c in
                                        (curves[i] for i in order)]))


def curve_rms_relative(fc, fr, target_fc, target_fr) -> float:
    """RMS of (achieved − target)/target over every compression and rebound point."""
    a = np.concatenate([np.asarray(fc, float), np.asarray(fr, float)])
    b = np.concatenate([np.asarray(target_fc, float), np.asarray(target_fr, float)])
    return float(np.sqrt(np.mean(((a - b) / b) ** 2)))


# ---- pictures -------------------------------------------------------------------------------

def plot_dyno(path: str, curve: Optional[dict] = None, loops: Optional[dict] = None,
              overlays: Sequence[tuple] = (), trace: Optional[dict] = None,
              title: Optional[str] = None, label: str = "model") -> None:
    """One page: the peak-force curve (compression and rebound against peak speed; `overlays`
    more curves as `(label, dyno JSON dict)`, e.g. a recording or a target), the F–x and F–v
    loops of every speed (`loops` from `dyno_loops`), or the continuous profile's F–v `trace`."""
    from jaxdamper._mpl import pyplot as _pyplot

    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    ax = axes[0]
    styles = [("o-", "C0")] + [(m, c) for m, c in zip(("s--", "^:", "d-.", "x--"),
                                                      ("C3", "C2", "C4", "C5"))]
    for (name, cj), (mk, col) in zip([(label, curve)] * (curve is not None) + list(overlays),
                                     styles):
        if cj is None:
            continue
        v = np.asarray(cj["speeds"], float)
        ax.plot(v, np.asarray(cj["force_compression"]) / 1e3, mk, color=col,
                label=f"{name}: compression")
        ax.plot(v, -np.asarray(cj["force_rebound"]) / 1e3, mk, color=col, mfc="none",
                label=f"{name}: rebound (|F|)")
    ax.set(xlabel="peak speed [m/s]", ylabel="peak force [kN]", title="damper curve")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    if loops is not None:
        for i in range(loops["force"].shape[0]):
            lab = f"{np.max(np.abs(loops['ydot'][i])):.3g} m/s"
            axes[1].plot(loops["y"][i] * 1e3, loops["force"][i] / 1e3, lw=1, label=lab)
            axes[2].plot(loops["ydot"][i], loops["force"][i] / 1e3, lw=1, label=lab)
        axes[1].legend(fontsize=7)
    if trace is not None:
        axes[1].plot(trace["y"] * 1e3, trace["force"] / 1e3, lw=1, color="C1")
        axes[2].plot(trace["ydot"], trace["force"] / 1e3, lw=1, color="C1",
                     label="continuous profile")
        axes[2].legend(fontsize=7)
    axes[1].set(xlabel="displacement [mm] (+ compression)", ylabel="force [kN]",
                title="F–x loops (last cycle)")
    axes[2].set(xlabel="velocity [m/s]", ylabel="force [kN]", title="F–v loops")
    for a in axes[1:]:
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
