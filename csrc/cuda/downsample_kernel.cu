// CUDA implementation of crl::downsample and crl::downsample_backward (formula and degenerate
// cases: csrc/downsample.h, whose per-axis geometry, tent weights and NaN rule both this file
// and the CPU kernel call, so weights agree to the bit).
//
// Separable and gather-only, consecutive threads on consecutive columns (coalesced):
//   forward   1. vertical:   per (plane, yt, x)  value / valid / nan sums over the y taps
//             2. horizontal: per (plane, yt, xt) the same over the x taps, then Caffe's rule
//   backward  1. vertical + 2'. per (plane, yt, xt) the scaled gradient g / valid (0 at NaN)
//             3. per (plane, yt, x) gather of the x-transpose over the outputs reading x
//             4. per (plane, i, x)  gather of the y-transpose, 0 at NaN inputs
// No atomics: bitwise deterministic. Weights are recomputed per tap (a few flops in double)
// rather than read from tables, so nothing is copied to the device per call; the taps are
// those of downsample_weighted_taps / _sources, as in the CPU tables, so a tap of weight 0
// is never read (an inf there would give 0 * inf = NaN).
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/OpMathType.h>
#include <c10/cuda/CUDAException.h>
#include <c10/cuda/CUDAGuard.h>
#include <c10/cuda/CUDAStream.h>
#include <torch/library.h>

#include <algorithm>

#include "downsample.h"

namespace crl {
namespace {

constexpr int kThreads = 256;

int64_t blocks_for(int64_t n) {
  return std::min<int64_t>((n + kThreads - 1) / kThreads, int64_t(1) << 20);
}

#define CRL_GRID_STRIDE_LOOP(index, total)                                           \
  for (int64_t index = blockIdx.x * int64_t(blockDim.x) + threadIdx.x; index < (total); \
       index += int64_t(gridDim.x) * blockDim.x)

// Step 1: sums[0 / 1 / 2][plane, yt, x] = value / valid / nan sums over output row yt's taps.
template <typename scalar_t, typename acc_t>
__global__ void vertical_kernel(const scalar_t* __restrict__ input, acc_t* __restrict__ value,
                                acc_t* __restrict__ valid, acc_t* __restrict__ nan,
                                DownsampleAxis axis_y, int64_t width, int64_t total) {
  CRL_GRID_STRIDE_LOOP(index, total) {
    const int64_t x = index % width;
    const int64_t yt = (index / width) % axis_y.size_out;
    const int64_t plane = index / (width * axis_y.size_out);
    int64_t first = 0, last = 0;
    downsample_weighted_taps(axis_y, yt, first, last);
    const double centre = downsample_centre(axis_y, yt);
    const scalar_t* column = input + plane * axis_y.size_in * width + x;
    acc_t v_sum = acc_t(0), valid_sum = acc_t(0), nan_sum = acc_t(0);
    for (int64_t i = first; i <= last; ++i) {
      const acc_t w = static_cast<acc_t>(downsample_tent(i, centre, axis_y.scale));
      const acc_t v = static_cast<acc_t>(column[i * width]);
      if (v != v) {
        nan_sum += w;
      } else {
        v_sum += w * v;
        valid_sum += w;
      }
    }
    if (value != nullptr) value[index] = v_sum;
    valid[index] = valid_sum;
    nan[index] = nan_sum;
  }
}

// sum over output column xt's x taps of row[x] (row: one output row of a step-1 buffer).
template <typename acc_t>
__device__ __forceinline__ acc_t horizontal_sum(const acc_t* row, const DownsampleAxis& axis_x,
                                                int64_t xt) {
  int64_t first = 0, last = 0;
  downsample_weighted_taps(axis_x, xt, first, last);
  const double centre = downsample_centre(axis_x, xt);
  acc_t sum = acc_t(0);
  for (int64_t i = first; i <= last; ++i) {
    sum += static_cast<acc_t>(downsample_tent(i, centre, axis_x.scale)) * row[i];
  }
  return sum;
}

// Step 2: top[plane, yt, xt].
template <typename scalar_t, typename acc_t>
__global__ void combine_kernel(const acc_t* __restrict__ value, const acc_t* __restrict__ valid,
                               const acc_t* __restrict__ nan, scalar_t* __restrict__ top,
                               DownsampleAxis axis_x, int64_t total) {
  CRL_GRID_STRIDE_LOOP(index, total) {
    const int64_t xt = index % axis_x.size_out;
    const int64_t row = (index / axis_x.size_out) * axis_x.size_in;
    top[index] = static_cast<scalar_t>(
        downsample_combine(horizontal_sum(value + row, axis_x, xt),
                           horizontal_sum(valid + row, axis_x, xt),
                           horizontal_sum(nan + row, axis_x, xt)));
  }
}

// Step 2': scaled[plane, yt, xt] = grad_top / valid_weight, 0 where the output is NaN.
template <typename scalar_t, typename acc_t>
__global__ void scale_kernel(const scalar_t* __restrict__ grad_top,
                             const acc_t* __restrict__ valid, const acc_t* __restrict__ nan,
                             acc_t* __restrict__ scaled, DownsampleAxis axis_x, int64_t total) {
  CRL_GRID_STRIDE_LOOP(index, total) {
    const int64_t xt = index % axis_x.size_out;
    const int64_t row = (index / axis_x.size_out) * axis_x.size_in;
    scaled[index] = static_cast<acc_t>(grad_top[index]) *
                    downsample_grad_scale(horizontal_sum(valid + row, axis_x, xt),
                                          horizontal_sum(nan + row, axis_x, xt));
  }
}

// Steps 3 and 4 share this: out[..., i, ...] = sum over the outputs t reading input index i of
// tent(i, c(t)) src[..., t, ...]; `stride` separates consecutive t in src.
template <typename acc_t>
__device__ __forceinline__ acc_t transpose_sum(const acc_t* src, int64_t stride,
                                               const DownsampleAxis& axis, int64_t i) {
  int64_t first = 0, last = 0;
  downsample_weighted_sources(axis, i, first, last);
  acc_t sum = acc_t(0);
  for (int64_t t = first; t <= last; ++t) {
    sum += static_cast<acc_t>(downsample_weight(axis, t, i)) * src[t * stride];
  }
  return sum;
}

// Step 3: spread[plane, yt, x] = sum over xt of wx(xt, x) scaled[plane, yt, xt].
template <typename acc_t>
__global__ void spread_kernel(const acc_t* __restrict__ scaled, acc_t* __restrict__ spread,
                              DownsampleAxis axis_x, int64_t total) {
  CRL_GRID_STRIDE_LOOP(index, total) {
    const int64_t x = index % axis_x.size_in;
    const int64_t row = index / axis_x.size_in;
    spread[index] = transpose_sum(scaled + row * axis_x.size_out, 1, axis_x, x);
  }
}

// Step 4: grad_input[plane, i, x] = sum over yt of wy(yt, i) spread[plane, yt, x].
template <typename scalar_t, typename acc_t>
__global__ void gather_kernel(const acc_t* __restrict__ spread,
                              const scalar_t* __restrict__ input,
                              scalar_t* __restrict__ grad_input, DownsampleAxis axis_y,
                              int64_t width, int64_t total) {
  CRL_GRID_STRIDE_LOOP(index, total) {
    const int64_t x = index % width;
    const int64_t i = (index / width) % axis_y.size_in;
    const int64_t plane = index / (width * axis_y.size_in);
    const acc_t v = static_cast<acc_t>(input[index]);
    const acc_t sum =
        transpose_sum(spread + plane * axis_y.size_out * width + x, width, axis_y, i);
    grad_input[index] = static_cast<scalar_t>(v != v ? acc_t(0) : sum);
  }
}

#undef CRL_GRID_STRIDE_LOOP

at::Tensor downsample_cuda(const at::Tensor& input_arg, int64_t height, int64_t width) {
  constexpr const char* op = "crl::downsample";
  check_downsample_input(op, input_arg, height, width);
  const c10::cuda::CUDAGuard guard(input_arg.device());
  const at::Tensor input = input_arg.contiguous();
  at::Tensor top = at::empty({input.size(0), input.size(1), height, width}, input.options());
  if (top.numel() == 0) {
    return top;
  }
  const auto stream = c10::cuda::getCurrentCUDAStream();
  const DownsampleAxis axis_y = downsample_axis(input.size(2), height);
  const DownsampleAxis axis_x = downsample_axis(input.size(3), width);
  const int64_t planes = input.size(0) * input.size(1);
  AT_DISPATCH_FLOATING_TYPES_AND2(
      at::kHalf, at::kBFloat16, input.scalar_type(), "downsample_cuda", [&] {
        using acc_t = at::opmath_type<scalar_t>;
        const auto acc_dtype = c10::CppTypeToScalarType<acc_t>::value;
        // value / valid / nan sums of the vertical pass: 3 x planes x Ht x Wb.
        const int64_t count = planes * height * input.size(3);
        at::Tensor sums = at::empty({3, count}, input.options().dtype(acc_dtype));
        acc_t* value = sums.mutable_data_ptr<acc_t>();
        vertical_kernel<scalar_t, acc_t><<<blocks_for(count), kThreads, 0, stream>>>(
            input.const_data_ptr<scalar_t>(), value, value + count, value + 2 * count, axis_y,
            input.size(3), count);
        C10_CUDA_KERNEL_LAUNCH_CHECK();
        combine_kernel<scalar_t, acc_t><<<blocks_for(top.numel()), kThreads, 0, stream>>>(
            value, value + count, value + 2 * count, top.mutable_data_ptr<scalar_t>(), axis_x,
            top.numel());
        C10_CUDA_KERNEL_LAUNCH_CHECK();
      });
  return top;
}

at::Tensor downsample_backward_cuda(const at::Tensor& grad_output_arg,
                                    const at::Tensor& input_arg) {
  constexpr const char* op = "crl::downsample_backward";
  check_downsample_grad(op, grad_output_arg, input_arg);
  check_downsample_input(op, input_arg, grad_output_arg.size(2), grad_output_arg.size(3));
  const c10::cuda::CUDAGuard guard(input_arg.device());
  const at::Tensor grad_output = grad_output_arg.contiguous();
  const at::Tensor input = input_arg.contiguous();
  at::Tensor grad_input = at::empty_like(input, at::MemoryFormat::Contiguous);
  if (input.numel() == 0) {
    return grad_input;
  }
  const auto stream = c10::cuda::getCurrentCUDAStream();
  const int64_t height = grad_output.size(2), width = grad_output.size(3);
  const int64_t in_width = input.size(3);
  const DownsampleAxis axis_y = downsample_axis(input.size(2), height);
  const DownsampleAxis axis_x = downsample_axis(in_width, width);
  const int64_t planes = input.size(0) * input.size(1);
  AT_DISPATCH_FLOATING_TYPES_AND2(
      at::kHalf, at::kBFloat16, input.scalar_type(), "downsample_backward_cuda", [&] {
        using acc_t = at::opmath_type<scalar_t>;
        const auto options = input.options().dtype(c10::CppTypeToScalarType<acc_t>::value);
        const int64_t count = planes * height * in_width;  // planes x Ht x Wb
        // valid / nan sums, then the spread gradient (planes x Ht x Wb each), then the scaled
        // output gradient (planes x Ht x Wt).
        at::Tensor buffers = at::empty({3 * count + grad_output.numel()}, options);
        acc_t* valid = buffers.mutable_data_ptr<acc_t>();
        acc_t* nan = valid + count;
        acc_t* spread = nan + count;
        acc_t* scaled = spread + count;
        vertical_kernel<scalar_t, acc_t><<<blocks_for(count), kThreads, 0, stream>>>(
            input.const_data_ptr<scalar_t>(), nullptr, valid, nan, axis_y, in_width, count);
        C10_CUDA_KERNEL_LAUNCH_CHECK();
        scale_kernel<scalar_t, acc_t><<<blocks_for(grad_output.numel()), kThreads, 0, stream>>>(
            grad_output.const_data_ptr<scalar_t>(), valid, nan, scaled, axis_x,
            grad_output.numel());
        C10_CUDA_KERNEL_LAUNCH_CHECK();
        spread_kernel<acc_t><<<blocks_for(count), kThreads, 0, stream>>>(scaled, spread, axis_x,
                                                                         count);
        C10_CUDA_KERNEL_LAUNCH_CHECK();
        gather_kernel<scalar_t, acc_t><<<blocks_for(input.numel()), kThreads, 0, stream>>>(
            spread, input.const_data_ptr<scalar_t>(), grad_input.mutable_data_ptr<scalar_t>(),
            axis_y, in_width, input.numel());
        C10_CUDA_KERNEL_LAUNCH_CHECK();
      });
  return grad_input;
}

}  // namespace
}  // namespace crl

TORCH_LIBRARY_IMPL(crl, CUDA, m) {
  m.impl("downsample", &crl::downsample_cuda);
  m.impl("downsample_backward", &crl::downsample_backward_cuda);
}
