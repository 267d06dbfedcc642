"""L1Loss, the loss of DispNet and CRL (dispflownet-release l1_loss_layer), NaN-masked.

diff = bottom0 - bottom1 (or bottom0 alone); entries where diff is NaN (invalid ground truth)
are dropped. loss = sum |diff| / normalizer, or with `l2_per_location` the sum over
locations of sqrt(sum_c diff^2 + epsilon). The normalizer is the batch size N, or with
`normalize_by_num_entries` the number of non-NaN entries divided by C (so, for a one-channel
disparity, the mean over valid pixels: docs/conventions.md §4). `plateau` zeroes errors below it.
One deviation: with no valid entry Caffe divides 0 by 0; we hold the normalizer at 1
(loss 0, not NaN), so a batch without ground truth at some scale does not poison training.

`edge_weight` (0 in every spec; set by training's --edge-weight, never by a prototxt) weighs
each error within EDGE_RADIUS px of a depth edge of the target by 1 + edge_weight: a
neighbour pair of the target more than EDGE_STEP px apart, as crl.metrics.regions defines
its "depth edges" region. The steps are the target's values at its own scale, so at 1/k a
slope steeper than 1/k px a row counts as an edge too. The normalizer is unchanged.
"""

import torch
import torch.nn as nn
import torch.nn.functional as F

from crl.layers.checks import expect_bottoms, expect_same_shapes, expect_tops
from crl.layers.registry import LAYERS, Built
from crl.metrics.regions import EDGE_STEP
from crl.proto import LayerSpec

EDGE_RADIUS = 2  # px around one (the "depth edges" region's radius)


def depth_edge_mask(target: torch.Tensor) -> torch.Tensor:
    """N x C x H x W bool: within EDGE_RADIUS px of a neighbour pair of `target` more than
    EDGE_STEP apart (pairs with a NaN side are no edge)."""
    across = (target[..., :, 1:] - target[..., :, :-1]).abs() > EDGE_STEP
    down = (target[..., 1:, :] - target[..., :-1, :]).abs() > EDGE_STEP
    edge = torch.zeros(target.shape, dtype=torch.bool, device=target.device)
    edge[..., :, :-1] |= across
    edge[..., :, 1:] |= across
    edge[..., :-1, :] |= down
    edge[..., 1:, :] |= down
    size = 2 * EDGE_RADIUS + 1
    return F.max_pool2d(edge.float(), size, stride=1, padding=EDGE_RADIUS) > 0


class L1Loss(nn.Module):
    """prediction, target N x C x H x W (target NaN = invalid) -> scalar loss."""

    def __init__(self, l2_per_location=False, normalize_by_num_entries=False, epsilon=1e-2,
                 plateau=0.0):
        super().__init__()
        self.l2_per_location = l2_per_location
        self.normalize_by_num_entries = normalize_by_num_entries
        self.epsilon, self.plateau = epsilon, plateau
        self.edge_weight = 0.0

    def forward(self, prediction: torch.Tensor, target: torch.Tensor | None = None) -> torch.Tensor:
        diff = prediction if target is None else prediction - target
        valid = ~torch.isnan(diff)
        diff = torch.where(valid, diff, torch.zeros((), dtype=diff.dtype, device=diff.device))
        if self.normalize_by_num_entries:
            normalizer = (valid.sum() / diff.shape[1]).clamp(min=1)
        else:
            normalizer = diff.shape[0]
        if self.l2_per_location:
            squared = diff.square().sum(1)
            if self.plateau > 0:
                squared = torch.where(squared < self.plateau ** 2, torch.zeros_like(squared), squared)
            error = (squared + self.epsilon).sqrt()
            return self._weigh_edges(error, target, per_location=True).sum() / normalizer
        error = diff.abs()
        if self.plateau > 0:
            error = torch.where(error < self.plateau, torch.zeros_like(error), error)
        return self._weigh_edges(error, target).sum() / normalizer

    def _weigh_edges(self, error, target, per_location=False):
        if self.edge_weight == 0 or target is None:
            return error
        near_edge = depth_edge_mask(target.detach())
        if per_location:
            near_edge = near_edge.any(1)
        return error * (1 + self.edge_weight * near_edge.to(error.dtype))

    def extra_repr(self) -> str:
        text = (f"l2_per_location={self.l2_per_location}, "
                f"normalize_by_num_entries={self.normalize_by_num_entries}")
        return text + (f", edge_weight={self.edge_weight}" if self.edge_weight else "")


@LAYERS.register("L1Loss", is_loss=True)
def build_l1_loss(layer: LayerSpec, bottom_shapes: list) -> Built:
    """L1Loss(prediction[, target]) -> scalar (l1_loss_param)."""
    expect_bottoms(layer, bottom_shapes, 1, 2)
    expect_tops(layer, 1)
    expect_same_shapes(layer, bottom_shapes, "prediction and target")
    block = layer.block("l1_loss_param")
    if block.l2_prescale_by_channels:
        raise block.error(f"layer '{layer.name}': expected l2_prescale_by_channels false "
                          f"(the old style is not supported)", "l2_prescale_by_channels")
    module = L1Loss(block.l2_per_location, block.normalize_by_num_entries, block.epsilon,
                    block.plateau)
    return Built(module, [()])
