// CUDA implementation of crl::warp and crl::warp_backward (formula: csrc/warp.h; the per-pixel
// math is warp_sample, shared with the CPU loop).
//
// Forward: one thread per output element, consecutive threads on consecutive x (coalesced).
// Backward, without atomics and bitwise deterministic:
// - grad_disparity is a gather: one thread per (n, y, x) sums over the C channels;
// - grad_image is a scatter within a row: one block per (n, c, y) row stages the row's
//   gradient and samples in shared memory (all threads), then one thread adds them into a
//   shared accumulator in column order, the same order as the CPU kernel, and the block writes
//   the row out. Rows run in parallel; a row's scatter is serial but touches shared memory only.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/OpMathType.h>
#include <c10/cuda/CUDAStream.h>
#include <c10/cuda/CUDAException.h>
#include <c10/cuda/CUDAGuard.h>
#include <torch/library.h>

#include <algorithm>
#include <limits>

#include "warp.h"

namespace crl {
namespace {

constexpr int kThreads = 256;

int64_t blocks_for(int64_t n) {
  return std::min<int64_t>((n + kThreads - 1) / kThreads, int64_t(1) << 20);
}

// image(n, c, y, i) or 0 outside [0, W-1]; `row` points at (n, c, y, 0).
template <typename scalar_t, typename acc_t>
__device__ __forceinline__ acc_t tap(const scalar_t* row, int32_t i, int64_t width) {
  return i >= 0 && i < width ? static_cast<acc_t>(row[i]) : acc_t(0);
}

template <typename scalar_t>
__global__ void warp_forward_kernel(const scalar_t* __restrict__ image,
                                    const scalar_t* __restrict__ disparity,
                                    scalar_t* __restrict__ top, int64_t channels, int64_t height,
                                    int64_t width, int64_t total) {
  using acc_t = at::opmath_type<scalar_t>;
  for (int64_t index = blockIdx.x * int64_t(blockDim.x) + threadIdx.x; index < total;
       index += int64_t(gridDim.x) * blockDim.x) {
    const int64_t x = index % width;
    const int64_t y = (index / width) % height;
    const int64_t n = index / (width * height * channels);
    int32_t left = 0;
    const acc_t frac = warp_sample<acc_t>(
        static_cast<acc_t>(x), static_cast<acc_t>(disparity[(n * height + y) * width + x]),
        static_cast<acc_t>(width), left);
    const scalar_t* row = image + (index - x);
    top[index] = static_cast<scalar_t>((acc_t(1) - frac) * tap<scalar_t, acc_t>(row, left, width) +
                                       frac * tap<scalar_t, acc_t>(row, left + 1, width));
  }
}

template <typename scalar_t>
__global__ void warp_grad_disparity_kernel(const scalar_t* __restrict__ grad_top,
                                           const scalar_t* __restrict__ image,
                                           const scalar_t* __restrict__ disparity,
                                           scalar_t* __restrict__ grad_disparity,
                                           int64_t channels, int64_t height, int64_t width,
                                           int64_t total) {
  using acc_t = at::opmath_type<scalar_t>;
  const int64_t plane = height * width;
  for (int64_t index = blockIdx.x * int64_t(blockDim.x) + threadIdx.x; index < total;
       index += int64_t(gridDim.x) * blockDim.x) {
    const int64_t x = index % width;
    const int64_t n = index / plane;
    const int64_t row_offset = index - x - n * plane;  // y * W
    int32_t left = 0;
    warp_sample<acc_t>(static_cast<acc_t>(x), static_cast<acc_t>(disparity[index]),
                       static_cast<acc_t>(width), left);
    acc_t sum = acc_t(0);
    for (int64_t c = 0; c < channels; ++c) {
      const int64_t offset = (n * channels + c) * plane + row_offset;
      const scalar_t* row = image + offset;
      // d top / d d = -(I(x0 + 1) - I(x0)).
      sum += static_cast<acc_t>(grad_top[offset + x]) *
             (tap<scalar_t, acc_t>(row, left, width) - tap<scalar_t, acc_t>(row, left + 1, width));
    }
    grad_disparity[index] = static_cast<scalar_t>(sum);
  }
}

// Shared memory layout per block: accumulator [W + 2] (index x0 + 1, x0 in [-1, W-1] after
// dropping taps outside), then gradient [W], left taps [W] and fractions [W].
template <typename acc_t>
size_t grad_image_shared_bytes(int64_t width) {
  return sizeof(acc_t) * (3 * width + 2) + sizeof(int32_t) * width;
}

template <typename scalar_t>
__global__ void warp_grad_image_kernel(const scalar_t* __restrict__ grad_top,
                                       const scalar_t* __restrict__ disparity,
                                       scalar_t* __restrict__ grad_image, int64_t channels,
                                       int64_t height, int64_t width) {
  using acc_t = at::opmath_type<scalar_t>;
  extern __shared__ unsigned char shared_bytes[];
  acc_t* accumulator = reinterpret_cast<acc_t*>(shared_bytes);
  acc_t* grad = accumulator + width + 2;
  acc_t* frac = grad + width;
  int32_t* left = reinterpret_cast<int32_t*>(frac + width);

  const int64_t row = blockIdx.x;  // (n * C + c) * H + y
  const int64_t y = row % height;
  const int64_t n = row / (height * channels);
  const scalar_t* g = grad_top + row * width;
  const scalar_t* d = disparity + (n * height + y) * width;
  for (int64_t x = threadIdx.x; x < width; x += blockDim.x) {
    grad[x] = static_cast<acc_t>(g[x]);
    int32_t l = 0;
    frac[x] = warp_sample<acc_t>(static_cast<acc_t>(x), static_cast<acc_t>(d[x]),
                                 static_cast<acc_t>(width), l);
    left[x] = l;
  }
  for (int64_t x = threadIdx.x; x < width + 2; x += blockDim.x) {
    accumulator[x] = acc_t(0);
  }
  __syncthreads();
  if (threadIdx.x == 0) {
    for (int64_t x = 0; x < width; ++x) {
      // Taps outside [0, W-1] read zero, so their gradient is dropped; x0 in [-2, W+1].
      const int32_t l = left[x];
      if (l >= -1 && l <= width - 1) {
        if (l >= 0) accumulator[l + 1] += (acc_t(1) - frac[x]) * grad[x];
        accumulator[l + 2] += frac[x] * grad[x];
      }
    }
  }
  __syncthreads();
  scalar_t* out = grad_image + row * width;
  for (int64_t x = threadIdx.x; x < width; x += blockDim.x) {
    out[x] = static_cast<scalar_t>(accumulator[x + 1]);
  }
}

at::Tensor warp_cuda(const at::Tensor& image_arg, const at::Tensor& disparity_arg) {
  constexpr const char* op = "crl::warp";
  check_warp_inputs(op, image_arg, disparity_arg);
  const c10::cuda::CUDAGuard guard(image_arg.device());
  const at::Tensor image = image_arg.contiguous();
  const at::Tensor disparity = disparity_arg.contiguous();
  at::Tensor top = at::empty_like(image, at::MemoryFormat::Contiguous);
  const int64_t total = top.numel();
  if (total == 0) {
    return top;
  }
  const auto stream = c10::cuda::getCurrentCUDAStream();
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, image.scalar_type(), "warp_cuda", [&] {
    warp_forward_kernel<scalar_t><<<blocks_for(total), kThreads, 0, stream>>>(
        image.const_data_ptr<scalar_t>(), disparity.const_data_ptr<scalar_t>(),
        top.mutable_data_ptr<scalar_t>(), image.size(1), image.size(2), image.size(3), total);
    C10_CUDA_KERNEL_LAUNCH_CHECK();
  });
  return top;
}

std::tuple<at::Tensor, at::Tensor> warp_backward_cuda(const at::Tensor& grad_output_arg,
                                                      const at::Tensor& image_arg,
                                                      const at::Tensor& disparity_arg) {
  constexpr const char* op = "crl::warp_backward";
  check_warp_inputs(op, image_arg, disparity_arg);
  check_warp_grad(op, grad_output_arg, image_arg);
  const c10::cuda::CUDAGuard guard(image_arg.device());
  const at::Tensor grad_output = grad_output_arg.contiguous();
  const at::Tensor image = image_arg.contiguous();
  const at::Tensor disparity = disparity_arg.contiguous();
  at::Tensor grad_image = at::empty_like(image, at::MemoryFormat::Contiguous);
  at::Tensor grad_disparity = at::zeros_like(disparity, at::MemoryFormat::Contiguous);
  if (image.numel() == 0) {
    return {grad_image, grad_disparity};
  }
  const int64_t channels = image.size(1), height = image.size(2), width = image.size(3);
  const auto stream = c10::cuda::getCurrentCUDAStream();
  AT_DISPATCH_FLOATING_TYPES_AND2(
      at::kHalf, at::kBFloat16, image.scalar_type(), "warp_backward_cuda", [&] {
        using acc_t = at::opmath_type<scalar_t>;
        const int64_t pixels = disparity.numel();
        warp_grad_disparity_kernel<scalar_t><<<blocks_for(pixels), kThreads, 0, stream>>>(
            grad_output.const_data_ptr<scalar_t>(), image.const_data_ptr<scalar_t>(),
            disparity.const_data_ptr<scalar_t>(), grad_disparity.mutable_data_ptr<scalar_t>(),
            channels, height, width, pixels);
        C10_CUDA_KERNEL_LAUNCH_CHECK();

        const size_t shared = grad_image_shared_bytes<acc_t>(width);
        const int device = image.device().index();
        int shared_optin = 0;
        C10_CUDA_CHECK(cudaDeviceGetAttribute(&shared_optin,
                                              cudaDevAttrMaxSharedMemoryPerBlockOptin, device));
        TORCH_CHECK(shared <= static_cast<size_t>(shared_optin), op,
                    ": argument 'image' is too wide for the CUDA backward (W = ", width,
                    " needs ", shared, " bytes of shared memory per block, the device has ",
                    shared_optin, ")");
        if (shared > 48 * 1024) {
          C10_CUDA_CHECK(cudaFuncSetAttribute(warp_grad_image_kernel<scalar_t>,
                                              cudaFuncAttributeMaxDynamicSharedMemorySize,
                                              static_cast<int>(shared)));
        }
        const int64_t rows = image.size(0) * channels * height;
        TORCH_CHECK(rows <= std::numeric_limits<int32_t>::max(), op,
                    ": argument 'image' has too many rows (N x C x H = ", rows,
                    ") for the CUDA backward's grid");
        warp_grad_image_kernel<scalar_t><<<rows, kThreads, shared, stream>>>(
            grad_output.const_data_ptr<scalar_t>(), disparity.const_data_ptr<scalar_t>(),
            grad_image.mutable_data_ptr<scalar_t>(), channels, height, width);
        C10_CUDA_KERNEL_LAUNCH_CHECK();
      });
  return {grad_image, grad_disparity};
}

}  // namespace
}  // namespace crl

TORCH_LIBRARY_IMPL(crl, CUDA, m) {
  m.impl("warp", &crl::warp_cuda);
  m.impl("warp_backward", &crl::warp_backward_cuda);
}
