"""On-the-fly FlyingThings3D-like stereo data: the `synthetic` dataset.

Sample i of a dataset with seed s is rendered from `numpy.random.default_rng([s, split,
i])`, so it is the same in every process, worker order and run. Views are quantised to
8 bits like real photos, so a sample read back from disk (crl.data.synthetic.write) is
identical to the one generated in memory.
"""

from __future__ import annotations

import numpy as np
from torch.utils.data import Dataset

from crl.data.registry import register_dataset
from crl.data.sample import build_sample, mask_to_tensor
from crl.data.synthetic.options import SceneOptions
from crl.data.synthetic.render import LENS_SIGMA, Rendering, blur_views, render
from crl.data.synthetic.scene import random_scene

_SPLIT_CODES = {"train": 0, "val": 1, "test": 2}


class SyntheticStereo(Dataset):
    """Random layered scenes with exact disparity and occlusion masks.

    Args:
        length: number of samples.
        seed: base seed; `split` selects a disjoint stream ("train", "val", "test").
        **knobs: the fields of SceneOptions (the view size, the largest disparity and what the
            scenes hold; its docstring says what each means), e.g. height=64, far_background=0.

    Items: the contract dict plus `noc_mask` (visible in the right view) and `occ_mask`.
    """

    def __init__(self, length=1000, seed=0, split="train", **knobs):
        if split not in _SPLIT_CODES:
            raise ValueError(f"SyntheticStereo: split must be one of {sorted(_SPLIT_CODES)}, got {split!r}")
        if length < 0:
            raise ValueError(f"SyntheticStereo: need length >= 0, got {length}")
        try:
            self.options = SceneOptions(**knobs)
        except ValueError as error:
            raise ValueError(f"SyntheticStereo: {error}") from None
        self.length, self.seed, self.split = int(length), int(seed), split

    def __len__(self) -> int:
        return self.length

    def name(self, index: int) -> str:
        return f"synthetic/{self.split}/{index:07d}"

    def rendering(self, index: int) -> Rendering:
        """The scene of sample `index`, views quantised to 8 bits (as float32 in [0, 1])."""
        if not 0 <= index < self.length:
            raise IndexError(f"SyntheticStereo: index {index} out of range for length {self.length}")
        rng = np.random.default_rng([self.seed, _SPLIT_CODES[self.split], index])
        options = self.options
        result = render(random_scene(rng, options), options.height, options.width)
        if options.blur > 0 and rng.random() < options.blur:  # no draw at 0: the scenes without blur
            result = blur_views(result, float(rng.uniform(*LENS_SIGMA)))
        result.left = quantise(result.left)
        result.right = quantise(result.right)
        return result

    def __getitem__(self, index: int) -> dict:
        scene = self.rendering(index)
        return build_sample(
            self.name(index),
            to_uint8(scene.left),
            to_uint8(scene.right),
            scene.disparity,
            noc_mask=mask_to_tensor(~scene.occluded),
            occ_mask=mask_to_tensor(scene.occluded),
        )


def to_uint8(image: np.ndarray) -> np.ndarray:
    """float [0, 1] H x W x 3 -> uint8, rounding to nearest."""
    return np.clip(np.rint(image * 255.0), 0, 255).astype(np.uint8)


def quantise(image: np.ndarray) -> np.ndarray:
    """Rounds a float [0, 1] image to the nearest 8-bit level, staying float32."""
    return to_uint8(image).astype(np.float32) / 255.0


@register_dataset("synthetic")
def _make_synthetic(root, split, **kwargs):
    return SyntheticStereo(split=split, **kwargs)
