// Correlation1D: DispNetC's 1-D cost volume (Caffe layer "Correlation1D", dispflownet-release
// correlation_1d_layer.{cpp,cu}). SPEC §2.
//
//   left, right:  N x C x H x W        top: N x D x H_out x W_out
//   kr = (kernel_size - 1) / 2,  border = max_displacement + kr
//   W_out = ceil((W + 2 pad - 2 border) / stride_1),  H_out = ceil((H - 2 kr) / stride_1)
//   r = max_displacement / stride_2,  D = 2r + 1 (single_direction 0) or r + 1 (-1 / +1)
//   o_d = (d + shift) * stride_2,  shift = -r (0), 0 (+1), -(r + 1) (-1; Caffe's x_shift)
//   top[n, d, y, x] = 1 / (kernel_size^2 C) * sum_{j, i < kernel_size} sum_c
//       left(c, y s1 + j, X + i) * right(c, y s1 + j, X + i + o_d),   X = x s1 + max_displacement - pad
// in unpadded columns (Caffe pads x only, by `pad` zeros; every read outside [0, W) is zero).
//
// This header holds the per-element geometry that the CPU loops and the CUDA kernels share.
#pragma once

#include <cstdint>

#include "macros.h"

namespace crl {

// The layer parameters (Caffe's correlation_param names) and the derived geometry.
struct Correlation1DGeometry {
  int64_t pad, kernel_size, max_displacement, stride_1, stride_2, single_direction;
  int64_t channels, height, width;  // C, H, W of the inputs
  int64_t kernel_radius;            // kr
  int64_t radius;                   // r: offsets per side
  int64_t shift;                    // o_d = (d + shift) * stride_2
  int64_t out_channels;             // D
  int64_t out_height, out_width;    // H_out, W_out (<= 0 when the input is too small)
};

// Ceiling division for a numerator that may be <= 0 (then the result is <= 0, as Caffe's
// float ceil gives), with a positive denominator.
CRL_HOST_DEVICE CRL_INLINE int64_t correlation1d_ceil_div(int64_t num, int64_t den) {
  return num > 0 ? (num + den - 1) / den : -((-num) / den);
}

CRL_HOST_DEVICE CRL_INLINE Correlation1DGeometry make_correlation1d_geometry(
    int64_t channels, int64_t height, int64_t width, int64_t pad, int64_t kernel_size,
    int64_t max_displacement, int64_t stride_1, int64_t stride_2, int64_t single_direction) {
  Correlation1DGeometry g{};
  g.pad = pad;
  g.kernel_size = kernel_size;
  g.max_displacement = max_displacement;
  g.stride_1 = stride_1;
  g.stride_2 = stride_2;
  g.single_direction = single_direction;
  g.channels = channels;
  g.height = height;
  g.width = width;
  g.kernel_radius = (kernel_size - 1) / 2;
  g.radius = max_displacement / stride_2;
  // Caffe: neighborhood_grid_width = 2r + 1, or r + 1 for one direction; x_shift = -r,
  // 0 (+1) or -neighborhood_grid_width (-1), so the left-only volume skips offset zero.
  g.out_channels = single_direction == 0 ? 2 * g.radius + 1 : g.radius + 1;
  g.shift = single_direction == 0 ? -g.radius : (single_direction > 0 ? 0 : -(g.radius + 1));
  const int64_t border = max_displacement + g.kernel_radius;
  g.out_width = correlation1d_ceil_div(width + 2 * pad - 2 * border, stride_1);
  g.out_height = correlation1d_ceil_div(height - 2 * g.kernel_radius, stride_1);
  return g;
}

// Column offset o_d of output channel d (right column = left column + o_d).
CRL_HOST_DEVICE CRL_INLINE int64_t correlation1d_offset(const Correlation1DGeometry& g, int64_t d) {
  return (d + g.shift) * g.stride_2;
}

// First (unpadded) left column of the window of output column x; may be negative.
CRL_HOST_DEVICE CRL_INLINE int64_t correlation1d_window_x(const Correlation1DGeometry& g, int64_t x) {
  return x * g.stride_1 + g.max_displacement - g.pad;
}

// First input row of the window of output row y (Caffe pads no rows, so it is in range).
CRL_HOST_DEVICE CRL_INLINE int64_t correlation1d_window_y(const Correlation1DGeometry& g, int64_t y) {
  return y * g.stride_1;
}

// 1 / (kernel_size^2 C): Caffe divides each sum by sumelems = kernel_size^2 * channels.
CRL_HOST_DEVICE CRL_INLINE double correlation1d_scale(const Correlation1DGeometry& g) {
  return 1.0 / static_cast<double>(g.kernel_size * g.kernel_size * g.channels);
}

// The output rows whose windows contain input row `row`: y in [*first, *last] (empty when
// *first > *last). Lets the backward gather per input row, without atomics.
CRL_HOST_DEVICE CRL_INLINE void correlation1d_rows_using(const Correlation1DGeometry& g, int64_t row,
                                                         int64_t* first, int64_t* last) {
  // y s1 <= row <= y s1 + kernel_size - 1
  const int64_t lo = row - (g.kernel_size - 1);
  *first = lo > 0 ? (lo + g.stride_1 - 1) / g.stride_1 : 0;
  const int64_t hi = row / g.stride_1;
  *last = hi < g.out_height - 1 ? hi : g.out_height - 1;
}

}  // namespace crl

#include <ATen/ATen.h>

namespace crl {

// Validates the forward arguments (dims, matching N / C / H / W, dtype, device, parameter
// ranges, a non-empty output plane) and returns the geometry. Shared by the CPU and CUDA
// implementations; defined in correlation1d.cpp.
Correlation1DGeometry check_correlation1d_args(const char* op, const at::Tensor& left,
                                               const at::Tensor& right, int64_t pad,
                                               int64_t kernel_size, int64_t max_displacement,
                                               int64_t stride_1, int64_t stride_2,
                                               int64_t single_direction);

// As above, plus grad_output must be N x D x H_out x W_out like the forward's result.
Correlation1DGeometry check_correlation1d_backward_args(
    const at::Tensor& grad_output, const at::Tensor& left, const at::Tensor& right, int64_t pad,
    int64_t kernel_size, int64_t max_displacement, int64_t stride_1, int64_t stride_2,
    int64_t single_direction);

}  // namespace crl
