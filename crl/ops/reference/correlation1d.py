"""Slow, obviously-correct Correlation1D (docs/conventions.md §2) in pure torch: tests and benchmarks only.

A direct transcription of the formula: zero-pad along x, then for every offset and every
window position add the channel sum of left * shifted right, and divide by k^2 C.
"""

import torch
import torch.nn.functional as F


def correlation1d(left: torch.Tensor, right: torch.Tensor, *, pad: int = 0, kernel_size: int = 1,
                  max_displacement: int = 1, stride_1: int = 1, stride_2: int = 1,
                  single_direction: int = 0) -> torch.Tensor:
    """left, right: N x C x H x W -> N x D x H_out x W_out, computed in the inputs' dtype."""
    n, channels, height, width = left.shape
    # Window centres: every position whose window and whole reach of offsets fit the padded
    # image (Caffe's border = max_displacement + kernel radius), every stride_1-th one.
    kernel_radius = (kernel_size - 1) // 2
    border = max_displacement + kernel_radius
    out_width = len(range(border, width + 2 * pad - border, stride_1))
    out_height = len(range(kernel_radius, height - kernel_radius, stride_1))
    # The offsets, in channel order: -r .. r, 0 .. r, or -(r + 1) .. -1 (Caffe's x_shift for
    # single_direction -1 skips offset 0), times stride_2.
    radius = max_displacement // stride_2
    steps = {0: range(-radius, radius + 1), 1: range(0, radius + 1),
             -1: range(-(radius + 1), 0)}[single_direction]
    offsets = [step * stride_2 for step in steps]
    # Extra zero columns on both sides so that every read, even one before the padded image
    # (single_direction -1 can reach -(r + 1) stride_2 < -max_displacement), is a plain slice.
    extra = (max_displacement // stride_2 + 1) * stride_2 + kernel_size
    left_p = F.pad(left, (pad + extra, pad + extra))
    right_p = F.pad(right, (pad + extra, pad + extra))
    out = left.new_zeros(n, len(offsets), out_height, out_width)
    rows = (out_height - 1) * stride_1 + 1
    cols = (out_width - 1) * stride_1 + 1
    for d, offset in enumerate(offsets):
        for j in range(kernel_size):
            for i in range(kernel_size):
                x0 = extra + max_displacement + i  # padded column of output x = 0's window
                a = left_p[:, :, j:j + rows:stride_1, x0:x0 + cols:stride_1]
                b = right_p[:, :, j:j + rows:stride_1, x0 + offset:x0 + offset + cols:stride_1]
                assert a.shape == b.shape == (n, channels, out_height, out_width)
                out[:, d] += (a * b).sum(1)
    return out / (kernel_size * kernel_size * channels)
