"""Scoring disparity files computed beforehand by any method (the KITTI devkit's way).

A predictions directory holds one file per sample, named like the dataset's left
image (the sample's `name`): KITTI `000000_10.png` (16-bit, value / 256), or PFM.
Looked up, in order, for a sample named N:

    DIR/N.png, DIR/N.pfm, DIR/disp_0/N.png (KITTI submission layout), DIR/N/disp0.pfm
    (Middlebury SDK layout), and DIR/<basename of N>.png / .pfm.
"""

from __future__ import annotations

import os

import torch

from crl.data.errors import StereoDataError
from crl.data.flyingthings3d import read_disparity_pfm
from crl.data.images import disparity_to_tensor
from crl.data.kitti_png import read_kitti_disparity


def candidate_paths(root: str, name: str) -> list[str]:
    """Where the prediction for sample `name` may live, in lookup order."""
    base = os.path.join(root, *name.split("/"))
    short = os.path.join(root, name.split("/")[-1])
    return [
        base + ".png",
        base + ".pfm",
        os.path.join(root, "disp_0", name + ".png"),
        os.path.join(base, "disp0.pfm"),
        short + ".png",
        short + ".pfm",
    ]


def read_disparity_file(path: str) -> torch.Tensor:
    """A KITTI PNG or PFM disparity file as float32 1 x H x W (NaN = invalid)."""
    if path.endswith(".png"):
        return disparity_to_tensor(read_kitti_disparity(path))
    return disparity_to_tensor(read_disparity_pfm(path))


class PredictionsDirectory:
    """Method that returns the stored prediction for a sample: `method(sample) -> 1 x H x W`."""

    def __init__(self, root):
        root = os.fspath(root)
        if not os.path.isdir(root):
            raise StereoDataError(f"{root}: predictions directory not found")
        self.root = root

    def find(self, name: str) -> str:
        candidates = candidate_paths(self.root, name)
        for path in candidates:
            if os.path.isfile(path):
                return path
        raise StereoDataError(
            f"{self.root}: no prediction for sample {name!r}; looked for {', '.join(candidates)}"
        )

    def __call__(self, sample: dict) -> torch.Tensor:
        path = self.find(sample["name"])
        prediction = read_disparity_file(path)
        expected = tuple(sample["disparity"].shape[-2:])
        if tuple(prediction.shape[-2:]) != expected:
            raise StereoDataError(
                f"{path}: prediction is {prediction.shape[-2]} x {prediction.shape[-1]} (H x W) but sample "
                f"{sample['name']!r} is {expected[0]} x {expected[1]}"
            )
        return prediction
