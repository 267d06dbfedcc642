"""FlyingThings3D in the SceneFlow layout (Mayer et al., CVPR 2016).

    ROOT/frames_cleanpass/TRAIN/A/0000/left/0006.png     (or frames_finalpass, .webp)
    ROOT/frames_cleanpass/TRAIN/A/0000/right/0006.png
    ROOT/disparity/TRAIN/A/0000/left/0006.pfm           (positive, left view)
    ROOT/occlusions/TRAIN/A/0000/left/0006.png          (optional; written by our
                                                         synthetic generator, 255 = occluded)

Samples are named after their left image, e.g. "TRAIN/A/0000/left/0006".
CRL (Pang et al. 2017, Sec. 4.1) drops a sample when more than 25% of its
disparities exceed 300 px; `screen=True` does the same.
"""

from __future__ import annotations

import glob
import json
import os

import numpy as np
from torch.utils.data import Dataset
from tqdm import tqdm

from crl.data.errors import StereoDataError
from crl.data.images import read_rgb
from crl.data.kitti_png import read_png_unchanged
from crl.data.pfm import read_pfm
from crl.data.registry import register_dataset
from crl.data.sample import StereoFiles, build_sample, check_files_exist, check_same_size, mask_to_tensor

_SPLITS = {"train": "TRAIN", "test": "TEST"}
_PASSES = ("cleanpass", "finalpass")
_IMAGE_EXTENSIONS = (".png", ".webp")


def read_disparity_pfm(path: str) -> np.ndarray:
    """A SceneFlow disparity PFM as H x W float32 (channel 0 of a 3-channel file)."""
    disparity = read_pfm(path)
    return disparity[:, :, 0] if disparity.ndim == 3 else disparity


def exceeds_screening(disparity: np.ndarray, threshold: float = 300.0, fraction: float = 0.25) -> bool:
    """True when more than `fraction` of the pixels have disparity above `threshold` (CRL Sec. 4.1)."""
    return float(np.mean(np.abs(disparity) > threshold)) > fraction


def _list_files(root: str, split_dir: str, render_pass: str) -> list[StereoFiles]:
    frames = os.path.join(root, f"frames_{render_pass}", split_dir)
    pattern = os.path.join(frames, "*", "*", "left", "*")
    lefts = sorted(p for p in glob.glob(pattern) if os.path.splitext(p)[1] in _IMAGE_EXTENSIONS)
    files = []
    for left in lefts:
        relative = os.path.relpath(left, frames)
        letter, sequence, _, filename = relative.split(os.sep)
        frame = os.path.splitext(filename)[0]
        tail = (split_dir, letter, sequence)
        files.append(
            StereoFiles(
                name="/".join((*tail, "left", frame)),
                left=left,
                right=os.path.join(frames, letter, sequence, "right", filename),
                disparity=os.path.join(root, "disparity", *tail, "left", frame + ".pfm"),
                extras={"occlusion": os.path.join(root, "occlusions", *tail, "left", frame + ".png")},
            )
        )
    return files


class FlyingThings3D(Dataset):
    """FlyingThings3D stereo pairs with positive left-view disparity.

    Args:
        root: directory holding frames_<pass>/ and disparity/.
        split: "train" (TRAIN) or "test" (TEST).
        render_pass: "cleanpass" or "finalpass".
        screen: drop samples with > 25% of disparities above 300 (reads every PFM once).
        screen_cache: optional JSON file remembering the screening result per sample name.
    """

    def __init__(
        self, root, split="train", render_pass="cleanpass", screen=True, screen_cache=None, progress=False
    ):
        if split not in _SPLITS:
            raise ValueError(f"FlyingThings3D: split must be one of {sorted(_SPLITS)}, got {split!r}")
        if render_pass not in _PASSES:
            raise ValueError(f"FlyingThings3D: render_pass must be one of {_PASSES}, got {render_pass!r}")
        root = os.fspath(root)
        files = _list_files(root, _SPLITS[split], render_pass)
        if not files:
            raise StereoDataError(
                f"{root}: no FlyingThings3D samples found; expected "
                f"frames_{render_pass}/{_SPLITS[split]}/<A|B|C>/<seq>/left/<frame>.png"
            )
        for sample_files in files:
            check_files_exist(sample_files)
        self.dropped: list[str] = []
        if screen:
            keep = self._screen(files, screen_cache, progress)
            self.dropped = [f.name for f in files if not keep[f.name]]
            files = [f for f in files if keep[f.name]]
        self.files = files

    @staticmethod
    def _screen(files, cache_path, progress) -> dict[str, bool]:
        keep: dict[str, bool] = {}
        if cache_path is not None and os.path.isfile(cache_path):
            with open(cache_path, encoding="utf-8") as handle:
                keep = json.load(handle)
        todo = [f for f in files if f.name not in keep]
        for sample_files in tqdm(todo, desc="screening FlyingThings3D", disable=not progress):
            keep[sample_files.name] = not exceeds_screening(read_disparity_pfm(sample_files.disparity))
        if cache_path is not None and todo:
            with open(cache_path, "w", encoding="utf-8") as handle:
                json.dump(keep, handle, indent=0, sort_keys=True)
        return keep

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, index: int) -> dict:
        files = self.files[index]
        left, right = read_rgb(files.left), read_rgb(files.right)
        disparity = read_disparity_pfm(files.disparity)
        arrays = {files.left: left, files.right: right, files.disparity: disparity}
        extras = {}
        occlusion_path = files.extras["occlusion"]
        if os.path.isfile(occlusion_path):
            occluded = read_png_unchanged(occlusion_path)
            arrays[occlusion_path] = occluded
            occluded = occluded > 0 if occluded.ndim == 2 else occluded[:, :, 0] > 0
            extras = {
                "occ_mask": mask_to_tensor(occluded),
                "noc_mask": mask_to_tensor(~occluded & np.isfinite(disparity)),
            }
        check_same_size(arrays)
        return build_sample(files.name, left, right, disparity, **extras)


@register_dataset("flyingthings3d")
def _make_flyingthings3d(root, split, **kwargs):
    if root is None:
        raise ValueError(
            "flyingthings3d needs root= (the directory holding frames_cleanpass/ and disparity/)"
        )
    return FlyingThings3D(root, split, **kwargs)
