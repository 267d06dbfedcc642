// Non-temporal ("streaming") stores for outputs the kernels write once and do not read back.
//
// A plain store to a line that is not in cache first reads the line from memory (read for
// ownership), so writing a gradient the size of the inputs moves twice its size. Streaming
// stores write whole lines through the write-combining buffers instead; the Correlation1D
// backward writes 31 MB of gradients at CRL's size and was bound by that traffic.
// call stream_fence() once a thread's streaming stores are done, before the op returns.
#pragma once

#include <cstdint>

#if defined(__x86_64__) || defined(__SSE2__)
#include <immintrin.h>
#define CRL_HAS_STREAM_STORE 1
#else
#define CRL_HAS_STREAM_STORE 0
#endif

namespace crl {

// dst[i] = scale * src[i] for i < n, streaming where dst is 16-byte aligned.
inline void store_scaled_streaming(const float* src, float scale, float* dst, int64_t n) {
  int64_t i = 0;
#if CRL_HAS_STREAM_STORE
  for (; i < n && (reinterpret_cast<uintptr_t>(dst + i) & 15) != 0; ++i) dst[i] = scale * src[i];
  const __m128 s = _mm_set1_ps(scale);
  for (; i + 4 <= n; i += 4) _mm_stream_ps(dst + i, _mm_mul_ps(s, _mm_loadu_ps(src + i)));
#endif
  for (; i < n; ++i) dst[i] = scale * src[i];
}

// Orders this thread's streaming stores before whatever follows (they are weakly ordered).
inline void stream_fence() {
#if CRL_HAS_STREAM_STORE
  _mm_sfence();
#endif
}

}  // namespace crl
