// Correlation1D CPU kernel, part 1 of 2: the row plan and the row buffers; the sums
// themselves are in cpu/correlation1d_terms.h, the loop over rows in correlation1d_kernel.cpp.
//
// What it computes: make_row_plan turns the layer's geometry (csrc/correlation1d.h) into a
// RowPlan: for every window column i and offset d, where the left and the right read of the
// layer's sum lie in the row buffers, and the size of every buffer a task needs. The copies
// move one image row (all C channels) into a row buffer, one grad_output row into the
// backward's layouts, and a gradient row buffer back into its tensor, scaled.
//
// Row buffers: each task of the kernel handles one image row and copies that row of both
// inputs into zero-guarded row buffers laid out [phase][c][m], with padded column
// u = m * stride_1 + phase (+ a margin). Every window read of the layer is then a contiguous
// run of m, with no bounds checks, and reads outside the image hit zeros (Caffe's zero
// padding along x). With stride_1 = 1 there is one phase: C rows of the padded image row.
//
// Blocking: the tilings of correlation1d_terms.h always read and write whole register
// blocks, so the plan sizes the buffers for the widest block (kMaxBlock columns, kMaxRows
// rows) instead of handling ragged edges in the inner loops: out_len rounds W_out up to
// kMaxBlock, each row has kMaxBlock columns of guard (plus the spread of the offsets) on
// both sides, and a buffer has kMaxRows spare zero rows for a block of channels past the
// last one. The only loops blocked in this file are the transposes of store_transposed:
// 8 x 8 AVX blocks for float (cpu/transpose.h), else 16 x 16 blocks, so that both the reads
// and the writes stay within a few cache lines.
#pragma once

#include <algorithm>
#include <cstdint>
#include <type_traits>
#include <vector>

#include "correlation1d.h"
#include "cpu/isa.h"
#include "cpu/stream_store.h"
#include "cpu/transpose.h"
#include "macros.h"

namespace crl {
namespace correlation1d_kernels {

// Widest block (in elements) of any tiling (correlation1d_terms.h); sizes the buffer guards.
constexpr int64_t kMaxBlock = 64;
// Channels per pass of the forward (see forward_terms; 32, 64 and 128 measured alike for
// forward_gemm_terms).
constexpr int64_t kChannelChunk = 32;
// Most accumulator rows of any outer_block tiling (correlation1d_terms.h).
constexpr int64_t kMaxRows = 12;

// Where every term of the layer's sum lives in the row buffers of one row.
struct RowPlan {
  Correlation1DGeometry g;
  int64_t margin;       // buffer column u = padded column + margin, so that every read is >= 0
  int64_t phase_len;    // length of one [phase][c] row of a row buffer
  int64_t origin;       // index of m = 0 in that row (room for negative reads of the backward)
  int64_t out_len;      // W_out rounded up to kMaxBlock
  int64_t grad_len;     // length of one row of the grad_output buffer
  int64_t grad_origin;  // index of x = 0 in it
  int64_t acc_extent;   // the gradient kernels write [origin, origin + acc_extent) of a row
  // The unit-stride forward's x-major accumulator: row x at x * fwd_stride, offset d at
  // column fwd_guard + d; the guards take the rectangle's entries outside the band.
  int64_t fwd_stride, fwd_guard;
  // grad_output of one row in the two layouts of the unit-stride backward (grad_gemm_terms),
  // zero outside the band:
  //   gt[x][kMaxBlock + d] = G[d][x]          (gt_stride per x)
  //   h[t][x] = G[t - x][x] for t = x + d      at t * h_stride + h_skew + x - t
  // h is stored skewed, a strip of the columns x near t only (a rectangle of grad_gemm_terms
  // reads t - x in [-(kMaxBlock - 1), kMaxBlock + D - 2]), so it takes O(W_out (D + block))
  // memory, not the dense (W_out + D) x W_out matrix of which only that band is used.
  int64_t gt_stride, gt_size, h_stride, h_skew, h_rows, h_size;
  std::vector<int64_t> left_off;   // [i]: offset of left window column i (phase * C * len + q)
  std::vector<int64_t> right_off;  // [i * D + d]: the same for the right read of offset d
  std::vector<int64_t> right_q;    // [i * D + d]: q of that read
  std::vector<int64_t> right_phase;
  std::vector<int64_t> channel_off;  // [c]: c * phase_len
  std::vector<int64_t> grad_off;     // [d]: d * grad_len

  int64_t buffer_size() const { return g.stride_1 * g.channels * phase_len; }
  // Allocation of a row buffer: kMaxRows spare zero rows, which a block of channels past
  // the last one reads (outer_block always reads MR rows).
  int64_t buffer_alloc() const { return buffer_size() + kMaxRows * phase_len; }
  int64_t phase_stride() const { return g.channels * phase_len; }
};

inline RowPlan make_row_plan(const Correlation1DGeometry& g) {
  RowPlan p;
  p.g = g;
  const int64_t s1 = g.stride_1, D = g.out_channels, k = g.kernel_size;
  const int64_t lowest_read = g.max_displacement + correlation1d_offset(g, 0);
  p.margin = lowest_read < 0 ? (-lowest_read + s1 - 1) / s1 * s1 : 0;
  std::vector<int64_t> left_q(k), left_phase(k);
  for (int64_t i = 0; i < k; ++i) {
    const int64_t u = g.max_displacement + i + p.margin;
    left_q[i] = u / s1;
    left_phase[i] = u % s1;
  }
  p.right_q.resize(k * D);
  p.right_phase.resize(k * D);
  for (int64_t i = 0; i < k; ++i) {
    for (int64_t d = 0; d < D; ++d) {
      const int64_t u = g.max_displacement + i + correlation1d_offset(g, d) + p.margin;
      p.right_q[i * D + d] = u / s1;
      p.right_phase[i * D + d] = u % s1;
    }
  }
  const auto [q_lo, q_hi] = std::minmax_element(p.right_q.begin(), p.right_q.end());
  const int64_t q_max = std::max(*q_hi, *std::max_element(left_q.begin(), left_q.end()));
  const int64_t span = *q_hi - *q_lo;
  p.out_len = (g.out_width + kMaxBlock - 1) / kMaxBlock * kMaxBlock;
  p.origin = span + kMaxBlock;
  p.phase_len = p.origin + q_max + p.out_len + span + 2 * kMaxBlock;
  p.grad_origin = span + kMaxBlock;
  p.grad_len = p.grad_origin + p.out_len + span + 2 * kMaxBlock;
  p.acc_extent = q_max + p.out_len + kMaxBlock;
  p.fwd_guard = kMaxRows;
  p.fwd_stride = kMaxRows + D + kMaxRows + kMaxBlock;
  p.gt_stride = D + 2 * kMaxBlock;
  p.gt_size = p.out_len * p.gt_stride;
  p.h_skew = kMaxBlock + D - 2;
  p.h_stride = p.h_skew + kMaxBlock;
  p.h_rows = p.out_len + D + kMaxBlock;
  p.h_size = p.h_rows * p.h_stride;
  p.left_off.resize(k);
  for (int64_t i = 0; i < k; ++i) p.left_off[i] = left_phase[i] * p.phase_stride() + left_q[i];
  p.right_off.resize(k * D);
  for (int64_t t = 0; t < k * D; ++t) {
    p.right_off[t] = p.right_phase[t] * p.phase_stride() + p.right_q[t];
  }
  p.channel_off.resize(g.channels);
  for (int64_t c = 0; c < g.channels; ++c) p.channel_off[c] = c * p.phase_len;
  p.grad_off.resize(D);
  for (int64_t d = 0; d < D; ++d) p.grad_off[d] = d * p.grad_len;
  return p;
}

// dst[d * dst_stride + x] = scale * src[x * src_stride + d] for x < W_out, d < D: AVX
// blocks for float (cpu/transpose.h), else 16 x 16 blocks so that both sides stay within a
// few cache lines (a plain loop strides one of them).
template <typename scalar_t, typename T>
void store_transposed(const T* src, int64_t src_stride, int64_t W_out, int64_t D, T scale,
                      scalar_t* dst, int64_t dst_stride) {
#if CRL_HAS_X86_ISA_DISPATCH
  if constexpr (std::is_same_v<scalar_t, float> && std::is_same_v<T, float>) {
    if (cpu_isa() != CpuIsa::kDefault) {
      transpose_scaled_avx2(src, src_stride, W_out, D, scale, dst, dst_stride);
      return;
    }
  }
#endif
  constexpr int64_t kBlock = 16;
  for (int64_t d0 = 0; d0 < D; d0 += kBlock) {
    const int64_t d1 = std::min(D, d0 + kBlock);
    for (int64_t x0 = 0; x0 < W_out; x0 += kBlock) {
      const int64_t x1 = std::min(W_out, x0 + kBlock);
      for (int64_t d = d0; d < d1; ++d) {
        for (int64_t x = x0; x < x1; ++x) {
          dst[d * dst_stride + x] = static_cast<scalar_t>(src[x * src_stride + d] * scale);
        }
      }
    }
  }
}

// Copies image row `src` (C channels, strides in elements) into a row buffer, converting to
// the accumulation type T. Only the image's own columns are written: the buffer starts out
// zero, so the padding, the guards (Caffe's zero padding along x) stay zero for every row.
template <typename scalar_t, typename T>
void copy_row_to_buffer(const RowPlan& p, const scalar_t* src, int64_t stride_c,
                        int64_t stride_x, T* buf) {
  const auto& g = p.g;
  const int64_t shift = g.pad + p.margin;
  if (stride_c == 1 && g.stride_1 == 1 && g.channels > 1) {
    // Channels-last input (the nets run NHWC on CPU): the row is W x C, transposed in blocks.
    store_transposed<T, scalar_t>(src, stride_x, g.width, g.channels, scalar_t(1),
                                  buf + p.origin + shift, p.phase_len);
    return;
  }
  for (int64_t c = 0; c < g.channels; ++c) {
    const scalar_t* row = src + c * stride_c;
    T* dst = buf + c * p.phase_len + p.origin;
    if (g.stride_1 == 1 && stride_x == 1) {
      // The common case as a plain, vectorisable copy.
      for (int64_t col = 0; col < g.width; ++col) dst[col + shift] = T(row[col]);
    } else {
      for (int64_t col = 0; col < g.width; ++col) {
        const int64_t u = col + shift;
        dst[(u % g.stride_1) * p.phase_stride() + u / g.stride_1] = T(row[col * stride_x]);
      }
    }
  }
}

// Copies grad_output[n, :, y, :] into the body of a zero-guarded D x grad_len buffer.
template <typename scalar_t, typename T>
void copy_grad_to_buffer(const RowPlan& p, const scalar_t* src, int64_t stride_d,
                         int64_t stride_x, T* buf) {
  for (int64_t d = 0; d < p.g.out_channels; ++d) {
    T* dst = buf + d * p.grad_len + p.grad_origin;
    for (int64_t x = 0; x < p.g.out_width; ++x) dst[x] = T(src[d * stride_d + x * stride_x]);
  }
}

// Writes grad_output[n, :, y, :] into the gt and h layouts of RowPlan (their other entries
// stay zero from the allocation). The row is first copied to `rows` (D x W_out, contiguous),
// then both layouts are written in their own order, so the stores are contiguous.
template <typename scalar_t, typename T>
void copy_grad_skewed(const RowPlan& p, const scalar_t* src, int64_t stride_d, int64_t stride_x,
                      T* rows, T* gt, T* h) {
  const int64_t D = p.g.out_channels, W_out = p.g.out_width;
  for (int64_t d = 0; d < D; ++d) {
    for (int64_t x = 0; x < W_out; ++x) rows[d * W_out + x] = T(src[d * stride_d + x * stride_x]);
  }
  store_transposed(rows, W_out, D, W_out, T(1), gt + kMaxBlock, p.gt_stride);
  for (int64_t t = 0; t < W_out + D - 1; ++t) {  // h[t][x] = G[t - x][x]
    T* dst = h + t * p.h_stride + p.h_skew - t;
    const int64_t x_lo = std::max<int64_t>(0, t - D + 1), x_hi = std::min<int64_t>(W_out, t + 1);
    for (int64_t x = x_lo; x < x_hi; ++x) dst[x] = rows[(t - x) * W_out + x];
  }
}

// Zeroes the part of each [phase][c] row that the gradient kernels accumulate into.
template <typename T>
void zero_accumulated(const RowPlan& p, T* buf) {
  for (int64_t r = 0; r < p.g.stride_1 * p.g.channels; ++r) {
    T* row = buf + r * p.phase_len + p.origin;
    std::fill(row, row + p.acc_extent, T(0));
  }
}

// Writes scale * buffer back into row `dst` of a grad tensor (inverse of copy_row_to_buffer),
// float rows with streaming stores (cpu/stream_store.h: the caller fences).
template <typename scalar_t, typename T>
void store_row_buffer(const RowPlan& p, const T* buf, T scale, scalar_t* dst, int64_t stride_c) {
  const auto& g = p.g;
  const int64_t shift = g.pad + p.margin;
  for (int64_t c = 0; c < g.channels; ++c) {
    const T* src = buf + c * p.phase_len + p.origin;
    scalar_t* row = dst + c * stride_c;
    if constexpr (std::is_same_v<scalar_t, float> && std::is_same_v<T, float>) {
      if (g.stride_1 == 1) {
        store_scaled_streaming(src + shift, scale, row, g.width);
        continue;
      }
    }
    if (g.stride_1 == 1) {
      for (int64_t col = 0; col < g.width; ++col) {
        row[col] = static_cast<scalar_t>(scale * src[col + shift]);
      }
      continue;
    }
    for (int64_t col = 0; col < g.width; ++col) {
      const int64_t u = col + shift;
      row[col] = static_cast<scalar_t>(
          scale * src[(u % g.stride_1) * p.phase_stride() + u / g.stride_1]);
    }
  }
}

}  // namespace correlation1d_kernels
}  // namespace crl
