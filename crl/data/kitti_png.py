"""KITTI 2012/2015 16-bit disparity PNGs.

The KITTI devkit stores disparity d as the uint16 value round(d * 256), with 0
meaning "no ground truth" (devkit `io_disp.h`, DisparityImage::read/write).
"""

from __future__ import annotations

import os

import cv2
import numpy as np

from crl.data.errors import StereoDataError
from crl.data.images import imread_checked

_SCALE = 256.0
_MAX_VALUE = 65535


def read_png_unchanged(path: str | os.PathLike) -> np.ndarray:
    """Reads a PNG with its stored depth and channels, raising a clear error if unreadable."""
    return imread_checked(path, cv2.IMREAD_UNCHANGED)


def read_kitti_disparity(path: str | os.PathLike) -> np.ndarray:
    """Reads a KITTI disparity PNG.

    Returns:
        float32 H x W disparity in pixels, NaN where the file stores 0 (invalid).
    """
    raw = read_png_unchanged(path)
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise StereoDataError(
            f"{os.fspath(path)}: expected a 1-channel 16-bit KITTI disparity PNG, "
            f"got dtype {raw.dtype} with shape {raw.shape}"
        )
    disparity = raw.astype(np.float32) / _SCALE
    disparity[raw == 0] = np.nan
    return disparity


def write_kitti_disparity(path: str | os.PathLike, disparity: np.ndarray) -> None:
    """Writes an H x W disparity map as a KITTI 16-bit PNG.

    Non-finite or non-positive values become 0 (invalid). Valid values are clamped to
    [1/256, 65535/256] as the devkit writer does, so a valid pixel never reads back as
    invalid.
    """
    disparity = np.asarray(disparity, dtype=np.float64)
    if disparity.ndim != 2:
        raise ValueError(f"write_kitti_disparity: disparity must be H x W, got shape {disparity.shape}")
    valid = np.isfinite(disparity) & (disparity > 0)
    scaled = np.where(valid, disparity, 0.0) * _SCALE
    encoded = np.clip(np.round(scaled), 1, _MAX_VALUE).astype(np.uint16)
    encoded[~valid] = 0
    if not cv2.imwrite(os.fspath(path), encoded):
        raise StereoDataError(f"{os.fspath(path)}: could not write PNG")
