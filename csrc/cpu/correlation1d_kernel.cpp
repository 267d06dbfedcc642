// Correlation1D on the CPU: forward and backward (Caffe ships a CUDA forward / backward only;
// this is ours). Formula and shapes: csrc/correlation1d.h.
//
// Layout. Each task handles one image row. It first copies the row of both inputs into
// zero-guarded "row buffers", all C channels, laid out [phase][c][m] with the padded column
// u = m * stride_1 + phase (+ a margin): every window read of the layer then becomes a read of
// a contiguous run of m, with no bounds checks, and out-of-image reads hit zeros. The output
// column x is the vector lane: out[d][x .. x + V) += left_buf[c][x + qL ..] * right_buf[c][x +
// qR_d ..], blocked over several offsets d (band_block.h). The backward gathers per input row
// (grad_left by output column, grad_right by right column), so there are no atomics and the
// result does not depend on the thread count.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/OpMathType.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <algorithm>
#include <vector>

#include "correlation1d.h"
#include "cpu/band_block.h"
#include "cpu/isa.h"

namespace crl {
namespace {

// Widest block (in elements) of any tiling below; sizes the buffer guards.
constexpr int64_t kMaxBlock = 64;
// Channels per pass of the forward (see forward_terms).
constexpr int64_t kChannelChunk = 32;
// Most accumulator rows of any outer-product tiling below.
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
  // grad_output of one row in the two layouts of the unit-stride backward (grad_gemm_terms):
  // gt[x][kMaxBlock + d] = G[d][x] and h[d + x][x] = G[d][x], zero elsewhere.
  int64_t gt_stride, gt_size, h_stride, h_size;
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

RowPlan make_row_plan(const Correlation1DGeometry& g) {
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
  p.gt_stride = D + 2 * kMaxBlock;
  p.gt_size = p.out_len * p.gt_stride;
  p.h_stride = p.out_len + kMaxBlock;
  p.h_size = (p.out_len + D + kMaxBlock) * p.h_stride;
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

// Copies image row `src` (C channels, strides in elements) into a row buffer, converting to
// the accumulation type T. Only the image's own columns are written: the buffer starts out
// zero, so the padding, the guards (Caffe's zero padding along x) stay zero for every row.
//
// `next` (or nullptr) is the row this thread copies next: its lines are prefetched channel by
// channel, so that they arrive while this row is computed. The C channel rows of an image
// row are C far-apart streams, too many for the hardware prefetcher; without this the copy
// was a quarter of the forward's time, waiting on memory.
template <typename scalar_t, typename T>
void copy_row_to_buffer(const RowPlan& p, const scalar_t* src, int64_t stride_c,
                        int64_t stride_x, T* buf, const scalar_t* next = nullptr) {
  const auto& g = p.g;
  const int64_t shift = g.pad + p.margin;
  constexpr int64_t kLine = 64 / sizeof(scalar_t);
  for (int64_t c = 0; c < g.channels; ++c) {
    const scalar_t* row = src + c * stride_c;
    if (next != nullptr) {
      for (int64_t col = 0; col < g.width * stride_x; col += kLine) {
        __builtin_prefetch(next + c * stride_c + col);
      }
    }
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
  for (int64_t x = 0; x < W_out; ++x) {
    T* dst = gt + x * p.gt_stride + kMaxBlock;
    for (int64_t d = 0; d < D; ++d) dst[d] = rows[d * W_out + x];
  }
  for (int64_t t = 0; t < W_out + D - 1; ++t) {  // h[t][x] = G[t - x][x]
    T* dst = h + t * p.h_stride;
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

// Register tilings per instruction set: vector bytes, accumulator rows, vectors per row.
template <int Bytes_, int Rows_, int Vectors_>
struct Tiling {
  static constexpr int kBytes = Bytes_, kRows = Rows_, kVectors = Vectors_;
};
using TilingAvx512 = Tiling<64, 6, 2>;  // 16 of the 32 zmm registers accumulate
using TilingAvx2 = Tiling<32, 6, 2>;    // 12 of the 16 ymm registers
using TilingDefault = Tiling<16, 4, 2>; // 8 of the 16 xmm registers (SSE2 / NEON)

// Outer-product tilings: output columns per block (MR), vectors of right columns (NV).
template <int Bytes_, int Rows_, int Vectors_>
struct OuterTiling {
  static constexpr int kBytes = Bytes_, kRows = Rows_, kVectors = Vectors_;
};
using OuterAvx512 = OuterTiling<64, 8, 3>;  // 24 zmm accumulators
using OuterAvx2 = OuterTiling<32, 4, 3>;    // 12 ymm
using OuterDefault = OuterTiling<16, 4, 2>; // 8 xmm
using GradOuterAvx512 = OuterTiling<64, 12, 2>;  // 24 zmm; 72% of its rectangle is band

template <typename T, typename Tile>
constexpr int64_t block_width() {
  return Tile::kVectors * Tile::kBytes / static_cast<int64_t>(sizeof(T));
}

// acc[d][x] += sum_c left_buf[c][x + qL_i] * right_buf[c][x + qR_{i,d}] for window column i;
// acc is D x out_len. `lb`, `rb` point at the buffers' origins.
template <typename T, typename Tile>
CRL_INLINE void forward_terms(const RowPlan& p, int64_t i, const T* lb, const T* rb, T* acc) {
  constexpr int64_t kWidth = block_width<T, Tile>();
  const auto& g = p.g;
  const int64_t D = g.out_channels;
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
// rectangle sum_c left[c][x + qL_i] right[c][j] is one outer_block; the entries with
// j = x + qR_{i,d} are the band, added into acc[x][d] (x-major, so that the band's rows are
// contiguous). About 84% of the rectangle is band at CRL's 81 offsets, and the product runs
// near the fp32 peak.
template <typename T, typename Tile>
CRL_INLINE void forward_gemm_terms(const RowPlan& p, int64_t i, const T* lb, const T* rb,
                                   T* acc) {
  constexpr int64_t kRows = Tile::kRows;
  constexpr int64_t kCols = Tile::kVectors * Tile::kBytes / static_cast<int64_t>(sizeof(T));
  const auto& g = p.g;
  const int64_t D = g.out_channels;
  const int64_t q_left = p.left_off[i];           // one phase: offsets are plain columns
  const int64_t q_first = p.right_off[i * D];     // right column of offset 0 at x = 0
  const int64_t chunks = (kRows - 1 + D + kCols - 1) / kCols;
  T tile[kRows * kCols];
  // Channels in chunks (as in forward_terms) so a block's rows stay in L1.
  for (int64_t c0 = 0; c0 < g.channels; c0 += kChannelChunk) {
    const int64_t nc = std::min<int64_t>(kChannelChunk, g.channels - c0);
    const T* lc = lb + c0 * p.phase_len + q_left;
    const T* rc = rb + c0 * p.phase_len + q_first;
    for (int64_t x0 = 0; x0 < g.out_width; x0 += kRows) {
      const int64_t rows = std::min<int64_t>(kRows, g.out_width - x0);
      for (int64_t chunk = 0; chunk < chunks; ++chunk) {
        const int64_t d_first = chunk * kCols;  // offset of tile column 0 in row a = 0
        outer_block<T, Tile::kBytes, kRows, Tile::kVectors>(
            tile, kCols, lc + x0, 1, p.phase_len, rc + x0 + d_first, p.phase_len, nc);
        for (int64_t a = 0; a < rows; ++a) {
          // tile[a][l] holds offset d = d_first + l - a of output column x0 + a.
          const int64_t d_lo = std::max<int64_t>(0, d_first - a);
          const int64_t d_hi = std::min<int64_t>(D, d_first + kCols - a);
          T* dst = acc + (x0 + a) * D;
          const T* src = tile + a * kCols + a;
          for (int64_t d = d_lo; d < d_hi; ++d) dst[d] += src[d - d_first];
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

// Both gradients for stride_1 = stride_2 = 1 as matrix products over the skewed grad layouts
// (j = x + q0 + d is the right column of offset d at output column x):
//   grad_left[c][x + qL]  += sum_t right[c][q0 + t] h[t][x]          (t = x + d)
//   grad_right[c][j]      += sum_x left[c][x + qL] gt[x][j - x - q0]  (d = j - x - q0)
// Each is an outer_block over MR channels x CW columns; the zeros of h and gt outside the
// band make the rectangle exact.
template <typename T, typename Tile>
CRL_INLINE void grad_gemm_terms(const RowPlan& p, int64_t i, const T* gt, const T* h,
                                const T* lb, const T* rb, T* glb, T* grb) {
  constexpr int64_t kRows = Tile::kRows;
  constexpr int64_t kCols = Tile::kVectors * Tile::kBytes / static_cast<int64_t>(sizeof(T));
  const auto& g = p.g;
  const int64_t D = g.out_channels, C = g.channels, W_out = g.out_width;
  const int64_t q_left = p.left_off[i], q0 = p.right_off[i * D];
  T tile[kRows * kCols];
  const auto add_tile = [&](T* dst, int64_t c0) {
    for (int64_t a = 0; a < std::min<int64_t>(kRows, C - c0); ++a) {
      T* row = dst + (c0 + a) * p.phase_len;
      for (int64_t v = 0; v < kCols; ++v) row[v] += tile[a * kCols + v];
    }
  };
  for (int64_t x0 = 0; x0 < W_out; x0 += kCols) {
    for (int64_t c0 = 0; c0 < C; c0 += kRows) {
      outer_block<T, Tile::kBytes, kRows, Tile::kVectors>(
          tile, kCols, rb + c0 * p.phase_len + q0 + x0, p.phase_len, 1,
          h + x0 * p.h_stride + x0, p.h_stride, kCols + D - 1);
      add_tile(glb + q_left + x0, c0);
    }
  }
  for (int64_t j0 = q0; j0 < q0 + W_out + D - 1; j0 += kCols) {
    const int64_t x_lo = std::max<int64_t>(0, j0 - q0 - D + 1);
    const int64_t x_hi = std::min<int64_t>(W_out, j0 + kCols - q0);
    if (x_lo >= x_hi) continue;
    for (int64_t c0 = 0; c0 < C; c0 += kRows) {
      outer_block<T, Tile::kBytes, kRows, Tile::kVectors>(
          tile, kCols, lb + c0 * p.phase_len + q_left + x_lo, p.phase_len, 1,
          gt + x_lo * p.gt_stride + (j0 - x_lo - q0 + kMaxBlock), p.gt_stride - 1,
          x_hi - x_lo);
      add_tile(grb + j0, c0);
    }
  }
}

// The per-row steps as one function per instruction set (isa.h); each inlines the kernels.
template <typename T>
struct RowKernels {
  using Forward = void (*)(const RowPlan&, int64_t, const T*, const T*, T*);
  using Grad = void (*)(const RowPlan&, int64_t, const T*, const T*, T*);
  using GradGemm = void (*)(const RowPlan&, int64_t, const T*, const T*, const T*, const T*,
                           T*, T*);
  Forward forward, forward_gemm;
  Grad grad_left, grad_right;
  GradGemm grad_gemm;
};

template <typename T>
void forward_default(const RowPlan& p, int64_t i, const T* lb, const T* rb, T* acc) {
  forward_terms<T, TilingDefault>(p, i, lb, rb, acc);
}
template <typename T>
void grad_gemm_default(const RowPlan& p, int64_t i, const T* gt, const T* h, const T* lb,
                         const T* rb, T* glb, T* grb) {
  grad_gemm_terms<T, OuterDefault>(p, i, gt, h, lb, rb, glb, grb);
}
template <typename T>
void forward_gemm_default(const RowPlan& p, int64_t i, const T* lb, const T* rb, T* acc) {
  forward_gemm_terms<T, OuterDefault>(p, i, lb, rb, acc);
}
template <typename T>
void grad_left_default(const RowPlan& p, int64_t i, const T* grad, const T* rb, T* glb) {
  grad_left_terms<T, TilingDefault>(p, i, grad, rb, glb);
}
template <typename T>
void grad_right_default(const RowPlan& p, int64_t i, const T* grad, const T* lb, T* grb) {
  grad_right_terms<T, TilingDefault>(p, i, grad, lb, grb);
}

#if CRL_HAS_X86_ISA_DISPATCH
template <typename T>
CRL_TARGET_AVX512 void forward_avx512(const RowPlan& p, int64_t i, const T* lb, const T* rb,
                                      T* acc) {
  forward_terms<T, TilingAvx512>(p, i, lb, rb, acc);
}
template <typename T>
CRL_TARGET_AVX512 void grad_gemm_avx512(const RowPlan& p, int64_t i, const T* gt, const T* h, const T* lb,
                         const T* rb, T* glb, T* grb) {
  grad_gemm_terms<T, GradOuterAvx512>(p, i, gt, h, lb, rb, glb, grb);
}
template <typename T>
CRL_TARGET_AVX512 void forward_gemm_avx512(const RowPlan& p, int64_t i, const T* lb,
                                           const T* rb, T* acc) {
  forward_gemm_terms<T, OuterAvx512>(p, i, lb, rb, acc);
}
template <typename T>
CRL_TARGET_AVX512 void grad_left_avx512(const RowPlan& p, int64_t i, const T* grad, const T* rb,
                                        T* glb) {
  grad_left_terms<T, TilingAvx512>(p, i, grad, rb, glb);
}
template <typename T>
CRL_TARGET_AVX512 void grad_right_avx512(const RowPlan& p, int64_t i, const T* grad,
                                         const T* lb, T* grb) {
  grad_right_terms<T, TilingAvx512>(p, i, grad, lb, grb);
}
template <typename T>
CRL_TARGET_AVX2 void forward_avx2(const RowPlan& p, int64_t i, const T* lb, const T* rb, T* acc) {
  forward_terms<T, TilingAvx2>(p, i, lb, rb, acc);
}
template <typename T>
CRL_TARGET_AVX2 void grad_gemm_avx2(const RowPlan& p, int64_t i, const T* gt, const T* h, const T* lb,
                         const T* rb, T* glb, T* grb) {
  grad_gemm_terms<T, OuterAvx2>(p, i, gt, h, lb, rb, glb, grb);
}
template <typename T>
CRL_TARGET_AVX2 void forward_gemm_avx2(const RowPlan& p, int64_t i, const T* lb, const T* rb,
                                       T* acc) {
  forward_gemm_terms<T, OuterAvx2>(p, i, lb, rb, acc);
}
template <typename T>
CRL_TARGET_AVX2 void grad_left_avx2(const RowPlan& p, int64_t i, const T* grad, const T* rb,
                                    T* glb) {
  grad_left_terms<T, TilingAvx2>(p, i, grad, rb, glb);
}
template <typename T>
CRL_TARGET_AVX2 void grad_right_avx2(const RowPlan& p, int64_t i, const T* grad, const T* lb,
                                     T* grb) {
  grad_right_terms<T, TilingAvx2>(p, i, grad, lb, grb);
}
#endif

template <typename T>
RowKernels<T> row_kernels() {
#if CRL_HAS_X86_ISA_DISPATCH
  switch (cpu_isa()) {
    case CpuIsa::kAvx512:
      return {&forward_avx512<T>, &forward_gemm_avx512<T>, &grad_left_avx512<T>,
              &grad_right_avx512<T>, &grad_gemm_avx512<T>};
    case CpuIsa::kAvx2:
      return {&forward_avx2<T>, &forward_gemm_avx2<T>, &grad_left_avx2<T>,
              &grad_right_avx2<T>, &grad_gemm_avx2<T>};
    default:
      break;
  }
#endif
  return {&forward_default<T>, &forward_gemm_default<T>, &grad_left_default<T>,
          &grad_right_default<T>, &grad_gemm_default<T>};
}

// dst[d * dst_stride + x] = scale * src[x * D + d] for x < W_out, d < D, in 16 x 16 blocks
// so that both sides stay within a few cache lines (a plain loop strides one of them).
template <typename scalar_t, typename T>
void store_transposed(const T* src, int64_t W_out, int64_t D, T scale, scalar_t* dst,
                      int64_t dst_stride) {
  constexpr int64_t kBlock = 16;
  for (int64_t d0 = 0; d0 < D; d0 += kBlock) {
    const int64_t d1 = std::min(D, d0 + kBlock);
    for (int64_t x0 = 0; x0 < W_out; x0 += kBlock) {
      const int64_t x1 = std::min(W_out, x0 + kBlock);
      for (int64_t d = d0; d < d1; ++d) {
        for (int64_t x = x0; x < x1; ++x) {
          dst[d * dst_stride + x] = static_cast<scalar_t>(src[x * D + d] * scale);
        }
      }
    }
  }
}

// Forward over all N * H_out output rows. T is the accumulation type (float for half/bf16).
template <typename scalar_t, typename T>
void forward_cpu(const RowPlan& p, const at::Tensor& left, const at::Tensor& right,
                 at::Tensor& out) {
  const auto& g = p.g;
  const auto kernels = row_kernels<T>();
  // Unit strides make the band a plain diagonal band of a matrix product (forward_gemm_terms).
  const bool gemm = g.stride_1 == 1 && g.stride_2 == 1;
  const auto forward = gemm ? kernels.forward_gemm : kernels.forward;
  const scalar_t* lp = left.const_data_ptr<scalar_t>();
  const scalar_t* rp = right.const_data_ptr<scalar_t>();
  scalar_t* op = out.mutable_data_ptr<scalar_t>();
  const auto ls = left.strides(), rs = right.strides(), os = out.strides();
  const T scale = static_cast<T>(correlation1d_scale(g));
  at::parallel_for(0, left.size(0) * g.out_height, 1, [&](int64_t begin, int64_t end) {
    std::vector<T> lbuf(p.buffer_alloc()), rbuf(p.buffer_alloc());
    std::vector<T> acc(g.out_channels * p.out_len);
    for (int64_t task = begin; task < end; ++task) {
      const int64_t n = task / g.out_height, y = task % g.out_height;
      std::fill(acc.begin(), acc.end(), T(0));
      for (int64_t j = 0; j < g.kernel_size; ++j) {
        const int64_t row = correlation1d_window_y(g, y) + j;
        // The next task's first window row (if this thread has one) is fetched meanwhile.
        const bool prefetch = j + 1 == g.kernel_size && task + 1 < end;
        const int64_t next_n = (task + 1) / g.out_height;
        const int64_t next_row = correlation1d_window_y(g, (task + 1) % g.out_height);
        copy_row_to_buffer(p, lp + n * ls[0] + row * ls[2], ls[1], ls[3], lbuf.data(),
                           prefetch ? lp + next_n * ls[0] + next_row * ls[2] : nullptr);
        copy_row_to_buffer(p, rp + n * rs[0] + row * rs[2], rs[1], rs[3], rbuf.data(),
                           prefetch ? rp + next_n * rs[0] + next_row * rs[2] : nullptr);
        for (int64_t i = 0; i < g.kernel_size; ++i) {
          forward(p, i, lbuf.data() + p.origin, rbuf.data() + p.origin, acc.data());
        }
      }
      scalar_t* dst = op + n * os[0] + y * os[2];
      if (gemm) {
        store_transposed(acc.data(), g.out_width, g.out_channels, scale, dst, os[1]);
      } else {
        for (int64_t d = 0; d < g.out_channels; ++d) {
          const T* src = acc.data() + d * p.out_len;
          for (int64_t x = 0; x < g.out_width; ++x) {
            dst[d * os[1] + x] = static_cast<scalar_t>(src[x] * scale);
          }
        }
      }
    }
  });
}

// Writes scale * buffer back into row `dst` of a grad tensor (inverse of copy_row_to_buffer).
template <typename scalar_t, typename T>
void store_row_buffer(const RowPlan& p, const T* buf, T scale, scalar_t* dst, int64_t stride_c) {
  const auto& g = p.g;
  const int64_t shift = g.pad + p.margin;
  for (int64_t c = 0; c < g.channels; ++c) {
    const T* src = buf + c * p.phase_len + p.origin;
    scalar_t* row = dst + c * stride_c;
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

// Backward over all N * H input rows: each gathers from the output rows whose windows hold it.
template <typename scalar_t, typename T>
void backward_cpu(const RowPlan& p, const at::Tensor& grad_out, const at::Tensor& left,
                  const at::Tensor& right, at::Tensor& grad_left, at::Tensor& grad_right) {
  const auto& g = p.g;
  const auto kernels = row_kernels<T>();
  const scalar_t* gp = grad_out.const_data_ptr<scalar_t>();
  const scalar_t* lp = left.const_data_ptr<scalar_t>();
  const scalar_t* rp = right.const_data_ptr<scalar_t>();
  scalar_t* glp = grad_left.mutable_data_ptr<scalar_t>();
  scalar_t* grp = grad_right.mutable_data_ptr<scalar_t>();
  const auto gs = grad_out.strides(), ls = left.strides(), rs = right.strides();
  const auto os = grad_left.strides();  // grad_left and grad_right are contiguous, alike
  const T scale = static_cast<T>(correlation1d_scale(g));
  const bool gemm = g.stride_1 == 1 && g.stride_2 == 1;  // as in forward_cpu
  at::parallel_for(0, left.size(0) * g.height, 1, [&](int64_t begin, int64_t end) {
    std::vector<T> lbuf(p.buffer_alloc()), rbuf(p.buffer_alloc());
    std::vector<T> glbuf(p.buffer_size()), grbuf(p.buffer_size());
    std::vector<T> gbuf(gemm ? g.out_channels * g.out_width : g.out_channels * p.grad_len);
    std::vector<T> gt(gemm ? p.gt_size : 0), h(gemm ? p.h_size : 0);
    for (int64_t task = begin; task < end; ++task) {
      const int64_t n = task / g.height, row = task % g.height;
      int64_t first = 0, last = -1;
      correlation1d_rows_using(g, row, &first, &last);
      zero_accumulated(p, glbuf.data());
      zero_accumulated(p, grbuf.data());
      if (first <= last) {
        const bool prefetch = task + 1 < end;
        const int64_t next_n = (task + 1) / g.height, next_row = (task + 1) % g.height;
        copy_row_to_buffer(p, lp + n * ls[0] + row * ls[2], ls[1], ls[3], lbuf.data(),
                           prefetch ? lp + next_n * ls[0] + next_row * ls[2] : nullptr);
        copy_row_to_buffer(p, rp + n * rs[0] + row * rs[2], rs[1], rs[3], rbuf.data(),
                           prefetch ? rp + next_n * rs[0] + next_row * rs[2] : nullptr);
      }
      for (int64_t y = first; y <= last; ++y) {
        if (gemm) {
          copy_grad_skewed(p, gp + n * gs[0] + y * gs[2], gs[1], gs[3], gbuf.data(), gt.data(),
                           h.data());
          for (int64_t i = 0; i < g.kernel_size; ++i) {
            kernels.grad_gemm(p, i, gt.data(), h.data(), lbuf.data() + p.origin,
                              rbuf.data() + p.origin, glbuf.data() + p.origin,
                              grbuf.data() + p.origin);
          }
          continue;
        }
        copy_grad_to_buffer(p, gp + n * gs[0] + y * gs[2], gs[1], gs[3], gbuf.data());
        const T* grad = gbuf.data() + p.grad_origin;
        for (int64_t i = 0; i < g.kernel_size; ++i) {
          kernels.grad_left(p, i, grad, rbuf.data() + p.origin, glbuf.data() + p.origin);
          kernels.grad_right(p, i, grad, lbuf.data() + p.origin, grbuf.data() + p.origin);
        }
      }
      store_row_buffer(p, glbuf.data(), scale, glp + n * os[0] + row * os[2], os[1]);
      store_row_buffer(p, grbuf.data(), scale, grp + n * os[0] + row * os[2], os[1]);
    }
  });
}

at::Tensor correlation1d_cpu(const at::Tensor& left, const at::Tensor& right, int64_t pad,
                             int64_t kernel_size, int64_t max_displacement, int64_t stride_1,
                             int64_t stride_2, int64_t single_direction) {
  const auto g = check_correlation1d_args("crl::correlation1d", left, right, pad, kernel_size,
                                          max_displacement, stride_1, stride_2, single_direction);
  auto out = at::empty({left.size(0), g.out_channels, g.out_height, g.out_width}, left.options());
  if (out.numel() == 0) return out;
  const RowPlan plan = make_row_plan(g);
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, left.scalar_type(),
                                  "crl::correlation1d", [&] {
                                    using acc_t = at::opmath_type<scalar_t>;
                                    forward_cpu<scalar_t, acc_t>(plan, left, right, out);
                                  });
  return out;
}

std::tuple<at::Tensor, at::Tensor> correlation1d_backward_cpu(
    const at::Tensor& grad_output, const at::Tensor& left, const at::Tensor& right, int64_t pad,
    int64_t kernel_size, int64_t max_displacement, int64_t stride_1, int64_t stride_2,
    int64_t single_direction) {
  const auto g = check_correlation1d_backward_args(grad_output, left, right, pad, kernel_size,
                                                   max_displacement, stride_1, stride_2,
                                                   single_direction);
  auto grad_left = at::empty(left.sizes(), left.options().memory_format(at::MemoryFormat::Contiguous));
  auto grad_right = at::empty(left.sizes(), left.options().memory_format(at::MemoryFormat::Contiguous));
  if (grad_left.numel() == 0) return {grad_left, grad_right};
  const RowPlan plan = make_row_plan(g);
  AT_DISPATCH_FLOATING_TYPES_AND2(
      at::kHalf, at::kBFloat16, left.scalar_type(), "crl::correlation1d_backward", [&] {
        using acc_t = at::opmath_type<scalar_t>;
        backward_cpu<scalar_t, acc_t>(plan, grad_output, left, right, grad_left, grad_right);
      });
  return {grad_left, grad_right};
}

}  // namespace
}  // namespace crl

TORCH_LIBRARY_IMPL(crl, CPU, m) {
  m.impl("correlation1d", &crl::correlation1d_cpu);
  m.impl("correlation1d_backward", &crl::correlation1d_backward_cpu);
}
