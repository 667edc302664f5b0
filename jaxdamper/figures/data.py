"""The data behind the paper's figures 7–17 and 19 and the project's own maps.

Data and drawing are separate (drawing: `jaxdamper.figures.draw`):
`figure_data(key)` is a pure computation returning a dict of
numpy arrays and floats (what the tests check), `draw(key, data, path)` only plots it, and
`make_figures(out_dir, only)` does both for a selection. Keys are the paper's figure numbers
`"07"` … `"17"`, `"19"`, plus `"A"` (β × d energy map), `"B"` (δ × k chatter map) and `"C"`
(sensitivity bars).

Units. Figures 9, 10 and 12–17 are drawn, as the paper draws them, in the dimensionless units
of eq 39/40: τ = t/T, G = F/f, Y = y/ν, dY/dτ = T·ẏ/ν, H = X/h and flows Q̂ = Q·T/(A·ν) (the
scale that makes Z′ = Y′ − Q̂_o − Q̂_v). All of them use the *reference* scales of Table 1
(ξ, f, T, ν, h of `scales(Params())`) so that the β and d variants share axes with figure 12;
dY/dτ is the same under the variant's own scales (T/ν = 2A·D2/D1 depends on neither β nor d).
Figures 7, 8, 11 and 19 are physical or coefficient-level, as in the paper.

Choices where the paper's text is incomplete (docs/models.md §4 lists the reconstruction):

* Figure 10: M2 (constant-pressure blow-off, eq 9/10) with the reference set's d1 = A²D1 =
  2.84e6 N·s/m, d2 = A³D2 = 3.6e8 N·s²/m², F_crit = A·kX_c/A_v = 1.01e4 N and the default bypass
  (d_b = 2 mm, l_b = 17 mm: d1⁽²⁾ = 1.11e4 N·s/m); the caption's exponents were lost.
* Figure 11: M6 (eq 23–35) driven by y = 1 mm·sin(30 t) for β = 0.1, 0.5, 1.9, 10 (×1e-9 1/Pa),
  with a rebound orifice `d_reb` = 1.5·d so the negative-velocity side (z < 0) has lower
  coefficients (D ∝ d⁻⁴: × 0.2), as the paper describes; the paper took its values from [10].
  Last of six periods (the start-up transient of M6 decays with time constant ~2T ∝ β).
  Without a valve the forces differ by 30× across β, so the loops are drawn normalised,
  G / max|G|, to compare their shapes.
* Figure 15 is d × 5 (the caption's "500 % larger", read as the issue does), figure 16 d × 0.2.
* Figure 17: the input "1 × 10^? sin(t)" lost its exponent; we use y = 10 mm·sin(τ), i.e.
  ω = 1/T = 30.4 rad/s (the fundamental of eq 41) and the amplitude that gives eq 41's velocity
  range. With 1 mm the δ −60 % oscillations die out within each blow-off (see `valve_oscillation`).
"""

from __future__ import annotations

import math
from typing import Callable, Optional

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

from jaxdamper.batch import SolveOptions, batch_metrics
from jaxdamper.groups import scales
from jaxdamper.inputs import eq41, sine
from jaxdamper.metrics import period_metrics
from jaxdamper.models import algebraic as alg
from jaxdamper.models.full import FullModel
from jaxdamper.params import Params
from jaxdamper.solve import simulate

PAPER_KEYS = ("07", "08", "09", "10", "11", "12", "13", "14", "15", "16", "17", "19")
EXTRA_KEYS = ("A", "B", "C")
KEYS = PAPER_KEYS + EXTRA_KEYS

FILE_NAMES = {
    "07": "fig07_inertia.png",
    "08": "fig08_force_velocity.png",
    "09": "fig09_input.png",
    "10": "fig10_algebraic_eq41.png",
    "11": "fig11_compressible_beta.png",
    "12": "fig12_full_beta1.9e-9.png",
    "13": "fig13_full_beta10e-9.png",
    "14": "fig14_full_beta0.1e-9.png",
    "15": "fig15_full_d_x5.png",
    "16": "fig16_full_d_x0.2.png",
    "17": "fig17_full_delta_minus60.png",
    "19": "fig19_work_vs_stroke.png",
    "A": "figA_beta_d_energy_map.png",
    "B": "figB_delta_k_chatter_map.png",
    "C": "figC_sensitivity.png",
}

REFERENCE = Params()
FIG11_BETAS = (0.1e-9, 0.5e-9, 1.9e-9, 10e-9)
FIG11_AMPLITUDE = 1e-3  # [m], y = A·sin(30 t)
FIG11_D_REB_FACTOR = 1.5
FIG11_PERIODS = 6  # M6 relaxes with time constant ~2T(β): 0.35 s at β = 10e-9
FIG17_AMPLITUDE = 10e-3  # [m]
FIG17_DELTA_FACTOR = 0.4
FULL_VARIANTS = {  # figures 12–17: (parameter changes, input)
    "12": dict(),
    "13": dict(beta=10e-9),
    "14": dict(beta=0.1e-9),
    "15": dict(d=5.0 * REFERENCE.d),
    "16": dict(d=0.2 * REFERENCE.d),
    "17": dict(delta=FIG17_DELTA_FACTOR * REFERENCE.delta),
}
FULL_TITLES = {
    "12": "Figure 12: β = 1.9e-9 1/Pa (reference set)",
    "13": "Figure 13: β = 10e-9 1/Pa",
    "14": "Figure 14: β = 0.1e-9 1/Pa",
    "15": "Figure 15: orifice d × 5",
    "16": "Figure 16: orifice d × 0.2",
    "17": "Figure 17: valve damping δ − 60 %, y = 10 mm·sin τ",
}
N_SAVE_FULL = 8001  # two periods: ~25 samples per valve period (f_v = 712 Hz)


# ---- helpers ----------------------------------------------------------------------------


def fig17_drive():
    """The figure 17 input: y = FIG17_AMPLITUDE·sin(t/T), T the reference time scale."""
    return sine(FIG17_AMPLITUDE, 1.0 / float(scales(REFERENCE).T))


def loop_area(velocity, force):
    """Area enclosed by the (closed) curve force(velocity), |∮ F dv| [force × velocity units].

    The hysteresis measure of figures 11–14: zero for a force that is a single-valued
    function of velocity (the algebraic models), growing with the phase lag that
    compressibility introduces. Trapezoidal rule, curve closed from last to first sample.
    """
    v = np.append(np.asarray(velocity, float), velocity[0])
    f = np.append(np.asarray(force, float), force[0])
    return float(abs(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(v))))


def hysteresis_index(velocity, force):
    """Loop area normalised by its bounding box, |∮F dv| / (ptp v · ptp F) [–].

    A shape measure independent of the force amplitude (which M6 shrinks as β grows): 0 for a
    single-valued F(v), π/4·sin φ for a force lagging a sine velocity by φ (π/4 for F ∝ y).
    """
    return loop_area(velocity, force) / (float(np.ptp(velocity)) * float(np.ptp(force)))


def first_crossing_time(t, force, level):
    """First time |force| reaches `level` (linear interpolation); NaN if it never does."""
    a = np.abs(np.asarray(force, float))
    idx = np.nonzero(a >= level)[0]
    if idx.size == 0:
        return math.nan
    i = int(idx[0])
    if i == 0:
        return float(t[0])
    w = (level - a[i - 1]) / (a[i] - a[i - 1])
    return float(t[i - 1] + w * (t[i] - t[i - 1]))


def valve_oscillation(x, xdot, t, k, m_v, swing_fraction=0.05):
    """Share of the open time in which the valve oscillates (the figure 17 criterion).

    Counts the swings between successive extrema of the valve travel `x` (sign changes of
    `xdot`) while the valve is open whose size exceeds `swing_fraction` of the largest lift,
    and divides by the 2·f_v·t_open swings a valve oscillating at its natural frequency
    f_v = sqrt(k/m_v)/2π during the whole open time t_open would make. ≈ 0 for a regular
    blow-off (one lift per force pulse, its overshoot damped within a cycle or two); ≈ 1 (or
    more: the flow stiffens the spring) when the oscillation persists through blow-off.
    Sampling must resolve f_v (≥ ~10 samples per valve period).

    **Returns:** `(share, n_swings)`.
    """
    x, xdot, t = (np.asarray(a, float) for a in (x, xdot, t))
    opened = x > 0
    both = opened[1:] & opened[:-1]
    ext = np.nonzero((np.sign(xdot[1:]) * np.sign(xdot[:-1]) < 0) & both)[0] + 1
    if ext.size < 2 or x.max() <= 0:
        return 0.0, 0
    swings = np.abs(np.diff(x[ext])) > swing_fraction * x.max()
    # count only swings whose two extrema lie in one open interval
    same = np.array([np.all(opened[a:b + 1]) for a, b in zip(ext[:-1], ext[1:])])
    n = int(np.sum(swings & same))
    t_open = float(np.sum(np.diff(t)[both]))
    f_v = math.sqrt(k / m_v) / (2 * math.pi)
    return (n / (2.0 * f_v * t_open) if t_open > 0 else 0.0), n


def _dimensionless_columns(traj, s):
    d = traj.data
    return dict(tau=d["t"] / s.T, G=d["force"] / s.f, dY=d["ydot"] * s.T / s.nu,
                Y=d["y"] / s.nu)


# ---- data: the paper's figures ----------------------------------------------------------


def data_07() -> dict:
    """Figure 7 (section 4.4, before eq 38): full model on eq 41 without and with a 10 kg
    piston. `rel_diff` = max|F₁₀ − F₀| / max|F₀|, `inertia_bound` = m·max|ÿ| / max|F₀|
    (ÿ from the input), `peak_accel` [m/s²]."""
    m = 10.0
    runs, status = {}, 0
    for name, mass in (("m0", 0.0), ("m10", m)):
        tr = simulate(REFERENCE.replace(m=mass), eq41(), n_save=4001)
        runs[name] = tr.data
        status = max(status, tr.status)
    t = runs["m0"]["t"]
    f0, f1 = runs["m0"]["force"], runs["m10"]["force"]
    drv = eq41()
    tt = jnp.linspace(0.0, drv.period, 20001)
    acc = np.asarray(jax.vmap(drv)(tt)[2])
    peak_acc = float(np.max(np.abs(acc)))
    i_acc = int(np.argmax(np.abs(np.asarray(jax.vmap(drv)(jnp.asarray(t))[2]))))
    peak_f = float(np.max(np.abs(f0)))
    return dict(t=t, force_m0=f0, force_m10=f1, mass=m, peak_accel=peak_acc,
                rel_diff=float(np.max(np.abs(f1 - f0)) / peak_f),
                inertia_bound=m * peak_acc / peak_f, i_max_accel=i_acc, status=status)


FIG8_REFERENCE = dict(d1=1.0, d2=1.0, d1_bypass=0.2, d3=0.0, f_crit=0.5)
FIG8_VARIANTS = {"reference": {}, "d2 = 0": dict(d2=0.0), "F_crit = 0.2": dict(f_crit=0.2),
                 "d1 = 2": dict(d1=2.0)}


def data_08() -> dict:
    """Figure 8 (section 5.1): M2 force–velocity (eq 9/10) for y = sin t, m = 0, reference
    d1 = 1, d2 = 1, d1⁽²⁾ = 0.2, d3 = 0, F_crit = 0.5 and the variants d2 = 0, F_crit = 0.2,
    d1 = 2. Also the energy per cycle ∮F dy = ∫F·ẏ dt [J] and v_crit of each variant."""
    t = np.linspace(0.0, 2 * np.pi, 4001)
    v = np.cos(t)
    out = dict(t=t, v=v, variants=tuple(FIG8_VARIANTS))
    for name, change in FIG8_VARIANTS.items():
        c = {**FIG8_REFERENCE, **change}
        f = np.asarray(alg.constant_pressure_force(jnp.asarray(v), **c))
        out[f"force[{name}]"] = f
        out[f"energy[{name}]"] = float(np.trapezoid(f * v, t))
        out[f"v_crit[{name}]"] = float(alg.critical_velocity(c["f_crit"], d1=c["d1"],
                                                             d2=c["d2"]))
    return out


def data_09() -> dict:
    """Figure 9: the input eq 41, two periods, as Y(τ) and dY/dτ (reference scales)."""
    s = scales(REFERENCE)
    drv = eq41()
    t = jnp.linspace(0.0, 2 * drv.period, 2001)
    y, yd, _ = jax.vmap(drv)(t)
    return dict(tau=np.asarray(t / s.T), Y=np.asarray(y / s.nu), dY=np.asarray(yd * s.T / s.nu))


def data_10() -> dict:
    """Figure 10 (section 5.1): M2 on eq 41, reference coefficients (module docstring), in
    G, τ and dY/dτ. `loop_area` over the last period (dimensionless, G × dY/dτ)."""
    s = scales(REFERENCE)
    tr = simulate(REFERENCE, eq41(), model="constant-pressure", n_save=4001)
    out = _dimensionless_columns(tr, s)
    h = len(out["G"]) // 2
    out["loop_area"] = loop_area(out["dY"][h:], out["G"][h:])
    out.update(d1=float(REFERENCE.d1), d2=float(REFERENCE.d2),
               d1_bypass=float(REFERENCE.d1_bypass), f_crit=float(REFERENCE.critical_force))
    return out


def data_11() -> dict:
    """Figure 11 (section 4.3, 5.2.1): M6 for several β with a sine input and lower
    coefficients for z < 0 (d_reb = 1.25 d). Last period of two, dimensionless (G, dY/dτ)
    in reference scales; `loop_area[β]`, `hysteresis[β]` (`hysteresis_index`) and
    `asymmetry[β]` = max G / |min G|. A symmetric run (d_reb = d) at the reference β gives
    `asymmetry_symmetric`."""
    s = scales(REFERENCE)
    drv = sine(FIG11_AMPLITUDE, 30.0)
    out = dict(betas=np.array(FIG11_BETAS))
    base = REFERENCE.replace(d_reb=FIG11_D_REB_FACTOR * REFERENCE.d)
    for beta in FIG11_BETAS + (None,):
        p = base.replace(beta=beta) if beta is not None else REFERENCE
        tr = simulate(p, drv, model="compressible", periods=FIG11_PERIODS,
                      n_save=1000 * FIG11_PERIODS + 1)
        cols = _dimensionless_columns(tr, s)
        G, dY = cols["G"][-1001:], cols["dY"][-1001:]
        if beta is None:
            out["asymmetry_symmetric"] = float(G.max() / -G.min())
            continue
        out[f"G[{beta:g}]"], out[f"dY[{beta:g}]"] = G, dY
        out[f"loop_area[{beta:g}]"] = loop_area(dY, G)
        out[f"hysteresis[{beta:g}]"] = hysteresis_index(dY, G)
        out[f"asymmetry[{beta:g}]"] = float(G.max() / -G.min())
    return out


def data_full(key: str) -> dict:
    """Figures 12–17 (sections 5.2.1–5.2.3): the full model M7 (eq 36/37) on eq 41 (figure 17:
    on `fig17_drive()`), two periods, in reference dimensionless units.

    Arrays: `tau, G, dY, H, dQ` (dQ = |Q̂_o| − |Q̂_v|, the caption's "difference in flow between
    orifice and valve"). Scalars over the last period: `loop_area` (G × dY/dτ), `hysteresis`
    (`hysteresis_index`), `open_fraction`,
    `force_max`, `force_min` [N], `t_crit` (first time |F| ≥ F_crit [s]), `osc_share`,
    `n_swings` (`valve_oscillation`), `n_steps`, `status`. Figure 17 also carries the same
    for the reference δ on its input (`ref_*`, `ref_H`).
    """
    s = scales(REFERENCE)
    p = REFERENCE.replace(**FULL_VARIANTS[key])
    drv = fig17_drive() if key == "17" else eq41()
    out = _full_run(p, drv, s)
    if key == "17":
        ref = _full_run(REFERENCE, drv, s)
        for k in ("loop_area", "hysteresis", "open_fraction", "force_max", "force_min", "osc_share",
                  "n_swings", "H", "G"):
            out["ref_" + k] = ref[k]
    return out


def _full_run(p: Params, drv, s) -> dict:
    tr = simulate(p, drv, n_save=N_SAVE_FULL)
    d = tr.data
    out = _dimensionless_columns(tr, s)
    qs = REFERENCE.A * s.nu / s.T
    out["H"] = d["x"] / s.h
    out["dQ"] = (np.abs(d["q_orifice"]) - np.abs(d["q_valve"])) / qs
    h = len(d["t"]) // 2
    out["loop_area"] = loop_area(out["dY"][h:], out["G"][h:])
    out["hysteresis"] = hysteresis_index(out["dY"][h:], out["G"][h:])
    out["open_fraction"] = float(np.mean(d["x"][h:-1] > 0))
    out["force_max"], out["force_min"] = float(d["force"].max()), float(d["force"].min())
    out["t_crit"] = first_crossing_time(d["t"], d["force"], float(p.critical_force))
    share, n = valve_oscillation(d["x"][h:], d["xdot"][h:], d["t"][h:], float(p.k),
                                 float(p.m_v))
    out.update(osc_share=share, n_swings=n, n_steps=tr.n_steps, status=tr.status)
    return out


def data_19() -> dict:
    """Figure 19 (section 6, eq 42–47): energy against stroke for ε = 1, d1⁽¹⁾ = 2, ω = 1 and
    the d1⁽²⁾ that reproduces the paper's optimum (helper C's `_optimum_linear`)."""
    from jaxdamper.design import optimum_linear as ol
    lo, hi = (float(v) for v in ol.valid_strokes(ol.PAPER_D1_LOW, ol.PAPER_D1_HIGH))
    y = np.linspace(lo, hi, 400)
    wq = np.asarray(ol.work_per_quarter(jnp.asarray(y), ol.PAPER_D1_LOW, ol.PAPER_D1_HIGH))
    opt = ol.optimum(ol.PAPER_D1_LOW, ol.PAPER_D1_HIGH)
    return dict(stroke=y, energy_quarter=wq, energy_cycle=4 * wq, d1_low=ol.PAPER_D1_LOW,
                d1_high=ol.PAPER_D1_HIGH, **{f"opt_{k}": v for k, v in opt.items()},
                paper=dict(ol.PAPER_OPTIMUM))


# ---- data: the new capabilities ---------------------------------------------------------

GRID_N = 12
GRID_RTOL = 1e-4
GRID_ATOL = 1e-6
BETA_RANGE = (0.2e-9, 20e-9)  # [1/Pa]
D_RANGE = (0.25e-3, 1.5e-3)  # [m]
DELTA_RANGE = (5.0, 100.0)  # [N·s/m]
K_RANGE = (0.5e5, 5e5)  # [N/m]


# Figures A and B trace the same four parameters (the two a map does not vary sit at the
# reference values), so on grids of the same size they are one kernel: `figures A B`, and the
# tests, compile the chunk once (~10 CPU-s) instead of once per map.
GRID_NAMES = ("beta", "d", "delta", "k")


def _grid_metrics(names, values, drive, max_steps=100_000):
    """Period metrics of M7 at the points `values` (one flat array per name in `names`, the
    rest of GRID_NAMES at REFERENCE), through the one batching engine
    (`jaxdamper.batch.batch_metrics`, one compiled chunk for the whole grid)."""
    given = dict(zip(names, values))
    n = len(np.asarray(values[0]))
    vals = np.stack([np.asarray(given[k], dtype=float) if k in given
                     else np.full(n, float(getattr(REFERENCE, k))) for k in GRID_NAMES], axis=1)
    opts = SolveOptions(periods=2.0, rtol=GRID_RTOL, atol=GRID_ATOL, max_steps=max_steps)
    return batch_metrics(GRID_NAMES, vals, REFERENCE, drive, model="full", options=opts,
                         chunk=vals.shape[0])


def data_A(n: int = GRID_N) -> dict:
    """β × d map of the energy per cycle [J] (last of two periods of eq 41), open fraction and
    peak force, from one vmapped `period_metrics` call on an n × n log grid (rtol 1e-4)."""
    betas = np.geomspace(*BETA_RANGE, n)
    ds = np.geomspace(*D_RANGE, n)
    B, D = np.meshgrid(betas, ds, indexing="ij")
    r = _grid_metrics(("beta", "d"), (B.ravel(), D.ravel()), eq41())
    return dict(beta=betas, d=ds, **{k: v.reshape(n, n) for k, v in r.items()})


def data_B(n: int = GRID_N) -> dict:
    """δ × k map of valve openings per period (the chatter measure of `period_metrics`) on eq
    41, X_c fixed (so F_crit = A·kX_c/A_v moves with k), n × n grid, rtol 1e-4."""
    deltas = np.geomspace(*DELTA_RANGE, n)
    ks = np.geomspace(*K_RANGE, n)
    Dl, K = np.meshgrid(deltas, ks, indexing="ij")
    r = _grid_metrics(("delta", "k"), (Dl.ravel(), K.ravel()), eq41())
    return dict(delta=deltas, k=ks, **{k: v.reshape(n, n) for k, v in r.items()})


SENS_NAMES = ("beta", "d", "delta", "k")
SENS_METRICS = ("energy", "force_max", "valve_travel_max")


def data_C() -> dict:
    """Elasticities ∂ln M/∂ln p of energy, peak force and largest valve lift w.r.t. β, d, δ,
    k at the reference set on eq 41: one forward-mode Jacobian (jax.jacfwd, diffrax
    ForwardMode) of `period_metrics` in the log-multipliers s_p (p = p_ref·e^{s_p})."""
    model = FullModel()
    base = np.array([float(getattr(REFERENCE, n)) for n in SENS_NAMES])

    def metrics(s):
        vals = jnp.asarray(base) * jnp.exp(s)
        p = REFERENCE.replace(**{n: vals[i] for i, n in enumerate(SENS_NAMES)})
        r = period_metrics(model, p, eq41(), periods=2.0, rtol=1e-8,
                           atol=1e-10, adjoint=diffrax.ForwardMode())
        return jnp.stack([r[m] for m in SENS_METRICS])

    s0 = jnp.zeros(len(SENS_NAMES))
    val = np.asarray(jax.jit(metrics)(s0))
    jac = np.asarray(jax.jit(jax.jacfwd(metrics))(s0))
    return dict(names=SENS_NAMES, metrics=SENS_METRICS, values=val,
                elasticity=jac / val[:, None])


_DATA: dict[str, Callable[[], dict]] = {
    "07": data_07, "08": data_08, "09": data_09, "10": data_10, "11": data_11,
    **{k: (lambda k=k: data_full(k)) for k in FULL_VARIANTS},
    "19": data_19, "A": data_A, "B": data_B, "C": data_C,
}


def figure_data(key: str) -> dict:
    """The data behind one figure (see the module docstring for the keys)."""
    key = _normalise_key(key)
    return _DATA[key]()


def _normalise_key(key) -> str:
    k = str(key).strip().upper()
    if k.isdigit():
        k = f"{int(k):02d}"
    if k not in _DATA:
        raise ValueError(f"unknown figure {key!r}: allowed are {', '.join(KEYS)}")
    return k


def parse_only(text: Optional[str]) -> tuple:
    """`"12,13,A"` → ("12", "13", "A"); None or "" → all keys."""
    if not text:
        return KEYS
    return tuple(dict.fromkeys(_normalise_key(k) for k in text.split(",") if k.strip()))
