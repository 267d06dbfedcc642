"""Pooling error counts over a dataset, as the KITTI devkit does.

The devkit sums outlier and pixel counts over all images before dividing, so large
images weigh more; `per_image=True` in `summary` averages per-image figures instead.
Every EPE and bad-tau rate of crl (the evaluation table, errors by region, the paired
bootstrap) is counted by `count_errors` and divided by `pooled_epe` / `pooled_rate`, so the
figures agree wherever they are printed.

Regions: "all" (every pixel with gt) and "noc" (non-occluded, when a `noc_mask` is
given); each is split into background / foreground when an object mask is given
(KITTI obj_map > 0 = foreground), giving D1-bg, D1-fg and D1-all.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from crl.metrics.errors import d1_outliers, signed_errors

PARTS = ("bg", "fg")


@dataclasses.dataclass
class ErrorCounts:
    """Sums over pixels: count, sum of |error|, of the signed error (pred - gt), bad-tau
    counts, D1 outlier count."""

    pixels: int = 0
    abs_error: float = 0.0
    bad: dict = dataclasses.field(default_factory=dict)
    d1: int = 0
    signed_error: float = 0.0

    def add(self, other: "ErrorCounts") -> None:
        self.pixels += other.pixels
        self.abs_error += other.abs_error
        self.signed_error += other.signed_error
        for threshold, count in other.bad.items():
            self.bad[threshold] = self.bad.get(threshold, 0) + count
        self.d1 += other.d1


def count_errors(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor | None,
                 thresholds: tuple[float, ...], max_disparity: float | None = None) -> ErrorCounts:
    """Error counts of one image over `mask` (bool, like gt; None: every pixel with gt)."""
    signed, scored_gt = signed_errors(pred, gt, mask, max_disparity)
    error = signed.abs()
    return ErrorCounts(
        pixels=int(error.numel()),
        abs_error=float(error.sum()),
        bad={t: int((error > t).sum()) for t in thresholds},
        d1=int(d1_outliers(error, scored_gt).sum()),
        signed_error=float(signed.sum()),
    )


def _pooled(total, pixels, scale):
    pixels = np.asarray(pixels, np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        result = np.where(pixels > 0, scale * np.asarray(total, np.float64) / pixels, np.nan)
    return float(result) if result.ndim == 0 else result


def pooled_epe(abs_error, pixels):
    """EPE (px) of pooled sums: the summed |error| over the pixel count; NaN without pixels.
    Numbers or arrays (the bootstrap divides many resampled sums at once)."""
    return _pooled(abs_error, pixels, 1.0)


def pooled_rate(count, pixels):
    """A bad-tau or D1 rate (%) of pooled counts; NaN without pixels. Numbers or arrays."""
    return _pooled(count, pixels, 100.0)


def figures(counts: dict[str, ErrorCounts], thresholds: tuple[float, ...]) -> dict:
    """{"epe", "bad<t>", "d1", "pixels"} over all parts, plus "d1_bg" / "d1_fg" when split."""
    total = ErrorCounts()
    for part in counts.values():
        total.add(part)
    result = {"epe": pooled_epe(total.abs_error, total.pixels)}
    for threshold in thresholds:
        result[f"bad{threshold:g}"] = pooled_rate(total.bad.get(threshold, 0), total.pixels)
    result["d1"] = pooled_rate(total.d1, total.pixels)
    for part in PARTS:
        if part in counts:
            result[f"d1_{part}"] = pooled_rate(counts[part].d1, counts[part].pixels)
    result["pixels"] = total.pixels
    return result


class MetricAccumulator:
    """Collects per-image counts; `summary()` gives pooled (or per-image mean) figures.

    Args:
        thresholds: the bad-tau thresholds in px (3 is the paper's 3PE).
        max_disparity: optional; pixels with gt above it are not scored.
    """

    def __init__(self, thresholds: tuple[float, ...] = (1.0, 2.0, 3.0),
                 max_disparity: float | None = None):
        self.thresholds = tuple(float(t) for t in thresholds)
        self.max_disparity = max_disparity
        self.images: list[dict] = []  # {"name": str, "counts": {region: {part: ErrorCounts}}}

    def update(self, pred: torch.Tensor, gt: torch.Tensor, *, noc_mask: torch.Tensor | None = None,
               fg_mask: torch.Tensor | None = None, name: str | None = None) -> dict:
        """Scores one image (tensors of equal shape) and returns its figures per region."""
        regions = {"all": torch.ones_like(gt, dtype=torch.bool)}
        if noc_mask is not None:
            regions["noc"] = noc_mask
        counts = {}
        for region, mask in regions.items():
            if fg_mask is None:
                parts = {"all": mask}
            else:
                parts = {"bg": mask & ~fg_mask, "fg": mask & fg_mask}
            counts[region] = {
                part: count_errors(pred, gt, part_mask, self.thresholds, self.max_disparity)
                for part, part_mask in parts.items()
            }
        name = f"image{len(self.images)}" if name is None else name
        self.images.append({"name": name, "counts": counts})
        return self._image_figures(counts)

    def _image_figures(self, counts) -> dict:
        return {region: figures(parts, self.thresholds) for region, parts in counts.items()}

    def per_image(self) -> list[dict]:
        """[{"name": ..., "all": {...}, "noc": {...}}] in update order."""
        return [{"name": image["name"], **self._image_figures(image["counts"])} for image in self.images]

    def summary(self, per_image: bool = False) -> dict:
        """Figures per region, pooled over pixels (default) or averaged over images."""
        if per_image:
            return self._mean_over_images()
        pooled: dict[str, dict[str, ErrorCounts]] = {}
        for image in self.images:
            for region, parts in image["counts"].items():
                for part, counts in parts.items():
                    pooled.setdefault(region, {}).setdefault(part, ErrorCounts()).add(counts)
        return self._image_figures(pooled)

    def _mean_over_images(self) -> dict:
        rows = self.per_image()
        result: dict[str, dict] = {}
        for region in {region for row in rows for region in row if region != "name"}:
            keys = {key for row in rows if region in row for key in row[region]}
            result[region] = {}
            for key in sorted(keys):
                values = [row[region][key] for row in rows if region in row and key in row[region]]
                finite = [v for v in values if not (isinstance(v, float) and math.isnan(v))]
                if key == "pixels":  # a count: the images' total, not a mean
                    result[region][key] = sum(finite)
                else:
                    result[region][key] = sum(finite) / len(finite) if finite else math.nan
        return result
