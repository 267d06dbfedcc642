"""Where a disparity map goes wrong: the pixels with ground truth split into four regions.

- depth edges: within `radius` px of a neighbour pair whose disparities differ by over 1 px;
- steep in y: off the edges, a surface coming nearer by 0.1 to 1 px a row (floors, roads);
- weak texture: off both, a grey-level gradient under 2/255 (nothing to match);
- the rest: textured, fronto-parallel or mildly slanted surfaces.

tools/scene_statistics.py uses the same thresholds, so a region's share here and the
statistics of the training scenes speak of the same pixels.

`disparity_bands` splits the same pixels by their true disparity instead (far to near), and
each region's `bias` (the mean signed error) tells a net that reads far surfaces too near and
near ones too far (a squeeze toward the middle of the range) from one that is only noisy.
`edge_distance_bands` splits them by their distance from the nearest depth edge: a map
smoothed across its edges is off near them and right far from them. `border_bands` splits
them by the image side they are nearest and their distance from it: a net's convolutions see
their zero padding there, and what it has learned of scenes' borders (the bottom rows are
mostly floor, the nearest surface) shows as a bias at one side.
"""

from __future__ import annotations

import cv2
import numpy as np

EDGE_STEP = 1.0  # px between neighbours: a depth edge
STEEP_RISE = 0.1  # px a row: a surface that comes nearer row by row
WEAK_GRADIENT = 2.0 / 255.0  # grey levels a pixel: too faint to match
REGIONS = ("depth edges", "steep in y", "weak texture", "rest")


def _steps(disparity: np.ndarray):
    """|d(x+1) - d(x)| and |d(y+1) - d(y)| at each pixel (0 at the last column / row and
    wherever either side has no ground truth)."""
    values = np.where(np.isfinite(disparity) & (disparity > 0), disparity, np.nan)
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
    """{region: H x W bool} for an H x W x 3 view in [0, 1] and its H x W ground truth (0 or
    non-finite where there is none). The regions are disjoint and cover every pixel with
    ground truth."""
    if view.shape[:2] != disparity.shape:
        raise ValueError(f"region_masks: view {view.shape[:2]} and disparity {disparity.shape} differ in size")
    valid = np.isfinite(disparity) & (disparity > 0)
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


def _bands(values: np.ndarray, valid: np.ndarray, edges, caller: str) -> dict[str, np.ndarray]:
    """{band: H x W bool} of the `valid` pixels split at the increasing `edges` of `values`."""
    edges = [float(edge) for edge in edges]
    if not valid_band_edges(edges):
        raise ValueError(f"{caller}: expected increasing positive edges, got {edges}")
    values = np.where(valid, values, 0.0)
    bounds = [0.0, *edges, np.inf]
    names = [f"< {edges[0]:g}", *(f"{a:g}-{b:g}" for a, b in zip(edges, edges[1:])), f">= {edges[-1]:g}"]
    return {name: valid & (values >= low) & (values < high)
            for name, low, high in zip(names, bounds, bounds[1:])}


def disparity_bands(truth: np.ndarray, edges) -> dict[str, np.ndarray]:
    """{band: H x W bool} of the pixels with ground truth, split at the increasing disparities
    `edges` (px): "< e1", "e1-e2", ..., ">= en". The bands are disjoint and cover them all."""
    valid = np.isfinite(truth) & (truth > 0)
    return _bands(truth, valid, edges, "disparity_bands")


def edge_distance(truth: np.ndarray) -> np.ndarray:
    """H x W float32: each pixel's distance (px) from the nearest depth edge of the ground
    truth (a neighbour pair more than EDGE_STEP apart; as large as the image where there is none)."""
    across, down = _steps(truth)
    edge = (across > EDGE_STEP) | (down > EDGE_STEP)
    if not edge.any():
        return np.full(truth.shape, float(max(truth.shape)), np.float32)
    return cv2.distanceTransform((~edge).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def edge_distance_bands(truth: np.ndarray, edges) -> dict[str, np.ndarray]:
    """{band: H x W bool} of the pixels with ground truth, split at the increasing distances
    `edges` (px) from the nearest depth edge: "< e1", ..., ">= en"; disjoint, covering them all."""
    valid = np.isfinite(truth) & (truth > 0)
    return _bands(edge_distance(truth), valid, edges, "edge_distance_bands")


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
    valid = np.isfinite(truth) & (truth > 0)
    bounds = [0.0, *edges]
    names = [f"< {edges[0]:g}", *(f"{a:g}-{b:g}" for a, b in zip(edges, edges[1:]))]
    bands = {}
    for index, side in enumerate(BORDER_SIDES):
        for name, low, high in zip(names, bounds, bounds[1:]):
            bands[f"{side} {name}"] = valid & (nearest == index) & (distance >= low) & (distance < high)
    bands["inner"] = valid & (distance >= edges[-1])
    return bands


def errors_by_region(disparity: np.ndarray, truth: np.ndarray, masks: dict[str, np.ndarray]) -> dict:
    """{region: {"share", "epe", "three_pe", "bias"}} of a predicted H x W disparity; share is
    the region's fraction of the pixels with ground truth, 3PE in percent, bias the mean of
    prediction - truth (px; positive: read nearer than it is)."""
    signed = disparity.astype(np.float64) - np.nan_to_num(truth)
    error = np.abs(signed)
    total = sum(int(mask.sum()) for mask in masks.values())
    result = {}
    for name, mask in masks.items():
        count = int(mask.sum())
        result[name] = {
            "share": count / max(total, 1),
            "epe": float(error[mask].mean()) if count else float("nan"),
            "three_pe": 100.0 * float((error[mask] > 3.0).mean()) if count else float("nan"),
            "bias": float(signed[mask].mean()) if count else float("nan"),
        }
    return result
