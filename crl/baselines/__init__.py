"""Methods that evaluation can score beside CRL: OpenCV SGBM and precomputed predictions."""

from crl.baselines.predictions import PredictionsDirectory, read_disparity_file
from crl.baselines.sgbm import SGBM, fill_background

__all__ = [
    "PredictionsDirectory",
    "SGBM",
    "fill_background",
    "read_disparity_file",
]
