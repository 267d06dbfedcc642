"""The Middlebury 2014 Motorcycle pair bundled with scikit-image: the built-in real sample.

`skimage.data.stereo_motorcycle()` ships it at quarter scale (741 x 500, block-averaged
with `downscale_local_mean`) with ground-truth left disparity; unknown pixels are inf
(the docstring says NaN; the bundled array uses inf). Left x matches right x - d.
"""

from __future__ import annotations

from torch.utils.data import Dataset

from crl.data.registry import register_dataset
from crl.data.sample import build_sample


def load_motorcycle() -> dict:
    """The Motorcycle sample as a contract dict (disparity NaN where unknown)."""
    from skimage.data import stereo_motorcycle

    left, right, disparity = stereo_motorcycle()
    return build_sample("Motorcycle", left, right, disparity)


class Motorcycle(Dataset):
    """A one-sample dataset holding the bundled Motorcycle pair (loaded on first use)."""

    def __init__(self):
        self._sample = None

    def __len__(self) -> int:
        return 1

    def __getitem__(self, index: int) -> dict:
        if index not in (0, -1):
            raise IndexError(f"Motorcycle has one sample, got index {index}")
        if self._sample is None:
            self._sample = load_motorcycle()
        return {k: v.clone() if hasattr(v, "clone") else v for k, v in self._sample.items()}


@register_dataset("motorcycle")
def _make_motorcycle(root, split):
    if split not in ("all", "test", "train"):
        raise ValueError(f"motorcycle: split must be 'all', 'test' or 'train', got {split!r}")
    return Motorcycle()
