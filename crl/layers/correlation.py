"""Correlation1D, DispNetC's cost volume (SPEC §2), as the `crl.ops.correlation1d` op."""

import math

import torch.nn as nn

from crl.layers.checks import (expect_at_least, expect_block_value, expect_bottoms,
                               expect_same_shapes, expect_tops)
from crl.layers.registry import LAYERS, Built
from crl.layers.sampling import ops


class Correlation1D(nn.Module):
    """left, right N x C x H x W -> N x D x H_out x W_out, D = 2r + 1 (r + 1 one-sided),
    r = max_displacement // stride_2; channel c compares left x with right x + o_c."""

    def __init__(self, pad, kernel_size, max_displacement, stride_1, stride_2, single_direction):
        super().__init__()
        self.settings = dict(pad=pad, kernel_size=kernel_size, max_displacement=max_displacement,
                             stride_1=stride_1, stride_2=stride_2,
                             single_direction=single_direction)

    def forward(self, left, right):
        return ops().correlation1d(left, right, **self.settings)

    def extra_repr(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.settings.items())


def correlation1d_shape(shape, pad, kernel_size, max_displacement, stride_1, stride_2,
                        single_direction) -> tuple:
    """Top shape of Correlation1D for a bottom of `shape` (SPEC §2's formulas)."""
    n, _, height, width = shape
    kernel_radius = (kernel_size - 1) // 2
    border = max_displacement + kernel_radius
    out_width = math.ceil((width + 2 * pad - 2 * border) / stride_1)
    out_height = math.ceil((height - 2 * kernel_radius) / stride_1)
    radius = max_displacement // stride_2
    channels = 2 * radius + 1 if single_direction == 0 else radius + 1
    return (n, channels, out_height, out_width)


@LAYERS.register("Correlation1D")
def build_correlation1d(layer, bottom_shapes) -> Built:
    """Correlation1D(left, right) (correlation_param, dispflownet-release)."""
    expect_bottoms(layer, bottom_shapes, 2)
    expect_tops(layer, 1)
    expect_same_shapes(layer, bottom_shapes)
    block = layer.block("correlation_param")
    kernel_size, max_displacement = block.kernel_size, block.max_displacement
    expect_block_value(layer, block, "kernel_size", kernel_size is not None and kernel_size % 2 == 1,
                       "an odd number")
    expect_block_value(layer, block, "max_displacement", max_displacement is not None,
                       "a value")
    expect_at_least(layer, block, ("stride_1", "stride_2"))
    expect_block_value(layer, block, "single_direction", block.single_direction in (-1, 0, 1),
                       "-1, 0 or 1")
    expect_block_value(layer, block, "do_abs", not block.do_abs, "false (not supported)")
    expect_block_value(layer, block, "correlation_type", block.correlation_type == "MULTIPLY",
                       "MULTIPLY (SUBTRACT is not supported)")
    settings = dict(pad=block.pad, kernel_size=kernel_size, max_displacement=max_displacement,
                    stride_1=block.stride_1, stride_2=block.stride_2,
                    single_direction=block.single_direction)
    ops()  # a missing C++ extension fails here, at build time, with its build command
    top = correlation1d_shape(bottom_shapes[0], **settings)
    if min(top[2:]) < 1:
        raise layer.error(f"expected a positive output size, found {top[2]} x {top[3]} from "
                          f"bottom {tuple(bottom_shapes[0])}")
    channels = bottom_shapes[0][1]
    macs = top[0] * top[1] * top[2] * top[3] * channels * kernel_size * kernel_size
    return Built(Correlation1D(**settings), [top], macs=macs)
