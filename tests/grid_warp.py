"""A view warp for data tests that does not depend on crl.ops (so the data tests check the
data alone): grid_sample with zeros padding and align_corners=True is docs/conventions.md §2's Warp."""

import torch
import torch.nn.functional as F


def warp_right_to_left(right, disparity):
    """right (3 x H x W) sampled at x - d, bilinear, zeros outside."""
    height, width = disparity.shape[-2:]
    xs = torch.arange(width, dtype=torch.float32)[None, :] - disparity[0]
    ys = torch.arange(height, dtype=torch.float32)[:, None].expand(height, width)
    grid = torch.stack((2 * xs / (width - 1) - 1, 2 * ys / (height - 1) - 1), dim=-1)[None]
    return F.grid_sample(right[None], grid, mode="bilinear", padding_mode="zeros", align_corners=True)[0]
