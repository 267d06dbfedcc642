"""L1Loss, the loss of DispNet and CRL (dispflownet-release l1_loss_layer), NaN-masked.

diff = bottom0 - bottom1 (or bottom0 alone); entries where diff is NaN (invalid ground truth)
are dropped. loss = sum |diff| / normalizer, or with `l2_per_location` the sum over
locations of sqrt(sum_c diff^2 + epsilon). The normalizer is the batch size N, or with
`normalize_by_num_entries` the number of non-NaN entries divided by C (so, for a one-channel
disparity, the mean over valid pixels: SPEC §4). `plateau` zeroes errors below it.
One deviation: with no valid entry Caffe divides 0 by 0; we hold the normalizer at 1
(loss 0, not NaN), so a batch without ground truth at some scale does not poison training.
"""

import torch
import torch.nn as nn

from crl.layers.checks import expect_bottoms, expect_same_shapes, expect_tops
from crl.layers.registry import LAYERS, Built
from crl.proto import LayerSpec


class L1Loss(nn.Module):
    """prediction, target N x C x H x W (target NaN = invalid) -> scalar loss."""

    def __init__(self, l2_per_location=False, normalize_by_num_entries=False, epsilon=1e-2,
                 plateau=0.0):
        super().__init__()
        self.l2_per_location = l2_per_location
        self.normalize_by_num_entries = normalize_by_num_entries
        self.epsilon, self.plateau = epsilon, plateau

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
            return (squared + self.epsilon).sqrt().sum() / normalizer
        error = diff.abs()
        if self.plateau > 0:
            error = torch.where(error < self.plateau, torch.zeros_like(error), error)
        return error.sum() / normalizer

    def extra_repr(self) -> str:
        return (f"l2_per_location={self.l2_per_location}, "
                f"normalize_by_num_entries={self.normalize_by_num_entries}")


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
