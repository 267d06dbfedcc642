"""Resampling layers: Downsample and Warp (adapters building the crl.ops modules of CRL's custom
ops), Resample and Remap (pure torch)."""

from types import ModuleType

import torch
import torch.nn as nn
import torch.nn.functional as F

from crl.layers.checks import expect_bottoms, expect_tops
from crl.layers.registry import LAYERS, Built
from crl.proto import LayerSpec


def ops() -> ModuleType:
    """crl.ops, imported on first use because it loads the C++ extension: a net without the
    custom layers builds without it, and one with them fails at build time with the build
    command."""
    from crl import ops as crl_ops
    return crl_ops


class Resample(nn.Module):
    """dispflownet-release Resample: N x C x Hb x Wb -> N x C x Ht x Wt.

    Caffe's kernel samples at x_in = (x + 0.5) * Wb / Wt - 0.5 (half-pixel centres) with
    weights renormalised over the taps inside the image. LINEAR is therefore bilinear with
    align_corners=False; when shrinking with `antialias` the triangle widens by the scale
    (PIL-style, torch's antialias=True); NEAREST rounds that position ('nearest-exact').
    Caffe swaps the x and y scales in that formula; we use each axis's own (identical
    whenever both axes scale alike). Caffe has no backward here; autograd gives one.
    """

    def __init__(self, mode: str, antialias: bool, size=None):
        super().__init__()
        self.mode, self.antialias, self.size = mode, antialias, size

    def forward(self, x: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        size = self.size if reference is None else tuple(reference.shape[-2:])
        if self.mode == "NEAREST":
            return F.interpolate(x, size=size, mode="nearest-exact")
        shrinking = size[0] < x.shape[-2] or size[1] < x.shape[-1]
        return F.interpolate(x, size=size, mode="bilinear", align_corners=False,
                             antialias=self.antialias and shrinking)

    def extra_repr(self) -> str:
        return f"{self.mode}, antialias={self.antialias}, size={self.size or 'reference'}"


class Remap(nn.Module):
    """The CRL release's Remap: sample `image` (N x C x H x W) at absolute pixel coordinates
    `coords` (N x 2 x Ho x Wo, channel 0 = x, 1 = y), bilinear, zero outside; this is
    grid_sample with zeros padding and align_corners=True (pixel i at -1 + 2 i / (W - 1))."""

    def forward(self, image: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
        height, width = image.shape[-2:]
        grid_x = coords[:, 0] * (2.0 / max(width - 1, 1)) - 1.0
        grid_y = coords[:, 1] * (2.0 / max(height - 1, 1)) - 1.0
        grid = torch.stack((grid_x, grid_y), dim=-1)
        return F.grid_sample(image, grid, mode="bilinear", padding_mode="zeros",
                             align_corners=True)


def _target_size(layer, bottom_shapes, block, height_field: str, width_field: str):
    """(H, W) from the reference bottom (second bottom) or from the parameter block."""
    if len(bottom_shapes) == 2:
        return None, tuple(bottom_shapes[1][-2:])
    height, width = getattr(block, height_field), getattr(block, width_field)
    if not height or not width:
        raise layer.error(f"expected a reference bottom or {height_field} and {width_field} in "
                          f"its parameter block, found neither")
    return (height, width), (height, width)


@LAYERS.register("Downsample")
def build_downsample(layer: LayerSpec, bottom_shapes: list) -> Built:
    """Downsample(input[, reference]) (downsample_param: top_height, top_width)."""
    expect_bottoms(layer, bottom_shapes, 1, 2)
    expect_tops(layer, 1)
    fixed, size = _target_size(layer, bottom_shapes, layer.block("downsample_param"),
                               "top_height", "top_width")
    n, c = bottom_shapes[0][:2]
    height, width = fixed or (0, 0)  # (0, 0): the size comes from the reference bottom
    return Built(ops().Downsample(top_height=height, top_width=width), [(n, c, *size)])


@LAYERS.register("Resample")
def build_resample(layer: LayerSpec, bottom_shapes: list) -> Built:
    """Resample(input[, reference]) (resample_param: type LINEAR | NEAREST, antialias,
    height, width). CUBIC is refused: Caffe's cubic kernel (a = -0.5) is not torch's."""
    expect_bottoms(layer, bottom_shapes, 1, 2)
    expect_tops(layer, 1)
    block = layer.block("resample_param")
    if block.type not in ("LINEAR", "NEAREST"):
        raise block.error(f"layer '{layer.name}': expected type LINEAR or NEAREST, found "
                          f"{block.type}", "type")
    fixed, size = _target_size(layer, bottom_shapes, block, "height", "width")
    n, c = bottom_shapes[0][:2]
    return Built(Resample(str(block.type), block.antialias, fixed), [(n, c, *size)])


@LAYERS.register("Warp")
def build_warp(layer: LayerSpec, bottom_shapes: list) -> Built:
    """Warp(image, disparity) -> image warped by the disparity."""
    expect_bottoms(layer, bottom_shapes, 2)
    expect_tops(layer, 1)
    image, disparity = bottom_shapes
    if disparity[1] != 1 or disparity[0] != image[0] or disparity[2:] != image[2:]:
        raise layer.error(f"expected disparity '{layer.bottoms[1]}' N x 1 x H x W matching image "
                          f"{tuple(image)}, found {tuple(disparity)}", "bottom")
    return Built(ops().Warp(), [tuple(image)])


@LAYERS.register("Remap")
def build_remap(layer: LayerSpec, bottom_shapes: list) -> Built:
    """Remap(image, coords) with coords N x 2 x Ho x Wo absolute (x, y) pixel positions."""
    expect_bottoms(layer, bottom_shapes, 2)
    expect_tops(layer, 1)
    image, coords = bottom_shapes
    if coords[1] != 2 or coords[0] != image[0]:
        raise layer.error(f"expected coordinates '{layer.bottoms[1]}' N x 2 x H x W with "
                          f"N = {image[0]}, found {tuple(coords)}", "bottom")
    return Built(Remap(), [(image[0], image[1], coords[2], coords[3])])
