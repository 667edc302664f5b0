"""Displacement inputs y(t) with velocity ẏ and acceleration ÿ (SI: m, m/s, m/s²).

Every input is an `eqx.Module` whose call `drive(t) -> (y, ydot, yddot)` is a pure JAX function,
so inputs travel in the `args` of a right-hand side and can be vmapped or differentiated.
"""

from __future__ import annotations

import os
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np


class Drive(eqx.Module):
    """Base class of displacement inputs."""

    def __call__(self, t):  # pragma: no cover - interface
        raise NotImplementedError

    @property
    def period(self) -> float:
        """Fundamental period [s] (the span of the data for sampled inputs)."""
        raise NotImplementedError


# sin/cos as polynomials (fdlibm's kernels, Cody–Waite reduction by π/2): XLA's f64 cos and
# sin cost ~27 ns an element on this machine's CPU, these ~2.5 (one fused loop of multiply-adds,
# benchmarks/results/sweep_profile_after.md), within 2.3e-16 of NumPy's for |x| < 1e6
# (tests/test_inputs_sincos.py); beyond, the reduction loses ~ε·|x|, the order of the
# argument's own rounding.
_PIO2_1, _PIO2_1T = 1.57079632673412561417e+00, 6.07710050650619224932e-11
_SIN = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
        2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_COS = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
        -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)


def sincos(x):
    """`(cos x, sin x)` for float64 `x` from polynomials (see the comment above)."""
    k = jnp.round(x * (2.0 / np.pi))
    r = (x - k * _PIO2_1) - k * _PIO2_1T  # |r| <= π/4
    z = r * r
    ps, pc = _SIN[-1], _COS[-1]
    for a, b in zip(_SIN[-2::-1], _COS[-2::-1]):
        ps, pc = ps * z + a, pc * z + b
    sin_r = r + r * z * ps
    cos_r = 1.0 - 0.5 * z + z * z * pc
    q = jnp.mod(k, 4.0)  # quadrant
    s = jnp.where(q == 0, sin_r, jnp.where(q == 1, cos_r, jnp.where(q == 2, -sin_r, -cos_r)))
    c = jnp.where(q == 0, cos_r, jnp.where(q == 1, -sin_r, jnp.where(q == 2, -cos_r, sin_r)))
    return c, s


def _coefficients(x) -> list:
    """The amplitudes `x` [N] as a list of N scalars: Python floats when `x` is concrete (a
    fixed input such as eq 41: each a constant of the computation, where indexing the array
    traced a slice and a reshape per coefficient per call, ~40 of the ~240 StableHLO ops of
    one evaluation of eq 41; the same float64 values, so the same results bit for bit), else
    the traced array's elements."""
    if isinstance(x, jax.core.Tracer):
        return [x[i] for i in range(jnp.shape(x)[0])]
    return [float(v) for v in np.asarray(x, dtype=np.float64).reshape(-1)]


class Harmonic(Drive):
    """y(t) = Σₙ aₙ cos(nωt) + bₙ sin(nωt), n = 1…N.

    **Fields:** `a`, `b` amplitudes [m], shape `[N]`; `omega` fundamental [rad/s].
    """

    a: Any
    b: Any
    omega: Any

    def __call__(self, t):
        # Every frequency is an integer multiple nω of the fundamental, so one sin/cos pair
        # gives them all by angle addition: cos((n+1)θ) = cos nθ·cos θ − sin nθ·sin θ,
        # sin((n+1)θ) = sin nθ·cos θ + cos nθ·sin θ. Agrees with direct evaluation to ~1e-15
        # relative (tests/test_metrics_exact.py); the transcendentals were ~97 % of the full model's
        # right-hand side with 2N of them (benchmarks/results/sweep_profile_before.md). The
        # pair itself comes from polynomials (`sincos`).
        c1, s1 = sincos(self.omega * t)
        c, s = c1, s1
        a, b = _coefficients(self.a), _coefficients(self.b)
        y = ydot = yddot = jnp.zeros_like(c1 * a[0])
        for i in range(len(a)):
            w = (i + 1) * self.omega
            acs = a[i] * c + b[i] * s
            y = y + acs
            ydot = ydot + w * (b[i] * c - a[i] * s)
            yddot = yddot - (w * w) * acs
            c, s = c * c1 - s * s1, s * c1 + c * s1
        return y, ydot, yddot

    def direct(self, t):
        """The same input with every harmonic's cos/sin evaluated directly (2N calls)."""
        n = jnp.arange(1, jnp.shape(self.a)[0] + 1, dtype=jnp.result_type(float))
        w = n * self.omega
        c, s = jnp.cos(w * t), jnp.sin(w * t)
        y = jnp.sum(self.a * c + self.b * s)
        ydot = jnp.sum(w * (-self.a * s + self.b * c))
        yddot = jnp.sum(-(w**2) * (self.a * c + self.b * s))
        return y, ydot, yddot

    @property
    def period(self):
        return 2.0 * np.pi / float(self.omega)


class Fixed(Drive):
    """The kinematics `(y, ẏ, ÿ)` at one time, evaluated beforehand (`values_at`): a drive that
    returns them whatever time it is called at. The solver hands one to a right-hand side in
    place of the input for a stage whose time it evaluated the input at, so that the input is
    evaluated once per step for all the stages, not once per stage (issue 21)."""

    y: Any
    ydot: Any
    yddot: Any

    def __call__(self, t):
        return self.y, self.ydot, self.yddot


def shares_values(drive) -> bool:
    """Whether `values_at` may stand for `drive`: a `Harmonic` or a `Sampled` input itself
    (their call is elementwise in t and they have no other attribute a model reads, such as a
    recording's `temperature`); a subclass or any other drive is evaluated where it is called."""
    return type(drive) in (Harmonic, Sampled)


def values_at(drive, times) -> list:
    """`drive` at each of the scalar `times`, as one `Fixed` per time, each computed once for
    every reader of it.

    Each value is divided by an exact one formed from its time (1 + 0·t: 1 for every finite
    t; a non-finite t gives a NaN input either way), which leaves it as it is (x/1 = x for
    every float x): the same values bit for bit. It is there for XLA: a computation of
    multiply-adds only (the polynomial `sincos`, the harmonics) is cheap in its cost model,
    and its fusion pass copies a cheap producer into every fused loop that reads it (here a
    stage's right-hand side, split by XLA into several loops, and the monitor's force); a
    division is not copied, so each value is computed in one loop and read by all of them
    (issue 21, benchmarks/results/compile.md). Evaluated time by time: on a stack of the
    times (one [lanes, times] computation) XLA split the harmonics into a dozen loops over
    the whole stack, ~25x slower than the same work on [lanes] arrays."""
    out = []
    for t in times:
        one = 1.0 + 0.0 * t
        out.append(Fixed(*(v / one for v in drive(t))))
    return out


def sine(amplitude: float, omega: float) -> Harmonic:
    """y = amplitude·sin(ωt) [m]."""
    if not (np.isfinite(amplitude) and amplitude > 0):
        raise ValueError(f"sine amplitude {amplitude!r} is invalid: must be a finite number > 0 "
                         "(m)")
    if not (np.isfinite(omega) and omega > 0):
        raise ValueError(f"sine omega {omega!r} is invalid: must be a finite number > 0 (rad/s)")
    return Harmonic(a=jnp.zeros(1), b=jnp.array([float(amplitude)]), omega=float(omega))


# Eq 41, millimetres, fundamental 30 rad/s.
EQ41_COS_MM = (2.5, 0.25, 0.9, 0.4, 0.05)
EQ41_SIN_MM = (4.0, 5.0, -0.3, 0.2, -0.3)
EQ41_OMEGA = 30.0


def eq41(scale: float = 1.0) -> Harmonic:
    """The paper's multi-harmonic input (eq 41), converted from mm to m, times `scale`."""
    return Harmonic(a=jnp.array(EQ41_COS_MM) * 1e-3 * scale,
                    b=jnp.array(EQ41_SIN_MM) * 1e-3 * scale, omega=EQ41_OMEGA)


def piecewise_cubic(knots, coef, t):
    """(y, ẏ, ÿ) at `t` of the piecewise cubic with breakpoints `knots` [n] and SciPy
    `CubicSpline.c` coefficients `coef` [4, n-1] (constant extrapolation of the end pieces)."""
    i = jnp.clip(jnp.searchsorted(knots, t, side="right") - 1, 0, knots.shape[0] - 2)
    s = t - knots[i]
    c3, c2, c1, c0 = coef[0, i], coef[1, i], coef[2, i], coef[3, i]
    y = ((c3 * s + c2) * s + c1) * s + c0
    ydot = (3.0 * c3 * s + 2.0 * c2) * s + c1
    yddot = 6.0 * c3 * s + 2.0 * c2
    return y, ydot, yddot


class Sampled(Drive):
    """Test-rig data interpolated by a C² cubic spline (irregular spacing allowed).

    Outside the data the end polynomials are extrapolated; simulate within `[t[0], t[-1]]`.
    **Fields:** `t` knots [s], shape `[n]`; `coef` spline coefficients, shape `[4, n-1]`
    (highest power first, in local time t − tᵢ).
    """

    t: Any
    coef: Any
    # The span t[-1] - t[0] as a plain float, fixed when the input is built: `period` is read
    # while a solve is being traced (jit, vmap, grad), where the knots are tracers.
    span: float = eqx.field(static=True, default=None)

    @staticmethod
    def from_samples(t, y) -> "Sampled":
        from scipy.interpolate import CubicSpline

        t = np.asarray(t, dtype=float)
        y = np.asarray(y, dtype=float)
        if t.ndim != 1 or y.shape != t.shape:
            raise ValueError("input samples must be two 1-D columns t, y of equal length")
        if t.size < 4:
            raise ValueError(f"input has {t.size} samples: at least 4 are needed")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
            raise ValueError("input samples contain NaN or inf: all t, y must be finite")
        if np.any(np.diff(t) <= 0):
            i = int(np.argmax(np.diff(t) <= 0)) + 1
            raise ValueError(f"input times must increase strictly: t[{i}]={float(t[i])!r} <= "
                             f"t[{i - 1}]={float(t[i - 1])!r}")
        cs = CubicSpline(t, y, bc_type="not-a-knot")
        return Sampled(t=jnp.asarray(t), coef=jnp.asarray(cs.c), span=float(t[-1] - t[0]))

    def __call__(self, t):
        return piecewise_cubic(self.t, self.coef, t)

    @property
    def period(self):
        if self.span is not None:
            return self.span
        return float(self.t[-1] - self.t[0])  # built by hand from concrete knots


# Memory a recording costs per sample: t, y, the spline's four coefficients, SciPy's work
# arrays and the device copies (a generous bound, see jaxdamper._limits).
BYTES_PER_SAMPLE = 8 * 32


def read_csv(path: str) -> Sampled:
    """Read a `t,y` CSV (header row, seconds and metres; `#` lines are comments) into a
    `Sampled` input. Every problem is a one-line `ValueError` naming the file (and the row)."""
    from jaxdamper._limits import check_memory

    where = f"input CSV {path!r}"
    try:
        size = os.path.getsize(path)
        # a row takes at least 4 bytes ("0,0\n"): bound the samples before reading any
        check_memory(f"{where} ({size} bytes, up to {size // 4} samples)",
                     (size // 4) * BYTES_PER_SAMPLE + size, "use a shorter recording")
        with open(path, newline="") as fh:
            text = fh.read()
    except IsADirectoryError:
        raise ValueError(f"{where} is a directory, not a file") from None
    except OSError as e:
        raise ValueError(f"cannot read {where}: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{where} is not text (UTF-8)") from None
    rows = [(n, line) for n, line in enumerate(text.splitlines(), start=1)
            if line.strip() and not line.lstrip().startswith("#")]
    if not rows:
        raise ValueError(f"{where} is empty: it needs a header t,y and at least 4 rows")
    header = [h.strip().strip('"').strip() for h in rows[0][1].split(",")]
    if "t" not in header or "y" not in header:
        raise ValueError(f"{where} must have a header with columns t,y (found "
                         f"{','.join(header)!r})")
    it, iy = header.index("t"), header.index("y")
    t = np.empty(len(rows) - 1)
    y = np.empty(len(rows) - 1)
    for k, (n, line) in enumerate(rows[1:]):
        cells = line.split(",")
        if len(cells) != len(header):
            raise ValueError(f"{where} line {n} has {len(cells)} columns, the header has "
                             f"{len(header)}")
        try:
            t[k], y[k] = float(cells[it]), float(cells[iy])
        except ValueError:
            raise ValueError(f"{where} line {n}: t and y must be numbers (found "
                             f"{line.strip()[:60]!r})") from None
    try:
        return Sampled.from_samples(t, y)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None


def parse_input(spec: str) -> Drive:
    """`eq41`, `sine:AMPLITUDE_M:OMEGA_RAD_S` or `csv:PATH` (docs/cli.md)."""
    if spec == "eq41":
        return eq41()
    if spec.startswith("sine:"):
        parts = spec.split(":")
        if len(parts) != 3:
            raise ValueError(f"input {spec!r} is malformed: use sine:AMPLITUDE_M:OMEGA_RAD_S")
        try:
            amp, om = float(parts[1]), float(parts[2])
        except ValueError:
            raise ValueError(f"input {spec!r} is malformed: amplitude and omega must be "
                             "numbers") from None
        return sine(amp, om)
    if spec.startswith("csv:"):
        return read_csv(spec[4:])
    raise ValueError(f"unknown input {spec!r}: allowed are eq41, sine:AMPLITUDE_M:OMEGA_RAD_S, "
                     "csv:PATH")
