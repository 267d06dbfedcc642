"""Correlation1D: DispNetC's 1-D cost volume (Caffe layer "Correlation1D"), as `crl::correlation1d`.

    top[n, d, y, x] = 1 / (k^2 C) * sum_{j, i < k} sum_c
        left[n, c, y s1 + j, X + i] * right[n, c, y s1 + j, X + i + o_d],   X = x s1 + md - pad

with o_d = (d + shift) * stride_2 and reads outside the image zero (Caffe pads along x only).
docs/conventions.md §2 and docs/ops.md give the sizes; csrc/correlation1d.h the C++ side. The backward
(`crl::correlation1d_backward`, which Caffe ships for CUDA only) is wired in with
`torch.library.register_autograd`; `register_fake` gives torch.compile / torch.export shapes.
"""

import torch
from torch import nn

from crl.ops import _extension  # noqa: F401  (registers torch.ops.crl.correlation1d)
from crl.ops._autocast import run_in_float32_under_autocast
from crl.ops.geometry import correlation1d_geometry

_PARAMS = ("pad", "kernel_size", "max_displacement", "stride_1", "stride_2", "single_direction")


def correlation1d(left: torch.Tensor, right: torch.Tensor, *, pad: int = 0, kernel_size: int = 1,
                  max_displacement: int = 1, stride_1: int = 1, stride_2: int = 1,
                  single_direction: int = 0) -> torch.Tensor:
    """Cost volume of two feature maps.

    left, right: N x C x H x W (float32 / float64; float16 / bfloat16 accumulate in float32).
    Returns N x D x H_out x W_out with D = 2 (max_displacement // stride_2) + 1, or
    max_displacement // stride_2 + 1 when single_direction is -1 or +1. With CRL's settings
    (pad 40, kernel_size 1, max_displacement 40) channel 40 - d matches disparity d.
    """
    return torch.ops.crl.correlation1d(left, right, pad, kernel_size, max_displacement,
                                       stride_1, stride_2, single_direction)


@torch.library.register_fake("crl::correlation1d")
def _correlation1d_fake(left, right, pad, kernel_size, max_displacement, stride_1, stride_2,
                        single_direction):
    # The C++ checks do not run on fake / meta tensors; repeat the ones shapes depend on.
    torch._check(left.dim() == 4 and left.shape == right.shape,
                 lambda: f"crl::correlation1d: 'left' and 'right' must be N x C x H x W of one "
                         f"shape, got {tuple(left.shape)} and {tuple(right.shape)}")
    torch._check(left.device == right.device and left.dtype == right.dtype,
                 lambda: f"crl::correlation1d: 'left' and 'right' must share device and dtype, "
                         f"got {left.device}/{left.dtype} and {right.device}/{right.dtype}")
    geometry = correlation1d_geometry(
        left.shape[2], left.shape[3], pad=pad, kernel_size=kernel_size,
        max_displacement=max_displacement, stride_1=stride_1, stride_2=stride_2,
        single_direction=single_direction)
    torch._check(geometry.out_height > 0 and geometry.out_width > 0,
                 lambda: f"crl::correlation1d: input {tuple(left.shape)} is too small")
    return left.new_empty(left.shape[0], geometry.out_channels, geometry.out_height,
                          geometry.out_width)


@torch.library.register_fake("crl::correlation1d_backward")
def _correlation1d_backward_fake(grad_output, left, right, pad, kernel_size, max_displacement,
                                 stride_1, stride_2, single_direction):
    return (torch.empty_like(left, memory_format=torch.contiguous_format),
            torch.empty_like(right, memory_format=torch.contiguous_format))


def _setup_context(ctx, inputs, output):
    left, right, *params = inputs
    ctx.save_for_backward(left, right)
    ctx.params = params


def _backward(ctx, grad_output):
    left, right = ctx.saved_tensors
    grad_left, grad_right = torch.ops.crl.correlation1d_backward(grad_output, left, right,
                                                                 *ctx.params)
    return (grad_left, grad_right) + (None,) * len(_PARAMS)


torch.library.register_autograd("crl::correlation1d", _backward, setup_context=_setup_context)
run_in_float32_under_autocast("crl::correlation1d")


class Correlation1D(nn.Module):
    """Caffe's Correlation1D layer; parameters as in its `correlation_param`.

    forward(left, right): N x C x H x W each -> N x D x H_out x W_out (see `correlation1d`).
    Only Caffe's default correlation_type MULTIPLY with do_abs false is implemented.
    """

    def __init__(self, pad: int = 0, kernel_size: int = 1, max_displacement: int = 1,
                 stride_1: int = 1, stride_2: int = 1, single_direction: int = 0):
        super().__init__()
        self.pad = pad
        self.kernel_size = kernel_size
        self.max_displacement = max_displacement
        self.stride_1 = stride_1
        self.stride_2 = stride_2
        self.single_direction = single_direction

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        return correlation1d(left, right, **{name: getattr(self, name) for name in _PARAMS})

    def extra_repr(self) -> str:
        return ", ".join(f"{name}={getattr(self, name)}" for name in _PARAMS)
