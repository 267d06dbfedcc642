// Correlation1D on CUDA: forward and backward. Formula, shapes and the per-element geometry
// (shared with the CPU kernel): csrc/correlation1d.h.
//
// Forward: a block owns one output row segment, kTileX output columns x kOffsetsPerBlock
// offsets. It stages a chunk of channels of the left window columns and of the right
// columns its offsets reach in shared memory (coalesced loads along x, zeros outside the
// image), then each thread accumulates kOffsetsPerThread offsets of one column in registers.
// Caffe's kernel instead gives each output pixel a block and reduces over channels with a
// shared-memory tree.
// Backward: one thread per input element gathers over the output elements that read it
// (consecutive threads take consecutive columns, so the reads of grad_output and of the other
// input are coalesced); no atomics, so the result is deterministic.
// Both grids are capped at CUDA's limits and the kernels loop over the rest (grid-stride),
// so no size (H_out, N x offset blocks, N C H W elements) exceeds a grid dimension.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/OpMathType.h>
#include <c10/cuda/CUDAException.h>
#include <c10/cuda/CUDAGuard.h>
#include <c10/cuda/CUDAStream.h>
#include <torch/library.h>

#include <algorithm>

#include "correlation1d.h"

namespace crl {
namespace {

constexpr int kTileX = 32;             // output columns per block (threadIdx.x)
constexpr int kOffsetRows = 8;         // threadIdx.y
constexpr int kOffsetsPerThread = 4;   // register accumulators per thread
constexpr int kOffsetsPerBlock = kOffsetRows * kOffsetsPerThread;
constexpr int kChannelChunk = 8;       // channels staged in shared memory at a time
constexpr int kBackwardThreads = 256;

// Shared-memory columns a block stages: its left window columns and the right columns that
// its offsets reach.
struct ForwardTile {
  int64_t left_cols, right_cols;
};

CRL_HOST_DEVICE CRL_INLINE ForwardTile forward_tile(const Correlation1DGeometry& g) {
  const int64_t span = (kTileX - 1) * g.stride_1 + g.kernel_size;
  return {span, span + (kOffsetsPerBlock - 1) * g.stride_2};
}

// One block computes the tile (x0, y, n, d0) for every tile of its grid-stride loops (the
// grid is capped at CUDA's limits, see forward_grid); the loops are uniform across the
// block, so the __syncthreads inside them are reached by every thread.
template <typename scalar_t, typename acc_t>
__global__ void correlation1d_forward_kernel(Correlation1DGeometry g, int64_t batch,
                                             const scalar_t* __restrict__ left,
                                             const scalar_t* __restrict__ right,
                                             scalar_t* __restrict__ top) {
  extern __shared__ unsigned char shared_bytes[];
  acc_t* left_s = reinterpret_cast<acc_t*>(shared_bytes);
  const ForwardTile tile = forward_tile(g);
  acc_t* right_s = left_s + kChannelChunk * tile.left_cols;

  const int64_t offset_blocks = (g.out_channels + kOffsetsPerBlock - 1) / kOffsetsPerBlock;
  const int tx = threadIdx.x, ty = threadIdx.y;
  const int tid = ty * kTileX + tx;
  const int64_t plane = g.height * g.width;
  const acc_t scale = static_cast<acc_t>(correlation1d_scale(g));
  for (int64_t nd = blockIdx.z; nd < batch * offset_blocks; nd += gridDim.z) {
    const int64_t n = nd / offset_blocks;
    const int64_t d0 = (nd % offset_blocks) * kOffsetsPerBlock;
    for (int64_t y = blockIdx.y; y < g.out_height; y += gridDim.y) {
      for (int64_t x0 = static_cast<int64_t>(blockIdx.x) * kTileX; x0 < g.out_width;
           x0 += static_cast<int64_t>(gridDim.x) * kTileX) {
        const int64_t left_col0 = correlation1d_window_x(g, x0);  // unpadded, may be < 0
        const int64_t right_col0 = left_col0 + correlation1d_offset(g, d0);
        acc_t acc[kOffsetsPerThread] = {};
        for (int64_t j = 0; j < g.kernel_size; ++j) {
          const int64_t row = correlation1d_window_y(g, y) + j;
          for (int64_t c0 = 0; c0 < g.channels; c0 += kChannelChunk) {
            // Stage the chunk: consecutive threads load consecutive columns (coalesced).
            for (int64_t e = tid; e < kChannelChunk * tile.right_cols;
                 e += kTileX * kOffsetRows) {
              const int64_t cc = e / tile.right_cols, col = e % tile.right_cols;
              const int64_t c = c0 + cc;
              const int64_t base = (n * g.channels + c) * plane + row * g.width;
              const int64_t rc = right_col0 + col;
              right_s[e] = (c < g.channels && rc >= 0 && rc < g.width)
                               ? static_cast<acc_t>(right[base + rc]) : acc_t(0);
              if (col < tile.left_cols) {
                const int64_t lc = left_col0 + col;
                left_s[cc * tile.left_cols + col] =
                    (c < g.channels && lc >= 0 && lc < g.width)
                        ? static_cast<acc_t>(left[base + lc]) : acc_t(0);
              }
            }
            __syncthreads();
            for (int cc = 0; cc < kChannelChunk; ++cc) {
              for (int64_t i = 0; i < g.kernel_size; ++i) {
                const int64_t lcol = tx * g.stride_1 + i;
                const acc_t l = left_s[cc * tile.left_cols + lcol];
#pragma unroll
                for (int k = 0; k < kOffsetsPerThread; ++k) {
                  const int64_t dd = ty + k * kOffsetRows;  // offset within the block
                  acc[k] += l * right_s[cc * tile.right_cols + lcol + dd * g.stride_2];
                }
              }
            }
            __syncthreads();
          }
        }
        const int64_t x = x0 + tx;
        if (x < g.out_width) {
#pragma unroll
          for (int k = 0; k < kOffsetsPerThread; ++k) {
            const int64_t d = d0 + ty + k * kOffsetRows;
            if (d < g.out_channels) {
              top[((n * g.out_channels + d) * g.out_height + y) * g.out_width + x] =
                  static_cast<scalar_t>(acc[k] * scale);
            }
          }
        }
      }
    }
  }
}

// Element `index` = (n, c, row, col) of grad_left or grad_right (kRight):
//   grad_left[col]  = sum G[d, y, x] right[col + o_d]   over (y, i, d) with X(x) + i = col
//   grad_right[col] = sum G[d, y, x] left[col - o_d]    over (y, i, d) with X(x) + i + o_d = col
template <typename scalar_t, typename acc_t, bool kRight>
__device__ __forceinline__ void backward_element(const Correlation1DGeometry& g,
                                                 const scalar_t* __restrict__ grad,
                                                 const scalar_t* __restrict__ other,
                                                 scalar_t* __restrict__ out, int64_t index) {
  const int64_t col = index % g.width;
  const int64_t row = (index / g.width) % g.height;
  const int64_t c = (index / (g.width * g.height)) % g.channels;
  const int64_t n = index / (g.width * g.height * g.channels);
  int64_t first = 0, last = -1;
  correlation1d_rows_using(g, row, &first, &last);
  const scalar_t* other_row = other + ((n * g.channels + c) * g.height + row) * g.width;
  acc_t sum = 0;
  for (int64_t y = first; y <= last; ++y) {
    const scalar_t* grad_row = grad + (n * g.out_channels * g.out_height + y) * g.out_width;
    for (int64_t d = 0; d < g.out_channels; ++d) {
      const int64_t o = correlation1d_offset(g, d);
      const int64_t other_col = kRight ? col - o : col + o;
      if (other_col < 0 || other_col >= g.width) continue;
      const int64_t left_col = kRight ? other_col : col;
      for (int64_t i = 0; i < g.kernel_size; ++i) {
        // X(x) + i = left_col, X(x) = x s1 + max_displacement - pad
        const int64_t t = left_col - i - correlation1d_window_x(g, 0);
        if (t < 0 || t % g.stride_1 != 0) continue;
        const int64_t x = t / g.stride_1;
        if (x >= g.out_width) continue;
        sum += static_cast<acc_t>(grad_row[d * g.out_height * g.out_width + x]) *
               static_cast<acc_t>(other_row[other_col]);
      }
    }
  }
  out[index] = static_cast<scalar_t>(sum * static_cast<acc_t>(correlation1d_scale(g)));
}

// One thread per element of grad_left or grad_right, in a grid-stride loop.
template <typename scalar_t, typename acc_t, bool kRight>
__global__ void correlation1d_backward_kernel(Correlation1DGeometry g, int64_t batch,
                                              const scalar_t* __restrict__ grad,
                                              const scalar_t* __restrict__ other,
                                              scalar_t* __restrict__ out) {
  const int64_t total = batch * g.channels * g.height * g.width;
  for (int64_t index = static_cast<int64_t>(blockIdx.x) * blockDim.x + threadIdx.x;
       index < total; index += static_cast<int64_t>(gridDim.x) * blockDim.x) {
    backward_element<scalar_t, acc_t, kRight>(g, grad, other, out, index);
  }
}

// CUDA's grid limits: 2^31 - 1 blocks along x, 65535 along y and z. The kernels loop over
// what a capped grid does not cover, so any size runs.
constexpr int64_t kMaxGridX = 1 << 20;  // enough blocks for any device; the loops do the rest
constexpr int64_t kMaxGridYZ = 65535;

unsigned int capped_blocks(int64_t total, int64_t per_block, int64_t limit) {
  return static_cast<unsigned int>(std::min((total + per_block - 1) / per_block, limit));
}

at::Tensor correlation1d_cuda(const at::Tensor& left_in, const at::Tensor& right_in,
                              int64_t pad, int64_t kernel_size, int64_t max_displacement,
                              int64_t stride_1, int64_t stride_2, int64_t single_direction) {
  const auto g = check_correlation1d_args("crl::correlation1d", left_in, right_in, pad,
                                          kernel_size, max_displacement, stride_1, stride_2,
                                          single_direction);
  const c10::cuda::CUDAGuard guard(left_in.device());
  const auto left = left_in.contiguous(), right = right_in.contiguous();
  auto top = at::empty({left.size(0), g.out_channels, g.out_height, g.out_width},
                       left.options());
  if (top.numel() == 0) return top;
  const int64_t offset_blocks = (g.out_channels + kOffsetsPerBlock - 1) / kOffsetsPerBlock;
  const dim3 grid(capped_blocks(g.out_width, kTileX, kMaxGridX),
                  capped_blocks(g.out_height, 1, kMaxGridYZ),
                  capped_blocks(left.size(0) * offset_blocks, 1, kMaxGridYZ));
  const dim3 block(kTileX, kOffsetRows);
  const ForwardTile tile = forward_tile(g);
  AT_DISPATCH_FLOATING_TYPES_AND2(
      at::kHalf, at::kBFloat16, left.scalar_type(), "crl::correlation1d (CUDA)", [&] {
        using acc_t = at::opmath_type<scalar_t>;
        const size_t shared = kChannelChunk * (tile.left_cols + tile.right_cols) * sizeof(acc_t);
        TORCH_CHECK(shared <= 48 * 1024, "crl::correlation1d (CUDA): stride_1 ", stride_1,
                    " / stride_2 ", stride_2, " / kernel_size ", kernel_size,
                    " need ", shared, " bytes of shared memory per block, more than 48 KiB");
        correlation1d_forward_kernel<scalar_t, acc_t>
            <<<grid, block, shared, c10::cuda::getCurrentCUDAStream()>>>(
                g, left.size(0), left.const_data_ptr<scalar_t>(),
                right.const_data_ptr<scalar_t>(), top.mutable_data_ptr<scalar_t>());
        C10_CUDA_KERNEL_LAUNCH_CHECK();
      });
  return top;
}

std::tuple<at::Tensor, at::Tensor> correlation1d_backward_cuda(
    const at::Tensor& grad_in, const at::Tensor& left_in, const at::Tensor& right_in,
    int64_t pad, int64_t kernel_size, int64_t max_displacement, int64_t stride_1,
    int64_t stride_2, int64_t single_direction) {
  const auto g = check_correlation1d_backward_args(grad_in, left_in, right_in, pad, kernel_size,
                                                   max_displacement, stride_1, stride_2,
                                                   single_direction);
  const c10::cuda::CUDAGuard guard(left_in.device());
  const auto grad = grad_in.contiguous(), left = left_in.contiguous(),
             right = right_in.contiguous();
  auto grad_left = at::empty_like(left), grad_right = at::empty_like(right);
  if (grad_left.numel() == 0) return {grad_left, grad_right};
  const unsigned int blocks = capped_blocks(left.numel(), kBackwardThreads, kMaxGridX);
  const auto stream = c10::cuda::getCurrentCUDAStream();
  AT_DISPATCH_FLOATING_TYPES_AND2(
      at::kHalf, at::kBFloat16, left.scalar_type(), "crl::correlation1d_backward (CUDA)", [&] {
        using acc_t = at::opmath_type<scalar_t>;
        correlation1d_backward_kernel<scalar_t, acc_t, false>
            <<<blocks, kBackwardThreads, 0, stream>>>(
                g, left.size(0), grad.const_data_ptr<scalar_t>(),
                right.const_data_ptr<scalar_t>(), grad_left.mutable_data_ptr<scalar_t>());
        C10_CUDA_KERNEL_LAUNCH_CHECK();
        correlation1d_backward_kernel<scalar_t, acc_t, true>
            <<<blocks, kBackwardThreads, 0, stream>>>(
                g, left.size(0), grad.const_data_ptr<scalar_t>(),
                left.const_data_ptr<scalar_t>(), grad_right.mutable_data_ptr<scalar_t>());
        C10_CUDA_KERNEL_LAUNCH_CHECK();
      });
  return {grad_left, grad_right};
}

}  // namespace
}  // namespace crl

TORCH_LIBRARY_IMPL(crl, CUDA, m) {
  m.impl("correlation1d", &crl::correlation1d_cuda);
  m.impl("correlation1d_backward", &crl::correlation1d_backward_cuda);
}
