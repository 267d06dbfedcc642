"""Slow, obviously correct Downsample: Caffe DispNet's formula, one output pixel at a time.

Every output pixel gathers its whole (2 ry + 1) x (2 rx + 1) window at once and
sums tent weight x value directly, as Caffe's `DownsampleFeatures` kernel does,
so it shares nothing with the separable C++ kernel it checks. Tests and
benchmarks only; the library uses `crl.ops.downsample`.
"""

import math

import torch


def axis_geometry(size_in: int, size_out: int) -> tuple[list[float], float]:
    """Where output index t lands on the input axis, and how wide its tent is.

    Returns (centres, scale): centres[t] = t (size_in - 1) / (size_out - 1)
    (align corners, Caffe Downsample) and the tent half-width
    scale = max(1, (size_in - 1) / (size_out - 1)).
    Two cases Caffe leaves undefined (it divides by zero or leaves NaN holes):
    - size_out == 1 < size_in: one tent centred on the axis, half-width
      (size_in + 1) / 2, so every input index contributes (the centre most);
    - upsampling (scale < 1, including size_in == 1): the half-width is held at
      1 pixel, which is exact linear interpolation with corners aligned.
    """
    if size_out == 1 and size_in > 1:
        return [(size_in - 1) / 2.0], (size_in + 1) / 2.0
    if size_out == 1:
        return [0.0], 1.0
    centres = [t * (size_in - 1) / (size_out - 1) for t in range(size_out)]
    return centres, max(1.0, (size_in - 1) / (size_out - 1))


def _axis_taps(size_in, size_out, device):
    """Index and tent weight of every tap of every output index along one axis.

    Returns (index, weight), both size_out x K with K = 2 ceil(scale) + 1; taps
    outside [0, size_in - 1] get weight 0 (clipped) and index 0.
    """
    centres, scale = axis_geometry(size_in, size_out)
    radius = math.ceil(scale)
    centre = torch.tensor(centres, dtype=torch.float64, device=device)[:, None]
    offsets = torch.arange(-radius, radius + 1, device=device, dtype=torch.float64)
    index = torch.floor(centre + 0.5) + offsets  # round half up, as C's round() for x >= 0
    weight = (1 - (index - centre).abs() / scale).clamp(min=0)
    inside = (index >= 0) & (index <= size_in - 1)
    weight = torch.where(inside, weight, torch.zeros_like(weight))
    return torch.where(inside, index, torch.zeros_like(index)).long(), weight


def downsample(input: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Resize N x C x Hb x Wb to N x C x Ht x Wt, size = (Ht, Wt).

    top = sum(w v) / sum(w) over the non-NaN taps of the window, w the product
    of the two tent weights; NaN where nan_weight / valid_weight > 0.5, a ratio
    within 64 ulps of 1/2 counting as a tie (not NaN), as in csrc/downsample.h.
    Autograd through this gives the op's backward: the NaN mask is constant and
    NaN outputs pass no gradient.
    """
    height, width = size
    iy, wy = _axis_taps(input.shape[2], height, input.device)
    ix, wx = _axis_taps(input.shape[3], width, input.device)
    # values: N x C x Ht x Wt x Ky x Kx; weights: Ht x Wt x Ky x Kx.
    values = input[:, :, iy[:, None, :, None], ix[None, :, None, :]]
    weight = (wy[:, None, :, None] * wx[None, :, None, :]).to(input.dtype)
    is_nan = torch.isnan(values)
    clean = torch.where(is_nan, torch.zeros_like(values), values)
    value_sum = (clean * weight).sum((-2, -1))
    valid_weight = (weight * ~is_nan).sum((-2, -1))
    nan_weight = (weight * is_nan).sum((-2, -1))
    tie = 0.5 * (1 + 64 * torch.finfo(input.dtype).eps)
    undefined = nan_weight > tie * valid_weight
    # A safe denominator so that autograd passes 0, not NaN, through undefined outputs.
    top = value_sum / torch.where(undefined, torch.ones_like(valid_weight), valid_weight)
    return torch.where(undefined, torch.full_like(top, math.nan), top)
