"""Inference: trained checkpoints to disparity maps for stereo pairs of any size."""

from crl.inference.predictor import Prediction, Predictor, load_predictor

__all__ = ["Prediction", "Predictor", "load_predictor"]
