"""OpenCV StereoSGBM (Hirschmueller, PAMI 2008) as a baseline method: SGM beside CRL,
as in the paper's Table 4.

Defaults follow OpenCV's stereo_match sample for colour input: block 3, P1 = 8 C b^2,
P2 = 32 C b^2 (C = 3 channels), uniqueness 10, speckle window 100 / range 2 (x 16
internally), left-right check 1 px; mode 3WAY, OpenCV's fast variant. Two additions make it usable as a
dense baseline:
- both views are padded on the left by the disparity range first, so SGBM also
  scores the leftmost columns it would otherwise leave invalid;
- pixels SGBM rejects (left-right check, uniqueness, speckles) are filled along the
  row with the smaller (farther) of the nearest valid neighbours -- the KITTI devkit's
  background interpolation, so every pixel gets a disparity as the benchmarks require.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch

from crl.data.images import tensor_to_rgb

_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
}
_MIN_RANGE, _MAX_AUTO_RANGE = 16, 256


def fill_background(disparity: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Fills invalid pixels with min(nearest valid to the left, nearest valid to the right) per row.

    Rows without any valid pixel get the median of all valid pixels (0 when none).
    """
    height, width = disparity.shape
    columns = np.broadcast_to(np.arange(width), (height, width))
    left_index = np.maximum.accumulate(np.where(valid, columns, -1), axis=1)
    right_index = np.minimum.accumulate(np.where(valid, columns, width)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(height)[:, None]
    left_value = np.where(left_index >= 0, disparity[rows, np.clip(left_index, 0, width - 1)], np.inf)
    right_value = np.where(right_index < width, disparity[rows, np.clip(right_index, 0, width - 1)], np.inf)
    fallback = float(np.median(disparity[valid])) if valid.any() else 0.0
    filled = np.minimum(left_value, right_value)
    filled = np.where(np.isfinite(filled), filled, fallback)
    return np.where(valid, disparity, filled).astype(np.float32)


class SGBM:
    """Callable (left, right) -> disparity: 3 x H x W RGB [0, 1] tensors in, float32 1 x H x W out.

    Args:
        num_disparities: disparity range searched, rounded up to a multiple of 16; None
            picks a quarter of the image width per image (16 .. 256).
        block_size: matching block (odd). mode: "3way" (default), "sgbm" or "hh".
        fill: fill rejected pixels (devkit background interpolation); False leaves NaN.
    """

    def __init__(
        self,
        num_disparities=None,
        block_size=3,
        mode="3way",
        uniqueness_ratio=10,
        speckle_window_size=100,
        speckle_range=2,
        disp12_max_diff=1,
        pre_filter_cap=63,
        fill=True,
    ):
        if mode not in _MODES:
            raise ValueError(f"SGBM: mode must be one of {sorted(_MODES)}, got {mode!r}")
        if block_size % 2 != 1 or block_size < 1:
            raise ValueError(f"SGBM: block_size must be a positive odd number, got {block_size}")
        self.num_disparities = num_disparities
        self.block_size, self.mode = block_size, mode
        self.uniqueness_ratio, self.speckle_window_size, self.speckle_range = (
            uniqueness_ratio,
            speckle_window_size,
            speckle_range,
        )
        self.disp12_max_diff, self.pre_filter_cap, self.fill = disp12_max_diff, pre_filter_cap, fill

    def disparity_range(self, width: int) -> int:
        """numDisparities for an image `width` pixels wide (a multiple of 16)."""
        if self.num_disparities is not None:
            return 16 * max(1, math.ceil(self.num_disparities / 16))
        return min(max(16 * math.ceil(width / 4 / 16), _MIN_RANGE), _MAX_AUTO_RANGE)

    def _matcher(self, num_disparities: int):
        channels, block = 3, self.block_size
        return cv2.StereoSGBM_create(
            minDisparity=0,
            numDisparities=num_disparities,
            blockSize=block,
            P1=8 * channels * block * block,
            P2=32 * channels * block * block,
            disp12MaxDiff=self.disp12_max_diff,
            preFilterCap=self.pre_filter_cap,
            uniquenessRatio=self.uniqueness_ratio,
            speckleWindowSize=self.speckle_window_size,
            speckleRange=self.speckle_range,
            mode=_MODES[self.mode],
        )

    def __call__(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        if left.shape != right.shape or left.dim() != 3 or left.shape[0] != 3:
            raise ValueError(
                f"SGBM: left and right must both be 3 x H x W, got {tuple(left.shape)} and "
                f"{tuple(right.shape)}"
            )
        width = left.shape[-1]
        num_disparities = self.disparity_range(width)
        pad = ((0, 0), (num_disparities, 0), (0, 0))
        left_bgr = np.pad(tensor_to_rgb(left)[:, :, ::-1], pad, mode="edge")
        right_bgr = np.pad(tensor_to_rgb(right)[:, :, ::-1], pad, mode="edge")
        raw = self._matcher(num_disparities).compute(left_bgr, right_bgr)[:, num_disparities:]
        disparity = raw.astype(np.float32) / 16.0  # SGBM returns fixed point with 4 fractional bits
        valid = raw >= 0  # rejected pixels are (minDisparity - 1) * 16 = -16
        if self.fill:
            disparity = fill_background(disparity, valid)
        else:
            disparity[~valid] = np.nan
        return torch.from_numpy(np.ascontiguousarray(disparity))[None]
