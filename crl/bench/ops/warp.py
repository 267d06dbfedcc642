"""Warp benchmark: crl::warp against torch.nn.functional.grid_sample.

Case: a 1 x 3 x 384 x 1280 image (KITTI size fitted to multiples of 64). grid_sample (bilinear, zeros padding,
align_corners=True) runs on the equivalent grid, built once outside the timing (x from
x - d, y on the pixel rows), so only the sampling and its backward are timed; its gradient
goes to the image and the grid. Two disparity fields:
- smooth: a disparity map's typical shape, 40 +- 25 px varying by under 0.3 px per pixel;
- random: uniform in [0, 100) per pixel, the worst case for locality (every row gathers).
"""

import torch
import torch.nn.functional as F

from crl.bench.common import Report
from crl.ops import warp

N, C, H, W = 1, 3, 384, 1280


def smooth_disparity():
    y, x = torch.meshgrid(torch.arange(H, dtype=torch.float32),
                          torch.arange(W, dtype=torch.float32), indexing="ij")
    return (40 + 25 * torch.sin(x / 97) * torch.cos(y / 61)).expand(N, 1, H, W).contiguous()


def random_disparity():
    return torch.rand(N, 1, H, W) * 100


def grid_for(disparity):
    """The grid_sample grid (align_corners=True) that samples x - d on row y."""
    x = torch.arange(W, dtype=torch.float32)
    y = torch.arange(H, dtype=torch.float32)
    gx = (x - disparity[:, 0]) / (W - 1) * 2 - 1
    gy = (y / (H - 1) * 2 - 1)[:, None].expand(N, H, W)
    return torch.stack([gx, gy], dim=-1)


def grid_sample_warp(image, grid):
    return F.grid_sample(image, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


def _ours_forward_backward(image, disparity, grad):
    image = image.detach().requires_grad_()
    disparity = disparity.detach().requires_grad_()
    warp(image, disparity).backward(grad)
    return image.grad, disparity.grad


def _grid_sample_forward_backward(image, grid, grad):
    image = image.detach().requires_grad_()
    grid = grid.detach().requires_grad_()
    grid_sample_warp(image, grid).backward(grad)
    # Compared with ours through the image gradient (the grid's is d / d grid, not d / d d).
    return (image.grad,)


def run(report: Report) -> None:
    image = torch.randn(N, C, H, W)
    grad = torch.randn(N, C, H, W)
    pixels = N * H * W
    # Forward: 2 multiply-adds per output; reads image + disparity, writes the output.
    forward_flops = 4 * C * pixels
    forward_bytes = (2 * C + 1) * pixels * 4
    for label, disparity in (("smooth", smooth_disparity()), ("random", random_disparity())):
        grid = grid_for(disparity)
        title = f"Warp 1x{C}x{H}x{W}, {label} disparity"
        with torch.no_grad():
            report.compare(f"{title}, forward", lambda: warp(image, disparity),
                           {"grid_sample (torch)": lambda: grid_sample_warp(image, grid)},
                           flops=forward_flops, nbytes=forward_bytes)
        # Backward: the slope (2 flops) and two scattered multiply-adds (4 flops) per output;
        # reads grad, image, disparity, writes both gradients.
        report.compare(f"{title}, forward+backward",
                       lambda: _ours_forward_backward(image, disparity, grad),
                       {"grid_sample (torch)":
                            lambda: _grid_sample_forward_backward(image, grid, grad)},
                       flops=forward_flops + 6 * C * pixels,
                       nbytes=forward_bytes + (3 * C + 2) * pixels * 4)
