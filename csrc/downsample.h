// Downsample: Caffe DispNet's "Downsample" layer (dispflownet-release, downsample_layer.cu),
// the bilinear resize that pyramids sparse ground truth for the multi-scale losses and
// brings pr_s1 to each scale of DispResNet (SPEC §2), here with a backward Caffe never had.
//
//   input  N x C x Hb x Wb   ->   top  N x C x Ht x Wt
//
// Along each axis, output index t maps to the input position c(t) = t (Sb - 1) / (St - 1)
// (corners aligned) and reads the taps i within round(c) +- ceil(s), clipped to the image,
// with the tent weight max(0, 1 - |i - c| / s), s = (Sb - 1) / (St - 1). The 2-D weight is the
// product of the two axes' weights, and
//   top = sum(w v) / sum(w)   over the non-NaN taps, or NaN when
//   nan_weight / valid_weight > 0.5   (Caffe's test; NaN taps count in nan_weight only;
//                                      exact ties stay ties, see downsample_is_nan).
// Values are not rescaled. Equal sizes give the identity.
//
// Where Caffe is undefined this op chooses (and says so in docs/ops_warp_downsample.md):
// - St == 1 < Sb (Caffe divides by zero): one tent centred on the axis, c = (Sb - 1) / 2,
//   s = (Sb + 1) / 2, so that every input index contributes, the centre most;
// - upsampling, s < 1 (Caffe's tent is then narrower than the pixel spacing and leaves NaN
//   holes for s <= 1/2): s is held at 1, which is exact linear interpolation, i.e. bilinear
//   resizing with corners aligned; Sb == 1 broadcasts.
// The geometry is computed in double for every dtype (Caffe: float), so positions that are
// integers (e.g. identity axes) are exact.
//
// Backward (NaN-free input; with NaN taps the mask is held constant): d top / d v = w / sum(w)
// for each valid tap, 0 for NaN taps and for NaN outputs.
//
// This header holds the per-axis geometry and per-pixel combination that the CPU loops
// (csrc/cpu/downsample_kernel.cpp) and the CUDA kernels (csrc/cuda/downsample_kernel.cu)
// both call, and the argument checks of downsample.cpp.
#pragma once

#include <ATen/core/Tensor.h>

#include <cmath>
#include <cstdint>

#include "macros.h"

namespace crl {

// The geometry of one axis, resized from size_in to size_out.
struct DownsampleAxis {
  int64_t size_in;
  int64_t size_out;
  double scale;   // tent half-width s
  int64_t radius; // ceil(s): the taps of t are round(c(t)) +- radius
};

CRL_HOST_DEVICE CRL_INLINE DownsampleAxis downsample_axis(int64_t size_in, int64_t size_out) {
  double scale = 1.0;
  if (size_out == 1) {
    scale = size_in > 1 ? (size_in + 1) / 2.0 : 1.0;
  } else {
    const double step = static_cast<double>(size_in - 1) / static_cast<double>(size_out - 1);
    scale = step > 1.0 ? step : 1.0;
  }
  return DownsampleAxis{size_in, size_out, scale, static_cast<int64_t>(::ceil(scale))};
}

// c(t): the integer product first, so that c is exact whenever it is an integer.
CRL_HOST_DEVICE CRL_INLINE double downsample_centre(const DownsampleAxis& axis, int64_t t) {
  if (axis.size_out == 1) {
    return (axis.size_in - 1) / 2.0;
  }
  return static_cast<double>(t * (axis.size_in - 1)) / static_cast<double>(axis.size_out - 1);
}

CRL_HOST_DEVICE CRL_INLINE double downsample_tent(int64_t i, double centre, double scale) {
  const double w = 1.0 - ::fabs(static_cast<double>(i) - centre) / scale;
  return w > 0.0 ? w : 0.0;
}

// The taps of output index t, round(c) +- radius clipped to [0, size_in - 1], as [first, last].
// (round half up, as C's round() for c >= 0; every tap with a non-zero weight is inside.)
CRL_HOST_DEVICE CRL_INLINE void downsample_taps(const DownsampleAxis& axis, int64_t t,
                                                int64_t& first, int64_t& last) {
  const int64_t nearest = static_cast<int64_t>(::floor(downsample_centre(axis, t) + 0.5));
  first = nearest - axis.radius > 0 ? nearest - axis.radius : 0;
  last = nearest + axis.radius < axis.size_in - 1 ? nearest + axis.radius : axis.size_in - 1;
}

// The taps of output index t that carry weight: downsample_taps without the taps of weight 0
// at its ends (|i - c| >= s there), so that a tap the tent leaves out is not read at all and
// an inf there cannot turn the sum into NaN (0 * inf). The CPU tables and the CUDA kernels
// both sum over exactly these.
CRL_HOST_DEVICE CRL_INLINE void downsample_weighted_taps(const DownsampleAxis& axis, int64_t t,
                                                         int64_t& first, int64_t& last) {
  downsample_taps(axis, t, first, last);
  const double centre = downsample_centre(axis, t);
  while (first < last && downsample_tent(first, centre, axis.scale) == 0.0) ++first;
  while (last > first && downsample_tent(last, centre, axis.scale) == 0.0) --last;
}

// The weight with which output index t reads input index i (0 when i is not one of its taps).
CRL_HOST_DEVICE CRL_INLINE double downsample_weight(const DownsampleAxis& axis, int64_t t,
                                                    int64_t i) {
  int64_t first = 0, last = 0;
  downsample_taps(axis, t, first, last);
  return i < first || i > last ? 0.0 : downsample_tent(i, downsample_centre(axis, t), axis.scale);
}

// The output indices whose taps may include input index i, as [first, last]: a superset (one
// spare index each side against rounding); the tent weight is 0 for the extra ones. Used by
// the backward, which gathers instead of scattering.
CRL_HOST_DEVICE CRL_INLINE void downsample_sources(const DownsampleAxis& axis, int64_t i,
                                                   int64_t& first, int64_t& last) {
  first = 0;
  last = axis.size_out - 1;
  if (axis.size_out == 1 || axis.size_in == 1) {
    return;  // one output index, or every output reads the single input index
  }
  const double step =
      static_cast<double>(axis.size_in - 1) / static_cast<double>(axis.size_out - 1);
  const int64_t lo = static_cast<int64_t>(::floor((i - axis.scale) / step)) - 1;
  const int64_t hi = static_cast<int64_t>(::ceil((i + axis.scale) / step)) + 1;
  first = lo > 0 ? lo : 0;
  last = hi < axis.size_out - 1 ? hi : axis.size_out - 1;
}

// The output indices that read input index i with a non-zero weight, as [first, last] (the
// transpose of downsample_weighted_taps, for the backward's gathers).
CRL_HOST_DEVICE CRL_INLINE void downsample_weighted_sources(const DownsampleAxis& axis,
                                                            int64_t i, int64_t& first,
                                                            int64_t& last) {
  downsample_sources(axis, i, first, last);
  while (first < last && downsample_weight(axis, first, i) == 0.0) ++first;
  while (last > first && downsample_weight(axis, last, i) == 0.0) --last;
}

// Caffe's NaN test, nan_weight / valid_weight > 0.5, written as a product and with ties held
// as ties: the two sums are rounded differently by Caffe, by this op's separable passes and by
// its CUDA kernels, so a window whose NaN weight is exactly half the valid one (common at the
// borders, where the weights are symmetric) would otherwise come out NaN or not by rounding
// noise. A ratio within 64 ulps of 1/2 counts as 1/2 (not NaN). valid_weight == 0 < nan_weight
// is NaN, as in Caffe.
template <typename acc_t>
CRL_HOST_DEVICE CRL_INLINE bool downsample_is_nan(acc_t valid_weight, acc_t nan_weight) {
  constexpr acc_t kTie = acc_t(0.5) * (acc_t(1) + acc_t(64) * (sizeof(acc_t) == 4
                                                                   ? acc_t(1.1920929e-07)
                                                                   : acc_t(2.220446049250313e-16)));
  return nan_weight > kTie * valid_weight;
}

// The output value from the window's sums (Caffe's rule; 0 / 0 is NaN as in Caffe, though a
// window with no NaN always has a positive weight here).
template <typename acc_t>
CRL_HOST_DEVICE CRL_INLINE acc_t downsample_combine(acc_t value_sum, acc_t valid_weight,
                                                    acc_t nan_weight) {
  return downsample_is_nan(valid_weight, nan_weight) ? static_cast<acc_t>(NAN)
                                                     : value_sum / valid_weight;
}

// d top / d (w v) for the backward: 1 / valid_weight, or 0 where the output is NaN.
template <typename acc_t>
CRL_HOST_DEVICE CRL_INLINE acc_t downsample_grad_scale(acc_t valid_weight, acc_t nan_weight) {
  const bool defined = valid_weight > acc_t(0) && !downsample_is_nan(valid_weight, nan_weight);
  return defined ? acc_t(1) / valid_weight : acc_t(0);
}

// Argument checks shared by the CPU and CUDA entry points (defined in downsample.cpp). `op`
// names the calling op in the messages, e.g. "crl::downsample".
void check_downsample_input(const char* op, const at::Tensor& input, int64_t height,
                            int64_t width);
void check_downsample_grad(const char* op, const at::Tensor& grad_output,
                           const at::Tensor& input);

}  // namespace crl
