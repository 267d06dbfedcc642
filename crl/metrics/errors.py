"""Disparity error metrics on tensors (docs/conventions.md §5).

All functions take `pred` and `gt` of the same shape (e.g. 1 x H x W or N x 1 x H x W);
NaN (or inf) ground truth is invalid. `mask` (bool, same shape) restricts the pixels
further, and `max_disparity` drops pixels whose gt exceeds it. Rates are percentages.
A prediction must be finite wherever it is scored.
"""

from __future__ import annotations

import torch

THREE_PE = 3.0  # px: CRL's 3PE is bad-3, the share of pixels off by more (Pang et al. 2017, Sec. 4)
D1_ABSOLUTE = 3.0  # KITTI 2015 outlier: |error| > 3 px ...
D1_RELATIVE = 0.05  # ... and > 5% of |gt| (devkit evaluate_scene_flow)


def _check_shapes(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor | None) -> None:
    if pred.shape != gt.shape:
        raise ValueError(
            f"pred has shape {tuple(pred.shape)} but gt has shape {tuple(gt.shape)}; they must match"
        )
    if mask is not None and mask.shape != gt.shape:
        raise ValueError(
            f"mask has shape {tuple(mask.shape)} but gt has shape {tuple(gt.shape)}; they must match"
        )
    if mask is not None and mask.dtype != torch.bool:
        raise ValueError(f"mask must be a bool tensor, got dtype {mask.dtype}")


def valid_mask(
    gt: torch.Tensor, mask: torch.Tensor | None = None, max_disparity: float | None = None
) -> torch.Tensor:
    """Pixels that are scored: finite gt, inside `mask`, and gt <= max_disparity if given."""
    valid = torch.isfinite(gt)
    if mask is not None:
        valid &= mask
    if max_disparity is not None:
        valid &= gt <= max_disparity
    return valid


def signed_errors(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor | None = None,
                  max_disparity: float | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(pred - gt, gt) at the scored pixels, as flat float64 tensors."""
    _check_shapes(pred, gt, mask)
    valid = valid_mask(gt, mask, max_disparity)
    scored_pred = pred[valid].double()
    if not torch.isfinite(scored_pred).all():
        bad = int((~torch.isfinite(scored_pred)).sum())
        raise ValueError(
            f"pred is NaN or inf at {bad} scored pixel(s); fill invalid predictions before scoring"
        )
    scored_gt = gt[valid].double()
    return scored_pred - scored_gt, scored_gt


def scored_errors(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor | None = None,
                  max_disparity: float | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(|pred - gt|, gt) at the scored pixels, as flat float64 tensors."""
    error, scored_gt = signed_errors(pred, gt, mask, max_disparity)
    return error.abs(), scored_gt


def end_point_error(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor | None = None,
                    max_disparity: float | None = None) -> torch.Tensor:
    """EPE: mean |pred - gt| over scored pixels (NaN when there are none)."""
    error, _ = scored_errors(pred, gt, mask, max_disparity)
    return error.mean() if error.numel() else torch.tensor(float("nan"), dtype=torch.float64)


def bad_pixel_rate(pred: torch.Tensor, gt: torch.Tensor, threshold: float = THREE_PE,
                   mask: torch.Tensor | None = None,
                   max_disparity: float | None = None) -> torch.Tensor:
    """bad-tau: percent of scored pixels with |pred - gt| > threshold (tau = 3 is CRL's 3PE)."""
    error, _ = scored_errors(pred, gt, mask, max_disparity)
    if not error.numel():
        return torch.tensor(float("nan"), dtype=torch.float64)
    return 100.0 * (error > threshold).double().mean()


def d1_outliers(error: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """KITTI 2015 D1 outliers: error > 3 px and error > 5% of |gt| (bool, like `error`)."""
    return (error > D1_ABSOLUTE) & (error > D1_RELATIVE * gt.abs())


def d1_error(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor | None = None,
             max_disparity: float | None = None) -> torch.Tensor:
    """KITTI D1: percent of scored pixels that are D1 outliers."""
    error, scored_gt = scored_errors(pred, gt, mask, max_disparity)
    if not error.numel():
        return torch.tensor(float("nan"), dtype=torch.float64)
    return 100.0 * d1_outliers(error, scored_gt).double().mean()
