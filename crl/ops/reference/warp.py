"""Slow, obviously correct Warp: the formula of docs/conventions.md §2 written with torch ops.

Tests and benchmarks only; the library uses `crl.ops.warp` (the C++ op).
"""

import torch


def warp(image: torch.Tensor, disparity: torch.Tensor) -> torch.Tensor:
    """Sample each row of `image` at x - d with linear interpolation along x.

    image: N x C x H x W; disparity: N x 1 x H x W (positive, in pixels).
    Returns N x C x H x W with
        top(n, c, y, x) = (1 - a) * I(n, c, y, x0) + a * I(n, c, y, x0 + 1),
    where p = x - d(n, y, x), x0 = floor(p), a = p - x0, and a tap outside
    [0, W-1] reads zero (CRL's Remap layer; grid_sample with zeros padding and
    align_corners=True). Autograd through this gives the right-hand derivative
    in p at integer p (floor is piecewise constant).
    """
    n, c, h, w = image.shape
    columns = torch.arange(w, dtype=image.dtype, device=image.device)
    position = columns - disparity[:, 0]  # N x H x W
    left = torch.floor(position)
    frac = position - left
    left = left.long()

    def tap(index):
        inside = (index >= 0) & (index <= w - 1)
        clamped = index.clamp(0, w - 1)[:, None].expand(n, c, h, w)
        return torch.gather(image, 3, clamped) * inside[:, None].to(image.dtype)

    return (1 - frac)[:, None] * tap(left) + frac[:, None] * tap(left + 1)
