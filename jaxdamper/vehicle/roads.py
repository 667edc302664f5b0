"""Road inputs of the quarter-car: ISO 8608 random profiles, a bump, a sine, a measured profile.

Every road is an `eqx.Module` whose call `road(t) -> (h, ḣ)` gives the road height under the
tyre [m] and its rate [m/s] at time t, pure JAX (it travels in the `args` of the right-hand
side). `parse_road(spec, t_end)` builds one from the CLI/config spellings of docs/cli.md and
returns it with an `info` dict (kind, class, speed, seed, PSD constants, …) that goes into every
output for provenance.

ISO 8608:2016 random profile. Displacement PSD in the spatial frequency n [cycles/m]:
Gd(n) = Gd(n₀)·(n/n₀)^(−w), n₀ = 0.1 cycles/m, waviness w = 2, with Gd(n₀) the geometric mean
of the class: A 16, B 64, C 256, D 1024, E 4096, F 16384, G 65536, H 262144 (×10⁻⁶ m³).
A realisation is a sum of cosines on the lines nₖ = k/L of a road of length L,
h(x) = Σₖ sqrt(2·Gd(nₖ)·Δn)·cos(2πnₖx + φₖ), Δn = 1/L, with phases φₖ uniform in [0, 2π) drawn
from `numpy.random.default_rng(seed)` for nₖ in [n_min, n_max] (default the standard's
0.011…2.83 cycles/m); evaluated by one inverse FFT on a grid of spacing dx and interpolated by a
C² cubic spline. Each line carries exactly its share of the PSD, so any realisation's
periodogram sits on the class line (the random-phase method); tests check a Welch estimate in
octave bands. At speed v the time-domain PSD is G(f) = Gd(f/v)/v. The first `fade_in` metres
are faded in (½(1 − cos)) so the vehicle starts at rest on a flat road without a start-up jolt.
"""

from __future__ import annotations

import math
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np

__all__ = ["ISO8608_CLASSES", "N0", "WAVINESS", "ProfileRoad", "BumpRoad", "SineRoad",
           "SampledRoad", "iso8608_road", "iso8608_psd", "bump_road", "sine_road",
           "read_road_csv", "parse_road", "ROAD_SPELLINGS"]

N0 = 0.1            # reference spatial frequency [cycles/m]
WAVINESS = 2.0      # ISO 8608 waviness w
N_MIN, N_MAX = 0.011, 2.83      # the standard's spatial frequency range [cycles/m]
ISO8608_CLASSES = {c: 16e-6 * 4.0**i for i, c in enumerate("ABCDEFGH")}   # Gd(n0) [m^3]
ROAD_SPELLINGS = ("iso8608:CLASS:SPEED_M_S[:SEED]", "bump:HEIGHT_M:LENGTH_M:SPEED_M_S",
                  "sine:AMPLITUDE_M:FREQ_HZ", "csv:PATH")


def iso8608_psd(n, road_class: str = "C", waviness: float = WAVINESS):
    """Gd(n) [m³] of an ISO 8608 class at spatial frequencies `n` [cycles/m] (numpy)."""
    return ISO8608_CLASSES[road_class] * (np.asarray(n, dtype=float) / N0) ** (-waviness)


class ProfileRoad(eqx.Module):
    """A road profile h(x) on a uniform grid, cubic-spline interpolated, driven at `speed`.

    **Fields:** `coef` spline coefficients `[4, n−1]` (highest power first, local coordinate
    x − xᵢ), `dx` grid spacing [m], `speed` [m/s] (traced: it may be swept or differentiated).
    Beyond the grid the end polynomials extrapolate; `parse_road` makes the grid long enough.
    """

    coef: Any
    dx: Any
    speed: Any

    def __call__(self, t):
        x = self.speed * t
        n = self.coef.shape[1]
        i = jnp.clip(jnp.floor(x / self.dx).astype(jnp.int32), 0, n - 1)
        s = x - i * self.dx
        # O(1) interval on the uniform grid; `i` is clipped, so the gathers may skip XLA's
        # out-of-bounds handling: 3x cheaper per right-hand side under vmap than plain
        # indexing, which cost more than the rest of the quarter-car's right-hand side
        # (benchmarks/results/vehicle.md, profile)
        c3, c2, c1, c0 = (self.coef[r].at[i].get(mode="promise_in_bounds") for r in range(4))
        h = ((c3 * s + c2) * s + c1) * s + c0
        dh = (3.0 * c3 * s + 2.0 * c2) * s + c1
        return h, self.speed * dh

    @property
    def length(self) -> float:
        return float(self.dx) * self.coef.shape[1]


class BumpRoad(eqx.Module):
    """A (1 − cos) bump of `height` [m] and `length` [m] met at `speed` [m/s] at time `t0` [s]:
    h = height/2·(1 − cos(2πx/length)) for 0 <= x = speed·(t − t0) <= length, else 0."""

    height: Any
    length: Any
    speed: Any
    t0: Any = 0.1

    def __call__(self, t):
        x = self.speed * (t - self.t0)
        on = (x >= 0.0) & (x <= self.length)
        k = 2.0 * jnp.pi / self.length
        h = 0.5 * self.height * (1.0 - jnp.cos(k * x))
        dh = 0.5 * self.height * k * self.speed * jnp.sin(k * x)
        return jnp.where(on, h, 0.0), jnp.where(on, dh, 0.0)


class SineRoad(eqx.Module):
    """h = amplitude·sin(2πf·t) [m] (a road waviness met at constant speed, or a shaker rig)."""

    amplitude: Any
    freq: Any

    def __call__(self, t):
        w = 2.0 * jnp.pi * self.freq
        return self.amplitude * jnp.sin(w * t), self.amplitude * w * jnp.cos(w * t)


class SampledRoad(eqx.Module):
    """A measured road height h(t) (CSV `t,h`), C² cubic spline through the samples."""

    sampled: Any   # jaxdamper.inputs.Sampled

    def __call__(self, t):
        h, dh, _ = self.sampled(t)
        return h, dh


def _uniform_spline(h, dx):
    from scipy.interpolate import CubicSpline

    x = np.arange(h.size) * dx
    return np.asarray(CubicSpline(x, h, bc_type="not-a-knot").c)


def iso8608_road(road_class: str, speed: float, *, length: float, seed: int = 0,
                 dx: float = None, n_min: float = N_MIN, n_max: float = N_MAX,
                 waviness: float = WAVINESS, fade_in: float = None):
    """A seeded ISO 8608 realisation (module docstring) of at least `length` metres.

    The road is at least 1 km long (a power of two grid points), so the same seed gives the
    same first kilometre whatever `t_end` is asked for. `dx` defaults to 1/(8·n_max);
    `fade_in` [m] defaults to one second of travel.

    **Returns:** `(ProfileRoad, info dict)`.
    """
    if road_class not in ISO8608_CLASSES:
        raise ValueError(f"road class {road_class!r} is invalid: allowed are "
                         f"{', '.join(ISO8608_CLASSES)}")
    if not (np.isfinite(speed) and speed > 0):
        raise ValueError(f"road speed {speed!r} is invalid: must be a finite number > 0 (m/s)")
    dx = 1.0 / (8.0 * n_max) if dx is None else float(dx)
    need = max(float(length), 1000.0) + 4.0 * dx
    n = 1 << int(math.ceil(math.log2(need / dx)))
    L = n * dx
    k = np.arange(n // 2 + 1)
    nk = k / L
    band = (nk >= n_min) & (nk <= n_max)
    amp = np.zeros(k.size)
    amp[band] = np.sqrt(2.0 * iso8608_psd(nk[band], road_class, waviness) / L)
    rng = np.random.default_rng(int(seed))
    phase = rng.uniform(0.0, 2.0 * np.pi, size=k.size)
    # h_j = Σ amp_k cos(2π k j/n + φ_k) = Re Σ amp_k e^{iφ_k} e^{2πi k j/n}; irfft(X)·n with
    # X_k = amp_k e^{iφ_k}/2 for 0 < k < n/2 gives exactly this sum
    X = 0.5 * amp * np.exp(1j * phase)
    h = np.fft.irfft(X, n=n) * n
    fade = speed * 1.0 if fade_in is None else float(fade_in)
    x = np.arange(n) * dx
    if fade > 0:
        w = np.where(x < fade, 0.5 * (1.0 - np.cos(np.pi * np.clip(x / fade, 0, 1))), 1.0)
        h = h * w
    road = ProfileRoad(coef=jnp.asarray(_uniform_spline(h, dx)), dx=float(dx),
                       speed=float(speed))
    info = dict(kind="iso8608", road_class=road_class, speed=float(speed), seed=int(seed),
                Gd_n0=ISO8608_CLASSES[road_class], n0=N0, waviness=float(waviness),
                n_min=float(max(n_min, 1.0 / L)), n_max=float(n_max), length=float(L),
                dx=float(dx), fade_in=float(fade), method="random-phase sum of cosines "
                "(inverse FFT), cubic spline")
    return road, info


def _positive(what, v, unit):
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{what} {v!r} is invalid: must be a finite number > 0 ({unit})")
    return float(v)


def bump_road(height, length, speed, t0: float = 0.1):
    """A (1 − cos) bump; returns `(BumpRoad, info)`."""
    h = float(height)
    if not np.isfinite(h) or h == 0:
        raise ValueError(f"bump height {height!r} is invalid: must be a finite non-zero number "
                         "(m; negative for a pothole)")
    L = _positive("bump length", length, "m")
    v = _positive("bump speed", speed, "m/s")
    return BumpRoad(height=h, length=L, speed=v, t0=float(t0)), dict(
        kind="bump", height=h, length=L, speed=v, t0=float(t0), shape="1-cos")


def sine_road(amplitude, freq):
    """h = A·sin(2πft); returns `(SineRoad, info)`."""
    A = _positive("sine amplitude", amplitude, "m")
    f = _positive("sine frequency", freq, "Hz")
    return SineRoad(amplitude=A, freq=f), dict(kind="sine", amplitude=A, freq=f)


def read_road_csv(path: str):
    """A measured profile from a CSV with header `t,h` (s, m); returns `(SampledRoad, info)`."""
    from jaxdamper.inputs import Sampled

    try:
        data = np.genfromtxt(path, delimiter=",", names=True, dtype=float, comments="#")
    except OSError as e:
        raise ValueError(f"cannot read road CSV {path!r}: {e}") from None
    except ValueError as e:
        raise ValueError(f"road CSV {path!r} is malformed: {e}") from None
    names = data.dtype.names or ()
    if "t" not in names or "h" not in names:
        raise ValueError(f"road CSV {path!r} must have a header with columns t,h (found "
                         f"{', '.join(names) or 'none'})")
    try:
        s = Sampled.from_samples(np.atleast_1d(data["t"]), np.atleast_1d(data["h"]))
    except ValueError as e:
        raise ValueError(f"road CSV {path!r}: {e}") from None
    t = np.asarray(s.t)
    return SampledRoad(sampled=s), dict(kind="csv", path=str(path), n_samples=int(t.size),
                                        t_start=float(t[0]), t_stop=float(t[-1]))


def _numbers(spec, parts, names):
    if len(parts) != len(names):
        raise ValueError(f"road {spec!r} is malformed: use {':'.join(names)}")
    out = []
    for p, n in zip(parts[1:], names[1:]):
        try:
            out.append(float(p))
        except ValueError:
            raise ValueError(f"road {spec!r} is malformed: {n} must be a number, got "
                             f"{p!r}") from None
    return out


def parse_road(spec: str, t_end: float = 12.0, seed: int = None):
    """A road from its docs/cli.md spelling; returns `(road, info)`.

    `iso8608:CLASS:SPEED_M_S[:SEED]` (a random profile long enough for `t_end` seconds; the
    seed defaults to `seed` or 0), `bump:HEIGHT_M:LENGTH_M:SPEED_M_S`, `sine:AMPLITUDE_M:FREQ_HZ`,
    `csv:PATH` (columns `t,h`). Bad specs raise a one-line `ValueError`.
    """
    if not isinstance(spec, str):
        raise ValueError(f"road {spec!r} is invalid: must be a string, one of "
                         f"{', '.join(ROAD_SPELLINGS)}")
    parts = spec.split(":")
    kind = parts[0]
    if kind == "iso8608":
        if len(parts) not in (3, 4):
            raise ValueError(f"road {spec!r} is malformed: use iso8608:CLASS:SPEED_M_S[:SEED]")
        cls = parts[1].upper()
        if cls not in ISO8608_CLASSES:
            raise ValueError(f"road {spec!r}: class {parts[1]!r} is invalid: allowed are "
                             f"{', '.join(ISO8608_CLASSES)}")
        try:
            speed = float(parts[2])
        except ValueError:
            raise ValueError(f"road {spec!r} is malformed: SPEED_M_S must be a number") from None
        s = 0 if seed is None else seed
        if len(parts) == 4:
            try:
                s = int(parts[3])
            except ValueError:
                raise ValueError(f"road {spec!r} is malformed: SEED must be an integer") \
                    from None
        if s < 0:
            raise ValueError(f"road {spec!r}: seed {s} is invalid: must be an integer >= 0")
        if not (np.isfinite(speed) and speed > 0):
            raise ValueError(f"road {spec!r}: speed {speed!r} is invalid: must be a finite "
                             "number > 0 (m/s)")
        return iso8608_road(cls, speed, length=speed * float(t_end), seed=s)
    if kind == "bump":
        h, L, v = _numbers(spec, parts, ("bump", "HEIGHT_M", "LENGTH_M", "SPEED_M_S"))
        return bump_road(h, L, v)
    if kind == "sine":
        A, f = _numbers(spec, parts, ("sine", "AMPLITUDE_M", "FREQ_HZ"))
        return sine_road(A, f)
    if kind == "csv":
        if len(spec) <= 4:
            raise ValueError(f"road {spec!r} is malformed: use csv:PATH")
        return read_road_csv(spec[4:])
    raise ValueError(f"unknown road {spec!r}: allowed are {', '.join(ROAD_SPELLINGS)}")
