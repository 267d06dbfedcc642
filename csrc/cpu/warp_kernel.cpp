// CPU implementation of crl::warp and crl::warp_backward (formula: csrc/warp.h).
//
// Work is split over the N x H image rows with at::parallel_for, so batch 1 uses every core.
// Within a row the taps of every column are computed once (warp_sample) and reused by all C
// channels. The backward scatters into the image gradient sequentially inside its row, so no
// two threads touch the same element and the result is bitwise deterministic (no atomics).
//
// Speed: columns go in blocks of kBlock. Where a block's left taps are consecutive
// (x0(x + 1) = x0(x) + 1, true almost everywhere for a disparity that changes by less than a
// pixel per pixel) the two taps of the block are two contiguous vectors: the forward and the
// disparity gradient use plain vector loads instead of gathers, and the image-gradient
// scatter becomes a vector add of (1 - a) g plus a g shifted by one column. Other blocks gather
// their taps (hardware gathers on AVX2 / AVX-512) and scatter column by column; both give the
// same sums up to the order of additions.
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
// k = 0, 1, 2 and W + 3, W + 4, W + 5, so that the clamped taps x0 in [-2, W+1] and x0 + 1
// (warp_sample) read row[x0 + 3] and row[x0 + 4] with no bounds test.
constexpr int32_t kPadLeft = 3;
constexpr int64_t kPadTotal = 6;

// The samples of one image row: padded tap index, fraction, and which blocks are consecutive.
template <typename acc_t>
struct RowSamples {
  std::vector<int32_t> base;  // x0 + kPadLeft, an index into the padded row
  std::vector<acc_t> frac;
  std::vector<uint8_t> consecutive;  // per full block of kBlock columns

  explicit RowSamples(int64_t width)
      : base(width), frac(width), consecutive(width / kBlock) {}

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
      const int32_t* bb = b + block * kBlock;
      int32_t mismatches = 0;
#pragma omp simd reduction(+ : mismatches)
      for (int32_t k = 0; k < kBlock; ++k) {
        mismatches += bb[k] != bb[0] + k;
      }
      consecutive[block] = mismatches == 0;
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
// when the block is consecutive, else gathered into `left_buffer` / `right_buffer`.
template <CpuIsa Isa, typename acc_t>
CRL_INLINE void block_taps(const RowSamples<acc_t>& samples, const acc_t* row, int64_t x,
                           acc_t* left_buffer, acc_t* right_buffer, const acc_t*& left,
                           const acc_t*& right) {
  const int32_t* b = samples.base.data() + x;
  if (samples.consecutive[x / kBlock]) {
    left = row + b[0];
    right = row + b[0] + 1;
  } else {
    gather_block<Isa>(row, b, left_buffer, right_buffer);
    left = left_buffer;
    right = right_buffer;
  }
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

// grad_row[b] += (1 - a) g and grad_row[b + 1] += a g for columns [0, n), in column order.
// Sequential: two columns may hit the same element, so this loop must never be `omp simd`.
template <typename scalar_t, typename acc_t>
CRL_INLINE void scatter_general(const int32_t* b, const acc_t* a, const scalar_t* g,
                                acc_t* grad_row, int64_t n) {
  for (int64_t x = 0; x < n; ++x) {
    const acc_t gx = static_cast<acc_t>(g[x]);
    grad_row[b[x]] += (acc_t(1) - a[x]) * gx;
    grad_row[b[x] + 1] += a[x] * gx;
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

template <CpuIsa Isa, typename scalar_t>
CRL_INLINE void backward_rows(const WarpArgs<scalar_t>& args, int64_t begin, int64_t end) {
  using acc_t = at::opmath_type<scalar_t>;
  const int64_t channels = args.channels, height = args.height, width = args.width;
  const int64_t tail = width / kBlock * kBlock;
  RowSamples<acc_t> samples(width);
  std::vector<acc_t> padded(width + kPadTotal, acc_t(0));
  std::vector<acc_t> grad_padded(width + kPadTotal);
  std::vector<acc_t> grad_d(width);
  const int32_t* b = samples.base.data();
  const acc_t* a = samples.frac.data();
  const acc_t* row = padded.data();
  acc_t* grad_row = grad_padded.data();
  alignas(64) acc_t left_buffer[kBlock];
  alignas(64) acc_t right_buffer[kBlock];
  for (int64_t r = begin; r < end; ++r) {
    const int64_t n = r / height, y = r % height;
    samples.fill(args.disparity + r * width, width);
    std::fill(grad_d.begin(), grad_d.end(), acc_t(0));
    for (int64_t c = 0; c < channels; ++c) {
      const int64_t offset = ((n * channels + c) * height + y) * width;
      load_padded(args.image + offset, padded.data(), width);
      std::fill(grad_padded.begin(), grad_padded.end(), acc_t(0));
      const scalar_t* g = args.grad_top + offset;
      for (int64_t x = 0; x < tail; x += kBlock) {
        const acc_t *left, *right;
        block_taps<Isa>(samples, row, x, left_buffer, right_buffer, left, right);
        slope_block(left, right, g + x, grad_d.data() + x);
        if (samples.consecutive[x / kBlock]) {
          scatter_block(a + x, g + x, grad_row + b[x]);
        } else {
          scatter_general(b + x, a + x, g + x, grad_row, kBlock);
        }
      }
      slope_tail(row, b + tail, g + tail, grad_d.data() + tail, width - tail);
      scatter_general(b + tail, a + tail, g + tail, grad_row, width - tail);
      scalar_t* gi = args.grad_image + offset;
#pragma omp simd
      for (int64_t x = 0; x < width; ++x) {
        gi[x] = static_cast<scalar_t>(grad_row[x + kPadLeft]);
      }
    }
    scalar_t* gd = args.grad_disparity + r * width;
#pragma omp simd
    for (int64_t x = 0; x < width; ++x) {
      gd[x] = static_cast<scalar_t>(grad_d[x]);
    }
  }
}

// Wrappers per instruction set (csrc/cpu/isa.h): the always-inline row loops compile to
// AVX-512, AVX2+FMA or baseline code inside each, chosen at run time by cpu_isa().
#if CRL_HAS_X86_ISA_DISPATCH
template <typename scalar_t>
CRL_TARGET_AVX512 void forward_rows_avx512(const WarpArgs<scalar_t>& args, int64_t begin,
                                           int64_t end) {
  forward_rows<CpuIsa::kAvx512>(args, begin, end);
}
template <typename scalar_t>
CRL_TARGET_AVX2 void forward_rows_avx2(const WarpArgs<scalar_t>& args, int64_t begin,
                                       int64_t end) {
  forward_rows<CpuIsa::kAvx2>(args, begin, end);
}
template <typename scalar_t>
CRL_TARGET_AVX512 void backward_rows_avx512(const WarpArgs<scalar_t>& args, int64_t begin,
                                            int64_t end) {
  backward_rows<CpuIsa::kAvx512>(args, begin, end);
}
template <typename scalar_t>
CRL_TARGET_AVX2 void backward_rows_avx2(const WarpArgs<scalar_t>& args, int64_t begin,
                                        int64_t end) {
  backward_rows<CpuIsa::kAvx2>(args, begin, end);
}
#endif

template <typename scalar_t>
void forward_rows_dispatch(const WarpArgs<scalar_t>& args, int64_t begin, int64_t end) {
#if CRL_HAS_X86_ISA_DISPATCH
  switch (cpu_isa()) {
    case CpuIsa::kAvx512:
      return forward_rows_avx512(args, begin, end);
    case CpuIsa::kAvx2:
      return forward_rows_avx2(args, begin, end);
    default:
      break;
  }
#endif
  forward_rows<CpuIsa::kDefault>(args, begin, end);
}

template <typename scalar_t>
void backward_rows_dispatch(const WarpArgs<scalar_t>& args, int64_t begin, int64_t end) {
#if CRL_HAS_X86_ISA_DISPATCH
  switch (cpu_isa()) {
    case CpuIsa::kAvx512:
      return backward_rows_avx512(args, begin, end);
    case CpuIsa::kAvx2:
      return backward_rows_avx2(args, begin, end);
    default:
      break;
  }
#endif
  backward_rows<CpuIsa::kDefault>(args, begin, end);
}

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
                     [&](int64_t begin, int64_t end) { forward_rows_dispatch(args, begin, end); });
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
                           backward_rows_dispatch(args, begin, end);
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
