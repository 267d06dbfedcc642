"""Correlation1D, DispNetC's cost volume (docs/conventions.md §2): the adapter building crl.ops.Correlation1D."""

from crl.layers.checks import (expect_at_least, expect_block_value, expect_bottoms,
                               expect_same_shapes, expect_tops)
from crl.layers.registry import LAYERS, Built
from crl.layers.sampling import ops
from crl.proto import LayerSpec


def correlation1d_shape(shape: tuple, pad: int, kernel_size: int, max_displacement: int,
                        stride_1: int, stride_2: int, single_direction: int) -> tuple:
    """Top shape N x D x H_out x W_out of Correlation1D for a bottom of `shape` N x C x H x W."""
    from crl.ops.geometry import correlation1d_geometry
    n, _, height, width = shape
    geometry = correlation1d_geometry(height, width, pad=pad, kernel_size=kernel_size,
                                      max_displacement=max_displacement, stride_1=stride_1,
                                      stride_2=stride_2, single_direction=single_direction)
    return (n, geometry.out_channels, geometry.out_height, geometry.out_width)


@LAYERS.register("Correlation1D")
def build_correlation1d(layer: LayerSpec, bottom_shapes: list) -> Built:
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
    expect_at_least(layer, block, ("stride_1", "stride_2"))  # a zero would divide by zero
    expect_block_value(layer, block, "single_direction", block.single_direction in (-1, 0, 1),
                       "-1, 0 or 1")
    expect_block_value(layer, block, "do_abs", not block.do_abs, "false (not supported)")
    expect_block_value(layer, block, "correlation_type", block.correlation_type == "MULTIPLY",
                       "MULTIPLY (SUBTRACT is not supported)")
    settings = dict(pad=block.pad, kernel_size=kernel_size, max_displacement=max_displacement,
                    stride_1=block.stride_1, stride_2=block.stride_2,
                    single_direction=block.single_direction)
    crl_ops = ops()  # a missing C++ extension fails here, at build time, with its build command
    top = correlation1d_shape(bottom_shapes[0], **settings)
    if min(top[2:]) < 1:
        raise layer.error(f"expected a positive output size, found {top[2]} x {top[3]} from "
                          f"bottom {tuple(bottom_shapes[0])}")
    channels = bottom_shapes[0][1]
    macs = top[0] * top[1] * top[2] * top[3] * channels * kernel_size * kernel_size
    return Built(crl_ops.Correlation1D(**settings), [top], macs=macs)
