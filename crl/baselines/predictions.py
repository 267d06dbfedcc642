"""Scoring disparity files computed beforehand by any method (the KITTI devkit's way).

A predictions folder holds one file per sample (KITTI 16-bit PNG, value / 256, or PFM),
named after the sample's `name` or any trailing part of it, so that the files `crl infer`
writes over a dataset folder are found. For a sample named A/B/N, longest name first:

    DIR/A/B/N.png, DIR/A/B/N.pfm, DIR/disp_0/A/B/N.png (KITTI submission layout),
    DIR/A/B/N/disp0.pfm (Middlebury SDK layout), then the same for B/N and for N.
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
    parts = name.split("/")
    candidates = []
    for start in range(len(parts)):
        tail = parts[start:]
        base = os.path.join(root, *tail)
        candidates += [
            base + ".png",
            base + ".pfm",
            os.path.join(root, "disp_0", *tail) + ".png",
            os.path.join(base, "disp0.pfm"),
        ]
    return candidates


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
            ratio = prediction.shape[-1] / expected[1]
            hint = (f"; it is {ratio:.0f}x larger: predict on views at the scale scored (e.g. "
                    f"MiddEval3 trainingQ for quarter scale), or score at its scale (--downscale)"
                    if ratio >= 1.5 else "")
            raise StereoDataError(
                f"{path}: prediction is {prediction.shape[-2]} x {prediction.shape[-1]} (H x W) but sample "
                f"{sample['name']!r} is {expected[0]} x {expected[1]}{hint}"
            )
        return prediction
