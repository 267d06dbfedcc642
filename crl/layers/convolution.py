"""Convolution and Deconvolution, with Caffe's parameter names and blob layout.

Caffe semantics kept: several bottoms map to as many tops through one set of weights
(DispNetC's two towers); `kernel_size`/`pad`/`stride`/`dilation` may be given once or per
axis, or as `kernel_h`/`kernel_w` etc.; weights are (C_out, C_in/g, kh, kw) for Convolution
and (C_in, C_out/g, kh, kw) for Deconvolution, so Caffe weights load unchanged.
Output sides: conv (H + 2p - d(k-1) - 1) // s + 1; deconv s(H - 1) + d(k-1) + 1 - 2p.
"""

import torch
import torch.nn as nn
import torch.nn.functional as F

from crl.ops.winograd import winograd_conv2d, winograd_weight

from crl.layers.checks import (UNBOUNDED, expect_at_least, expect_bottoms, expect_parameters_fit,
                               expect_same_shapes)
from crl.layers.elementwise import rectify
from crl.layers.fillers import fill
from crl.layers.registry import LAYERS, Built
from crl.proto import LayerSpec


class Convolution(nn.Module):
    """N x C_in x H x W -> N x C_out x Ho x Wo for each bottom, one shared weight and bias.

    `transposed` makes it Caffe's Deconvolution (torch's conv_transpose2d, same layout).
    `winograd` (off by default; crl.ops.winograd.use_winograd sets it on the layers it suits)
    runs a 3 x 3 stride-1 layer by Winograd F(4x4, 3x3) on CPU float inputs outside autocast.
    `activation_slope` (None by default; crl.net.fuse.fuse_activations sets it) applies the
    following ReLU here, with that negative slope: in one oneDNN kernel with packed weights
    for CPU float32 inference, else as a separate op.
    """

    def __init__(self, in_channels, out_channels, kernel, stride, pad, dilation, group, bias,
                 transposed=False):
        super().__init__()
        self.in_channels, self.out_channels = in_channels, out_channels
        self.kernel, self.stride, self.pad, self.dilation = kernel, stride, pad, dilation
        self.group, self.transposed = group, transposed
        shape = self.weight_shape(in_channels, out_channels, kernel, group, transposed)
        self.weight = nn.Parameter(torch.empty(shape))
        self.bias = nn.Parameter(torch.zeros(out_channels)) if bias else None
        self.winograd = False
        self._winograd_cache = None  # (the weight's identity and version, U)
        self.activation_slope = None
        self._packed_cache = None  # (the weight's identity and version, oneDNN's packed weight)

    def _runs_winograd(self, x: torch.Tensor) -> bool:
        return (self.winograd and x.device.type == "cpu" and x.dtype in (torch.float32, torch.float64)
                and self.weight.dtype == x.dtype and not torch.is_autocast_enabled("cpu"))

    def _winograd_weight(self) -> torch.Tensor:
        """U of the current weights, recomputed only when they changed (an optimiser step, .to())."""
        key = (self.weight.data_ptr(), self.weight._version, self.weight.dtype)
        if self._winograd_cache is None or self._winograd_cache[0] != key:
            self._winograd_cache = (key, winograd_weight(self.weight))
        return self._winograd_cache[1]

    def __getstate__(self):
        # oneDNN's packed weights have no storage to copy or pickle; a copy packs its own.
        return {**super().__getstate__(), "_packed_cache": None}

    def _runs_fused(self, x: torch.Tensor) -> bool:
        return (self.activation_slope is not None and x.device.type == "cpu"
                and torch.backends.mkldnn.is_available()
                and x.dtype == torch.float32 and self.weight.dtype == torch.float32
                and not torch.is_autocast_enabled("cpu")
                and not (torch.is_grad_enabled() and (x.requires_grad or self.weight.requires_grad)))

    def _packed_weight(self, x: torch.Tensor) -> torch.Tensor:
        """The weights in oneDNN's layout for inputs like `x`, repacked only when they changed."""
        key = (self.weight.data_ptr(), self.weight._version)
        if self._packed_cache is None or self._packed_cache[0] != key:
            weight, pad, stride, dilation = (self.weight.detach(), list(self.pad),
                                             list(self.stride), list(self.dilation))
            if self.transposed:
                packed = torch.ops.mkldnn._reorder_convolution_transpose_weight(
                    weight, pad, [0, 0], stride, dilation, self.group, list(x.shape))
            else:
                packed = torch.ops.mkldnn._reorder_convolution_weight(
                    weight, pad, stride, dilation, self.group, list(x.shape))
            self._packed_cache = (key, packed)
        return self._packed_cache[1]

    def _fused(self, x: torch.Tensor) -> torch.Tensor:
        slope = self.activation_slope
        attribute, scalars = ("relu", []) if slope == 0.0 else ("leaky_relu", [slope])
        weight, bias = self._packed_weight(x), self.bias
        if self.transposed:
            return torch.ops.mkldnn._convolution_transpose_pointwise(
                x, weight, bias, list(self.pad), [0, 0], list(self.stride), list(self.dilation),
                self.group, attribute, scalars, "")
        return torch.ops.mkldnn._convolution_pointwise(
            x, weight, bias, list(self.pad), list(self.stride), list(self.dilation), self.group,
            attribute, scalars, "")

    def forward(self, *bottoms: torch.Tensor) -> torch.Tensor | tuple[torch.Tensor, ...]:
        if self._runs_winograd(bottoms[0]):
            transformed = self._winograd_weight()
            tops = tuple(winograd_conv2d(x, self.weight, self.bias, self.pad, transformed,
                                         self.activation_slope) for x in bottoms)
        elif self._runs_fused(bottoms[0]):
            tops = tuple(self._fused(x) for x in bottoms)
        else:
            tops = tuple(self._rectified(self._plain(x)) for x in bottoms)
        return tops[0] if len(tops) == 1 else tops

    def _plain(self, x: torch.Tensor) -> torch.Tensor:
        if self.transposed:
            return F.conv_transpose2d(x, self.weight, self.bias, self.stride, self.pad, 0,
                                      self.group, self.dilation)
        return F.conv2d(x, self.weight, self.bias, self.stride, self.pad, self.dilation, self.group)

    def _rectified(self, top: torch.Tensor) -> torch.Tensor:
        """The fused-in ReLU as the ReLU layer would apply it, where the kernel cannot."""
        return top if self.activation_slope is None else rectify(top, self.activation_slope)

    @staticmethod
    def weight_shape(in_channels, out_channels, kernel, group, transposed) -> tuple:
        """Caffe's weight blob: (C_out, C_in/g, kh, kw); (C_in, C_out/g, kh, kw) transposed."""
        return ((in_channels, out_channels // group) if transposed
                else (out_channels, in_channels // group)) + tuple(kernel)

    def extra_repr(self) -> str:
        kind = "deconv" if self.transposed else "conv"
        return (f"{kind} {self.in_channels}->{self.out_channels}, kernel={self.kernel}, "
                f"stride={self.stride}, pad={self.pad}, dilation={self.dilation}, "
                f"group={self.group}, bias={self.bias is not None}"
                + (", winograd" if self.winograd else "")
                + (f", fused ReLU {self.activation_slope}" if self.activation_slope is not None else ""))


def _per_axis(block, layer, name: str, stem: str, default: int) -> tuple:
    """(h, w) from `name` (one value or two) or from `stem_h` / `stem_w` (Caffe's rules)."""
    values = getattr(block, name)
    name_h, name_w = f"{stem}_h", f"{stem}_w"
    has_hw = block.has(name_h) or block.has(name_w)
    if has_hw and values:
        raise block.error(f"layer '{layer.name}': expected {name} or {name_h}/{name_w}, "
                          f"found both", name)
    if has_hw:
        h, w = getattr(block, name_h), getattr(block, name_w)
        if h is None or w is None:
            raise block.error(f"layer '{layer.name}': expected both {name_h} and {name_w}",
                              name_h if h is None else name_w)
        return (h, w)
    if not values:
        return (default, default)
    if len(values) > 2:
        raise block.error(f"layer '{layer.name}': expected 1 or 2 values of {name} for a "
                          f"2-D convolution, found {len(values)}", name)
    return (values[0], values[-1])


def _geometry(layer, block):
    if block.num_output is None:
        raise block.error(f"layer '{layer.name}' ({layer.type}): expected num_output, found none")
    # Caffe CHECKs these at setup; a zero would divide by zero in the shapes or the filler.
    expect_at_least(layer, block, ("num_output", "group", "stride", "stride_h", "stride_w",
                                   "dilation"))
    if block.axis != 1:
        raise block.error(f"layer '{layer.name}': expected axis 1 (channels), found {block.axis}",
                          "axis")
    kernel = _per_axis(block, layer, "kernel_size", "kernel", 0)
    if min(kernel) < 1:
        raise block.error(f"layer '{layer.name}' ({layer.type}): expected kernel_size, found none",
                          "kernel_size")
    stride = _per_axis(block, layer, "stride", "stride", 1)
    pad = _per_axis(block, layer, "pad", "pad", 0)
    dilation = block.dilation
    if len(dilation) > 2:
        raise block.error(f"layer '{layer.name}': expected 1 or 2 dilation values", "dilation")
    dilation = (dilation[0], dilation[-1]) if dilation else (1, 1)
    return kernel, stride, pad, dilation


def _build(layer, bottom_shapes, transposed: bool) -> Built:
    expect_bottoms(layer, bottom_shapes, 1, UNBOUNDED)
    expect_same_shapes(layer, bottom_shapes, "all bottoms (they share one set of weights)")
    if len(layer.tops) != len(layer.bottoms):
        raise layer.error(f"expected one top per bottom ({len(layer.bottoms)}), found "
                          f"{len(layer.tops)}", "top")
    block = layer.block("convolution_param")
    kernel, stride, pad, dilation = _geometry(layer, block)
    n, channels, height, width = bottom_shapes[0]
    group = block.group
    if channels % group or block.num_output % group:
        raise block.error(f"layer '{layer.name}': expected group to divide the input channels "
                          f"({channels}) and num_output ({block.num_output}), found {group}",
                          "group")
    weight = Convolution.weight_shape(channels, block.num_output, kernel, group, transposed)
    culprit = "num_output"
    if kernel[0] * kernel[1] > block.num_output:
        culprit = "kernel_size" if block.has("kernel_size") else "kernel_h"
    expect_parameters_fit(layer, block, culprit, weight)
    sides = []
    for size, k, s, p, d in zip((height, width), kernel, stride, pad, dilation):
        extent = d * (k - 1) + 1
        sides.append(s * (size - 1) + extent - 2 * p if transposed else (size + 2 * p - extent) // s + 1)
    if min(sides) < 1:
        raise layer.error(f"expected a positive output size, found {sides[0]} x {sides[1]} from "
                          f"input {height} x {width}")
    module = Convolution(channels, block.num_output, kernel, stride, pad, dilation, group,
                         block.bias_term, transposed)
    fill(module.weight, block.weight_filler, layer)
    if module.bias is not None:
        fill(module.bias, block.bias_filler, layer)
    top = (n, block.num_output, sides[0], sides[1])
    per_pixel = (channels // group) * kernel[0] * kernel[1] * block.num_output
    pixels = height * width if transposed else sides[0] * sides[1]
    macs = per_pixel * pixels * n * len(bottom_shapes)
    learnable = ("weight", "bias") if block.bias_term else ("weight",)
    return Built(module, [top] * len(layer.tops), learnable, macs)


@LAYERS.register("Convolution")
def build_convolution(layer: LayerSpec, bottom_shapes: list) -> Built:
    """Caffe Convolution (convolution_param)."""
    return _build(layer, bottom_shapes, transposed=False)


@LAYERS.register("Deconvolution")
def build_deconvolution(layer: LayerSpec, bottom_shapes: list) -> Built:
    """Caffe Deconvolution (convolution_param): the transpose of Convolution."""
    return _build(layer, bottom_shapes, transposed=True)
