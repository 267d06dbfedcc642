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
from crl.data.synthetic.options import check_scene_options
from crl.data.synthetic.render import LENS_SIGMA, Rendering, blur_views, render
from crl.data.synthetic.scene import random_scene

_SPLIT_CODES = {"train": 0, "val": 1, "test": 2}


class SyntheticStereo(Dataset):
    """Random layered scenes with exact disparity and occlusion masks.

    Args:
        length: number of samples.
        seed: base seed; `split` selects a disjoint stream ("train", "val", "test").
        height, width: view size (default 384 x 768, DispNet's training crop).
        max_disparity: largest disparity in pixels.
        num_objects: inclusive range of the number of foreground objects.
        far_background: fraction of scenes whose background is far (disparity 0 to 2 px).
        grain: fraction of surfaces whose texture carries fine, pixel-scale grain.
        ground: fraction of scenes with a ground plane (a floor or road) from a horizon row down.
        tilt: fraction of objects tilted steeply in y (0.1 to 0.6 px a row).
        thin: chance that each object brings a thin bar, 1.5 to 8 px wide (a spoke, a pole).
        photos: chance that a surface is textured with a photo patch (None: the texture
            mixture's own 30%).
        blur: fraction of scenes whose views both pass through the same lens blur (a
            Gaussian of 0.4 to 1.0 px), drawn after the scene: the same scenes as blur=0.
        curved: fraction of objects that bulge toward the camera (domes; rectangles and bars,
            tubes; rings, tori), shaded by one light per scene.

    Items: the contract dict plus `noc_mask` (visible in the right view) and `occ_mask`.
    """

    def __init__(
        self,
        length=1000,
        seed=0,
        split="train",
        height=384,
        width=768,
        max_disparity=128.0,
        num_objects=(4, 12),
        far_background=0.25,
        grain=0.0,
        ground=0.0,
        tilt=0.0,
        thin=0.0,
        photos=None,
        blur=0.0,
        curved=0.0,
    ):
        if split not in _SPLIT_CODES:
            raise ValueError(f"SyntheticStereo: split must be one of {sorted(_SPLIT_CODES)}, got {split!r}")
        try:
            check_scene_options(
                num_objects=num_objects, far_background=far_background, grain=grain, ground=ground, tilt=tilt,
                thin=thin, photos=photos, blur=blur, curved=curved,
            )
        except ValueError as error:
            raise ValueError(f"SyntheticStereo: {error}") from None
        if length < 0 or height < 8 or width < 8 or max_disparity <= 1:
            raise ValueError(
                f"SyntheticStereo: need length >= 0, height/width >= 8 and max_disparity > 1, got "
                f"length={length}, height={height}, width={width}, max_disparity={max_disparity}"
            )
        self.length, self.seed, self.split = int(length), int(seed), split
        self.height, self.width, self.max_disparity = int(height), int(width), float(max_disparity)
        self.num_objects = tuple(num_objects)
        self.far_background = float(far_background)
        self.grain = float(grain)
        self.ground = float(ground)
        self.tilt = float(tilt)
        self.thin = float(thin)
        self.photos = None if photos is None else float(photos)
        self.blur = float(blur)
        self.curved = float(curved)

    def __len__(self) -> int:
        return self.length

    def name(self, index: int) -> str:
        return f"synthetic/{self.split}/{index:07d}"

    def rendering(self, index: int) -> Rendering:
        """The scene of sample `index`, views quantised to 8 bits (as float32 in [0, 1])."""
        if not 0 <= index < self.length:
            raise IndexError(f"SyntheticStereo: index {index} out of range for length {self.length}")
        rng = np.random.default_rng([self.seed, _SPLIT_CODES[self.split], index])
        layers = random_scene(
            rng, self.height, self.width, self.max_disparity, self.num_objects, self.far_background, self.grain,
            self.ground, self.tilt, self.thin, self.photos, self.curved,
        )
        result = render(layers, self.height, self.width)
        if self.blur > 0 and rng.random() < self.blur:  # no draw at 0: the scenes of earlier releases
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
