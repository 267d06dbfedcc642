"""Assembling one stereo sample (the dict every dataset yields) with size checks.

Contract (docs/ARCHITECTURE.md): `left`, `right` float32 3 x H x W RGB in [0, 1];
`disparity` float32 1 x H x W, positive (left x matches right x - d), NaN = invalid;
optional bool masks `noc_mask` / `occ_mask` (1 x H x W), `obj_map` (uint8 1 x H x W,
0 = background) and `name` (str).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping

import numpy as np
import torch

from crl.data.errors import StereoDataError
from crl.data.images import disparity_to_tensor, rgb_to_tensor


@dataclasses.dataclass(frozen=True)
class StereoFiles:
    """Where one sample lives on disk. `extras` maps a role (e.g. "noc") to a file."""

    name: str
    left: str
    right: str
    disparity: str | None = None
    extras: Mapping[str, str] = dataclasses.field(default_factory=dict)


def check_files_exist(files: StereoFiles) -> None:
    """Raises StereoDataError naming the first missing view / ground-truth file."""
    roles = {"left view": files.left, "right view": files.right}
    if files.disparity is not None:
        roles["disparity"] = files.disparity
    for role, path in roles.items():
        if not os.path.isfile(path):
            raise StereoDataError(
                f"{path}: {role} of sample {files.name!r} not found (left view: {files.left})"
            )


def check_same_size(named_arrays: Mapping[str, np.ndarray]) -> None:
    """Raises StereoDataError unless all arrays share H x W; the message names every file and size."""
    sizes = {path: tuple(array.shape[:2]) for path, array in named_arrays.items()}
    if len(set(sizes.values())) > 1:
        listing = ", ".join(f"{path} is {h} x {w}" for path, (h, w) in sizes.items())
        raise StereoDataError(f"stereo sample files differ in size (H x W): {listing}")


def build_sample(
    name: str,
    left: np.ndarray,
    right: np.ndarray,
    disparity: np.ndarray | None,
    **extras: torch.Tensor,
) -> dict:
    """Numpy views (H x W x 3 uint8) and disparity (H x W float) -> the contract's dict.

    A missing disparity (test splits without ground truth) becomes all-NaN.
    """
    if disparity is None:
        disparity = np.full(left.shape[:2], np.nan, dtype=np.float32)
    sample = {
        "left": rgb_to_tensor(left),
        "right": rgb_to_tensor(right),
        "disparity": disparity_to_tensor(disparity),
        "name": name,
    }
    sample.update(extras)
    return sample


def mask_to_tensor(mask: np.ndarray) -> torch.Tensor:
    """H x W bool-like -> bool 1 x H x W."""
    return torch.from_numpy(np.ascontiguousarray(mask, dtype=bool))[None]
