"""Downsample benchmark: crl::downsample against pure-PyTorch formulations.

Case: a 1 x 1 x 384 x 1280 disparity (10 % NaN, as sparse ground truth) to each
level 1/2 ... 1/64 of the nets. Baselines, both exact (same NaN rule):
- dense matmul: the separable tent weights as dense Ht x Hb and Wt x Wb matrices (built once,
  outside the timing), out = Wy (v m) Wx^T / Wy m Wx^T with m the valid mask; autograd gives
  the backward;
- window gather (crl.ops.reference.downsample): every output gathers its whole 2-D window.
"""

import math

import torch

from crl.bench.common import Report
from crl.ops import downsample
from crl.ops import reference
from crl.ops.reference.downsample import _axis_taps

N, C, H, W = 1, 1, 384, 1280
NAN_FRACTION = 0.1


def tent_matrix(size_in, size_out):
    """size_out x size_in: row t holds output t's tent weights (clipped to the axis)."""
    index, weight = _axis_taps(size_in, size_out, "cpu")
    dense = torch.zeros(size_out, size_in, dtype=torch.float64)
    dense.scatter_add_(1, index, weight)
    return dense.float()


def dense_matmul(x, wy, wx):
    valid = ~torch.isnan(x)
    clean = torch.where(valid, x, torch.zeros_like(x))
    mask = valid.to(x.dtype)
    value_sum = wy @ clean @ wx.T
    valid_weight = wy @ mask @ wx.T
    nan_weight = wy @ (1 - mask) @ wx.T
    undefined = nan_weight > 0.5 * (1 + 64 * torch.finfo(x.dtype).eps) * valid_weight
    top = value_sum / torch.where(undefined, torch.ones_like(valid_weight), valid_weight)
    return torch.where(undefined, torch.full_like(top, math.nan), top)


def _forward_backward(fn, x, grad):
    x = x.detach().requires_grad_()
    fn(x).backward(grad)
    return x.grad


def run(report: Report) -> None:
    x = torch.randn(N, C, H, W)
    x[torch.rand_like(x) < NAN_FRACTION] = math.nan
    for level in range(1, 7):
        size = (H >> level, W >> level)
        wy, wx = tent_matrix(H, size[0]), tent_matrix(W, size[1])
        grad = torch.randn(N, C, *size)
        taps_y = 2 * math.ceil((H - 1) / (size[0] - 1)) + 1
        taps_x = 2 * math.ceil((W - 1) / (size[1] - 1)) + 1
        # Separable work: value, valid and NaN weight sums, a multiply-add each, vertically
        # over every input column and then horizontally per output.
        flops = 3 * 2 * N * C * size[0] * (taps_y * W + taps_x * size[1])
        in_bytes, out_bytes = x.numel() * 4, N * C * size[0] * size[1] * 4
        title = f"Downsample 1x1x{H}x{W} -> 1/{2 ** level} ({size[0]}x{size[1]})"
        baselines = {"dense matmul (torch)": lambda: dense_matmul(x, wy, wx),
                     "window gather (torch)": lambda: reference.downsample(x, size)}
        with torch.no_grad():
            report.compare(f"{title}, forward", lambda: downsample(x, size), baselines,
                           flops=flops, nbytes=in_bytes + out_bytes)
        report.compare(
            f"{title}, forward+backward",
            lambda: _forward_backward(lambda t: downsample(t, size), x, grad),
            {"dense matmul (torch)":
                 lambda: _forward_backward(lambda t: dense_matmul(t, wy, wx), x, grad),
             "window gather (torch)":
                 lambda: _forward_backward(lambda t: reference.downsample(t, size), x, grad)},
            # The backward redoes the weight sums and runs the transpose (2 more passes).
            flops=3 * flops, nbytes=3 * in_bytes + 2 * out_bytes)
