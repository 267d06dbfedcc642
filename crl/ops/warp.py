"""Warp: CRL's synthesized view (the release's Remap layer), as `crl::warp`.

    top(n, c, y, x) = (1 - a) I(n, c, y, x0) + a I(n, c, y, x0 + 1),
    p = x - d(n, y, x),  x0 = floor(p),  a = p - x0,

with taps outside [0, W-1] reading zero (grid_sample with zeros padding and align_corners=True).
DispResNet's left_s = Warp(right, pr_s1). The backward (`crl::warp_backward`) gives gradients to
the image and to the disparity, wired in with `torch.library.register_autograd`;
`register_fake` gives torch.compile / torch.export shapes. C++ side: csrc/warp.h.
"""

import torch
from torch import nn

from crl.ops import _extension  # noqa: F401  (registers torch.ops.crl.warp)
from crl.ops._autocast import run_in_float32_under_autocast


def warp(image: torch.Tensor, disparity: torch.Tensor) -> torch.Tensor:
    """Sample each row of `image` at x - disparity, linearly along x.

    image: N x C x H x W; disparity: N x 1 x H x W, positive, in pixels (a left pixel x matches
    the right pixel x - d). Returns N x C x H x W. float32 / float64; float16 / bfloat16
    accumulate in float32. d top / d d at an integer position x - d is the right-hand
    derivative (the slope of the segment to the right of it).
    """
    return torch.ops.crl.warp(image, disparity)


@torch.library.register_fake("crl::warp")
def _warp_fake(image, disparity):
    torch._check(image.dim() == 4 and disparity.dim() == 4,
                 lambda: "crl::warp: image must be N x C x H x W and disparity N x 1 x H x W")
    return torch.empty_like(image, memory_format=torch.contiguous_format)


@torch.library.register_fake("crl::warp_backward")
def _warp_backward_fake(grad_output, image, disparity):
    return (torch.empty_like(image, memory_format=torch.contiguous_format),
            torch.empty_like(disparity, memory_format=torch.contiguous_format))


def _setup_context(ctx, inputs, output):
    image, disparity = inputs
    ctx.save_for_backward(image, disparity)


def _backward(ctx, grad_output):
    image, disparity = ctx.saved_tensors
    grad_image, grad_disparity = torch.ops.crl.warp_backward(grad_output, image, disparity)
    # One pass computes both; drop what autograd did not ask for.
    return (grad_image if ctx.needs_input_grad[0] else None,
            grad_disparity if ctx.needs_input_grad[1] else None)


torch.library.register_autograd("crl::warp", _backward, setup_context=_setup_context)
run_in_float32_under_autocast("crl::warp")


class Warp(nn.Module):
    """CRL's Warp layer (no parameters): forward(image, disparity) -> warped image.

    image N x C x H x W, disparity N x 1 x H x W -> N x C x H x W (see `warp`).
    """

    def forward(self, image: torch.Tensor, disparity: torch.Tensor) -> torch.Tensor:
        return warp(image, disparity)
