"""Reading stereo views from disk as the tensors the data contract promises."""

from __future__ import annotations

import os

import cv2
import numpy as np
import torch

from crl.data.errors import StereoDataError


_JPEG_START, _JPEG_SCAN, _JPEG_END = b"\xff\xd8", b"\xff\xda", b"\xff\xd9"


def _is_truncated_jpeg(path: str) -> bool:
    """Whether a JPEG file stops before the end-of-image marker of its last scan.

    libjpeg decodes such a file anyway (grey or repeated rows where data is missing) and only
    warns on stderr, so cv2.imread cannot tell. Entropy-coded data escapes 0xFF bytes, so an
    0xFFD9 after the last start-of-scan marker is the real end (trailing bytes are allowed).
    """
    with open(path, "rb") as handle:
        if handle.read(2) != _JPEG_START:
            return False
        data = handle.read()
    last_scan = data.rfind(_JPEG_SCAN)
    return last_scan < 0 or data.find(_JPEG_END, last_scan) < 0


def imread_checked(path: str | os.PathLike, flags: int) -> np.ndarray:
    """cv2.imread that names the file when it is missing, unreadable or truncated."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise StereoDataError(f"{path}: image file not found")
    if _is_truncated_jpeg(path):
        raise StereoDataError(f"{path}: truncated JPEG file (it ends before the image data does)")
    image = cv2.imread(path, flags)
    if image is None:
        raise StereoDataError(f"{path}: unreadable or truncated image file")
    return image


def read_rgb(path: str | os.PathLike) -> np.ndarray:
    """Reads an 8-bit (or 16-bit, rescaled) colour or grey image as H x W x 3 uint8 RGB."""
    return cv2.cvtColor(imread_checked(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def write_rgb(path: str | os.PathLike, rgb: np.ndarray) -> None:
    """Writes an H x W x 3 uint8 RGB array (PNG/WebP by extension)."""
    if not cv2.imwrite(os.fspath(path), cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)):
        raise StereoDataError(f"{os.fspath(path)}: could not write image")


def rgb_to_tensor(rgb: np.ndarray) -> torch.Tensor:
    """H x W x 3 uint8 -> float32 3 x H x W in [0, 1]."""
    # numpy, not torch: the conversion then costs the same single-threaded time in loader workers
    return torch.from_numpy(rgb.transpose(2, 0, 1).astype(np.float32) / np.float32(255.0))


def tensor_to_rgb(image: torch.Tensor) -> np.ndarray:
    """float 3 x H x W in [0, 1] -> H x W x 3 uint8 (rounded, clipped)."""
    array = image.detach().cpu().clamp(0, 1).mul(255.0).round().to(torch.uint8)
    return np.ascontiguousarray(array.permute(1, 2, 0).numpy())


def disparity_to_tensor(disparity: np.ndarray) -> torch.Tensor:
    """H x W float -> float32 1 x H x W, with every non-finite value (inf = unknown) as NaN."""
    disparity = np.asarray(disparity, dtype=np.float32).copy()
    disparity[~np.isfinite(disparity)] = np.nan
    return torch.from_numpy(disparity)[None]
