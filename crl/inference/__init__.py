"""Inference: trained checkpoints to disparity maps for stereo pairs of any size."""

from crl.inference.fit import InputFit, fit_pair
from crl.inference.predictor import ModelFileError, Prediction, Predictor, load_predictor

__all__ = ["InputFit", "ModelFileError", "Prediction", "Predictor", "fit_pair", "load_predictor"]
