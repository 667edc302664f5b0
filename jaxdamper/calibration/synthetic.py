"""Synthetic dyno recordings made by the model itself, written the way a rig writes them
(tests and benchmarks: the real recordings may not be redistributed).

The rig runs y(t) = −a·cos(2πf·t) (at rest at one end of the stroke at t = 0, like a crank
dyno started from standstill), sampled at `rate` Hz with optional timing jitter (the sample
instants are irregular and logged as they were taken), written in the rig's frame: an
extension-positive displacement in mm around a non-centred `offset`, the force with the rig's
`force_sign`, ISO 8601 timestamps, voltage columns that must be ignored, and a temperature in °C.
"""

from __future__ import annotations

import csv
import datetime as _dt

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from jaxdamper._atomic import atomic_path
from jaxdamper.inputs import Harmonic

__all__ = ["synthetic_samples", "write_rig_csv"]


def synthetic_samples(model, params, *, freq=1.0, amplitude=0.0185, cycles=2.0, rate=300.0,
                      jitter=0.0, noise_force=0.0, noise_disp=0.0, temperature_c=None,
                      seed=0, rtol=1e-10, atol=1e-12):
    """(t [s], y_true [m, + compression], F_true [N], F_meas, y_meas, T [K] or None).

    `temperature_c`: None, a number or a callable t -> °C (the drive then logs it, so a model
    with `eta_T = 1` follows it)."""
    from jaxdamper.calibration.fit import simulate_recording

    rng = np.random.default_rng(seed)
    n = int(round(cycles * rate / freq)) + 1
    t = np.arange(n) / rate
    if jitter:
        t = t + np.clip(jitter * rng.standard_normal(n), -0.3 / rate, 0.3 / rate)
        t[0] = 0.0
    w = 2.0 * np.pi * freq
    drive = Harmonic(a=jnp.array([-amplitude]), b=jnp.zeros(1), omega=w)
    T = None
    if temperature_c is not None:
        T = (np.asarray(temperature_c(t)) if callable(temperature_c)
             else np.full(n, float(temperature_c))) + 273.15
    y = -amplitude * np.cos(w * t)

    class _Rec:  # the minimal recording interface simulate_recording needs
        pass

    rec = _Rec()
    rec.t = t
    if T is None:
        rec.drive = lambda: drive
    else:
        rec.drive = lambda: _HarmonicThermal(drive, t, T, 1.0 / freq)
    out, code = simulate_recording(model, params, rec, rtol=rtol, atol=atol)
    if code != 0:
        raise RuntimeError(f"synthetic recording: the solver failed (result {code})")
    F = out["force"]
    F_meas = F + noise_force * rng.standard_normal(n)
    y_meas = y + noise_disp * rng.standard_normal(n)
    return t, y, F, F_meas, y_meas, T


class _HarmonicThermal(eqx.Module):
    drive: eqx.Module
    T_t: object
    T_knots: object
    period: float = eqx.field(static=True)

    def __init__(self, drive, t, T, period):
        self.drive = drive
        self.T_t = jnp.asarray(t)
        self.T_knots = jnp.asarray(T)
        self.period = float(period)

    def __call__(self, t):
        return self.drive(t)

    def temperature(self, t):
        return jnp.interp(t, self.T_t, self.T_knots)

    def padded(self, n: int):
        """The logged temperature extended to `n` samples (1 s apart after the last, the last
        value held) and `period` 1, as `RecordingDrive.padded`."""
        from jaxdamper.calibration.recording import extended_knots, held_last

        extra = n - self.T_t.shape[0]
        if extra <= 0:
            return _HarmonicThermal(self.drive, self.T_t, self.T_knots, 1.0)
        return _HarmonicThermal(self.drive, extended_knots(self.T_t, extra),
                                held_last(self.T_knots, extra), 1.0)


def write_rig_csv(path, t, y, force, temperature_k=None, *, offset=0.0314, force_sign=-1.0,
                  iso=True, start="2025-11-14 20:09:00.563811") -> None:
    """Write samples in the dyno's own layout (`Timestamp, Force (V), Force (N),
    Displacement (V), Displacement (mm), Temperature (V), Temperature (C)`): displacement
    read as rod extension around `offset` [m], force with the rig's sign."""
    x_mm = (offset - np.asarray(y)) * 1e3
    Fr = force_sign * np.asarray(force)
    t0 = _dt.datetime.fromisoformat(start)
    head = (["Timestamp"] if iso else ["t (s)"]) + ["Force (V)", "Force (N)", "Displacement (V)",
                                                     "Displacement (mm)"]
    if temperature_k is not None:
        head += ["Temperature (V)", "Temperature (C)"]
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(head)
            for i in range(len(t)):
                stamp = ((t0 + _dt.timedelta(seconds=float(t[i]))).isoformat(" ") if iso
                         else repr(float(t[i])))
                row = [stamp, repr(Fr[i] / 198.4), repr(float(Fr[i])), repr(x_mm[i] / 9.64),
                       repr(float(x_mm[i]))]
                if temperature_k is not None:
                    Tc = float(temperature_k[i]) - 273.15
                    row += [repr(Tc / 25.4), repr(Tc)]
                w.writerow(row)
