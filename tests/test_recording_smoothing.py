"""Recordings that cannot be silently destroyed (issue 18 item 1): the displacement smoother is
right for 10³–10⁶ samples and 100 Hz–10 kHz, and a guard refuses a smoothed stroke that is not
the raw one within its noise.

References are the noise-free displacement each synthetic recording was made from (the crank
motion −a·cos ωt, or the model-made `synthetic_samples`), never the smoother's own output.
Before the fix (scipy `make_smoothing_spline` with GCV over the whole record) the long and tiled
cases collapse the stroke and pass silently."""

import glob
import os

import numpy as np
import pytest

from jaxdamper.calibration.recording import (
    cycle_frequency,
    read_recording,
    recording_from_arrays,
)

DYNO = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data", "dyno")
A = 0.0185  # half stroke [m], as the dyno's 37 mm


def crank(t, f, a=A, h2=0.03):
    """A crank rig's stroke (+ a 2nd harmonic of 3 %, as a finite connecting rod makes)."""
    w = 2 * np.pi * f
    return -a * np.cos(w * t) + h2 * a * (1 - np.cos(2 * w * t))


def noisy(t, y, seed=0, white=10e-6, ripple=40e-6, f_ripple=51.0):
    """White noise + the dyno's ~51 Hz ripple (docs/calibration.md §1)."""
    rng = np.random.default_rng(seed)
    return y + white * rng.standard_normal(t.size) + ripple * np.sin(2 * np.pi * f_ripple * t)


def _rec(t, x, **cfg):
    # force ∝ velocity (only the reader's sign detection looks at it); the rig reads extension
    v = np.gradient(-x, t)
    return recording_from_arrays(t, -x, 1000.0 * v, config=dict(cfg, force_sign=1),
                                 name="synthetic")


@pytest.mark.parametrize("rate,f,cycles", [
    (300.0, 1.05, 100),      # the shared 100-cycle recording's layout: 28 574 samples
    (10_000.0, 1.0, 100),    # 10 kHz: 10⁶ samples
    (100.0, 1.25, 10),       # resampled to 100 Hz: the ripple aliases to 49 Hz
    (10_000.0, 1.5, 8),      # a faster motion at 10 kHz (cutoff 30 Hz, under the ripple)
])
def test_long_and_resampled_recordings_keep_their_stroke(rate, f, cycles):
    rng = np.random.default_rng(1)
    n = int(cycles * rate / f) + 1
    t = np.arange(n) / rate + np.clip(0.05 / rate * rng.standard_normal(n), -0.2 / rate,
                                      0.2 / rate)
    t[0] = 0.0
    y_true = crank(t, f)
    r = _rec(t, noisy(t, y_true, seed=2))
    # the reader centres the raw reading; compare shapes after removing each one's mean
    err = (r.y_smooth - r.y_smooth.mean()) - (y_true - y_true.mean())
    # the noise is 10 µm white + 28 µm RMS ripple: the ripple goes, the white noise inside the
    # pass band stays (10 µm·sqrt(2 fc/rate)), the motion's 20 harmonics are kept
    fc = min(20 * f, 0.4 * rate)
    assert np.sqrt(np.mean(err ** 2)) < 1.2 * 10e-6 * np.sqrt(2 * fc / rate) + 1e-6
    assert abs(np.ptp(r.y_smooth) - np.ptp(y_true)) < 3e-5  # the noise: 10 µm + 40 µm ripple
    assert r.info["displacement_jumps"] == 0
    assert r.info["smoothing_cutoff_hz"] == pytest.approx(min(20 * f, 0.4 * rate), rel=0.05)
    # velocity from the smoothed stroke: the true peak speed within 1 %
    assert r.info["peak_speed"] == pytest.approx(np.max(np.abs(np.gradient(y_true, t))),
                                                 rel=0.01)


def test_tiled_recording_keeps_its_stroke_and_says_it_jumps(capsys):
    """A 2-cycle recording ending mid stroke, tiled 10× with continued timestamps: 19 mm steps
    at the seams. A low-pass across a step would ring (38.5 mm for 37.3 mm on the dyno file),
    GCV over the whole record flattened it to 0.3 mm: each piece is smoothed alone."""
    rate, f = 300.0, 1.25
    n1 = int(2.25 * rate / f)
    t1 = np.arange(n1) / rate
    t = np.concatenate([t1 + k * n1 / rate for k in range(10)])
    y_true = np.tile(crank(t1, f), 10)
    r = _rec(t, noisy(t, y_true, seed=3))
    err = (r.y_smooth - r.y_smooth.mean()) - (y_true - y_true.mean())
    assert np.sqrt(np.mean(err ** 2)) < 1e-5
    # each piece starts at an end of the stroke, where the zero-phase filter's odd extension
    # pivots on the first (noisy) sample: the stroke is kept within the noise (10 + 40 µm)
    assert abs(np.ptp(r.y_smooth) - np.ptp(y_true)) < 6e-5
    assert r.info["displacement_jumps"] == 9
    err_line = capsys.readouterr().err
    assert "jumps" in err_line and "9 sample(s)" in err_line


def test_noisy_model_made_recording_through_the_reader(tmp_path):
    """`synthetic_samples` (the quasi-static model's force over the crank motion), 40 µm of
    white displacement noise, jittered instants, written as the rig writes it."""
    from jaxdamper.calibration.config import FitConfig, start_params
    from jaxdamper.calibration.fit import model_by_name
    from jaxdamper.calibration.synthetic import synthetic_samples, write_rig_csv

    truth = start_params(FitConfig()).replace(p_gas=689e3)
    t, y, F, Fm, ym, T = synthetic_samples(model_by_name("quasi-static-valve"), truth, cycles=3,
                                           rate=1000.0, jitter=2e-5, noise_force=1.0,
                                           noise_disp=4e-5, seed=5)
    path = str(tmp_path / "noisy.csv")
    write_rig_csv(path, t, ym, Fm, None, iso=False)
    r = read_recording(path)
    err = (r.y_smooth - r.y_smooth.mean()) - (y - y.mean())
    assert np.sqrt(np.mean(err ** 2)) < 4e-5 / 3  # the noise is reduced, not just kept
    assert r.info["displacement_noise_m"] == pytest.approx(4e-5, rel=0.15)
    assert abs(np.ptp(r.y_smooth) - np.ptp(y)) < 4e-5


def test_guard_refuses_a_smoother_that_destroys_the_stroke(tmp_path):
    """A spline λ far too large flattens the stroke: refused with one line (the CLI exits 2),
    never used silently."""
    rate, f = 300.0, 1.0
    t = np.arange(int(3 * rate / f)) / rate
    x = noisy(t, crank(t, f))
    with pytest.raises(ValueError, match=r"would change the stroke: .* mm peak-to-peak where "
                                         r"the raw one is 3\d\.\d+ mm"):
        _rec(t, x, smoothing=1e2)
    # a cutoff below the cycle frequency is refused alike
    with pytest.raises(ValueError, match=r"low-pass at 0.3 Hz\) would change the stroke"):
        _rec(t, x, smoothing="lowpass:0.3")
    # and a sensible explicit cutoff passes
    r = _rec(t, x, smoothing="lowpass:15")
    assert r.info["smoothing_cutoff_hz"] == 15.0


def test_cli_exits_2_on_a_destroyed_stroke(tmp_path, capsys):
    from jaxdamper.calibration.synthetic import write_rig_csv
    from jaxdamper.cli import main

    rate, f = 300.0, 1.0
    t = np.arange(int(3 * rate / f)) / rate
    path = str(tmp_path / "r.csv")
    write_rig_csv(path, t, noisy(t, crank(t, f)), 100.0 * np.sin(2 * np.pi * t), iso=False)
    cfg = tmp_path / "fit.toml"
    cfg.write_text('[recording]\nsmoothing = 100.0\n')
    rc = main(["fit", path, "--config", str(cfg), "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "would change the stroke" in err[0]
    assert not (tmp_path / "o").exists()


def test_cycle_frequency_of_an_irregular_record():
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0, 20, 4000))
    assert cycle_frequency(t, np.sin(2 * np.pi * 0.7 * t)) == pytest.approx(0.7, abs=0.05)


# ---- the shared dyno recordings (skipped when absent) ---------------------------------------
@pytest.mark.skipif(not os.path.isdir(DYNO), reason="../shared/data/dyno/ absent")
def test_dyno_recordings_and_a_tiled_one_keep_their_stroke(tmp_path):
    for p in sorted(glob.glob(os.path.join(DYNO, "*.csv"))):
        if "n100" in p:
            continue  # 28 750 rows: the tiled file below is as long
        r = read_recording(p)
        assert abs(np.ptp(r.y_smooth) - np.ptp(r.y)) < 2e-4, p  # 37 mm within 0.2 mm
    raw = read_recording(os.path.join(DYNO, "t1_1_1_18_18_s6_n10_100psi.csv"),
                         {"smoothing": "none"})
    dt = float(np.median(np.diff(raw.t)))
    span = raw.t[-1] + dt
    t = np.concatenate([raw.t + k * span for k in range(10)])
    r = recording_from_arrays(t, np.tile(-raw.y, 10), np.tile(raw.force, 10),
                              config={"force_sign": 1}, name="tiled")
    # the case: GCV gave 0.3 mm peak-to-peak for the raw 37.3 mm
    assert abs(np.ptp(r.y_smooth) - np.ptp(r.y)) < 2e-4
    assert r.info["displacement_jumps"] == 9
