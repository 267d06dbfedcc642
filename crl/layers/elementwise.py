"""Element-wise layers: ReLU, NegReLU, AbsVal, Power, Eltwise (shape-preserving)."""

import torch
import torch.nn as nn
import torch.nn.functional as F

from crl.layers.checks import UNBOUNDED, expect_bottoms, expect_same_shapes, expect_tops
from crl.layers.registry import LAYERS, Built
from crl.proto import LayerSpec


def rectify(x: torch.Tensor, negative_slope: float) -> torch.Tensor:
    """Caffe's ReLU of `x`: x for x > 0, negative_slope * x otherwise."""
    return F.relu(x) if negative_slope == 0.0 else F.leaky_relu(x, negative_slope)


class ReLU(nn.Module):
    """Caffe ReLU: top = x for x > 0, negative_slope * x otherwise (leaky when slope != 0).

    `absorbed` (crl.net.fuse.fuse_activations): the convolution before it applies it, and
    this layer passes its input through."""

    def __init__(self, negative_slope: float = 0.0):
        super().__init__()
        self.negative_slope = negative_slope
        self.absorbed = False

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x if self.absorbed else rectify(x, self.negative_slope)

    def extra_repr(self) -> str:
        return f"negative_slope={self.negative_slope}"


class NegReLU(nn.Module):
    """The CRL release's NegReLU: top = min(x, 0), i.e. x for x < 0 and `positive_slope` * x
    otherwise (`relu_param.negative_slope` is read as that slope, 0 by default)."""

    def __init__(self, positive_slope: float = 0.0):
        super().__init__()
        self.positive_slope = positive_slope

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.positive_slope == 0.0:
            return torch.clamp(x, max=0.0)
        return torch.where(x < 0, x, self.positive_slope * x)


class AbsVal(nn.Module):
    """Caffe AbsVal: top = |x|."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.abs()


class Power(nn.Module):
    """Caffe Power: top = (shift + scale * x) ^ power."""

    def __init__(self, power: float, scale: float, shift: float):
        super().__init__()
        self.power, self.scale, self.shift = power, scale, shift

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = x * self.scale if self.scale != 1.0 else x
        y = y + self.shift if self.shift != 0.0 else y
        return y if self.power == 1.0 else y.pow(self.power)

    def extra_repr(self) -> str:
        return f"power={self.power}, scale={self.scale}, shift={self.shift}"


class Eltwise(nn.Module):
    """Caffe Eltwise over K same-shape bottoms: SUM (sum_k coeff_k x_k), PROD, or MAX.

    A single bottom is allowed (the releases scale a blob with `operation: SUM coeff: c`).
    """

    def __init__(self, operation: str, coeffs: tuple):
        super().__init__()
        self.operation, self.coeffs = operation, tuple(coeffs)
        self.plain_sum = all(c == 1.0 for c in self.coeffs)

    def forward(self, *bottoms: torch.Tensor) -> torch.Tensor:
        if self.operation == "PROD":
            top = bottoms[0]
            for x in bottoms[1:]:
                top = top * x
            return top
        if self.operation == "MAX":
            top = bottoms[0]
            for x in bottoms[1:]:
                top = torch.maximum(top, x)
            return top
        if self.plain_sum:
            top = bottoms[0]
            for x in bottoms[1:]:
                top = top + x
            return top
        top = bottoms[0] * self.coeffs[0]
        for coeff, x in zip(self.coeffs[1:], bottoms[1:]):
            top = top + coeff * x
        return top

    def extra_repr(self) -> str:
        return f"{self.operation}, coeffs={self.coeffs}" if self.operation == "SUM" else self.operation


def _unary(layer, bottom_shapes):
    if len(bottom_shapes) != 1:
        raise layer.error(f"expected 1 bottom, found {len(bottom_shapes)}", "bottom")
    expect_tops(layer, 1)
    return [tuple(bottom_shapes[0])]


@LAYERS.register("ReLU")
def build_relu(layer: LayerSpec, bottom_shapes: list) -> Built:
    """Caffe ReLU (relu_param.negative_slope)."""
    return Built(ReLU(layer.block("relu_param").negative_slope), _unary(layer, bottom_shapes))


@LAYERS.register("NegReLU")
def build_neg_relu(layer: LayerSpec, bottom_shapes: list) -> Built:
    """CRL release NegReLU: min(x, 0)."""
    return Built(NegReLU(layer.block("relu_param").negative_slope), _unary(layer, bottom_shapes))


@LAYERS.register("AbsVal")
def build_abs_val(layer: LayerSpec, bottom_shapes: list) -> Built:
    """Caffe AbsVal."""
    return Built(AbsVal(), _unary(layer, bottom_shapes))


@LAYERS.register("Power")
def build_power(layer: LayerSpec, bottom_shapes: list) -> Built:
    """Caffe Power (power_param: power, scale, shift)."""
    block = layer.block("power_param")
    return Built(Power(block.power, block.scale, block.shift), _unary(layer, bottom_shapes))


@LAYERS.register("Eltwise")
def build_eltwise(layer: LayerSpec, bottom_shapes: list) -> Built:
    """Caffe Eltwise (eltwise_param: operation, coeff); coeff only with SUM, one per bottom."""
    expect_bottoms(layer, bottom_shapes, 1, UNBOUNDED)
    expect_tops(layer, 1)
    expect_same_shapes(layer, bottom_shapes)
    block = layer.block("eltwise_param")
    coeffs = block.coeff or [1.0] * len(bottom_shapes)
    if block.coeff and block.operation != "SUM":
        raise block.error(f"layer '{layer.name}': expected coeff only with operation SUM, found "
                          f"it with {block.operation}", "coeff")
    if len(coeffs) != len(bottom_shapes):
        raise block.error(f"layer '{layer.name}': expected one coeff per bottom "
                          f"({len(bottom_shapes)}), found {len(coeffs)}", "coeff")
    return Built(Eltwise(block.operation, coeffs), [tuple(bottom_shapes[0])])
