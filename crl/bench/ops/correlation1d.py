"""Correlation1D benchmark: crl::correlation1d against pure-PyTorch formulations.

Cases: CRL's cost volume (conv2 features of a 384 x 1280 pair: 1 x 128 x 96 x 320, pad 40,
max_displacement 40, kernel_size 1 -> 81 channels) and a DispNetC-like size
(1 x 256 x 96 x 312, 41 offsets: max_displacement 40, stride_2 2). Baselines, all exact:
- shift-and-multiply: one (left * shifted right).sum(channels) per offset;
- band matmul: rows as a batch, channels-last, x in tiles of 64 (the fastest of 16 ... 400
  here); each tile is one batched matmul
  against the right columns its band can reach, then the band is read off the tile's
  product with a strided view (the least wasteful pure-torch formulation we found).
"""

import torch
import torch.nn.functional as F

from crl.bench.common import Report
from crl.ops import correlation1d

CASES = [
    # (label, N, C, H, W, pad, max_displacement, stride_2)
    ("CRL 1x128x96x320 md40", 1, 128, 96, 320, 40, 40, 1),
    ("DispNetC-like 1x256x96x312 md40 s2=2", 1, 256, 96, 312, 40, 40, 2),
]


def shift_multiply(left, right, pad, max_displacement, stride_2):
    """Pure torch, kernel_size 1, stride_1 1: one shifted product per offset."""
    width = left.shape[-1]
    out_width = width + 2 * pad - 2 * max_displacement
    right_p = F.pad(right, (pad, pad))
    left_p = F.pad(left, (pad, pad))[..., max_displacement:max_displacement + out_width]
    radius = max_displacement // stride_2
    planes = []
    for d in range(2 * radius + 1):
        start = max_displacement + (d - radius) * stride_2
        planes.append((left_p * right_p[..., start:start + out_width]).mean(1))
    return torch.stack(planes, 1)


def band_matmul(left, right, pad, max_displacement, stride_2, tile=64):
    """Pure torch, kernel_size 1, stride_1 1: per-row batched matmuls over x tiles."""
    n, channels, height, width = left.shape
    out_width = width + 2 * pad - 2 * max_displacement
    radius = max_displacement // stride_2
    reach = 2 * radius * stride_2  # right columns a left column's band spans, minus one
    first = max_displacement - radius * stride_2  # first right column of output 0's band
    # Channels-last rows: (N H) x W x C, padded along x (Caffe pads x only).
    lt = F.pad(left, (pad, pad)).permute(0, 2, 3, 1).reshape(n * height, -1, channels)
    rt = F.pad(right, (pad, pad + tile)).permute(0, 2, 3, 1).reshape(n * height, -1, channels)
    tiles = []
    for x0 in range(0, out_width, tile):
        t = min(tile, out_width - x0)
        a = lt[:, max_displacement + x0:max_displacement + x0 + t]  # B x t x C
        b = rt[:, first + x0:first + x0 + t + reach]  # B x (t + reach) x C
        prod = torch.bmm(a, b.transpose(1, 2))  # B x t x (t + reach)
        # Row i of the band holds right columns i, i + s2, ..., i + 2 r s2 of the product.
        band = prod.as_strided((prod.shape[0], t, 2 * radius + 1),
                               (prod.stride(0), prod.stride(1) + 1, stride_2))
        tiles.append(band)
    out = torch.cat(tiles, 1) / channels  # B x W_out x D
    return out.reshape(n, height, out_width, -1).permute(0, 3, 1, 2)


def _forward_and_backward(fn, left, right, grad):
    left = left.detach().requires_grad_()
    right = right.detach().requires_grad_()
    fn(left, right).backward(grad)
    return left.grad, right.grad


def run(report: Report) -> None:
    for label, n, c, h, w, pad, md, s2 in CASES:
        left = torch.randn(n, c, h, w)
        right = torch.randn(n, c, h, w)
        params = dict(pad=pad, kernel_size=1, max_displacement=md, stride_2=s2)

        def ours(l, r):
            return correlation1d(l, r, **params)

        def shift(l, r):
            return shift_multiply(l, r, pad, md, s2)

        def band(l, r):
            return band_matmul(l, r, pad, md, s2)

        out = ours(left, right)
        grad = torch.randn_like(out)
        volume = out.numel()
        flops = 2 * c * volume
        in_bytes = 2 * left.numel() * 4
        with torch.no_grad():
            report.compare(
                f"Correlation1D forward, {label}",
                lambda: ours(left, right),
                {"band matmul (torch)": lambda: band(left, right),
                 "shift-and-multiply (torch)": lambda: shift(left, right)},
                flops=flops, nbytes=in_bytes + volume * 4)
        # Forward + backward: 3 x the flops; reads inputs twice and grad_output, writes both
        # gradients and the output.
        report.compare(
            f"Correlation1D forward+backward, {label}",
            lambda: _forward_and_backward(ours, left, right, grad),
            {"band matmul (torch)": lambda: _forward_and_backward(band, left, right, grad),
             "shift-and-multiply (torch)":
                 lambda: _forward_and_backward(shift, left, right, grad)},
            flops=3 * flops, nbytes=3 * in_bytes + 2 * volume * 4)
