// CPU implementation of crl::warp and crl::warp_backward (formula: csrc/warp.h).
//
// Work is split over the N x H image rows with at::parallel_for, so batch 1 uses every core.
// Within a row the taps of every column are computed once (warp_sample) and reused by all C
// channels. The backward scatters into the image gradient sequentially inside its row, so no
// two threads touch the same element and the result is bitwise deterministic (no atomics).
//
// Speed: columns go in blocks of kBlock, classified once per row (shared by the C channels):
// - consecutive: x0(x + 1) = x0(x) + 1 across the block (a disparity that is locally constant).
//   The two taps are two contiguous vectors: plain vector loads, and the image-gradient scatter
//   is a vector add of (1 - a) g plus a g shifted by one column.
// - window: every left tap lies within [x0(first), x0(first) + 2 kLanes - 2] (a smooth
//   disparity whose taps repeat or skip: 78% of the blocks of bench/warp.py's smooth map, which
//   changes by up to 0.26 px per pixel, against 22% consecutive). On AVX-512 the taps come from two vector loads permuted in
//   registers (vpermt2ps), which is several times cheaper than a hardware gather.
// - gather: anything else (occlusion edges, noise): hardware gathers on AVX2 / AVX-512.
// Blocks that are not consecutive scatter column by column into kStreams accumulator rows,
// column x into row x mod kStreams, summed at the end: neighbouring columns hit the same or
// adjacent elements, and one row would chain every store to the next load (store forwarding
// latency, or memory-ordering stalls where the aliasing is irregular). All paths give the same
// sums up to the order of additions, which is fixed by W alone (not by the thread count).
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/OpMathType.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <algorithm>
#include <vector>

#include "cpu/isa.h"
#include "warp.h"

#if CRL_HAS_X86_ISA_DISPATCH
#include <immintrin.h>
#endif

namespace crl {
namespace {

constexpr int64_t kBlock = 16;

// Each channel row is copied into a zero-padded buffer, row[k] = I(k - 3) with zeros at
// k < 3 and k >= W + 3, so that the clamped taps x0 in [-2, W+1] and x0 + 1 (warp_sample) read
// row[x0 + 3] and row[x0 + 4] with no bounds test. The right pad also covers a window block's
// two vector loads, row[b .. b + 2 kBlock - 1] for b <= W + 4.
constexpr int32_t kPadLeft = 3;
constexpr int64_t kPadRight = 2 * kBlock + 1;
constexpr int64_t kPadTotal = kPadLeft + kPadRight;

// Accumulator rows of the non-consecutive image-gradient scatter (see the top of the file).
constexpr int64_t kStreams = 4;

// How a block of kBlock columns reads its taps (see the top of the file).
enum class BlockKind : uint8_t { kConsecutive, kWindow, kGather };

// Columns per AVX-512 register (16 floats, 8 doubles); a window block reads 2 kLanes taps from
// each group of kLanes columns.
template <typename acc_t>
constexpr int32_t kLanes = static_cast<int32_t>(64 / sizeof(acc_t));

// The kind of the block of left taps b[0 .. kBlock): consecutive, window (each group of
// kLanes columns within [b[g], b[g] + 2 kLanes - 2] of its first column g), or gather.
template <typename acc_t>
CRL_INLINE BlockKind classify_block(const int32_t* b) {
  int32_t not_consecutive = 0, outside_window = 0;
#pragma omp simd reduction(+ : not_consecutive, outside_window)
  for (int32_t k = 0; k < kBlock; ++k) {
    not_consecutive += b[k] != b[0] + k;
    const int32_t offset = b[k] - b[k / kLanes<acc_t> * kLanes<acc_t>];
    outside_window += offset < 0 || offset > 2 * kLanes<acc_t> - 2;
  }
  if (not_consecutive == 0) return BlockKind::kConsecutive;
  return outside_window == 0 ? BlockKind::kWindow : BlockKind::kGather;
}

// The samples of one image row: padded tap index, fraction, and the kind of every full block.
template <typename acc_t>
struct RowSamples {
  std::vector<int32_t> base;  // x0 + kPadLeft, an index into the padded row
  std::vector<acc_t> frac;
  std::vector<BlockKind> kind;  // per full block of kBlock columns

  explicit RowSamples(int64_t width) : base(width), frac(width), kind(width / kBlock) {}

  template <typename scalar_t>
  CRL_INLINE void fill(const scalar_t* disparity, int64_t width) {
    int32_t* b = base.data();
    acc_t* a = frac.data();
    const acc_t w = static_cast<acc_t>(width);
    // A 32-bit counter: int64 -> float conversions would not vectorise without AVX-512DQ.
#pragma omp simd
    for (int32_t x = 0; x < static_cast<int32_t>(width); ++x) {
      int32_t left;
      a[x] = warp_sample<acc_t>(static_cast<acc_t>(x), static_cast<acc_t>(disparity[x]), w, left);
      b[x] = left + kPadLeft;
    }
    for (int64_t block = 0; block < width / kBlock; ++block) {
      kind[block] = classify_block<acc_t>(b + block * kBlock);
    }
  }
};

// Copies one channel row into `padded` (W + kPadTotal entries, the zeros already in place).
template <typename scalar_t, typename acc_t>
CRL_INLINE void load_padded(const scalar_t* in, acc_t* padded, int64_t width) {
#pragma omp simd
  for (int64_t x = 0; x < width; ++x) {
    padded[x + kPadLeft] = static_cast<acc_t>(in[x]);
  }
}

// The taps of a block that is not consecutive: left[k] = row[b[k]], right[k] = row[b[k] + 1].
// Hardware gathers (vgatherdps / vgatherdpd) measure about twice as fast here as the scalar
// loads GCC emits for row[b[x]] (its default tuning avoids gathers). The intrinsics sit in
// functions of their own target, which inline into the per-ISA wrappers below.
#if CRL_HAS_X86_ISA_DISPATCH
CRL_TARGET_AVX512 inline void gather_block_avx512(const float* row, const int32_t* b,
                                                  float* left, float* right) {
  static_assert(kBlock == 16, "one zmm of float indices per block");
  const __m512i index = _mm512_loadu_si512(b);
  _mm512_storeu_ps(left, _mm512_i32gather_ps(index, row, 4));
  _mm512_storeu_ps(right, _mm512_i32gather_ps(index, row + 1, 4));
}
CRL_TARGET_AVX512 inline void gather_block_avx512(const double* row, const int32_t* b,
                                                  double* left, double* right) {
  for (int64_t k = 0; k < kBlock; k += 8) {
    const __m256i index = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(b + k));
    _mm512_storeu_pd(left + k, _mm512_i32gather_pd(index, row, 8));
    _mm512_storeu_pd(right + k, _mm512_i32gather_pd(index, row + 1, 8));
  }
}
CRL_TARGET_AVX2 inline void gather_block_avx2(const float* row, const int32_t* b, float* left,
                                              float* right) {
  for (int64_t k = 0; k < kBlock; k += 8) {
    const __m256i index = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(b + k));
    _mm256_storeu_ps(left + k, _mm256_i32gather_ps(row, index, 4));
    _mm256_storeu_ps(right + k, _mm256_i32gather_ps(row + 1, index, 4));
  }
}
CRL_TARGET_AVX2 inline void gather_block_avx2(const double* row, const int32_t* b, double* left,
                                              double* right) {
  for (int64_t k = 0; k < kBlock; k += 4) {
    const __m128i index = _mm_loadu_si128(reinterpret_cast<const __m128i*>(b + k));
    _mm256_storeu_pd(left + k, _mm256_i32gather_pd(row, index, 8));
    _mm256_storeu_pd(right + k, _mm256_i32gather_pd(row + 1, index, 8));
  }
}

// The taps of a window block from two vector loads at its first tap, permuted in registers.
CRL_TARGET_AVX512 inline void window_block_avx512(const float* row, const int32_t* b,
                                                  float* left, float* right) {
  const __m512 low = _mm512_loadu_ps(row + b[0]);
  const __m512 high = _mm512_loadu_ps(row + b[0] + 16);
  const __m512i local = _mm512_sub_epi32(_mm512_loadu_si512(b), _mm512_set1_epi32(b[0]));
  const __m512i next = _mm512_add_epi32(local, _mm512_set1_epi32(1));
  _mm512_storeu_ps(left, _mm512_permutex2var_ps(low, local, high));
  _mm512_storeu_ps(right, _mm512_permutex2var_ps(low, next, high));
}
CRL_TARGET_AVX512 inline void window_block_avx512(const double* row, const int32_t* b,
                                                  double* left, double* right) {
  for (int64_t k = 0; k < kBlock; k += 8) {
    const __m512d low = _mm512_loadu_pd(row + b[k]);
    const __m512d high = _mm512_loadu_pd(row + b[k] + 8);
    const __m256i offset = _mm256_sub_epi32(
        _mm256_loadu_si256(reinterpret_cast<const __m256i*>(b + k)), _mm256_set1_epi32(b[k]));
    const __m512i local = _mm512_cvtepi32_epi64(offset);
    const __m512i next = _mm512_add_epi64(local, _mm512_set1_epi64(1));
    _mm512_storeu_pd(left + k, _mm512_permutex2var_pd(low, local, high));
    _mm512_storeu_pd(right + k, _mm512_permutex2var_pd(low, next, high));
  }
}
#endif

template <CpuIsa Isa, typename acc_t>
CRL_INLINE void gather_block(const acc_t* row, const int32_t* b, acc_t* left, acc_t* right) {
#if CRL_HAS_X86_ISA_DISPATCH
  if constexpr (Isa == CpuIsa::kAvx512) {
    return gather_block_avx512(row, b, left, right);
  } else if constexpr (Isa == CpuIsa::kAvx2) {
    return gather_block_avx2(row, b, left, right);
  }
#endif
  for (int64_t k = 0; k < kBlock; ++k) {
    left[k] = row[b[k]];
    right[k] = row[b[k] + 1];
  }
}

// The left and right taps of block `x` (kBlock columns from x): two vectors of the padded row
// when the block is consecutive, else permuted (window blocks on AVX-512) or gathered into
// `left_buffer` / `right_buffer`.
template <CpuIsa Isa, typename acc_t>
CRL_INLINE void block_taps(const RowSamples<acc_t>& samples, const acc_t* row, int64_t x,
                           acc_t* left_buffer, acc_t* right_buffer, const acc_t*& left,
                           const acc_t*& right) {
  const int32_t* b = samples.base.data() + x;
  const BlockKind kind = samples.kind[x / kBlock];
  if (kind == BlockKind::kConsecutive) {
    left = row + b[0];
    right = row + b[0] + 1;
    return;
  }
  left = left_buffer;
  right = right_buffer;
#if CRL_HAS_X86_ISA_DISPATCH
  if constexpr (Isa == CpuIsa::kAvx512) {
    if (kind == BlockKind::kWindow) {
      return window_block_avx512(row, b, left_buffer, right_buffer);
    }
  }
#endif
  gather_block<Isa>(row, b, left_buffer, right_buffer);
}

// top = (1 - a) left + a right for the kBlock columns of a block.
template <typename scalar_t, typename acc_t>
CRL_INLINE void interpolate_block(const acc_t* left, const acc_t* right, const acc_t* a,
                                  scalar_t* out) {
#pragma omp simd
  for (int64_t k = 0; k < kBlock; ++k) {
    out[k] = static_cast<scalar_t>((acc_t(1) - a[k]) * left[k] + a[k] * right[k]);
  }
}

// grad_d += g (left - right), i.e. g d top / d d, for the kBlock columns of a block.
template <typename scalar_t, typename acc_t>
CRL_INLINE void slope_block(const acc_t* left, const acc_t* right, const scalar_t* g,
                            acc_t* grad_d) {
#pragma omp simd
  for (int64_t k = 0; k < kBlock; ++k) {
    grad_d[k] += static_cast<acc_t>(g[k]) * (left[k] - right[k]);
  }
}

// The same two for the last W mod kBlock columns, reading the padded row directly.
template <typename scalar_t, typename acc_t>
CRL_INLINE void interpolate_tail(const acc_t* row, const int32_t* b, const acc_t* a,
                                 scalar_t* out, int64_t n) {
  for (int64_t x = 0; x < n; ++x) {
    out[x] = static_cast<scalar_t>((acc_t(1) - a[x]) * row[b[x]] + a[x] * row[b[x] + 1]);
  }
}

template <typename scalar_t, typename acc_t>
CRL_INLINE void slope_tail(const acc_t* row, const int32_t* b, const scalar_t* g, acc_t* grad_d,
                           int64_t n) {
  for (int64_t x = 0; x < n; ++x) {
    grad_d[x] += static_cast<acc_t>(g[x]) * (row[b[x]] - row[b[x] + 1]);
  }
}

// shares[2k] = (1 - a) g and shares[2k + 1] = a g: what column k adds to its two taps.
template <typename scalar_t, typename acc_t>
CRL_INLINE void shares_of(const acc_t* a, const scalar_t* g, acc_t* shares, int64_t n) {
#pragma omp simd
  for (int64_t k = 0; k < n; ++k) {
    const acc_t gk = static_cast<acc_t>(g[k]);
    shares[2 * k] = (acc_t(1) - a[k]) * gk;
    shares[2 * k + 1] = a[k] * gk;
  }
}

// dst[0 .. 2) += pair[0 .. 2); both loads come first so the compiler can make this one
// two-element vector add.
template <typename acc_t>
CRL_INLINE void add_pair(acc_t* dst, const acc_t* pair) {
  const acc_t left = dst[0] + pair[0];
  const acc_t right = dst[1] + pair[1];
  dst[0] = left;
  dst[1] = right;
}

// acc[x mod kStreams][b] += (1 - a) g and acc[x mod kStreams][b + 1] += a g for columns
// [0, n) (shares from shares_of), in column order within each accumulator row; `acc` holds
// kStreams rows `stride` apart. Never `omp simd`: two columns may hit the same element.
template <typename acc_t>
CRL_INLINE void scatter_streams(const int32_t* b, const acc_t* shares, acc_t* acc,
                                int64_t stride, int64_t n) {
  int64_t x = 0;
  for (; x + kStreams <= n; x += kStreams) {
#pragma GCC unroll 4
    for (int64_t s = 0; s < kStreams; ++s) {
      add_pair(acc + s * stride + b[x + s], shares + 2 * (x + s));
    }
  }
  for (; x < n; ++x) {
    add_pair(acc + (x % kStreams) * stride + b[x], shares + 2 * x);
  }
}

// The same for a consecutive block starting at dst = grad_row + b0: element k gets the left
// share of column k and the right share of column k - 1.
template <typename scalar_t, typename acc_t>
CRL_INLINE void scatter_block(const acc_t* a, const scalar_t* g, acc_t* dst) {
  acc_t left[kBlock];
  acc_t right[kBlock + 1];
  right[0] = acc_t(0);
#pragma omp simd
  for (int64_t k = 0; k < kBlock; ++k) {
    const acc_t gk = static_cast<acc_t>(g[k]);
    left[k] = (acc_t(1) - a[k]) * gk;
    right[k + 1] = a[k] * gk;
  }
#pragma omp simd
  for (int64_t k = 0; k < kBlock; ++k) {
    dst[k] += left[k] + right[k];
  }
  dst[kBlock] += right[kBlock];
}

// Pointers (contiguous N x C x H x W images, N x 1 x H x W disparity) and sizes of one call.
template <typename scalar_t>
struct WarpArgs {
  const scalar_t* image;
  const scalar_t* disparity;
  const scalar_t* grad_top;  // backward only
  scalar_t* top;             // forward only
  scalar_t* grad_image;      // backward only
  scalar_t* grad_disparity;  // backward only
  int64_t channels, height, width;
};

// Rows [begin, end) of the flattened N x H row index.
template <CpuIsa Isa, typename scalar_t>
CRL_INLINE void forward_rows(const WarpArgs<scalar_t>& args, int64_t begin, int64_t end) {
  using acc_t = at::opmath_type<scalar_t>;
  const int64_t channels = args.channels, height = args.height, width = args.width;
  const int64_t tail = width / kBlock * kBlock;
  RowSamples<acc_t> samples(width);
  std::vector<acc_t> padded(width + kPadTotal, acc_t(0));
  const int32_t* b = samples.base.data();
  const acc_t* a = samples.frac.data();
  const acc_t* row = padded.data();
  alignas(64) acc_t left_buffer[kBlock];
  alignas(64) acc_t right_buffer[kBlock];
  for (int64_t r = begin; r < end; ++r) {
    const int64_t n = r / height, y = r % height;
    samples.fill(args.disparity + r * width, width);
    for (int64_t c = 0; c < channels; ++c) {
      const int64_t offset = ((n * channels + c) * height + y) * width;
      load_padded(args.image + offset, padded.data(), width);
      scalar_t* out = args.top + offset;
      for (int64_t x = 0; x < tail; x += kBlock) {
        const acc_t *left, *right;
        block_taps<Isa>(samples, row, x, left_buffer, right_buffer, left, right);
        interpolate_block(left, right, a + x, out + x);
      }
      interpolate_tail(row, b + tail, a + tail, out + tail, width - tail);
    }
  }
}

// The image gradient of one channel row: accumulates into kStreams zeroed rows `stride` apart
// (consecutive blocks into the first), then stores their sum. Also adds the channel's share of
// the disparity gradient to grad_d.
template <CpuIsa Isa, typename scalar_t, typename acc_t>
CRL_INLINE void backward_channel_row(const RowSamples<acc_t>& samples, const acc_t* row,
                                     const scalar_t* g, acc_t* acc, int64_t stride,
                                     acc_t* grad_d, scalar_t* gi, int64_t width) {
  const int64_t tail = width / kBlock * kBlock;
  const int32_t* b = samples.base.data();
  const acc_t* a = samples.frac.data();
  alignas(64) acc_t left_buffer[kBlock];
  alignas(64) acc_t right_buffer[kBlock];
  alignas(64) acc_t shares[2 * kBlock];
  std::fill(acc, acc + kStreams * stride, acc_t(0));
  for (int64_t x = 0; x < tail; x += kBlock) {
    const acc_t *left, *right;
    block_taps<Isa>(samples, row, x, left_buffer, right_buffer, left, right);
    slope_block(left, right, g + x, grad_d + x);
    if (samples.kind[x / kBlock] == BlockKind::kConsecutive) {
      scatter_block(a + x, g + x, acc + b[x]);
    } else {
      shares_of(a + x, g + x, shares, kBlock);
      scatter_streams(b + x, shares, acc, stride, kBlock);
    }
  }
  slope_tail(row, b + tail, g + tail, grad_d + tail, width - tail);
  shares_of(a + tail, g + tail, shares, width - tail);
  scatter_streams(b + tail, shares, acc, stride, width - tail);
  static_assert(kStreams == 4, "the sum below adds four rows");
  const acc_t* s0 = acc + kPadLeft;
  const acc_t* s1 = s0 + stride;
  const acc_t* s2 = s1 + stride;
  const acc_t* s3 = s2 + stride;
#pragma omp simd
  for (int64_t x = 0; x < width; ++x) {
    gi[x] = static_cast<scalar_t>((s0[x] + s1[x]) + (s2[x] + s3[x]));
  }
}

template <CpuIsa Isa, typename scalar_t>
CRL_INLINE void backward_rows(const WarpArgs<scalar_t>& args, int64_t begin, int64_t end) {
  using acc_t = at::opmath_type<scalar_t>;
  const int64_t channels = args.channels, height = args.height, width = args.width;
  const int64_t stride = width + kPadTotal;
  RowSamples<acc_t> samples(width);
  std::vector<acc_t> padded(stride, acc_t(0));
  std::vector<acc_t> accumulators(kStreams * stride);
  std::vector<acc_t> grad_d(width);
  for (int64_t r = begin; r < end; ++r) {
    const int64_t n = r / height, y = r % height;
    samples.fill(args.disparity + r * width, width);
    std::fill(grad_d.begin(), grad_d.end(), acc_t(0));
    for (int64_t c = 0; c < channels; ++c) {
      const int64_t offset = ((n * channels + c) * height + y) * width;
      load_padded(args.image + offset, padded.data(), width);
      backward_channel_row<Isa>(samples, padded.data(), args.grad_top + offset,
                                accumulators.data(), stride, grad_d.data(),
                                args.grad_image + offset, width);
    }
    scalar_t* gd = args.grad_disparity + r * width;
#pragma omp simd
    for (int64_t x = 0; x < width; ++x) {
      gd[x] = static_cast<scalar_t>(grad_d[x]);
    }
  }
}

// The row loops as kernels of run_for_cpu_isa (csrc/cpu/isa.h): compiled for AVX-512,
// AVX2+FMA or baseline, chosen at run time.
struct ForwardRows {
  template <CpuIsa Isa, typename scalar_t>
  static CRL_INLINE void run(const WarpArgs<scalar_t>& args, int64_t begin, int64_t end) {
    forward_rows<Isa>(args, begin, end);
  }
};
struct BackwardRows {
  template <CpuIsa Isa, typename scalar_t>
  static CRL_INLINE void run(const WarpArgs<scalar_t>& args, int64_t begin, int64_t end) {
    backward_rows<Isa>(args, begin, end);
  }
};

// Rows per parallel task: enough work (about 16k pixels) to amortise the task's setup.
int64_t grain_rows(int64_t channels, int64_t width) {
  return std::max<int64_t>(1, 16384 / std::max<int64_t>(1, channels * width));
}

at::Tensor warp_cpu(const at::Tensor& image_arg, const at::Tensor& disparity_arg) {
  constexpr const char* op = "crl::warp";
  check_warp_inputs(op, image_arg, disparity_arg);
  const at::Tensor image = image_arg.contiguous();
  const at::Tensor disparity = disparity_arg.contiguous();
  at::Tensor top = at::empty_like(image, at::MemoryFormat::Contiguous);
  if (top.numel() == 0) {
    return top;
  }
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, image.scalar_type(), "warp_cpu", [&] {
    WarpArgs<scalar_t> args{};
    args.image = image.const_data_ptr<scalar_t>();
    args.disparity = disparity.const_data_ptr<scalar_t>();
    args.top = top.mutable_data_ptr<scalar_t>();
    args.channels = image.size(1);
    args.height = image.size(2);
    args.width = image.size(3);
    at::parallel_for(0, image.size(0) * args.height, grain_rows(args.channels, args.width),
                     [&](int64_t begin, int64_t end) {
                       run_for_cpu_isa<ForwardRows>(args, begin, end);
                     });
  });
  return top;
}

std::tuple<at::Tensor, at::Tensor> warp_backward_cpu(const at::Tensor& grad_output_arg,
                                                     const at::Tensor& image_arg,
                                                     const at::Tensor& disparity_arg) {
  constexpr const char* op = "crl::warp_backward";
  check_warp_inputs(op, image_arg, disparity_arg);
  check_warp_grad(op, grad_output_arg, image_arg);
  const at::Tensor grad_output = grad_output_arg.contiguous();
  const at::Tensor image = image_arg.contiguous();
  const at::Tensor disparity = disparity_arg.contiguous();
  at::Tensor grad_image = at::empty_like(image, at::MemoryFormat::Contiguous);
  at::Tensor grad_disparity = at::empty_like(disparity, at::MemoryFormat::Contiguous);
  if (image.numel() == 0) {
    grad_disparity.zero_();  // C == 0 leaves a non-empty disparity with a zero gradient
    return {grad_image, grad_disparity};
  }
  AT_DISPATCH_FLOATING_TYPES_AND2(
      at::kHalf, at::kBFloat16, image.scalar_type(), "warp_backward_cpu", [&] {
        WarpArgs<scalar_t> args{};
        args.image = image.const_data_ptr<scalar_t>();
        args.disparity = disparity.const_data_ptr<scalar_t>();
        args.grad_top = grad_output.const_data_ptr<scalar_t>();
        args.grad_image = grad_image.mutable_data_ptr<scalar_t>();
        args.grad_disparity = grad_disparity.mutable_data_ptr<scalar_t>();
        args.channels = image.size(1);
        args.height = image.size(2);
        args.width = image.size(3);
        at::parallel_for(0, image.size(0) * args.height, grain_rows(args.channels, args.width),
                         [&](int64_t begin, int64_t end) {
                           run_for_cpu_isa<BackwardRows>(args, begin, end);
                         });
      });
  return {grad_image, grad_disparity};
}

}  // namespace
}  // namespace crl

TORCH_LIBRARY_IMPL(crl, CPU, m) {
  m.impl("warp", &crl::warp_cpu);
  m.impl("warp_backward", &crl::warp_backward_cpu);
}
