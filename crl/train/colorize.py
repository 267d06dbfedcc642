"""Disparity maps as colour images for TensorBoard."""

import cv2
import numpy as np
import torch


def colorize_disparity(disparity, max_disparity=None):
    """1 x H x W or H x W disparity (NaN = invalid) -> 3 x H x W uint8 RGB tensor.

    Values are scaled to [0, max_disparity] (the map's own finite maximum by default, so a
    prediction and its ground truth can share one scale) and mapped through cv2's MAGMA
    colour map; invalid pixels are black.
    """
    values = disparity.detach().float().cpu().reshape(disparity.shape[-2:]).numpy()
    valid = np.isfinite(values)
    if max_disparity is None:
        max_disparity = float(values[valid].max()) if valid.any() else 1.0
    scaled = np.clip(np.nan_to_num(values, nan=0.0) / max(max_disparity, 1e-6), 0.0, 1.0)
    bgr = cv2.applyColorMap((scaled * 255.0).astype(np.uint8), cv2.COLORMAP_MAGMA)
    bgr[~valid] = 0
    rgb = np.ascontiguousarray(bgr[..., ::-1].transpose(2, 0, 1))
    return torch.from_numpy(rgb)
