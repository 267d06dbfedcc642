"""Downsample: Caffe DispNet's "Downsample" layer, as `crl::downsample`, with a backward.

Align-corners mapping c(t) = t (Sb - 1) / (St - 1) per axis; separable tent weights
max(0, 1 - |i - c| / s), s = (Sb - 1) / (St - 1), over the taps round(c) +- ceil(s) clipped to
the image; top = weighted mean over the non-NaN taps, NaN when the NaN taps' weight exceeds half
the valid taps' (exact ties are not NaN). Values are not rescaled; equal sizes are the identity.
Where Caffe is undefined: St == 1 uses one tent over the whole axis, and upsampling (s < 1)
holds s at 1, i.e. bilinear interpolation with corners aligned. docs/conventions.md §2; csrc/downsample.h;
docs/ops_warp_downsample.md.

The backward (`crl::downsample_backward`; Caffe has none) is d top / d input for NaN-free
input; with NaN taps the mask is held constant, and NaN inputs and outputs pass no gradient.
"""

from collections.abc import Sequence

import torch
from torch import nn

from crl.ops import _extension  # noqa: F401  (registers torch.ops.crl.downsample)
from crl.ops._autocast import run_in_float32_under_autocast


def _size_pair(size) -> tuple[int, int]:
    if isinstance(size, int) or not isinstance(size, Sequence) or len(size) != 2:
        raise ValueError(f"crl.ops.downsample: argument 'size' must be a pair (height, width), "
                         f"got {size!r}")
    return size[0], size[1]


def downsample(input: torch.Tensor, size: Sequence[int]) -> torch.Tensor:
    """Resize input N x C x Hb x Wb to N x C x size[0] x size[1] (Caffe DispNet Downsample).

    NaN entries (invalid ground truth) are left out of each weighted mean. float32 / float64;
    float16 / bfloat16 accumulate in float32.
    """
    height, width = _size_pair(size)
    return torch.ops.crl.downsample(input, height, width)


@torch.library.register_fake("crl::downsample")
def _downsample_fake(input, height, width):
    torch._check(input.dim() == 4,
                 lambda: f"crl::downsample: argument 'input' must be N x C x H x W, got "
                         f"{input.dim()}-D")
    torch._check(height > 0 and width > 0,
                 lambda: f"crl::downsample: the output size must be positive, got "
                         f"{height} x {width}")
    return input.new_empty(input.shape[0], input.shape[1], height, width)


@torch.library.register_fake("crl::downsample_backward")
def _downsample_backward_fake(grad_output, input):
    return torch.empty_like(input, memory_format=torch.contiguous_format)


def _setup_context(ctx, inputs, output):
    ctx.save_for_backward(inputs[0])


def _backward(ctx, grad_output):
    (input,) = ctx.saved_tensors
    return torch.ops.crl.downsample_backward(grad_output, input), None, None


torch.library.register_autograd("crl::downsample", _backward, setup_context=_setup_context)
run_in_float32_under_autocast("crl::downsample")


class Downsample(nn.Module):
    """Caffe DispNet's Downsample layer; parameters as in its `downsample_param`.

    forward(input, reference=None): N x C x Hb x Wb -> N x C x Ht x Wt, where (Ht, Wt) is
    `reference`'s H x W when given (Caffe's second bottom), else (top_height, top_width).
    """

    def __init__(self, top_height: int = 0, top_width: int = 0):
        super().__init__()
        self.top_height = top_height
        self.top_width = top_width

    def forward(self, input: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        if reference is not None:
            return downsample(input, reference.shape[-2:])
        if self.top_height <= 0 or self.top_width <= 0:
            raise ValueError("Downsample: give a reference tensor, or top_height and top_width "
                             f"> 0 (got {self.top_height} x {self.top_width})")
        return downsample(input, (self.top_height, self.top_width))

    def extra_repr(self) -> str:
        return f"top_height={self.top_height}, top_width={self.top_width}"
