"""DataAugmentation in test mode: subtract the per-channel mean that the net stores.

The releases' DataAugmentation layer (dispflownet-release) both augments and subtracts a
mean it measures over the first `recompute_mean` training batches. Augmentation belongs to
our data pipeline, so only the mean is kept here: a buffer (saved in the state_dict) that,
while the module is training and fewer than `recompute_mean` batches have been seen,
becomes the running average of the batches' per-channel means:
    mean <- (mean * k + batch_mean) / (k + 1),   k = batches seen so far,
and is frozen afterwards (and in eval mode). `mean: ...` values give the starting mean.
The other augmentation fields are accepted and ignored.
"""

import torch
import torch.nn as nn

from crl.layers.registry import LAYERS, Built
from crl.proto import LayerSpec


class DataAugmentation(nn.Module):
    """image N x C x H x W -> image - mean[c]; mean is a (C,) buffer, `batches_seen` counts
    the training batches averaged into it."""

    def __init__(self, channels: int, recompute_mean: int, initial_mean=None):
        super().__init__()
        self.recompute_mean = recompute_mean
        mean = torch.zeros(channels) if initial_mean is None else torch.tensor(initial_mean)
        self.register_buffer("mean", mean.float())
        self.register_buffer("batches_seen", torch.zeros((), dtype=torch.long))

    def forward(self, image: torch.Tensor, *ignored_bottoms: torch.Tensor) -> torch.Tensor:
        if self.training and int(self.batches_seen) < self.recompute_mean:
            with torch.no_grad():
                seen = self.batches_seen.to(self.mean.dtype)
                batch_mean = image.detach().mean(dim=(0, 2, 3)).to(self.mean.dtype)
                self.mean.mul_(seen).add_(batch_mean).div_(seen + 1)
                self.batches_seen.add_(1)
        return image - self.mean.to(image.dtype).view(1, -1, 1, 1)

    def extra_repr(self) -> str:
        return f"channels={self.mean.numel()}, recompute_mean={self.recompute_mean}"


@LAYERS.register("DataAugmentation")
def build_data_augmentation(layer: LayerSpec, bottom_shapes: list) -> Built:
    """DataAugmentation(image[, augmentation params]) -> image minus the stored mean.

    augmentation_param: recompute_mean (batches), mean (starting values, one per channel),
    mean_per_pixel (must be false: the mean is per channel, docs/conventions.md §1).
    """
    if not 1 <= len(bottom_shapes) <= 2:
        raise layer.error(f"expected 1 or 2 bottoms, found {len(bottom_shapes)}", "bottom")
    if len(layer.tops) != 1:
        raise layer.error(f"expected 1 top (the augmentation-parameter top of the release is "
                          f"not supported), found {len(layer.tops)}", "top")
    shape = tuple(bottom_shapes[0])
    if len(shape) != 4:
        raise layer.error(f"expected bottom '{layer.bottoms[0]}' N x C x H x W, found {shape}")
    block = layer.block("augmentation_param")
    if block.mean_per_pixel and (block.recompute_mean or block.mean):
        raise block.error(f"layer '{layer.name}': expected mean_per_pixel: false (the mean is "
                          f"per channel; true is caffe.proto's default), found true",
                          "mean_per_pixel")
    initial = block.mean or None
    if initial is not None and len(initial) != shape[1]:
        raise block.error(f"layer '{layer.name}': expected {shape[1]} mean values (one per "
                          f"channel), found {len(initial)}", "mean")
    return Built(DataAugmentation(shape[1], block.recompute_mean, initial), [shape])
