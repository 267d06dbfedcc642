"""The geometry of the custom ops, written once for the library: Correlation1D's output size and
offsets, Downsample's per-axis tent weights (docs/conventions.md §2). The C++ side has its own copy in
csrc/<op>.h, which the kernels share; this one serves the fake kernels, the layer adapters
(crl/layers) and the ONNX decompositions (crl/export/portable_ops.py). The slow references in
crl/ops/reference share nothing with either, on purpose.

Plain integer arithmetic, so the sizes work for the symbolic shapes of torch.export too.
"""

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class Correlation1DGeometry:
    """Caffe's Correlation1D sizes (csrc/correlation1d.h):

    kernel_radius = (kernel_size - 1) // 2, border = max_displacement + kernel_radius,
    out_width = ceil((W + 2 pad - 2 border) / stride_1), out_height = ceil((H - 2 kernel_radius)
    / stride_1) (either is <= 0 when the input is too small), out_channels D = 2 r + 1, or r + 1
    for a single direction, r = max_displacement // stride_2; channel d compares left column
    X with right column X + offset(d), offset(d) = (d + shift) stride_2.
    """

    out_channels: int
    out_height: int
    out_width: int
    shift: int
    stride_2: int

    def offset(self, d: int) -> int:
        """Column offset of output channel d: right column = left column + offset(d)."""
        return (d + self.shift) * self.stride_2


def _ceil_div(num: int, den: int) -> int:
    """ceil(num / den) for den > 0 and any num (also a SymInt)."""
    return -((-num) // den)


def correlation1d_geometry(height: int, width: int, *, pad: int, kernel_size: int,
                           max_displacement: int, stride_1: int, stride_2: int,
                           single_direction: int) -> Correlation1DGeometry:
    """The Correlation1D geometry for an input of H x W (Caffe's correlation_param names)."""
    kernel_radius = (kernel_size - 1) // 2
    border = max_displacement + kernel_radius
    radius = max_displacement // stride_2
    if single_direction == 0:
        out_channels, shift = 2 * radius + 1, -radius
    else:
        # Caffe's x_shift: 0 for +1, -(r + 1) for -1 (the left-only volume skips offset 0).
        out_channels, shift = radius + 1, (0 if single_direction > 0 else -(radius + 1))
    return Correlation1DGeometry(
        out_channels=out_channels,
        out_height=_ceil_div(height - 2 * kernel_radius, stride_1),
        out_width=_ceil_div(width + 2 * pad - 2 * border, stride_1),
        shift=shift, stride_2=stride_2)


def downsample_tent_weights(size_in: int, size_out: int,
                            device: torch.device | None = None) -> torch.Tensor:
    """size_out x size_in float64 tent weights of Downsample along one axis (csrc/downsample.h):

    centre c(t) = t (Sb - 1) / (St - 1) (corners aligned), half-width s = max((Sb - 1) / (St - 1),
    1) (held at 1 when upsampling), weight max(0, 1 - |i - c| / s); a single output index
    centres one tent of half-width (Sb + 1) / 2 on the axis. Every tap of non-zero weight lies
    within round(c) +- ceil(s), the window the kernels read. Rows are not normalised.
    """
    if size_out == 1:
        scale = (size_in + 1) / 2.0 if size_in > 1 else 1.0
        centre = torch.full((1,), (size_in - 1) / 2.0, dtype=torch.float64, device=device)
    else:
        scale = max((size_in - 1) / (size_out - 1), 1.0)
        # The integer product first, so integer centres are exact (as the C++ geometry).
        centre = (torch.arange(size_out, dtype=torch.float64, device=device) * (size_in - 1)
                  / (size_out - 1))
    taps = torch.arange(size_in, dtype=torch.float64, device=device)
    return (1.0 - (taps[None, :] - centre[:, None]).abs() / scale).clamp(min=0.0)
