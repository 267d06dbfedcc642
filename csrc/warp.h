// Warp: CRL's "synthesized left image" (the release's Remap layer), left_s = Warp(right, pr_s1).
//
//   image      N x C x H x W
//   disparity  N x 1 x H x W   (positive, in pixels: left x matches right x - d, SPEC §1)
//   top        N x C x H x W   top(n,c,y,x) = (1-a) I(n,c,y,x0) + a I(n,c,y,x0+1)
//
// with p = x - d(n,y,x), x0 = floor(p), a = p - x0, and each tap outside [0, W-1] reading zero
// (no clamping, no renormalisation: grid_sample with zeros padding and align_corners=True).
// d top / d d = -(I(x0+1) - I(x0)) with the same zero taps; at integer p this is the slope of
// the segment [p, p+1], i.e. the right-hand derivative in p (floor is used, as grid_sample).
//
// This header holds the per-pixel math that the CPU loop (csrc/cpu/warp_kernel.cpp) and the
// CUDA kernels (csrc/cuda/warp_kernel.cu) both call, and the argument checks of warp.cpp.
#pragma once

#include <ATen/core/Tensor.h>

#include <cmath>
#include <cstdint>

#include "macros.h"

namespace crl {

// Where output column x samples its row: sets `left` to the left tap x0 = floor(x - d) and
// returns the fraction a = (x - d) - x0; the right tap is x0 + 1, and a tap outside [0, W-1]
// reads zero. The position is first clamped to [-2, W+1] (beyond it both taps are outside
// anyway, so the result is unchanged) with NaN sent to -2, which bounds x0 to [-2, W+1] and
// keeps the float -> int conversion defined for any disparity.
// Written so that the CPU row loop vectorises under GCC's default -ftrapping-math: plain
// compare-selects and a truncating conversion, no std::floor (floor(p) = trunc(p + 2) - 2 as
// p + 2 >= 0; rounding p + 2 costs at most half an ulp of W + 3, as x - d itself).
template <typename acc_t>
CRL_HOST_DEVICE CRL_INLINE acc_t warp_sample(acc_t column, acc_t disparity, acc_t width,
                                             int32_t& left) {
  acc_t position = column - disparity;
  position = position > acc_t(-2) ? position : acc_t(-2);  // NaN fails the test -> -2
  position = position < width + acc_t(1) ? position : width + acc_t(1);
  const acc_t shifted = position + acc_t(2);  // >= 0, so truncation is floor
  const int32_t whole = static_cast<int32_t>(shifted);
  left = whole - 2;
  return shifted - static_cast<acc_t>(whole);
}

// Argument checks shared by the CPU and CUDA entry points (defined in warp.cpp); they also
// bound W by 2^30 so that the 32-bit tap indices cannot overflow. `op` names the calling op
// in the messages, e.g. "crl::warp".
void check_warp_inputs(const char* op, const at::Tensor& image, const at::Tensor& disparity);
void check_warp_grad(const char* op, const at::Tensor& grad_output, const at::Tensor& image);

}  // namespace crl
