"""Colour images of disparity and error maps for --save-maps."""

from __future__ import annotations

import cv2
import numpy as np
import torch

# KITTI devkit error colours: bins of min(|e| / 3, 20 |e| / |gt|) (1 = the D1 outlier
# boundary), from dark blue (tiny error) to dark red (devkit io_disp.h errorImage).
ERROR_BINS = np.array([0.0, 0.0625, 0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, np.inf])
ERROR_COLOURS = np.array(
    [
        [49, 54, 149],
        [69, 117, 180],
        [116, 173, 209],
        [171, 217, 233],
        [224, 243, 248],
        [254, 224, 144],
        [253, 174, 97],
        [244, 109, 67],
        [215, 48, 39],
        [165, 0, 38],
    ],
    dtype=np.uint8,
)


def _plane(tensor: torch.Tensor) -> np.ndarray:
    return tensor.detach().cpu().reshape(tensor.shape[-2:]).double().numpy()


def colourise_disparity(disparity: torch.Tensor, max_disparity: float | None = None) -> np.ndarray:
    """1 x H x W (or H x W) disparity -> H x W x 3 uint8 RGB (magma); NaN is black."""
    values = _plane(disparity)
    finite = np.isfinite(values)
    top = max_disparity or (float(values[finite].max()) if finite.any() else 1.0)
    scaled = np.clip(np.where(finite, values, 0.0) / max(top, 1e-6), 0, 1)
    rgb = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_MAGMA)[:, :, ::-1].copy()
    rgb[~finite] = 0
    return rgb


def colourise_error(pred: torch.Tensor, gt: torch.Tensor) -> np.ndarray:
    """H x W x 3 uint8 RGB error map in the KITTI devkit's colours; pixels without gt are black."""
    pred_values, gt_values = _plane(pred), _plane(gt)
    valid = np.isfinite(gt_values) & np.isfinite(pred_values)
    error = np.abs(np.where(valid, pred_values - gt_values, 0.0))
    relative = np.minimum(error / 3.0, 20.0 * error / np.maximum(np.abs(gt_values), 1e-6))
    bins = np.clip(np.searchsorted(ERROR_BINS, relative, side="right") - 1, 0, len(ERROR_COLOURS) - 1)
    rgb = ERROR_COLOURS[bins]
    rgb[~valid] = 0
    return rgb
