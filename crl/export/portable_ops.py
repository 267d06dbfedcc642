"""CRL's three custom ops written with standard PyTorch operators, for ONNX export.

ONNX has no Correlation1D, and its GridSample / Resize do not implement Caffe's Warp and
Downsample rules exactly, so an ONNX graph cannot call `crl::*`. These functions state the
same formulas (docs/conventions.md §2; csrc/<op>.h) with operators every ONNX runtime has: Slice, Mul,
ReduceMean, Concat (Correlation1D); Floor, GatherElements, Where (Warp); MatMul with two
constant tent matrices (Downsample). `export_onnx` swaps them in for the C++ ops with
`ExportedProgram.run_decompositions`, then hands the graph to torch.onnx.

Limits, said rather than hidden:
- correlation1d: only kernel_size 1 and stride_1 1 (CRL's and DispNetC's settings); any
  pad, max_displacement, stride_2 and single_direction.
- downsample: exact for finite inputs. Caffe leaves NaN taps out of the mean; a matrix
  product cannot, so a NaN input spreads over its footprint. Inference never feeds NaN
  (the op pyramids ground truth only in training).
"""

import torch
import torch.nn.functional as F

from crl.ops.geometry import correlation1d_geometry, downsample_tent_weights


def correlation1d(left: torch.Tensor, right: torch.Tensor, pad: int, kernel_size: int,
                  max_displacement: int, stride_1: int, stride_2: int,
                  single_direction: int) -> torch.Tensor:
    """left, right N x C x H x W -> N x D x H x (W + 2 pad - 2 max_displacement), as
    crl::correlation1d: channel c = mean over channels of left(x) * right(x + o_c)."""
    if kernel_size != 1 or stride_1 != 1:
        raise NotImplementedError(
            f"ONNX export of Correlation1D: expected kernel_size 1 and stride_1 1, found "
            f"kernel_size {kernel_size}, stride_1 {stride_1}")
    geometry = correlation1d_geometry(
        left.shape[-2], left.shape[-1], pad=pad, kernel_size=kernel_size,
        max_displacement=max_displacement, stride_1=stride_1, stride_2=stride_2,
        single_direction=single_direction)
    out_width = geometry.out_width
    # Zeros on both sides, wide enough that every read (window start X = x + md - pad, plus
    # offsets down to -(r + 1) stride_2) lands inside the padded rows.
    margin = pad + max_displacement + stride_2
    left_p, right_p = F.pad(left, (margin, margin)), F.pad(right, (margin, margin))
    start = max_displacement - pad + margin
    window = left_p[..., start:start + out_width]
    channels = []
    for c in range(geometry.out_channels):
        offset = geometry.offset(c)
        shifted = right_p[..., start + offset:start + offset + out_width]
        channels.append((window * shifted).mean(dim=1, keepdim=True))
    return torch.cat(channels, dim=1)


def warp(image: torch.Tensor, disparity: torch.Tensor) -> torch.Tensor:
    """image N x C x H x W, disparity N x 1 x H x W -> image(x - d), linear along x, taps
    outside [0, W - 1] read zero (as crl::warp)."""
    width = image.shape[-1]
    columns = torch.arange(width, dtype=disparity.dtype, device=disparity.device)
    source = columns - disparity
    left_tap = torch.floor(source)
    frac = (source - left_tap).expand_as(image)
    result = None
    for tap, weight in ((left_tap, 1 - frac), (left_tap + 1, frac)):
        inside = (tap >= 0) & (tap <= width - 1)
        index = tap.clamp(0, width - 1).long().expand_as(image)
        value = torch.where(inside.expand_as(image), torch.gather(image, 3, index), 0.0)
        result = value * weight if result is None else result + value * weight
    return result


def tent_matrix(size_in: int, size_out: int, dtype: torch.dtype,
                device: torch.device) -> torch.Tensor:
    """size_out x size_in weights of crl::downsample along one axis, rows summing to 1."""
    weight = downsample_tent_weights(size_in, size_out, device=device)
    return (weight / weight.sum(dim=1, keepdim=True)).to(dtype)


def downsample(input: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """input N x C x Hb x Wb -> N x C x height x width, Caffe Downsample for finite inputs:
    the separable tent filter as rows @ input @ columns^T."""
    if (height, width) == tuple(input.shape[-2:]):
        return input.clone()
    rows = tent_matrix(input.shape[-2], height, input.dtype, input.device)
    columns = tent_matrix(input.shape[-1], width, input.dtype, input.device)
    return torch.matmul(torch.matmul(rows, input), columns.transpose(0, 1))


def decompositions() -> dict:
    """{crl op overload: portable function}, for ExportedProgram.run_decompositions."""
    return {torch.ops.crl.correlation1d.default: correlation1d,
            torch.ops.crl.warp.default: warp,
            torch.ops.crl.downsample.default: downsample}
