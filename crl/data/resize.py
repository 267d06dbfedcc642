"""Integer-factor downscaling of stereo samples (Middlebury 2014 at quarter scale)."""

from __future__ import annotations

import cv2
import numpy as np
import torch


def _crop_to_multiple(array: np.ndarray, factor: int) -> np.ndarray:
    height, width = array.shape[:2]
    return array[: height - height % factor, : width - width % factor]


def downscale_image(rgb: np.ndarray, factor: int) -> np.ndarray:
    """H x W x 3 uint8 -> (H // f) x (W // f) x 3 by block averaging (cv2 INTER_AREA).

    Block averaging is how scikit-image made its quarter-scale Motorcycle pair
    (`downscale_local_mean`); trailing rows/columns that do not fill a block are dropped.
    """
    if factor == 1:
        return rgb
    rgb = _crop_to_multiple(rgb, factor)
    size = (rgb.shape[1] // factor, rgb.shape[0] // factor)
    return cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)


def _blocks(array: np.ndarray, factor: int) -> torch.Tensor:
    """H x W -> (H // f) x (W // f) x f*f tensor of the pixels of each block."""
    array = _crop_to_multiple(array, factor)
    height, width = array.shape[0] // factor, array.shape[1] // factor
    tensor = torch.from_numpy(np.ascontiguousarray(array))
    return tensor.reshape(height, factor, width, factor).permute(0, 2, 1, 3).reshape(height, width, -1)


def downscale_disparity(disparity: np.ndarray, factor: int) -> np.ndarray:
    """H x W disparity (NaN/inf = unknown) -> (H // f) x (W // f), values divided by f.

    Each output pixel takes the lower median of the valid disparities of its f x f
    block -- an actual sample, so depth edges are not smeared into values that lie on
    neither surface -- and is unknown when fewer than half the block is valid.
    """
    if factor == 1:
        return disparity
    disparity = np.where(np.isfinite(disparity), disparity, np.nan).astype(np.float32)
    blocks = _blocks(disparity, factor)
    median = blocks.nanmedian(dim=-1).values
    valid_count = torch.isfinite(blocks).sum(dim=-1)
    median[valid_count * 2 < factor * factor] = float("nan")
    return (median / factor).numpy()


def downscale_mask(mask: np.ndarray, factor: int) -> np.ndarray:
    """H x W bool -> (H // f) x (W // f): True where at least half the block is True."""
    if factor == 1:
        return mask
    blocks = _blocks(mask.astype(np.uint8), factor)
    return (blocks.sum(dim=-1) * 2 >= factor * factor).numpy()
