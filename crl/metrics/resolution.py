"""The ground truth as a map of a coarser size would hold it: what a prediction level of
that size could score at best, near enough, once upsampled as the levels are."""

import torch
import torch.nn.functional as F


def truth_at_resolution(truth: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """truth: H x W (NaN or inf = no ground truth) -> H x W: the truth averaged over the
    pixels with ground truth of each cell of a height x width grid, then upsampled
    bilinearly. Both steps are normalised by the valid share (a cell without ground truth
    adds nothing), so every pixel with ground truth gets a value: its own cell is one of
    the four that bilinear sampling mixes, at a weight of at least a quarter."""
    if truth.dim() != 2:
        raise ValueError(f"truth: expected H x W, got shape {tuple(truth.shape)}")
    if not (1 <= height <= truth.shape[0] and 1 <= width <= truth.shape[1]):
        raise ValueError(f"size {height} x {width}: expected 1..{truth.shape[0]} x "
                         f"1..{truth.shape[1]}, the truth's own size at most")
    valid = torch.isfinite(truth)
    values = torch.where(valid, truth, torch.zeros_like(truth)).double()[None, None]
    weights = valid.double()[None, None]
    cell_sums = F.interpolate(values, size=(height, width), mode="area")
    cell_weights = F.interpolate(weights, size=(height, width), mode="area")
    full = tuple(truth.shape)
    sums = F.interpolate(cell_sums, size=full, mode="bilinear", align_corners=False)
    shares = F.interpolate(cell_weights, size=full, mode="bilinear", align_corners=False)
    return (sums / shares)[0, 0].to(truth.dtype)
