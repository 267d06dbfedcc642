"""Where a disparity map goes wrong: the pixels with ground truth split into four regions.

- depth edges: within `radius` px of a neighbour pair whose disparities differ by over 1 px;
- steep in y: off the edges, a surface coming nearer by 0.1 to 1 px a row (floors, roads);
- weak texture: off both, a grey-level gradient under 2/255 (nothing to match);
- the rest: textured, fronto-parallel or mildly slanted surfaces.

`border_bands` splits them by the image side they are nearest and their distance from it: a
net's convolutions see their zero padding there, and what it has learned of scenes' borders
(the bottom rows are mostly floor, the nearest surface) shows as a bias (the mean signed
error) at one side. `edge_distance` gives each pixel's distance from the nearest depth edge.

`RegionErrors` pools the regions, the border bands and (where the dataset marks them) the
occluded pixels over a dataset: `crl evaluate --regions`. Every figure is counted by
crl.metrics.accumulator.count_errors, as the evaluation table's are.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from crl.metrics.accumulator import ErrorCounts, count_errors, pooled_epe, pooled_rate
from crl.metrics.errors import THREE_PE

EDGE_STEP = 1.0  # px between neighbours: a depth edge
STEEP_RISE = 0.1  # px a row: a surface that comes nearer row by row
WEAK_GRADIENT = 2.0 / 255.0  # grey levels a pixel: too faint to match
REGIONS = ("depth edges", "steep in y", "weak texture", "rest")


def _steps(disparity: np.ndarray):
    """|d(x+1) - d(x)| and |d(y+1) - d(y)| at each pixel (0 at the last column / row and
    wherever either side has no ground truth)."""
    values = np.where(np.isfinite(disparity), disparity, np.nan)
    across, down = np.zeros(values.shape, np.float32), np.zeros(values.shape, np.float32)
    across[:, :-1] = np.nan_to_num(np.abs(np.diff(values, axis=1)))
    down[:-1, :] = np.nan_to_num(np.abs(np.diff(values, axis=0)))
    return across, down


def grey_gradient(view: np.ndarray) -> np.ndarray:
    """Gradient magnitude of an H x W x 3 view in [0, 1], H x W (0 at the last row and column)."""
    grey = view.mean(axis=2)
    gradient = np.zeros(grey.shape, np.float32)
    gradient[:-1, :-1] = np.hypot(np.diff(grey, axis=1)[:-1, :], np.diff(grey, axis=0)[:, :-1])
    return gradient


def region_masks(view: np.ndarray, disparity: np.ndarray, radius: int = 2) -> dict[str, np.ndarray]:
    """{region: H x W bool} for an H x W x 3 view in [0, 1] and its H x W ground truth (NaN or
    inf where there is none). The regions are disjoint and cover every pixel with
    ground truth."""
    if view.shape[:2] != disparity.shape:
        raise ValueError(f"region_masks: view {view.shape[:2]} and disparity {disparity.shape} differ in size")
    valid = np.isfinite(disparity)
    across, down = _steps(disparity)
    edge = (across > EDGE_STEP) | (down > EDGE_STEP)
    size = 2 * radius + 1
    edge = cv2.dilate(edge.astype(np.uint8), np.ones((size, size), np.uint8)) > 0
    steep = (down > STEEP_RISE) & (down <= EDGE_STEP) & ~edge
    weak = (grey_gradient(view) < WEAK_GRADIENT) & ~edge & ~steep
    rest = ~(edge | steep | weak)
    return {name: mask & valid for name, mask in zip(REGIONS, (edge, steep, weak, rest))}


def valid_band_edges(edges) -> bool:
    """Whether `edges` can split disparities into bands: at least one, positive, increasing."""
    return bool(edges) and edges[0] > 0 and all(b > a for a, b in zip(edges, edges[1:]))


def edge_distance(truth: np.ndarray) -> np.ndarray:
    """H x W float32: each pixel's distance (px) from the nearest depth edge of the ground
    truth (a neighbour pair more than EDGE_STEP apart; as large as the image where there is none)."""
    across, down = _steps(truth)
    edge = (across > EDGE_STEP) | (down > EDGE_STEP)
    if not edge.any():
        return np.full(truth.shape, float(max(truth.shape)), np.float32)
    return cv2.distanceTransform((~edge).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


BORDER_SIDES = ("top", "bottom", "left", "right")


def border_bands(truth: np.ndarray, edges) -> dict[str, np.ndarray]:
    """{band: H x W bool} of the pixels with ground truth by the image side they are nearest
    (ties go to the side first in BORDER_SIDES) and their distance (px, 0 on the outer
    row or column) from it, split at the increasing `edges`: "top < e1", "top e1-e2", ...,
    "right ...", then "inner" (at least the last edge from every side); disjoint, covering
    them all."""
    edges = [float(edge) for edge in edges]
    if not valid_band_edges(edges):
        raise ValueError(f"border_bands: expected increasing positive edges, got {edges}")
    height, width = truth.shape
    rows, columns = np.mgrid[:height, :width]
    distances = np.stack([rows, height - 1 - rows, columns, width - 1 - columns])
    nearest = distances.argmin(axis=0)
    distance = distances.min(axis=0)
    valid = np.isfinite(truth)
    bounds = [0.0, *edges]
    names = [f"< {edges[0]:g}", *(f"{a:g}-{b:g}" for a, b in zip(edges, edges[1:]))]
    bands = {}
    for index, side in enumerate(BORDER_SIDES):
        for name, low, high in zip(names, bounds, bounds[1:]):
            bands[f"{side} {name}"] = valid & (nearest == index) & (distance >= low) & (distance < high)
    bands["inner"] = valid & (distance >= edges[-1])
    return bands


def region_figures(counts: dict[str, ErrorCounts]) -> dict:
    """{region: {"share", "epe", "bad3", "bias", "pixels"}} of pooled counts; share is the
    region's fraction of all the regions' pixels, bad3 (3PE) in percent, bias the mean of
    prediction - truth (px; positive: read nearer than it is)."""
    total = sum(part.pixels for part in counts.values())
    return {name: {"share": part.pixels / max(total, 1),
                   "epe": pooled_epe(part.abs_error, part.pixels),
                   "bad3": pooled_rate(part.bad.get(THREE_PE, 0), part.pixels),
                   "bias": pooled_epe(part.signed_error, part.pixels),
                   "pixels": part.pixels}
            for name, part in counts.items()}


def region_counts(disparity, truth, masks: dict, max_disparity: float | None = None) -> dict:
    """{region: ErrorCounts} of a predicted map over each of `masks` (bool, the truth's shape;
    arrays or tensors)."""
    disparity, truth = (torch.as_tensor(np.asarray(value)) for value in (disparity, truth))
    return {name: count_errors(disparity, truth, torch.as_tensor(np.asarray(mask)), (THREE_PE,),
                               max_disparity)
            for name, mask in masks.items()}


def errors_by_region(disparity: np.ndarray, truth: np.ndarray, masks: dict[str, np.ndarray]) -> dict:
    """region_figures of a predicted H x W disparity over each of `masks` (H x W bool)."""
    return region_figures(region_counts(disparity, truth, masks))


BORDER = 16.0  # px: RegionErrors' border bands


def sample_regions(sample: dict, border: float = BORDER) -> dict[str, dict[str, np.ndarray]]:
    """{group: {region: H x W bool}} of a dataset sample: "structure" (REGIONS), "border"
    (border_bands at `border` px) and, where the sample has a noc_mask, "occlusion"."""
    view = sample["left"].permute(1, 2, 0).numpy()
    truth = sample["disparity"][0].numpy()
    groups = {"structure": region_masks(view, truth), "border": border_bands(truth, [border])}
    if "noc_mask" in sample:
        valid = np.isfinite(truth)
        visible = sample["noc_mask"][0].numpy()
        groups["occlusion"] = {"occluded": valid & ~visible, "non-occluded": valid & visible}
    return groups


class RegionErrors:
    """Errors by region pooled over every image of a dataset (`update` once per image)."""

    def __init__(self, max_disparity: float | None = None, border: float = BORDER):
        self.max_disparity, self.border = max_disparity, border
        self.counts: dict[str, dict[str, ErrorCounts]] = {}

    def update(self, sample: dict, prediction: torch.Tensor) -> None:
        """prediction: 1 x H x W, the shape of sample["disparity"]."""
        truth = sample["disparity"][0]
        for group, masks in sample_regions(sample, self.border).items():
            pooled = self.counts.setdefault(group, {})
            for name, part in region_counts(prediction[0], truth, masks, self.max_disparity).items():
                pooled.setdefault(name, ErrorCounts()).add(part)

    def summary(self) -> dict:
        """{group: region_figures}."""
        return {group: region_figures(counts) for group, counts in self.counts.items()}
