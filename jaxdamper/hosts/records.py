"""Ground-acceleration records for the storey host: read from a CSV (`t,a`, s and m/s²) or
synthesised with the Kanai–Tajimi spectrum (docs/models.md §10).

Kanai–Tajimi: white noise w(t) filtered by the ground, a_g = H·w with
H(s) = (2ζ_g ω_g s + ω_g²)/(s² + 2ζ_g ω_g s + ω_g²), i.e. the one-sided spectrum
S(ω) = S₀·(ω_g⁴ + 4ζ_g²ω_g²ω²)/((ω_g² − ω²)² + 4ζ_g²ω_g²ω²); defaults ω_g = 15.6 rad/s,
ζ_g = 0.6 (Kanai's firm soil), shaped by a trapezoidal envelope (2 s rise, strong motion, 30 %
of the record as an exponential decay) and scaled to a peak ground acceleration.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np


class GroundRecord(eqx.Module):
    """A sampled ground acceleration a_g(t) [m/s²], linear between samples, 0 outside."""

    t: Any
    a: Any

    def __call__(self, t):
        return jnp.interp(t, self.t, self.a, left=0.0, right=0.0)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])


def kanai_tajimi(duration: float = 20.0, dt: float = 0.005, pga: float = 3.0,
                 omega_g: float = 15.6, zeta_g: float = 0.6, seed: int = 0) -> GroundRecord:
    """A synthetic record (see the module docstring): `pga` [m/s²], `duration` [s], step `dt`."""
    from scipy import signal

    for name, v in (("duration", duration), ("dt", dt), ("pga", pga), ("omega_g", omega_g),
                    ("zeta_g", zeta_g)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"kanai-tajimi {name}={v!r} is invalid: must be a number > 0")
    if dt >= duration / 10:
        raise ValueError(f"kanai-tajimi dt={dt!r} is invalid: must be below duration/10")
    t = np.arange(0.0, duration + 0.5 * dt, dt)
    w = np.random.default_rng(seed).standard_normal(t.size) / np.sqrt(dt)
    sys = signal.lti([2 * zeta_g * omega_g, omega_g**2], [1.0, 2 * zeta_g * omega_g, omega_g**2])
    _, a, _ = signal.lsim(sys, w, t)
    rise, decay_from = 2.0, 0.7 * duration
    env = np.clip(t / rise, 0.0, 1.0) * np.where(t > decay_from,
                                                  np.exp(-3.0 * (t - decay_from)
                                                         / (duration - decay_from)), 1.0)
    a = a * env
    a *= pga / np.max(np.abs(a))
    return GroundRecord(t=jnp.asarray(t), a=jnp.asarray(a))


def write_record(record: GroundRecord, path: str) -> None:
    """Write `t,a` (header row, s and m/s²)."""
    arr = np.column_stack([np.asarray(record.t), np.asarray(record.a)])
    np.savetxt(path, arr, delimiter=",", header="t,a", comments="", fmt="%.10g")


def read_record(path: str) -> GroundRecord:
    """Read a CSV with columns `t,a` (header row; s, m/s²; increasing t)."""
    try:
        data = np.genfromtxt(path, delimiter=",", names=True)
    except OSError as exc:
        raise ValueError(f"record {path!r} cannot be read: {exc}") from None
    names = data.dtype.names or ()
    if "t" not in names or "a" not in names:
        raise ValueError(f"record {path!r} is invalid: needs columns t,a (s, m/s^2), "
                         f"found {', '.join(names)}")
    t, a = np.atleast_1d(data["t"]), np.atleast_1d(data["a"])
    if t.size < 2 or not np.all(np.isfinite(t)) or not np.all(np.isfinite(a)) \
            or np.any(np.diff(t) <= 0):
        raise ValueError(f"record {path!r} is invalid: needs >= 2 finite rows with increasing t")
    return GroundRecord(t=jnp.asarray(t), a=jnp.asarray(a))


def parse_record(spec: str) -> GroundRecord:
    """`csv:PATH` or `kanai-tajimi[:PGA[:SEED[:DURATION]]]` (m/s², integer, s)."""
    if spec.startswith("csv:"):
        return read_record(spec[4:])
    if spec.startswith("kanai-tajimi"):
        parts = spec.split(":")[1:]
        try:
            pga = float(parts[0]) if len(parts) > 0 else 3.0
            seed = int(parts[1]) if len(parts) > 1 else 0
            duration = float(parts[2]) if len(parts) > 2 else 20.0
        except ValueError:
            raise ValueError(f"record {spec!r} is invalid: kanai-tajimi[:PGA[:SEED[:DURATION]]]"
                             ) from None
        return kanai_tajimi(duration=duration, pga=pga, seed=seed)
    raise ValueError(f"record {spec!r} is invalid: allowed are csv:PATH, "
                     "kanai-tajimi[:PGA[:SEED[:DURATION]]]")
