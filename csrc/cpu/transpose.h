// Scaled float transposes in 8 x 8 AVX blocks, for the Correlation1D kernels' change from
// their x-major accumulators to the N x D x H x W output. A scalar transpose of CRL's
// 81 x 320 cost-volume rows was an eighth of the forward's time.
#pragma once

#include <cstdint>

#include "cpu/isa.h"

#if CRL_HAS_X86_ISA_DISPATCH
#include <immintrin.h>
#endif

namespace crl {

#if CRL_HAS_X86_ISA_DISPATCH
// dst[r * dst_stride + c] = scale * src[c * src_stride + r] for r, c < 8.
CRL_TARGET_AVX2 inline void transpose8x8_scaled(const float* src, int64_t src_stride,
                                                float scale, float* dst, int64_t dst_stride) {
  __m256 r[8], t[8], u[8];
  for (int i = 0; i < 8; ++i) r[i] = _mm256_loadu_ps(src + i * src_stride);
  for (int i = 0; i < 8; i += 2) {
    t[i] = _mm256_unpacklo_ps(r[i], r[i + 1]);
    t[i + 1] = _mm256_unpackhi_ps(r[i], r[i + 1]);
  }
  for (int i = 0; i < 8; i += 4) {
    u[i] = _mm256_shuffle_ps(t[i], t[i + 2], 0x44);
    u[i + 1] = _mm256_shuffle_ps(t[i], t[i + 2], 0xEE);
    u[i + 2] = _mm256_shuffle_ps(t[i + 1], t[i + 3], 0x44);
    u[i + 3] = _mm256_shuffle_ps(t[i + 1], t[i + 3], 0xEE);
  }
  const __m256 s = _mm256_set1_ps(scale);
  for (int i = 0; i < 4; ++i) {
    _mm256_storeu_ps(dst + i * dst_stride,
                     _mm256_mul_ps(s, _mm256_permute2f128_ps(u[i], u[i + 4], 0x20)));
    _mm256_storeu_ps(dst + (i + 4) * dst_stride,
                     _mm256_mul_ps(s, _mm256_permute2f128_ps(u[i], u[i + 4], 0x31)));
  }
}

// dst[c * dst_stride + r] = scale * src[r * src_stride + c] for r < rows, c < cols.
CRL_TARGET_AVX2 inline void transpose_scaled_avx2(const float* src, int64_t src_stride,
                                                  int64_t rows, int64_t cols, float scale,
                                                  float* dst, int64_t dst_stride) {
  const int64_t rows8 = rows / 8 * 8, cols8 = cols / 8 * 8;
  for (int64_t c0 = 0; c0 < cols8; c0 += 8) {
    for (int64_t r0 = 0; r0 < rows8; r0 += 8) {
      transpose8x8_scaled(src + r0 * src_stride + c0, src_stride, scale,
                          dst + c0 * dst_stride + r0, dst_stride);
    }
  }
  // The ragged edges, element by element.
  for (int64_t c = 0; c < cols; ++c) {
    const int64_t r_first = c < cols8 ? rows8 : 0;
    for (int64_t r = r_first; r < rows; ++r) {
      dst[c * dst_stride + r] = scale * src[r * src_stride + c];
    }
  }
}
#endif

}  // namespace crl
