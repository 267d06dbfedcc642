"""The evaluation loop: run a method (or two, to compare them) over a dataset and pool its errors."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import torch
from tqdm import tqdm

from crl.metrics.accumulator import MetricAccumulator
from crl.metrics.paired import PairedDifference, PairedTiles
from crl.metrics.regions import RegionErrors
from crl.metrics.visualize import colourise_disparity, colourise_error


def as_disparity_map(prediction: object, sample: dict) -> torch.Tensor:
    """Checks a method's output against the sample and returns it as float32 1 x H x W."""
    if not torch.is_tensor(prediction):
        raise TypeError(
            f"method returned {type(prediction).__name__} for {sample['name']!r}; expected a tensor"
        )
    height, width = sample["disparity"].shape[-2:]
    if prediction.numel() != height * width or prediction.shape[-2:] != (height, width):
        raise ValueError(
            f"method returned shape {tuple(prediction.shape)} for {sample['name']!r}; "
            f"expected 1 x {height} x {width}"
        )
    return prediction.detach().float().cpu().reshape(1, height, width)


def save_maps(directory: str, sample: dict, prediction: torch.Tensor, max_disparity: float | None) -> None:
    """Writes <name>_disp.png, <name>_gt.png and <name>_error.png (KITTI error colours)."""
    os.makedirs(directory, exist_ok=True)
    stem = os.path.join(directory, sample["name"].replace("/", "_"))
    gt = sample["disparity"]
    finite_gt = gt[torch.isfinite(gt)]
    top = max_disparity or (float(finite_gt.max()) if finite_gt.numel() else None)
    images = {
        "_disp.png": colourise_disparity(prediction, top),
        "_gt.png": colourise_disparity(gt, top),
        "_error.png": colourise_error(prediction, gt),
    }
    for suffix, rgb in images.items():
        if not cv2.imwrite(stem + suffix, rgb[:, :, ::-1]):
            raise OSError(f"{stem + suffix}: could not write image")


def scored_samples(dataset: Sequence[dict], methods: dict[str, Callable[[dict], torch.Tensor]],
                   progress: bool = True, description: str = "evaluating"):
    """Yields (sample, {name: its 1 x H x W prediction}) for every sample of `dataset`."""
    for index in tqdm(range(len(dataset)), desc=description, disable=not progress, unit="img"):
        sample = dataset[index]
        yield sample, {name: as_disparity_map(method(sample), sample) for name, method in methods.items()}


def update_accumulator(accumulator: MetricAccumulator, sample: dict, prediction: torch.Tensor) -> None:
    """Scores one prediction, with the sample's `noc_mask` for the "noc" region and
    `obj_map > 0` as the foreground (KITTI D1-fg) when present."""
    foreground = sample["obj_map"] > 0 if "obj_map" in sample else None
    accumulator.update(prediction, sample["disparity"], noc_mask=sample.get("noc_mask"),
                       fg_mask=foreground, name=sample["name"])


def evaluate(
    dataset: Sequence[dict],
    method: Callable[[dict], torch.Tensor],
    *,
    thresholds: tuple[float, ...] = (1.0, 2.0, 3.0),
    max_disparity: float | None = None,
    maps_dir: str | None = None,
    progress: bool = True,
    description: str = "evaluating",
    observers: Sequence = (),
) -> MetricAccumulator:
    """Scores `method(sample) -> disparity` on every sample of `dataset`; each of `observers`
    (a RegionErrors, a Readings) is updated with (sample, prediction) too. Returns the filled
    accumulator."""
    accumulator = MetricAccumulator(thresholds, max_disparity)
    for sample, predictions in scored_samples(dataset, {"method": method}, progress, description):
        prediction = predictions["method"]
        update_accumulator(accumulator, sample, prediction)
        for observer in observers:
            observer.update(sample, prediction)
        if maps_dir is not None:
            save_maps(maps_dir, sample, prediction, max_disparity)
    return accumulator


@dataclass
class Comparison:
    """Two methods scored on the same samples: each one's accumulator (and RegionErrors when
    asked), and b's figures minus a's with their bootstrap interval over tiles."""

    accumulators: dict
    regions: dict | None
    difference: PairedDifference


def compare(
    dataset: Sequence[dict],
    methods: dict[str, Callable[[dict], torch.Tensor]],
    *,
    thresholds: tuple[float, ...] = (1.0, 2.0, 3.0),
    max_disparity: float | None = None,
    tile: int = 32,
    resamples: int = 2000,
    progress: bool = True,
    description: str = "comparing",
    regions: bool = False,
) -> Comparison:
    """Scores the two `methods` ({name: method}, a then b) on every sample of `dataset`."""
    if len(methods) != 2:
        raise ValueError(f"compare: expected two methods, got {len(methods)}")
    accumulators = {name: MetricAccumulator(thresholds, max_disparity) for name in methods}
    by_region = {name: RegionErrors(max_disparity) for name in methods} if regions else None
    tiles = PairedTiles(tile, max_disparity)
    for sample, predictions in scored_samples(dataset, methods, progress, description):
        for name, prediction in predictions.items():
            update_accumulator(accumulators[name], sample, prediction)
            if by_region is not None:
                by_region[name].update(sample, prediction)
        tiles.update(*predictions.values(), sample["disparity"])
    return Comparison(accumulators, by_region, tiles.difference(resamples))
