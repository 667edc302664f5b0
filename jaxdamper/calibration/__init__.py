"""Calibration of the damper models to test-rig (dyno) recordings: reading recordings as they
come off a rig, the algebraic least-squares baseline, the Levenberg–Marquardt fit through the
diffrax solve, its statistics, prediction and pictures, joint fits of a test log with the
adjuster model (`adjusted_params`, docs/calibration.md §9)."""

from jaxdamper.calibration.adjusters import AdjusterModel as AdjusterModel
from jaxdamper.calibration.adjusters import adjusted_params as adjusted_params
from jaxdamper.calibration.baseline import Baseline as Baseline
from jaxdamper.calibration.baseline import fit_baseline as fit_baseline
from jaxdamper.calibration.config import FitConfig as FitConfig
from jaxdamper.calibration.config import load_fit_config as load_fit_config
from jaxdamper.calibration.config import load_test_log as load_test_log
from jaxdamper.calibration.fit import FitResult as FitResult
from jaxdamper.calibration.fit import fit_model as fit_model
from jaxdamper.calibration.fit import levenberg_marquardt as levenberg_marquardt
from jaxdamper.calibration.fit import simulate_recording as simulate_recording
from jaxdamper.calibration.predict import fitted_params as fitted_params
from jaxdamper.calibration.predict import load_fit as load_fit
from jaxdamper.calibration.predict import predict as predict
from jaxdamper.calibration.recording import Recording as Recording
from jaxdamper.calibration.recording import read_recording as read_recording
from jaxdamper.calibration.recording import recording_from_arrays as recording_from_arrays

__all__ = ["Baseline", "fit_baseline", "Recording", "read_recording", "recording_from_arrays",
           "FitConfig", "load_fit_config", "FitResult", "fit_model", "levenberg_marquardt",
           "simulate_recording", "load_fit", "predict", "AdjusterModel", "adjusted_params",
           "fitted_params", "load_test_log"]
