"""Caffe's weight fillers (caffe/include/caffe/filler.hpp), drawing from torch's global RNG.

Fan-in and fan-out follow Caffe's blob arithmetic: fan_in = count / shape[0] and
fan_out = count / shape[1]. For a Convolution weight (C_out, C_in/g, kh, kw) that is
C_in/g * kh * kw; for a Deconvolution weight, which Caffe (and torch) store as
(C_in, C_out/g, kh, kw), fan_in is C_out/g * kh * kw, the "C_out k^2" of DispNet's release.
"""

import math

import torch

from crl.proto import LayerSpec, ParamBlock


def _fan(tensor: torch.Tensor, variance_norm: str) -> float:
    count = tensor.numel()
    fan_in = count / tensor.shape[0]
    fan_out = count / tensor.shape[1] if tensor.dim() > 1 else count
    return {"FAN_IN": fan_in, "FAN_OUT": fan_out, "AVERAGE": (fan_in + fan_out) / 2}[variance_norm]


def _bilinear(tensor: torch.Tensor) -> None:
    """Caffe BilinearFiller: the kernel of bilinear upsampling by the stride (FCN's deconv init)."""
    kernel_h, kernel_w = tensor.shape[-2:]
    f = math.ceil(kernel_w / 2)
    c = (2 * f - 1 - f % 2) / (2 * f)
    xs = 1 - (torch.arange(kernel_w, dtype=torch.float64) / f - c).abs()
    ys = 1 - (torch.arange(kernel_h, dtype=torch.float64) / f - c).abs()
    tensor.copy_((ys[:, None] * xs[None, :]).expand_as(tensor))


@torch.no_grad()
def fill(tensor: torch.Tensor, filler: ParamBlock, layer: LayerSpec) -> None:
    """Initialise `tensor` in place as Caffe's filler `filler` (a FillerParameter block) would."""
    kind = filler.type
    if filler.sparse >= 0 and kind != "gaussian":
        raise filler.error(f"layer '{layer.name}': expected sparse only with a gaussian filler, "
                           f"found it with {kind!r}", "sparse")
    if kind == "constant":
        tensor.fill_(filler.value)
    elif kind == "uniform":
        tensor.uniform_(filler.min, filler.max)
    elif kind == "gaussian":
        tensor.normal_(filler.mean, filler.std)
        if filler.sparse >= 0:
            # Caffe keeps each weight with probability sparse / num_outputs (shape[0]).
            keep = torch.rand_like(tensor) < filler.sparse / tensor.shape[0]
            tensor.mul_(keep)
    elif kind == "xavier":
        scale = math.sqrt(3.0 / _fan(tensor, filler.variance_norm))
        tensor.uniform_(-scale, scale)
    elif kind == "msra":
        tensor.normal_(0.0, math.sqrt(2.0 / _fan(tensor, filler.variance_norm)))
    elif kind == "bilinear":
        _bilinear(tensor)
    else:
        known = "constant, uniform, gaussian, xavier, msra, bilinear"
        raise filler.error(f"layer '{layer.name}': expected a filler type ({known}), "
                           f"found {kind!r}", "type")
