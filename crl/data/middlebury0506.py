"""Middlebury 2005 and 2006 (Scharstein & Pal, Hirschmüller & Scharstein, CVPR 2007).

One folder a scene, in the layout the Middlebury site distributes:

    ROOT/Cloth3/{view1.png, view5.png, disp1.png, disp5.png}

view1 / view5 are the rectified left / right views (a left pixel x matches right x - d);
disp1 / disp5 are 8-bit grey disparities of the left / right view, stored as d times the
scale's factor (1 at full size, 1/2 at half size, 1/3 at third size: the stored value is
the full-size disparity in pixels, so a half-size PNG holds 2 d), 0 = unknown. The size is
told by the image height, which is 1110 rows at full size for every scene of both years (555
at half size, 370 at third size), or given as `size=` and checked.

Scenes with the same name and another number (Cloth1 ... Cloth4) show the same objects, so
held-out scenes are held out by family: `split="val"` is the families in
`VALIDATION_FAMILIES`, `split="train"` the others, `split="all"` every scene.
"""

from __future__ import annotations

import os
import re

import numpy as np
from torch.utils.data import Dataset

from crl.data.errors import StereoDataError
from crl.data.images import read_rgb
from crl.data.kitti_png import read_png_unchanged
from crl.data.registry import register_dataset
from crl.data.sample import StereoFiles, build_sample, check_files_exist, check_same_size

# Full-size scenes of both years are 1110 rows high; the site's half and third sizes divide it.
FULL_HEIGHT = 1110
SIZES = {"full": 1, "half": 2, "third": 3}

# The fixed validation families: one weakly textured (Bowling: plain balls and pins), one
# nearly textureless office scene (Midd), one textured 2005 scene (Moebius); 5 of the 16
# scenes. Chosen once, by family and before any model was scored on them; never changed.
VALIDATION_FAMILIES = ("Bowling", "Midd", "Moebius")

_SPLITS = ("train", "val", "all")


def scene_family(scene: str) -> str:
    """'Cloth3' -> 'Cloth': the scene's name without its trailing number."""
    return re.sub(r"\d+$", "", scene)


def _scene_files(root: str, scene: str) -> StereoFiles:
    folder = os.path.join(root, scene)
    return StereoFiles(
        name=scene,
        left=os.path.join(folder, "view1.png"),
        right=os.path.join(folder, "view5.png"),
        disparity=os.path.join(folder, "disp1.png"),
        extras={"right_disparity": os.path.join(folder, "disp5.png")},
    )


def size_factor(path: str, height: int) -> int:
    """The divisor (1, 2 or 3) of the size whose height `height` is; raises naming `path`."""
    for name, factor in SIZES.items():
        if abs(height * factor - FULL_HEIGHT) <= factor:
            return factor
    known = ", ".join(f"{name} {FULL_HEIGHT // f}" for name, f in SIZES.items())
    raise StereoDataError(f"{path}: {height} rows high is none of the Middlebury 2005/2006 sizes "
                          f"({known} rows)")


def read_disparity_png(path: str, factor: int) -> np.ndarray:
    """An 8-bit grey Middlebury 2005/2006 disparity PNG as H x W float32 pixels at the scene's
    size (value / factor), NaN where the file stores 0."""
    raw = read_png_unchanged(path)
    if raw.ndim != 2 or raw.dtype != np.uint8:
        channels = 1 if raw.ndim == 2 else raw.shape[2]
        raise StereoDataError(f"{path}: a Middlebury 2005/2006 disparity must be an 8-bit grey PNG, "
                              f"found {raw.dtype.itemsize * 8}-bit with {channels} channel(s)")
    disparity = raw.astype(np.float32) / np.float32(factor)
    disparity[raw == 0] = np.nan
    return disparity


class Middlebury0506(Dataset):
    """Middlebury 2005/2006 scenes with both views' ground truth.

    Items carry `right_disparity` (1 x H x W, the right view's, positive; NaN unknown) beside
    the contract's fields.

    Args:
        root: the folder holding the scene folders.
        split: "train", "val" (the families in `validation_families`) or "all".
        size: "full", "half" or "third" to check every scene against; None tells each scene's
            size from its height.
        validation_families: the families held out as "val".
    """

    def __init__(self, root, split="all", size=None, validation_families=VALIDATION_FAMILIES):
        if split not in _SPLITS:
            raise ValueError(f"Middlebury0506: split must be one of {', '.join(_SPLITS)}, got {split!r}")
        if size is not None and size not in SIZES:
            raise ValueError(f"Middlebury0506: size must be one of {', '.join(SIZES)} or None, got {size!r}")
        root = os.fspath(root)
        if not os.path.isdir(root):
            raise StereoDataError(f"{root}: no such folder")
        scenes = sorted(name for name in os.listdir(root)
                        if os.path.isfile(os.path.join(root, name, "view1.png")))
        if not scenes:
            raise StereoDataError(f"{root}: no Middlebury 2005/2006 scenes found; expected "
                                  f"<scene>/view1.png, view5.png, disp1.png, disp5.png")
        held_out = set(validation_families)
        if split == "val":
            scenes = [s for s in scenes if scene_family(s) in held_out]
        elif split == "train":
            scenes = [s for s in scenes if scene_family(s) not in held_out]
        if not scenes:
            raise StereoDataError(f"{root}: no scene of the {split!r} split (validation families: "
                                  f"{', '.join(sorted(held_out))})")
        self.root, self.split, self.size = root, split, size
        self.files = [_scene_files(root, s) for s in scenes]
        for files in self.files:
            check_files_exist(files)
            right_truth = files.extras["right_disparity"]
            if not os.path.isfile(right_truth):
                raise StereoDataError(f"{right_truth}: right-view disparity of sample "
                                      f"{files.name!r} not found (left view: {files.left})")

    def __len__(self) -> int:
        return len(self.files)

    @property
    def scenes(self) -> list[str]:
        return [files.name for files in self.files]

    def __getitem__(self, index: int) -> dict:
        files = self.files[index]
        left, right = read_rgb(files.left), read_rgb(files.right)
        factor = size_factor(files.left, left.shape[0])
        if self.size is not None and factor != SIZES[self.size]:
            raise StereoDataError(f"{files.left}: {left.shape[0]} rows high is a "
                                  f"{dict(zip(SIZES.values(), SIZES))[factor]}-size scene, "
                                  f"not {self.size} size as asked")
        right_path = files.extras["right_disparity"]
        disparity = read_disparity_png(files.disparity, factor)
        right_disparity = read_disparity_png(right_path, factor)
        check_same_size({files.left: left, files.right: right, files.disparity: disparity,
                         right_path: right_disparity})
        sample = build_sample(files.name, left, right, disparity)
        sample["right_disparity"] = build_sample(files.name, right, left, right_disparity)["disparity"]
        return sample


@register_dataset("middlebury0506")
def _make_middlebury0506(root, split, **kwargs):
    if root is None:
        raise ValueError("middlebury0506 needs root= (the folder holding the scene folders)")
    return Middlebury0506(root, "all" if split is None else split, **kwargs)
