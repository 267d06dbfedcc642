"""Slow, obviously-correct Correlation1D (SPEC §2) in pure torch: tests and benchmarks only.

A direct transcription of the formula: zero-pad along x, then for every offset and every
window position add the channel sum of left * shifted right, and divide by k^2 C.
"""

import math

import torch
import torch.nn.functional as F


def correlation1d_geometry(channels, height, width, *, pad, kernel_size, max_displacement,
                           stride_1, stride_2, single_direction):
    """(D, H_out, W_out, shift) of Caffe's Correlation1D; o_d = (d + shift) * stride_2."""
    kernel_radius = (kernel_size - 1) // 2
    border = max_displacement + kernel_radius
    radius = max_displacement // stride_2
    if single_direction == 0:
        out_channels, shift = 2 * radius + 1, -radius
    else:
        # Caffe's x_shift: 0 for +1, -(r + 1) for -1 (the left-only volume skips offset 0).
        out_channels, shift = radius + 1, (0 if single_direction > 0 else -(radius + 1))
    out_width = math.ceil((width + 2 * pad - 2 * border) / stride_1)
    out_height = math.ceil((height - 2 * kernel_radius) / stride_1)
    return out_channels, out_height, out_width, shift


def correlation1d(left, right, *, pad=0, kernel_size=1, max_displacement=1, stride_1=1,
                  stride_2=1, single_direction=0):
    """left, right: N x C x H x W -> N x D x H_out x W_out, computed in the inputs' dtype."""
    n, channels, height, width = left.shape
    out_channels, out_height, out_width, shift = correlation1d_geometry(
        channels, height, width, pad=pad, kernel_size=kernel_size,
        max_displacement=max_displacement, stride_1=stride_1, stride_2=stride_2,
        single_direction=single_direction)
    # Extra zero columns on both sides so that every read, even one before the padded image
    # (single_direction -1 can reach -(r + 1) stride_2 < -max_displacement), is a plain slice.
    extra = (max_displacement // stride_2 + 1) * stride_2 + kernel_size
    left_p = F.pad(left, (pad + extra, pad + extra))
    right_p = F.pad(right, (pad + extra, pad + extra))
    out = left.new_zeros(n, out_channels, out_height, out_width)
    rows = (out_height - 1) * stride_1 + 1
    cols = (out_width - 1) * stride_1 + 1
    for d in range(out_channels):
        offset = (d + shift) * stride_2
        for j in range(kernel_size):
            for i in range(kernel_size):
                x0 = extra + max_displacement + i  # padded column of output x = 0's window
                a = left_p[:, :, j:j + rows:stride_1, x0:x0 + cols:stride_1]
                b = right_p[:, :, j:j + rows:stride_1, x0 + offset:x0 + offset + cols:stride_1]
                assert a.shape == b.shape == (n, channels, out_height, out_width)
                out[:, d] += (a * b).sum(1)
    return out / (kernel_size * kernel_size * channels)
