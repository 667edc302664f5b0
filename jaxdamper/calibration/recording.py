"""Test-rig recordings as they come off a dyno: columns, units, sign, offset, noise, jitter.

`read_recording(path, config)` returns a `Recording` in the model's frame (docs/models.md §2/§8):

* time in seconds from the first sample (ISO 8601 `Timestamp` columns are parsed; the actual,
  jittered timestamps are kept: the displacement spline takes irregular knots, nothing is
  resampled onto an ideal 300 Hz grid);
* displacement y in metres, measured from the middle of the stroke (the rig's stroke, e.g.
  12.7–50 mm, is not centred), positive when the rod moves **in** (compression), which is the
  direction the gas spring resists. The dyno's displacement sensor reads rod *extension*
  (config `displacement_positive = "extension"`, the default; the 100/150 psi pair shows it:
  more gas pressure adds force in the direction of decreasing reading);
* force in newtons, positive when it resists positive ẏ. The rig's own sign is found from the
  energy balance: a damper dissipates, ∫F·ẏ dt > 0 over the record (`force_sign = "auto"`), or
  set in the config (`force_sign = 1` / `-1`);
* displacement noise: y is replaced by a zero-phase Butterworth low-pass at 20× the cycle
  frequency (on a uniform resampling, then back to the logged instants), so ẏ and ÿ of the
  input are not noise-amplified; every smoothed recording is guarded: the residual raw −
  smoothed must be noise-sized and the stroke kept, else `ValueError` (a global GCV smoothing
  spline, used before, collapsed long recordings: 37 mm → 0.3 mm); the measured force is kept
  as it is (its noise is what the least-squares fit averages).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import re
import sys
from typing import Any, Optional

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from jaxdamper.inputs import piecewise_cubic
from jaxdamper.toml_io import ConfigError, refuse_compressed, reject_unknown

__all__ = ["Recording", "RecordingDrive", "ThermalRecordingDrive", "read_recording",
           "recording_from_arrays", "RECORDING_KEYS", "MIN_SAMPLES"]

MIN_SAMPLES = 50
RECORDING_KEYS = ("time", "displacement", "force", "temperature", "time_unit",
                  "displacement_unit", "force_unit", "temperature_unit", "force_sign",
                  "displacement_positive", "skip_cycles", "smoothing", "set")

_TIME_NAMES = ("t", "time", "timestamp", "time_s")
_DISP_NAMES = ("displacement", "disp", "position", "stroke", "y", "x")
_FORCE_NAMES = ("force", "load", "f")
_TEMP_NAMES = ("temperature", "temp", "oil_temperature", "oil temperature")

_UNITS = {
    "time": {"s": 1.0, "ms": 1e-3},
    "displacement": {"m": 1.0, "mm": 1e-3, "cm": 1e-2},
    "force": {"n": 1.0, "kn": 1e3},
    "temperature": {"c": "C", "°c": "C", "degc": "C", "k": "K"},
}
_DEFAULT_UNIT = {"time": "s", "displacement": "m", "force": "n", "temperature": "c"}


# ---- the input the solver sees ---------------------------------------------------------------
def extended_knots(t, extra: int):
    """Knot times `t` with `extra` more, 1 s apart after the last (the padding of a
    recording's drive: never reached, a solve over the recording ends at its last sample)."""
    return jnp.concatenate([t, t[-1] + jnp.arange(1, extra + 1, dtype=jnp.float64)])


def held_last(x, extra: int):
    """`x` with its last value repeated `extra` more times (a logged signal past its end)."""
    return jnp.concatenate([x, jnp.full(extra, x[-1])])


class RecordingDrive(eqx.Module):
    """The recording's (smoothed) displacement as a C² cubic spline over its own timestamps:
    `drive(t) -> (y, ẏ, ÿ)` [m, m/s, m/s²]; `period` is the cycle period [s] (static)."""

    t: Any
    coef: Any
    period: float = eqx.field(static=True)

    def __call__(self, t):
        return piecewise_cubic(self.t, self.coef, t)

    def padded(self, n_knots: int) -> "RecordingDrive":
        """The same drive with its knots extended to `n_knots` (1 s apart after the last) and
        `period` 1 (the models do not read it): drives of recordings of one padded length
        share one compiled kernel (`jaxdamper.solve.padded_length`).

        The added pieces continue the last piece (its Taylor coefficients at the last knot),
        since `piecewise_cubic` evaluates a time equal to the last knot on the piece that
        starts there: y, ẏ and ÿ at the last sample are the unpadded drive's to the bit (the
        zero pieces used until issue 21's eighth round gave y = ẏ = 0 there). Beyond the last
        sample the pieces are never reached: a solve over the recording ends there."""
        extra = n_knots - self.t.shape[0]
        kw = dict(t=self.t, coef=self.coef, period=1.0)
        if extra > 0:
            kw["t"] = extended_knots(self.t, extra)
            c3, c2, c1, c0 = self.coef[:, -1]
            h = self.t[-1] - self.t[-2]
            end = jnp.stack([c3, 3.0 * c3 * h + c2, (3.0 * c3 * h + 2.0 * c2) * h + c1,
                             ((c3 * h + c2) * h + c1) * h + c0])
            kw["coef"] = jnp.concatenate([self.coef, jnp.tile(end[:, None], (1, extra))],
                                         axis=1)
        if isinstance(self, ThermalRecordingDrive):
            kw["T_knots"] = self.T_knots if extra <= 0 else held_last(self.T_knots, extra)
        return type(self)(**kw)


class ThermalRecordingDrive(RecordingDrive):
    """A `RecordingDrive` that also logs the oil temperature [K] (linear between samples);
    the models read it through `temperature(t)` when `eta_T = 1` (docs/models.md §8)."""

    T_knots: Any = None

    def temperature(self, t):
        return jnp.interp(t, self.t, self.T_knots)


def make_drive(t, y, period, temperature=None) -> RecordingDrive:
    from scipy.interpolate import CubicSpline

    cs = CubicSpline(np.asarray(t, float), np.asarray(y, float), bc_type="not-a-knot")
    if temperature is None:
        return RecordingDrive(t=jnp.asarray(t), coef=jnp.asarray(cs.c), period=float(period))
    return ThermalRecordingDrive(t=jnp.asarray(t), coef=jnp.asarray(cs.c), period=float(period),
                                 T_knots=jnp.asarray(temperature))


# ---- the recording ---------------------------------------------------------------------------
@dataclasses.dataclass
class Recording:
    """One dyno run in the model's frame (see the module docstring).

    **Attributes:** `name`; `t` [s] (from 0, as logged); `y` measured displacement [m] from mid
    stroke, + = compression; `y_smooth` its smoothing spline at `t`; `force` [N] (+ resists +ẏ);
    `temperature` [K] or None; `mask` samples that count in the fit (start-up cycles left
    out); `info` what was detected (columns, units, signs, offset, cycles, noise, jitter);
    `overrides` per-recording parameters from the config (e.g. `p_gas`).
    """

    name: str
    t: np.ndarray
    y: np.ndarray
    y_smooth: np.ndarray
    force: np.ndarray
    temperature: Optional[np.ndarray]
    mask: np.ndarray
    info: dict
    overrides: dict = dataclasses.field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        return int(np.sum(self.mask))

    @property
    def period(self) -> float:
        return float(self.info["period"])

    def drive(self) -> RecordingDrive:
        return make_drive(self.t, self.y_smooth, self.period, self.temperature)

    def velocity(self) -> np.ndarray:
        """ẏ of the smoothed displacement at the samples [m/s] (the drive's own ẏ)."""
        return _spline_deriv(self.t, self.y_smooth)


def _spline_deriv(t, y):
    from scipy.interpolate import CubicSpline

    return CubicSpline(t, y, bc_type="not-a-knot")(t, 1)


# ---- reading ---------------------------------------------------------------------------------
def _split_header(h: str):
    m = re.match(r"^\s*(.*?)\s*(?:[\(\[]\s*(.*?)\s*[\)\]])?\s*$", h)
    return m.group(1).strip().lower(), (m.group(2) or "").strip().lower()


def _find(headers, names, kind, path, wanted=None):
    """Index of the column for `kind`: the config's name, else the first header whose name is
    one of `names` and whose unit is not a voltage."""
    if wanted is not None:
        for i, h in enumerate(headers):
            if h.strip().lower() == str(wanted).strip().lower():
                return i
        raise ValueError(f"recording {path!r}: no column named {wanted!r} for the {kind} "
                         f"(headers are {', '.join(headers)})")
    for name in names:
        for i, h in enumerate(headers):
            n, u = _split_header(h)
            if n == name and u not in ("v", "mv", "volt", "volts"):
                return i
    return None


def _unit(kind, header, configured, path):
    u = str(configured).strip().lower() if configured is not None else _split_header(header)[1]
    u = u or _DEFAULT_UNIT[kind]
    table = _UNITS[kind]
    if u not in table:
        raise ValueError(f"recording {path!r}: unit {u!r} of the {kind} column {header!r} is "
                         f"not allowed: use one of {', '.join(table)}")
    return table[u]


def _parse_times(col, path, header):
    try:
        return np.array([float(v) for v in col])
    except ValueError:
        pass
    try:
        ts = np.array([np.datetime64(v.strip().replace(" ", "T"), "ns") for v in col])
    except ValueError:
        bad = next(i for i, v in enumerate(col) if not _is_time(v))
        raise ValueError(f"recording {path!r}: time column {header!r} row {bad + 2} "
                         f"({col[bad]!r}) is neither a number nor an ISO 8601 time") from None
    return (ts - ts[0]).astype("timedelta64[ns]").astype(np.int64) * 1e-9


def _is_time(v):
    try:
        np.datetime64(v.strip().replace(" ", "T"), "ns")
        return True
    except ValueError:
        return False


def _numbers(col, path, header):
    out = np.empty(len(col))
    for i, v in enumerate(col):
        try:
            out[i] = float(v)
        except ValueError:
            raise ValueError(f"recording {path!r}: column {header!r} row {i + 2} ({v!r}) is not "
                             "a number") from None
        if not math.isfinite(out[i]):
            raise ValueError(f"recording {path!r}: column {header!r} row {i + 2} is {v.strip()}: "
                             "all values must be finite")
    return out


# a damper's stroke on a rig: metres assumed for a unitless column is refused above this
_MAX_STROKE_M = 2.0


def _check_assumed_units(path, headers, cfg, columns) -> None:
    """A displacement or force column with no unit in its header and none in the config:
    refuse a displacement whose stroke would be absurd in metres (a unitless "Displacement" of
    12.7–50 read as metres is a 37 m stroke), otherwise say in one line on stderr which unit
    was assumed (issue 23: metres assumed silently, fit RMS 3585 N, converged)."""
    for idx, kind, values in columns:
        if cfg.get(f"{kind}_unit") is not None or _split_header(headers[idx])[1]:
            continue
        unit = {"displacement": "m", "force": "N"}[kind]
        if kind == "displacement" and np.ptp(values) > _MAX_STROKE_M:
            raise ValueError(f"recording {path!r}: the displacement column {headers[idx]!r} has "
                             f"no unit, and in metres its stroke would be "
                             f"{np.ptp(values):.4g} m: give the unit in the header "
                             f"(\"{headers[idx]} (mm)\") or set [recording] displacement_unit "
                             f"= \"mm\"")
        print(f"jaxdamper: warning: recording {path!r}: the {kind} column {headers[idx]!r} has "
              f"no unit: {unit} assumed (peak-to-peak {np.ptp(values):.4g} {unit}); set "
              f"[recording] {kind}_unit if it is not", file=sys.stderr)


def check_recording_config(cfg: dict, where: str = "[recording]") -> dict:
    """Validate a `[recording]` table (column names, units, signs, start-up cycles)."""
    cfg = dict(cfg or {})
    reject_unknown(where, cfg, RECORDING_KEYS, "key")
    fs = cfg.get("force_sign", "auto")
    if fs not in ("auto", 1, -1):
        raise ConfigError(f"{where}: force_sign={fs!r}: allowed are \"auto\", 1, -1")
    dp = cfg.get("displacement_positive", "extension")
    if dp not in ("extension", "compression"):
        raise ConfigError(f"{where}: displacement_positive={dp!r}: allowed are \"extension\", "
                          "\"compression\"")
    sk = cfg.get("skip_cycles", 0)
    if isinstance(sk, bool) or not isinstance(sk, int) or sk < 0:
        raise ConfigError(f"{where}: skip_cycles={sk!r}: must be an integer >= 0")
    sm = cfg.get("smoothing", "auto")
    if not (sm in ("auto", "none") or _lowpass_spec(sm) is not None
            or (isinstance(sm, (int, float)) and not isinstance(sm, bool)
                and math.isfinite(sm) and sm > 0)):
        raise ConfigError(f"{where}: smoothing={sm!r}: allowed are \"auto\", \"none\", "
                          "\"lowpass:HZ\" (a cutoff > 0 Hz) or a number > 0 (a smoothing "
                          "spline's λ)")
    st = cfg.get("set", {})
    if not isinstance(st, dict):
        raise ConfigError(f"{where}: set must be a table name = value")
    for k, v in st.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{where}: set {k}={v!r}: must be a finite number")
    return cfg


def read_recording(path: str, config: Optional[dict] = None) -> Recording:
    """Read a rig CSV (header row) into a `Recording`; `config` is a `[recording]` table
    (keys `RECORDING_KEYS`). Bad files raise `ValueError` with one line, before any fit."""
    cfg = check_recording_config(config or {})
    if not os.path.isfile(path):
        raise ValueError(f"recording {path!r} not found")
    refuse_compressed(path, "recording")
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"recording {path!r} cannot be read: {e}") from None
    if not rows:
        raise ValueError(f"recording {path!r} is empty: it needs a header row and data")
    headers = [h.strip() for h in rows[0]]
    data = rows[1:]
    for i, r in enumerate(data):
        if len(r) != len(headers):
            raise ValueError(f"recording {path!r}: row {i + 2} has {len(r)} fields, the header "
                             f"has {len(headers)}")
    it = _find(headers, _TIME_NAMES, "time", path, cfg.get("time"))
    ix = _find(headers, _DISP_NAMES, "displacement", path, cfg.get("displacement"))
    iF = _find(headers, _FORCE_NAMES, "force", path, cfg.get("force"))
    iT = _find(headers, _TEMP_NAMES, "temperature", path, cfg.get("temperature"))
    for idx, kind in ((it, "time"), (ix, "displacement"), (iF, "force")):
        if idx is None:
            raise ValueError(f"recording {path!r} has no {kind} column (headers are "
                             f"{', '.join(headers)}): name it in the config, [recording] {kind} = "
                             "\"...\"")
    if len(data) < MIN_SAMPLES:
        raise ValueError(f"recording {path!r} has {len(data)} samples: at least {MIN_SAMPLES} "
                         "are needed")
    cols = list(zip(*data))
    t = _parse_times(cols[it], path, headers[it])
    if not np.all(np.isfinite(t)):
        raise ValueError(f"recording {path!r}: time column {headers[it]!r} has NaN/inf values")
    if not _split_header(headers[it])[0] == "timestamp":
        t = t * _unit("time", headers[it], cfg.get("time_unit"), path)
    x = _numbers(cols[ix], path, headers[ix]) * _unit("displacement", headers[ix],
                                                       cfg.get("displacement_unit"), path)
    F = _numbers(cols[iF], path, headers[iF]) * _unit("force", headers[iF],
                                                       cfg.get("force_unit"), path)
    T = None
    if iT is not None:
        T = _numbers(cols[iT], path, headers[iT])
        if _unit("temperature", headers[iT], cfg.get("temperature_unit"), path) == "C":
            T = T + 273.15
    cols_used = {"time": headers[it], "displacement": headers[ix], "force": headers[iF],
                 "temperature": headers[iT] if iT is not None else None}
    rec = recording_from_arrays(t, x, F, T, name=os.path.basename(path), config=cfg,
                                columns=cols_used, source=path)
    _check_assumed_units(path, headers, cfg, ((ix, "displacement", x), (iF, "force", F)))
    return rec


# ---- displacement smoothing (docs/calibration.md §1) ---------------------------------------
CUTOFF_HARMONICS = 20.0   # the low-pass cutoff, in multiples of the cycle frequency
_BUTTER_ORDER = 4         # per pass; sosfiltfilt runs it forward and back (zero phase)


def cycle_frequency(t, y) -> float:
    """The recording's cycle frequency [Hz]: the largest peak of the spectrum of y (mean
    removed, Hann window) on a uniform resampling; 1/duration when it is under one cycle."""
    n = t.size
    dt = (t[-1] - t[0]) / (n - 1)
    yu = np.interp(t[0] + dt * np.arange(n), t, y)
    spec = np.abs(np.fft.rfft((yu - yu.mean()) * np.hanning(n)))
    k = int(np.argmax(spec[1:])) + 1
    return float(k / (n * dt))


def lowpass_cutoff(t, y) -> float:
    """The automatic cutoff [Hz]: CUTOFF_HARMONICS × the cycle frequency (the crank motion's
    harmonics above the 10th are below the noise), at most 0.8 × the Nyquist frequency."""
    dt = (t[-1] - t[0]) / (t.size - 1)
    return float(min(CUTOFF_HARMONICS * cycle_frequency(t, y), 0.8 * 0.5 / dt))


def _lowpass(t, y, fc):
    """Zero-phase Butterworth low-pass at `fc` [Hz] (order 4, run forward and back: −6 dB at
    fc, −0.4 % at fc/2) on a uniform resampling of y (C² spline through the logged instants,
    n samples over the same span), then back to the logged (jittered) instants."""
    from scipy.interpolate import CubicSpline
    from scipy.signal import butter, sosfiltfilt

    n = t.size
    dt = (t[-1] - t[0]) / (n - 1)
    nyq = 0.5 / dt
    if fc >= 0.99 * nyq:  # nothing above the cutoff can be told from the samples
        return y.copy()
    tu = t[0] + dt * np.arange(n)
    yu = CubicSpline(t, y, bc_type="not-a-knot")(tu)
    sos = butter(_BUTTER_ORDER, fc, fs=1.0 / dt, output="sos")
    # odd extension (value and slope continuous) over ~10 cutoff periods against end effects
    pad = int(min(n - 1, max(3 * (2 * _BUTTER_ORDER + 1), math.ceil(10.0 / (fc * dt)))))
    ys = sosfiltfilt(sos, yu, padtype="odd", padlen=pad)
    return CubicSpline(tu, ys, bc_type="not-a-knot")(t)


_MIN_PIECE = 3 * (2 * _BUTTER_ORDER + 1)


def displacement_jumps(y) -> np.ndarray:
    """Indices i where y jumps between samples i−1 and i: |Δy| above 4× the 99th percentile of
    |Δy| (for motion plus noise the largest |Δy| is ~1.2× it, for noise alone ~2×): a recording
    spliced or tiled end to start, where a low-pass would ring."""
    d = np.abs(np.diff(y))
    lim = 4.0 * float(np.percentile(d, 99))
    if lim <= 0:
        return np.zeros(0, int)
    return np.flatnonzero(d > lim) + 1


def raw_noise(y) -> float:
    """Noise of the raw displacement from its second differences, robustly (MAD): σ of white
    noise exactly; the motion's own second difference is far below it at rig sample rates."""
    d2 = np.diff(y, 2)
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


def check_smoothed(y, ys, where, how) -> dict:
    """The guard on every smoothed recording: the residual raw − smoothed must be noise-sized
    and the smoothed stroke (peak-to-peak) must stay within the noise of the raw one. Raises
    `ValueError` (one line: what was seen, what to set) otherwise; returns the measures."""
    sig = raw_noise(y)
    ptp_raw, ptp_s = float(np.ptp(y)), float(np.ptp(ys))
    res = y - ys
    rms = float(np.sqrt(np.mean(res ** 2)))
    rms_max = max(4.0 * sig, 2e-3 * ptp_raw)
    ptp_tol = max(12.0 * sig, 5e-3 * ptp_raw)
    if rms > rms_max or abs(ptp_s - ptp_raw) > ptp_tol:
        raise ValueError(
            f"recording {where!r}: smoothing ({how}) would change the stroke: "
            f"{ptp_s * 1e3:.4g} mm peak-to-peak where the raw one is {ptp_raw * 1e3:.4g} mm, "
            f"residual RMS {rms * 1e6:.4g} µm against a raw noise of {sig * 1e6:.3g} µm "
            f"(allowed {rms_max * 1e6:.3g} µm, stroke within {ptp_tol * 1e6:.3g} µm): set "
            f"[recording] smoothing = \"none\" or \"lowpass:HZ\" with a cutoff above the "
            f"motion's harmonics")
    return dict(smoothing_residual_rms_m=rms, raw_noise_m=sig, stroke_smoothed_m=ptp_s)


def _smooth(t, x, smoothing, where="recording"):
    """(smoothed x, residual σ, info). `smoothing`: "auto" (zero-phase low-pass at
    `lowpass_cutoff`), "lowpass:HZ", "none", or a number: the λ of scipy's cubic smoothing
    spline. Every smoothed result passes `check_smoothed`."""
    if smoothing == "none":
        return x.copy(), 0.0, dict(smoothing="none")
    if isinstance(smoothing, str):
        fc = lowpass_cutoff(t, x) if smoothing == "auto" else float(smoothing.split(":", 1)[1])
        cuts = displacement_jumps(x)
        xs = np.empty_like(x)
        for a, b in zip(np.r_[0, cuts], np.r_[cuts, x.size]):
            # each piece between two jumps alone: a low-pass would ring at a step
            xs[a:b] = _lowpass(t[a:b], x[a:b], fc) if b - a > _MIN_PIECE else x[a:b]
        how = f"zero-phase low-pass at {fc:.4g} Hz"
        info = dict(smoothing=f"lowpass:{fc:.6g}", smoothing_cutoff_hz=fc,
                    displacement_jumps=int(cuts.size))
        if cuts.size:
            big = float(np.max(np.abs(x[cuts] - x[cuts - 1])))
            print(f"jaxdamper: warning: recording {where!r}: the displacement jumps (up to "
                  f"{big * 1e3:.3g} mm between two samples) at {cuts.size} sample(s), first at "
                  f"t = {float(t[cuts[0]]):.6g} s: a spliced recording? smoothed piecewise",
                  file=sys.stderr)
    else:
        from scipy.interpolate import make_smoothing_spline

        xs = make_smoothing_spline(t, x, lam=float(smoothing))(t)
        how = f"smoothing spline λ = {float(smoothing):.4g}"
        info = dict(smoothing=f"spline:{float(smoothing):.6g}")
    info.update(check_smoothed(x, xs, where, how))
    return xs, float(np.std(x - xs)), info


def _lowpass_spec(sm):
    """The cutoff of a "lowpass:HZ" string, or None when `sm` is not one."""
    if not (isinstance(sm, str) and sm.startswith("lowpass:")):
        return None
    try:
        fc = float(sm.split(":", 1)[1])
    except ValueError:
        return None
    return fc if math.isfinite(fc) and fc > 0 else None


def recording_from_arrays(t, x, force, temperature=None, *, name="recording", config=None,
                          columns=None, source=None) -> Recording:
    """A `Recording` from rig-frame arrays: `t` [s], displacement `x` [m] as the rig reads it,
    `force` [N] in the rig's sign, `temperature` [K] or None; `config` as `read_recording`."""
    cfg = check_recording_config(config or {})
    where = source or name
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    F = np.asarray(force, float)
    if t.size < MIN_SAMPLES:
        raise ValueError(f"recording {where!r} has {t.size} samples: at least {MIN_SAMPLES} are "
                         "needed")
    for arr, what in ((t, "time"), (x, "displacement"), (F, "force")) + (
            ((np.asarray(temperature, float), "temperature"),) if temperature is not None
            else ()):
        if not np.all(np.isfinite(arr)):
            i = int(np.argmax(~np.isfinite(arr)))
            raise ValueError(f"recording {where!r}: {what} sample {i} is not finite: all values "
                             "must be finite numbers")
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0)) + 1
        raise ValueError(f"recording {where!r}: times must increase strictly, sample {i} "
                         f"(t={float(t[i])!r} s) is not after sample {i - 1} "
                         f"(t={float(t[i - 1])!r} s)")
    if temperature is not None:
        temperature = np.asarray(temperature, float)
        if np.any(temperature <= 0):
            raise ValueError(f"recording {where!r}: temperature must be > 0 K")
    t = t - t[0]
    sign_x = -1.0 if cfg.get("displacement_positive", "extension") == "extension" else 1.0
    mid = 0.5 * (np.max(x) + np.min(x))
    y = sign_x * (x - mid)
    if np.ptp(y) <= 0:
        raise ValueError(f"recording {where!r}: the displacement never changes: nothing to fit")
    ys, disp_noise, smooth_info = _smooth(t, y, cfg.get("smoothing", "auto"), where)
    v = _spline_deriv(t, ys)
    fs = cfg.get("force_sign", "auto")
    dissipation = float(np.sum(0.5 * (F[1:] * v[1:] + F[:-1] * v[:-1]) * dt))
    if fs == "auto":
        fs = 1.0 if dissipation >= 0 else -1.0
    F = float(fs) * F
    # cycles: upward crossings of mid stroke by the smoothed displacement, with hysteresis
    amp = 0.5 * np.ptp(ys)
    up = _crossings(ys, 0.25 * amp)
    period = float(np.median(np.diff(t[up]))) if len(up) >= 2 else float(t[-1] - t[0])
    skip = int(cfg.get("skip_cycles", 0))
    mask = np.ones(t.size, bool)
    if skip:
        # the first upward mid-stroke crossing ends the first (start-up) cycle
        if skip >= len(up):
            raise ValueError(f"recording {where!r}: skip_cycles={skip} leaves nothing to fit "
                             f"({len(up)} mid-stroke crossings found)")
        mask &= t >= t[up[skip - 1]]
    if int(mask.sum()) < MIN_SAMPLES:
        raise ValueError(f"recording {where!r}: {int(mask.sum())} samples left to fit: at least "
                         f"{MIN_SAMPLES} are needed")
    info = dict(columns=columns, force_sign=float(fs), displacement_sign=sign_x,
                stroke_offset_m=float(mid), stroke_m=float(np.ptp(x)), period=period,
                n_cycles=max(len(up) - 1, 0), skip_cycles=skip,
                dt_median=float(np.median(dt)), dt_jitter_std=float(np.std(dt)),
                displacement_noise_m=disp_noise,
                force_noise_n=float(np.std(np.diff(F, 2)) / math.sqrt(6.0)),
                peak_speed=float(np.max(np.abs(v))), source=source, **smooth_info)
    ov = dict(cfg.get("set", {}))
    return Recording(name=name, t=t, y=y, y_smooth=ys, force=F, temperature=temperature,
                     mask=mask, info=info, overrides=ov)


def _crossings(y, hyst):
    """Indices where y crosses 0 upwards after having been below -hyst."""
    out, armed = [], False
    for i in range(1, y.size):
        if y[i] < -hyst:
            armed = True
        if armed and y[i - 1] < 0 <= y[i]:
            out.append(i)
            armed = False
    return np.asarray(out, int)
