"""KITTI 2015 stereo (Menze & Geiger, CVPR 2015).

    ROOT/training/image_2/000000_10.png    left view (frame 10 of each sequence has GT)
    ROOT/training/image_3/000000_10.png    right view
    ROOT/training/disp_occ_0/000000_10.png all pixels with GT (16-bit, value / 256, 0 = none)
    ROOT/training/disp_noc_0/000000_10.png non-occluded pixels only
    ROOT/training/obj_map/000000_10.png    0 = background, > 0 = foreground object id
    ROOT/testing/image_2/000000_10.png ... (no GT)

CRL (Sec. 4.1) splits the 200 training pairs 85% / 15% into train / validation. Our
split is a pure function of the sorted frame names, so it never changes: frame i
(in sorted order) goes to validation when floor((i+1) * 0.15) > floor(i * 0.15),
which spreads the 30 validation frames evenly over the 200.
"""

from __future__ import annotations

import glob
import os
from fractions import Fraction

import numpy as np
import torch
from torch.utils.data import Dataset

from crl.data.errors import StereoDataError
from crl.data.images import read_rgb
from crl.data.kitti_png import read_kitti_disparity, read_png_unchanged
from crl.data.registry import register_dataset
from crl.data.sample import StereoFiles, build_sample, check_files_exist, check_same_size, mask_to_tensor

VALIDATION_FRACTION = 0.15
_SPLITS = ("train", "val", "all", "test")


def validation_indices(count: int, fraction: float = VALIDATION_FRACTION) -> list[int]:
    """Evenly spread indices of the validation frames among `count` sorted frames.

    Exact rational arithmetic, so the split cannot drift with float rounding.
    """
    ratio = Fraction(fraction).limit_denominator(1000)
    num, den = ratio.numerator, ratio.denominator
    return [i for i in range(count) if (i + 1) * num // den > i * num // den]


def split_names(names: list[str], split: str, fraction: float = VALIDATION_FRACTION) -> list[str]:
    """The frames of `split` ("train", "val" or "all") among `names`, deterministically."""
    ordered = sorted(names)
    if split == "all":
        return ordered
    validation = set(validation_indices(len(ordered), fraction))
    want_validation = split == "val"
    return [name for i, name in enumerate(ordered) if (i in validation) == want_validation]


def _list_files(root: str, split: str, fraction: float) -> list[StereoFiles]:
    subset = "testing" if split == "test" else "training"
    base = os.path.join(root, subset)
    lefts = glob.glob(os.path.join(base, "image_2", "*_10.png"))
    names = [os.path.basename(p)[: -len(".png")] for p in lefts]
    chosen = sorted(names) if split == "test" else split_names(names, split, fraction)
    has_gt = split != "test"
    return [
        StereoFiles(
            name=name,
            left=os.path.join(base, "image_2", name + ".png"),
            right=os.path.join(base, "image_3", name + ".png"),
            disparity=os.path.join(base, "disp_occ_0", name + ".png") if has_gt else None,
            extras={
                "noc": os.path.join(base, "disp_noc_0", name + ".png"),
                "obj_map": os.path.join(base, "obj_map", name + ".png"),
            }
            if has_gt
            else {},
        )
        for name in chosen
    ]


class KITTI2015(Dataset):
    """KITTI 2015 pairs: `disparity` from disp_occ_0, `noc_mask` from disp_noc_0, `obj_map`.

    `occ_mask` marks pixels with GT in disp_occ_0 but not in disp_noc_0 (occluded in the
    right view). Test-split samples carry an all-NaN disparity and no masks.
    """

    def __init__(self, root, split="train", validation_fraction=VALIDATION_FRACTION):
        if split not in _SPLITS:
            raise ValueError(f"KITTI2015: split must be one of {_SPLITS}, got {split!r}")
        root = os.fspath(root)
        self.files = _list_files(root, split, validation_fraction)
        if not self.files:
            subset = "testing" if split == "test" else "training"
            raise StereoDataError(
                f"{root}: no KITTI 2015 frames found; expected {subset}/image_2/<frame>_10.png"
            )
        for files in self.files:
            check_files_exist(files)

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, index: int) -> dict:
        files = self.files[index]
        left, right = read_rgb(files.left), read_rgb(files.right)
        if files.disparity is None:
            check_same_size({files.left: left, files.right: right})
            return build_sample(files.name, left, right, None)
        disparity = read_kitti_disparity(files.disparity)
        arrays = {files.left: left, files.right: right, files.disparity: disparity}
        extras = {}
        if os.path.isfile(files.extras["noc"]):
            noc = np.isfinite(read_kitti_disparity(files.extras["noc"]))
            arrays[files.extras["noc"]] = noc
            extras["noc_mask"] = mask_to_tensor(noc & np.isfinite(disparity))
            extras["occ_mask"] = mask_to_tensor(np.isfinite(disparity) & ~noc)
        if os.path.isfile(files.extras["obj_map"]):
            obj_map = read_png_unchanged(files.extras["obj_map"])
            if obj_map.ndim != 2:
                raise StereoDataError(
                    f"{files.extras['obj_map']}: expected a 1-channel object map, got {obj_map.shape}"
                )
            arrays[files.extras["obj_map"]] = obj_map
            extras["obj_map"] = torch.from_numpy(obj_map.astype(np.uint8))[None]
        check_same_size(arrays)
        return build_sample(files.name, left, right, disparity, **extras)


@register_dataset("kitti2015")
def _make_kitti2015(root, split, **kwargs):
    if root is None:
        raise ValueError("kitti2015 needs root= (the directory holding training/ and testing/)")
    return KITTI2015(root, split, **kwargs)
