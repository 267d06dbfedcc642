"""Middlebury 2014 (Scharstein et al., GCPR 2014), optionally at reduced scale.

Scene directories are found one or two levels below ROOT, so both layouts work:

    ROOT/Motorcycle-perfect/{im0.png, im1.png, disp0.pfm, calib.txt}     (scenes2014 zips)
    ROOT/trainingQ/Motorcycle/{im0.png, im1.png, disp0GT.pfm, mask0nocc.png, calib.txt}
                                                                            (MiddEval3)

disp0 is positive left-view disparity with inf = unknown. mask0nocc.png (MiddEval3)
is 255 for non-occluded, 128 for occluded and 0 for unknown pixels. CRL evaluates at
quarter scale (`downscale=4`): views are block-averaged and disparities divided by 4.
`downscale` is always relative to full resolution: MiddEval3's trainingH / trainingQ
(and testH / testQ) folders already hold half / quarter-scale scenes, so they are shrunk
only by what remains (quarter scale of trainingQ is the files as they are).
Samples are named after the scene directory, relative to ROOT.
"""

from __future__ import annotations

import glob
import os
import re

import numpy as np
from torch.utils.data import Dataset

from crl.data.calibration import StereoCalibration
from crl.data.errors import StereoDataError
from crl.data.images import read_rgb
from crl.data.kitti_png import read_png_unchanged
from crl.data.pfm import read_pfm
from crl.data.registry import register_dataset
from crl.data.resize import downscale_disparity, downscale_image, downscale_mask
from crl.data.sample import StereoFiles, build_sample, check_files_exist, check_same_size, mask_to_tensor

_GT_NAMES = ("disp0.pfm", "disp0GT.pfm")
_NONOCC_VALUE, _OCC_VALUE = 255, 128


def _scene_files(root: str, scene_dir: str) -> StereoFiles:
    gt = next(
        (os.path.join(scene_dir, n) for n in _GT_NAMES if os.path.isfile(os.path.join(scene_dir, n))), None
    )
    return StereoFiles(
        name=os.path.relpath(scene_dir, root).replace(os.sep, "/"),
        left=os.path.join(scene_dir, "im0.png"),
        right=os.path.join(scene_dir, "im1.png"),
        disparity=gt,
        extras={
            "calib": os.path.join(scene_dir, "calib.txt"),
            "nonocc": os.path.join(scene_dir, "mask0nocc.png"),
        },
    )


# MiddEval3 folder letter -> how much smaller than full resolution its scenes are.
_MIDDEVAL3_SCALES = {"F": 1, "H": 2, "Q": 4}


def stored_scale(scene_dir: str) -> int:
    """1 for full-resolution scenes; 2 or 4 for those under MiddEval3's trainingH / testQ / ..."""
    for part in reversed(os.path.abspath(scene_dir).split(os.sep)):
        match = re.fullmatch(r"(training|test)([FHQ])", part)
        if match:
            return _MIDDEVAL3_SCALES[match.group(2)]
    return 1


def _find_scenes(root: str) -> list[str]:
    candidates = glob.glob(os.path.join(root, "*", "im0.png")) + glob.glob(
        os.path.join(root, "*", "*", "im0.png")
    )
    return sorted(os.path.dirname(p) for p in candidates)


class Middlebury2014(Dataset):
    """Middlebury 2014 scenes at 1/`downscale` of full resolution (4 = the paper's quarter
    scale); None keeps each scene as stored."""

    def __init__(self, root, split="all", downscale=None):
        if split not in ("all", "test", "train"):
            raise ValueError(f"Middlebury2014: split must be 'all', 'test' or 'train', got {split!r}")
        if downscale is not None and (not isinstance(downscale, int) or downscale < 1):
            raise ValueError(f"Middlebury2014: downscale must be a positive integer, got {downscale!r}")
        root = os.fspath(root)
        if not os.path.isdir(root):
            raise StereoDataError(f"{root}: no such folder")
        scenes = _find_scenes(root)
        if not scenes:
            raise StereoDataError(
                f"{root}: no Middlebury 2014 scenes found; expected <scene>/im0.png (and im1.png)"
            )
        self.files = [_scene_files(root, d) for d in scenes]
        for files in self.files:
            check_files_exist(files)
        self.stored_scales = [stored_scale(d) for d in scenes]
        self.downscale = downscale
        self.factors = [self._factor(d, stored) for d, stored in zip(scenes, self.stored_scales)]

    def _factor(self, scene_dir: str, stored: int) -> int:
        """How much more the scene must shrink to reach 1/downscale of full resolution."""
        if self.downscale is None:
            return 1
        if self.downscale % stored:
            raise StereoDataError(
                f"{scene_dir}: stored at 1/{stored} of full resolution (MiddEval3), so it cannot "
                f"be evaluated at 1/{self.downscale}; use a downscale that is a multiple of {stored}"
            )
        return self.downscale // stored

    def describe_scale(self) -> str:
        """The scale the samples come at, e.g. '1/4 of full resolution (stored so)'."""
        if self.downscale is None:
            scales = sorted(set(self.stored_scales))
            return "as stored (" + ", ".join(f"1/{s}" for s in scales) + " of full resolution)"
        shrunk = sorted({factor for factor in self.factors if factor > 1})
        how = (f"shrunk {', '.join(f'{f}x' for f in shrunk)} from the files" if shrunk
               else "the files as they are")
        return f"1/{self.downscale} of full resolution ({how})"

    def __len__(self) -> int:
        return len(self.files)

    def calib(self, index: int) -> StereoCalibration | None:
        """The scene's calib.txt, rescaled to the returned resolution; None when absent."""
        path = self.files[index].extras["calib"]
        if not os.path.isfile(path):
            return None
        return StereoCalibration.from_middlebury(path).scaled(1.0 / self.factors[index])

    def __getitem__(self, index: int) -> dict:
        files = self.files[index]
        left, right = read_rgb(files.left), read_rgb(files.right)
        arrays = {files.left: left, files.right: right}
        disparity = None
        if files.disparity is not None:
            disparity = read_pfm(files.disparity)
            disparity = disparity[:, :, 0] if disparity.ndim == 3 else disparity
            arrays[files.disparity] = disparity
        nonocc_path = files.extras["nonocc"]
        nonocc = read_png_unchanged(nonocc_path) if os.path.isfile(nonocc_path) else None
        if nonocc is not None:
            arrays[nonocc_path] = nonocc
        check_same_size(arrays)
        factor = self.factors[index]
        left, right = downscale_image(left, factor), downscale_image(right, factor)
        extras = {}
        if disparity is not None:
            disparity = downscale_disparity(disparity, factor)
            if nonocc is not None:
                valid = np.isfinite(disparity)
                extras["noc_mask"] = mask_to_tensor(downscale_mask(nonocc == _NONOCC_VALUE, factor) & valid)
                extras["occ_mask"] = mask_to_tensor(downscale_mask(nonocc == _OCC_VALUE, factor) & valid)
        return build_sample(files.name, left, right, disparity, **extras)


@register_dataset("middlebury2014")
def _make_middlebury2014(root, split, **kwargs):
    if root is None:
        raise ValueError("middlebury2014 needs root= (the directory holding the scene folders)")
    return Middlebury2014(root, "all" if split is None else split, **kwargs)
