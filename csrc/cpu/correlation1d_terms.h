// Correlation1D CPU kernel, part 2 of 2: the per-row sums over the row buffers of
// cpu/correlation1d_rows.h, each for one window column i of one window row (the caller,
// correlation1d_kernel.cpp, loops over both and over the image rows). With L, R the left and
// right row buffers, G the grad_output row, qL_i, qR_{i,d} the columns RowPlan gives:
//
//   forward_terms        acc[d][x] += sum_c L[c][x + qL_i] R[c][x + qR_{i,d}]
//   forward_gemm_terms   the same for stride_1 = stride_2 = 1, as a banded matrix product
//   grad_left_terms      gL[c][x + qL_i] += sum_d G[d][x] R[c][x + qR_{i,d}]
//   grad_right_terms     gR[c][m] += sum_d G[d][m - qR_{i,d}] L[c][m - qR_{i,d} + qL_i]
//   grad_gemm_terms      both gradients for unit strides, as banded matrix products
//
// Each is an always-inline template over a register tiling (Tiling, Tilings below), so that
// correlation1d_kernel.cpp instantiates it once per instruction set (cpu/isa.h).
//
// How they block. Two register-blocked inner kernels (cpu/band_block.h) do the arithmetic:
// - band_block (any strides): a block of accumulator rows x a run of columns; per summed
//   index it loads the shared row segment once and reuses it for every row of the block, but
//   each multiply-add still needs a shifted, unaligned load of its own, so it is load-bound.
//   The forward blocks offsets d (rows) x columns x and sums over channels; the gradients
//   block channels (rows) x columns and sum over offsets.
// - outer_block (unit strides): a block of rows x columns, per summed index MR broadcast
//   scalars times NV vectors, bound by the multiply-adds. It computes whole rectangles of
//   which only the band of offsets is wanted (72-84% at CRL's settings; forward_gemm_terms
//   and Tilings say which), which pays because with unit strides the band is a plain
//   diagonal band. The forward tiles output columns x right columns and sums over channels;
//   the gradients tile channels x columns and sum along the band through the skewed grad
//   layouts gt and h of RowPlan.
// Loop order, outermost first, and why:
// - the forwards: channels in chunks of kChannelChunk, then columns, then offsets, so that
//   one chunk's rows of both buffers stay in L1 while the blocks sweep over them;
// - the gradients: columns, then channels, so the block of grad_output columns that every
//   channel block reads stays in L1;
// - grad_right_terms: per phase, the offsets whose right read has that phase, in chunks of
//   16 neighbouring ones, so the range of columns m one chunk accumulates stays near W_out.
#pragma once

#include <algorithm>
#include <cstdint>

#include <c10/util/Exception.h>

#include "cpu/band_block.h"
#include "cpu/correlation1d_rows.h"
#include "cpu/isa.h"

namespace crl {
namespace correlation1d_kernels {

// Register tilings: vector bytes, accumulator rows, vectors per row.
template <int Bytes_, int Rows_, int Vectors_>
struct Tiling {
  static constexpr int kBytes = Bytes_, kRows = Rows_, kVectors = Vectors_;
};

// The tilings of each instruction set (cpu/isa.h):
//   Band       band_block, offset-blocked (forward_terms, grad_left_terms, grad_right_terms)
//   Outer      outer_block, rows are output columns (forward_gemm_terms)
//   GradOuter  outer_block, rows are channels (grad_gemm_terms)
template <CpuIsa Isa>
struct Tilings;
template <>
struct Tilings<CpuIsa::kAvx512> {
  using Band = Tiling<64, 6, 2>;        // 12 zmm; 6 x 2 measured best of 8x1 ... 12x1, 8x2
  using Outer = Tiling<64, 8, 3>;       // 24 zmm
  using GradOuter = Tiling<64, 12, 2>;  // 24 zmm; 72% of its rectangle is band
};
template <>
struct Tilings<CpuIsa::kAvx2> {
  using Band = Tiling<32, 6, 2>;   // 12 of the 16 ymm registers
  using Outer = Tiling<32, 4, 3>;  // 12 ymm
  using GradOuter = Outer;
};
template <>
struct Tilings<CpuIsa::kDefault> {
  using Band = Tiling<16, 4, 2>;  // 8 of the 16 xmm registers (SSE2 / NEON)
  using Outer = Tiling<16, 4, 2>;
  using GradOuter = Outer;
};

// Columns of one accumulator row of a tiling (its vectors times their lanes).
template <typename T, typename Tile>
constexpr int64_t block_width() {
  return Tile::kVectors * Tile::kBytes / static_cast<int64_t>(sizeof(T));
}

// What RowPlan's sizes assume of the tilings, one predicate per use:
// - band_block over W_out (forward_terms, grad_left_terms, grad_right_terms): a block of
//   columns ends within out_len (W_out rounded up to kMaxBlock), so its width divides
//   kMaxBlock;
// - outer_block with rows over W_out (forward_gemm_terms): the row count divides kMaxBlock
//   (the x-major accumulator has out_len rows), the width is at most kMaxBlock and the left
//   overhang (kRows - 1 columns) fits the fwd_guard = kMaxRows guard columns;
// - outer_block with rows over channels (grad_gemm_terms): a block past the last channel
//   reads the kMaxRows spare zero rows of a row buffer, and the width (columns past W_out)
//   is at most kMaxBlock, the buffers' guard.
template <typename T, typename Tile>
constexpr bool band_fits_row_plan() {
  return kMaxBlock % block_width<T, Tile>() == 0;
}
template <typename T, typename Tile>
constexpr bool column_rows_fit_row_plan() {
  return kMaxBlock % Tile::kRows == 0 && Tile::kRows <= kMaxRows &&
         block_width<T, Tile>() <= kMaxBlock;
}
template <typename T, typename Tile>
constexpr bool channel_rows_fit_row_plan() {
  return Tile::kRows <= kMaxRows && block_width<T, Tile>() <= kMaxBlock;
}

// acc[d][x] += sum_c left_buf[c][x + qL_i] * right_buf[c][x + qR_{i,d}] for window column i;
// acc is D x out_len. `lb`, `rb` point at the buffers' origins.
template <typename T, typename Tile>
CRL_INLINE void forward_terms(const RowPlan& p, int64_t i, const T* lb, const T* rb, T* acc) {
  constexpr int64_t kWidth = block_width<T, Tile>();
  static_assert(band_fits_row_plan<T, Tile>(), "the tiling overruns RowPlan's buffers");
  const auto& g = p.g;
  const int64_t D = g.out_channels;
  TORCH_INTERNAL_ASSERT_DEBUG_ONLY(p.out_len % kWidth == 0 && g.out_width <= p.out_len);
  // Channels in chunks, so that one chunk's rows of both buffers stay in L1 while x0 and
  // the offset blocks sweep over them.
  for (int64_t c0 = 0; c0 < g.channels; c0 += kChannelChunk) {
    const int64_t nc = std::min<int64_t>(kChannelChunk, g.channels - c0);
    const T* lc = lb + c0 * p.phase_len + p.left_off[i];
    const T* rc = rb + c0 * p.phase_len;
    for (int64_t x0 = 0; x0 < g.out_width; x0 += kWidth) {
      for (int64_t d0 = 0; d0 < D; d0 += Tile::kRows) {
        band_block_n<T, Tile::kBytes, Tile::kRows, Tile::kVectors>(
            std::min<int64_t>(Tile::kRows, D - d0), acc + d0 * p.out_len + x0, p.out_len,
            lc + x0, p.channel_off.data(), rc + x0, p.right_off.data() + i * D + d0,
            p.channel_off.data(), nc);
      }
    }
  }
}

// The forward for stride_1 = stride_2 = 1 (CRL's and DispNetC's settings) as a banded
// matrix product: for MR output columns x0.. and a run of right columns j0.., the MR x CW
// rectangle sum_c left[c][x + qL_i] right[c][j] is one outer_block; its entries with
// j = x + qR_{i,d} are the band. acc is x-major (acc[x][d] at x * fwd_stride + fwd_guard + d)
// and the rectangle is added with a row stride one short (outer_block with Add), so each of its
// rows lands on its own offsets; what falls outside 0 <= d < D goes into the guard columns.
// About 84% of the rectangle is band at CRL's 81 offsets. With `first` the first chunk of
// channels stores instead of adding (every acc entry of the band is written once per
// chunk), so acc needs no zeroing.
template <typename T, typename Tile>
CRL_INLINE void forward_gemm_terms(const RowPlan& p, int64_t i, const T* lb, const T* rb,
                                   T* acc, bool first) {
  constexpr int64_t kRows = Tile::kRows;
  constexpr int64_t kCols = block_width<T, Tile>();
  static_assert(column_rows_fit_row_plan<T, Tile>(), "the tiling overruns RowPlan's buffers");
  const auto& g = p.g;
  const int64_t D = g.out_channels;
  const int64_t q_left = p.left_off[i];           // one phase: offsets are plain columns
  const int64_t q_first = p.right_off[i * D];     // right column of offset 0 at x = 0
  const int64_t chunks = (kRows - 1 + D + kCols - 1) / kCols;
  // Rectangle (x0, chunk) writes row x0 + a at columns fwd_guard - a + chunk kCols + v: the
  // rows stay below out_len, the columns inside [0, fwd_stride).
  TORCH_INTERNAL_ASSERT_DEBUG_ONLY(p.out_len % kRows == 0 && g.out_width <= p.out_len);
  TORCH_INTERNAL_ASSERT_DEBUG_ONLY(p.fwd_guard >= kRows - 1 &&
                                   p.fwd_guard + chunks * kCols <= p.fwd_stride);
  for (int64_t c0 = 0; c0 < g.channels; c0 += kChannelChunk) {
    const int64_t nc = std::min<int64_t>(kChannelChunk, g.channels - c0);
    const T* lc = lb + c0 * p.phase_len + q_left;
    const T* rc = rb + c0 * p.phase_len + q_first;
    const bool store = first && c0 == 0;
    for (int64_t x0 = 0; x0 < g.out_width; x0 += kRows) {
      for (int64_t chunk = 0; chunk < chunks; ++chunk) {
        const int64_t d_first = chunk * kCols;  // offset of rectangle column 0 in row 0
        T* dst = acc + x0 * p.fwd_stride + p.fwd_guard + d_first;
        const T* a0 = lc + x0;
        const T* b0 = rc + x0 + d_first;
        if (store) {
          outer_block<T, Tile::kBytes, kRows, Tile::kVectors>(dst, p.fwd_stride - 1, a0, 1,
                                                              p.phase_len, b0, p.phase_len, nc);
        } else {
          outer_block<T, Tile::kBytes, kRows, Tile::kVectors, true>(
              dst, p.fwd_stride - 1, a0, 1, p.phase_len, b0, p.phase_len, nc);
        }
      }
    }
  }
}

// grad_left_buf[c][x + qL_i] += sum_d G[d][x] * right_buf[c][x + qR_{i,d}].
template <typename T, typename Tile>
CRL_INLINE void grad_left_terms(const RowPlan& p, int64_t i, const T* grad, const T* rb,
                                T* glb) {
  constexpr int64_t kWidth = block_width<T, Tile>();
  static_assert(band_fits_row_plan<T, Tile>(), "the tiling overruns RowPlan's buffers");
  const auto& g = p.g;
  for (int64_t x0 = 0; x0 < g.out_width; x0 += kWidth) {
    for (int64_t c0 = 0; c0 < g.channels; c0 += Tile::kRows) {
      band_block_n<T, Tile::kBytes, Tile::kRows, Tile::kVectors>(
          std::min<int64_t>(Tile::kRows, g.channels - c0),
          glb + p.left_off[i] + c0 * p.phase_len + x0, p.phase_len, grad + x0,
          p.grad_off.data(), rb + x0, p.channel_off.data() + c0,
          p.right_off.data() + i * g.out_channels, g.out_channels);
    }
  }
}

// grad_right_buf[phase][c][m] += sum_d G[d][m - qR_{i,d}] * left_buf[c][m - qR_{i,d} + qL_i]
// over the offsets d whose right read has that phase, in chunks of nearby offsets so the
// range of m stays close to W_out.
template <typename T, typename Tile>
CRL_INLINE void grad_right_terms(const RowPlan& p, int64_t i, const T* grad, const T* lb,
                                 T* grb) {
  constexpr int64_t kWidth = block_width<T, Tile>();
  static_assert(band_fits_row_plan<T, Tile>(), "the tiling overruns RowPlan's buffers");
  constexpr int64_t kChunk = 16;
  const auto& g = p.g;
  const int64_t D = g.out_channels;
  int64_t s_off[kChunk], t_off_b[kChunk];
  for (int64_t phase = 0; phase < g.stride_1; ++phase) {
    int64_t d = 0;
    while (d < D) {
      int64_t nb = 0, m_lo = 0, m_hi = 0;
      for (; d < D && nb < kChunk; ++d) {
        const int64_t t = i * D + d;
        if (p.right_phase[t] != phase) continue;
        const int64_t q = p.right_q[t];
        m_lo = nb == 0 ? q : std::min(m_lo, q);
        m_hi = nb == 0 ? q : std::max(m_hi, q);
        s_off[nb] = p.grad_off[d] - q;
        t_off_b[nb] = p.left_off[i] - q;
        ++nb;
      }
      if (nb == 0) continue;
      m_hi += g.out_width;
      TORCH_INTERNAL_ASSERT_DEBUG_ONLY(m_hi + kWidth - 1 <= p.acc_extent);
      T* dst = grb + phase * p.phase_stride();
      for (int64_t m0 = m_lo; m0 < m_hi; m0 += kWidth) {
        for (int64_t c0 = 0; c0 < g.channels; c0 += Tile::kRows) {
          band_block_n<T, Tile::kBytes, Tile::kRows, Tile::kVectors>(
              std::min<int64_t>(Tile::kRows, g.channels - c0), dst + c0 * p.phase_len + m0,
              p.phase_len, grad + m0, s_off, lb + m0, p.channel_off.data() + c0, t_off_b, nb);
        }
      }
    }
  }
}

// One rectangle of grad_gemm_terms: MR channel rows (a0, phase_len apart) times nb rows of
// b, stored into or added to dst. (A function, not a lambda: a lambda is not always-inline,
// and out of line it would lose the caller's instruction set.)
template <typename T, typename Tile>
CRL_INLINE void grad_product(const RowPlan& p, bool store, T* dst, const T* a0, const T* b0,
                             int64_t b_step, int64_t nb) {
  if (store) {
    outer_block<T, Tile::kBytes, Tile::kRows, Tile::kVectors>(dst, p.phase_len, a0,
                                                              p.phase_len, 1, b0, b_step, nb);
  } else {
    outer_block<T, Tile::kBytes, Tile::kRows, Tile::kVectors, true>(
        dst, p.phase_len, a0, p.phase_len, 1, b0, b_step, nb);
  }
}

// Both gradients for stride_1 = stride_2 = 1 as matrix products over the skewed grad layouts
// (j = x + q0 + d is the right column of offset d at output column x):
//   grad_left[c][x + qL]  += sum_t right[c][q0 + t] h[t][x]          (t = x + d)
//   grad_right[c][j]      += sum_x left[c][x + qL] gt[x][j - x - q0]  (d = j - x - q0)
// Each is an outer_block over MR channels x CW columns, added straight into the gradient
// row buffers (which keep kMaxRows spare rows for the last block of channels); the zeros of
// h and gt outside the band make the rectangle exact. Both layouts are skewed (RowPlan), so
// a rectangle's rows are read one element short of the row stride. The rectangles of one
// call are disjoint, so with `first` (the row's first contribution) they are stored, not
// added, and the buffers need no zeroing where they cover them (backward_cpu).
template <typename T, typename Tile>
CRL_INLINE void grad_gemm_terms(const RowPlan& p, int64_t i, const T* gt, const T* h,
                                const T* lb, const T* rb, T* glb, T* grb, bool first) {
  constexpr int64_t kRows = Tile::kRows;
  constexpr int64_t kCols = block_width<T, Tile>();
  static_assert(channel_rows_fit_row_plan<T, Tile>(), "the tiling overruns RowPlan's buffers");
  const auto& g = p.g;
  const int64_t D = g.out_channels, C = g.channels, W_out = g.out_width;
  const int64_t q_left = p.left_off[i], q0 = p.right_off[i * D];
  // The grad_left rectangle of columns x0.. reads h[x0 + s][x0 + v], s < kCols + D - 1,
  // v < kCols: rows below h_rows, t - x = s - v within the stored strip.
  TORCH_INTERNAL_ASSERT_DEBUG_ONLY(W_out + kCols + D - 2 <= p.h_rows);
  TORCH_INTERNAL_ASSERT_DEBUG_ONLY(p.h_skew >= kCols + D - 2 &&
                                   p.h_skew + kCols <= p.h_stride);
  for (int64_t x0 = 0; x0 < W_out; x0 += kCols) {
    for (int64_t c0 = 0; c0 < C; c0 += kRows) {
      grad_product<T, Tile>(p, first, glb + c0 * p.phase_len + q_left + x0,
                            rb + c0 * p.phase_len + q0 + x0, h + x0 * p.h_stride + p.h_skew,
                            p.h_stride - 1, kCols + D - 1);
    }
  }
  for (int64_t j0 = q0; j0 < q0 + W_out + D - 1; j0 += kCols) {
    const int64_t x_lo = std::max<int64_t>(0, j0 - q0 - D + 1);
    const int64_t x_hi = std::min<int64_t>(W_out, j0 + kCols - q0);
    for (int64_t c0 = 0; c0 < C; c0 += kRows) {
      grad_product<T, Tile>(p, first, grb + c0 * p.phase_len + j0,
                            lb + c0 * p.phase_len + q_left + x_lo,
                            gt + x_lo * p.gt_stride + (j0 - x_lo - q0 + kMaxBlock),
                            p.gt_stride - 1, x_hi - x_lo);
    }
  }
}

}  // namespace correlation1d_kernels
}  // namespace crl
