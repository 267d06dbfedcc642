// Winograd F(4x4, 3x3): a 3 x 3, stride-1 convolution computed tile by tile with 36
// multiplications per 4 x 4 outputs and input channel instead of 144 (Lavin & Gray,
// "Fast Algorithms for Convolutional Neural Networks", 2016), for the CPU inference path.
//
// With the interpolation points 0, 1, -1, 2, -2 and infinity:
//   U = G g G^T                 (per output and input channel; 6 x 6, done once per weight)
//   V = B^T d B                 (per 6 x 6 input tile, the tiles 4 apart)
//   Y = A^T (sum_c U . V) A     (4 x 4 outputs of the tile; the sum over c is 36 matrix products)
// The matrices are the standard ones (crl/ops/winograd.py holds G; these hold B^T and A^T as
// the row transforms below). In float32 the result differs from a direct convolution by about
// 1e-5 of the output's magnitude: F(4x4, 3x3) trades a little precision for 4x fewer products.
//
// Shapes:  input N x C x H x W (any memory layout; read as NHWC),
//          transformed_weight 36 x C x K (U, position-major: U[i * 6 + j][c][k]),
//          bias K or none  ->  output N x K x Ho x Wo in channels_last, Ho = H + 2 pad_h - 2,
//          Wo = W + 2 pad_w - 2 (zero padding, as conv2d's); with negative_slope s, each
//          output y becomes s y where y < 0 (the layer's leaky ReLU, fused).
#pragma once

#include <ATen/core/Tensor.h>

#include <optional>

#include "macros.h"

namespace crl {

// The six outputs of B^T z for one column z of a 6 x 6 tile (scalars, so that a loop over
// channels around it vectorises).
template <typename T>
CRL_INLINE void winograd_input_rows(T z0, T z1, T z2, T z3, T z4, T z5, T& r0, T& r1, T& r2, T& r3,
                                    T& r4, T& r5) {
  r0 = T(4) * z0 - T(5) * z2 + z4;
  r1 = -T(4) * (z1 + z2) + z3 + z4;
  r2 = T(4) * (z1 - z2) - z3 + z4;
  r3 = T(2) * (z3 - z1) - z2 + z4;
  r4 = T(2) * (z1 - z3) - z2 + z4;
  r5 = T(4) * z1 - T(5) * z3 + z5;
}

// The four outputs of A^T m for one column m of a 6 x 6 product.
template <typename T>
CRL_INLINE void winograd_output_rows(T m0, T m1, T m2, T m3, T m4, T m5, T& r0, T& r1, T& r2,
                                     T& r3) {
  const T a = m1 + m2, b = m1 - m2, c = m3 + m4, d = m3 - m4;
  r0 = m0 + a + c;
  r1 = b + T(2) * d;
  r2 = a + T(4) * c;
  r3 = b + T(8) * d + m5;
}

void check_winograd_arguments(const char* op, const at::Tensor& input,
                              const at::Tensor& transformed_weight,
                              const std::optional<at::Tensor>& bias, int64_t pad_h, int64_t pad_w);

}  // namespace crl
