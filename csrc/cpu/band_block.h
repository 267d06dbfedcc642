// The two register-blocked inner kernels of the Correlation1D CPU loops
// (cpu/correlation1d_terms.h). Each keeps a block of accumulators in vector registers for a
// whole sum and touches memory only to load its operands and, once at the end, to write the
// block to its destination; the caller loops over the blocks. The block size is a Tiling of
// correlation1d_terms.h (NA or MR rows, NV vectors a row), chosen per instruction set so that
// the accumulators and one row of operands fit in the vector registers without spilling.
//
// band_block: NA accumulator rows, each NV vectors long, summing products of shifted row
// segments,
//
//   acc[a * acc_stride + v] += sum_{b < nb} s0[s_off[b] + v] * t0[t_off_a[a] + t_off_b[b] + v]
//
// for v < NV * lanes. The s-row is loaded once per b and reused by all NA rows, so the loop
// issues (NA + 1) NV loads per NA NV fused multiply-adds.
//
// outer_block: MR rows of NV vectors, a rank-1 update per b (below).
//
// Vectors are GCC/Clang vector extensions of `Bytes` bytes: the same source compiles to zmm,
// ymm or xmm code depending on the target attribute of the function it is inlined into
// (csrc/cpu/isa.h).
#pragma once

#include <cstdint>
#include <cstring>

#include "macros.h"

namespace crl {

template <typename T, int Bytes>
struct VecOf {
  typedef T type __attribute__((vector_size(Bytes)));
};

template <typename V, typename T>
CRL_INLINE V load_vec(const T* p) {
  V v;
  std::memcpy(&v, p, sizeof(V));  // an unaligned vector load
  return v;
}

template <typename T, int Bytes, int NA, int NV>
CRL_INLINE void band_block(T* acc, int64_t acc_stride, const T* s0, const int64_t* s_off,
                           const T* t0, const int64_t* t_off_a, const int64_t* t_off_b,
                           int64_t nb) {
  using V = typename VecOf<T, Bytes>::type;
  constexpr int kLanes = Bytes / sizeof(T);
  int64_t off_a[NA];
  for (int a = 0; a < NA; ++a) off_a[a] = t_off_a[a];
  V sum[NA][NV];
  for (int a = 0; a < NA; ++a)
    for (int v = 0; v < NV; ++v) sum[a][v] = V{};
  for (int64_t b = 0; b < nb; ++b) {
    const T* s = s0 + s_off[b];
    const T* t = t0 + t_off_b[b];
    // An empty asm makes `t` opaque, so the compiler addresses each load as t + off_a[a]
    // (one base register, NA index registers) instead of re-adding t_off_b[b] + off_a[a]
    // in front of every multiply-add, which halved the throughput (GCC 12).
    asm("" : "+r"(t));
    V sv[NV];
    for (int v = 0; v < NV; ++v) sv[v] = load_vec<V>(s + v * kLanes);
    for (int a = 0; a < NA; ++a) {
      const T* ta = t + off_a[a];
      asm("" : "+r"(ta));  // keeps + v * kLanes a displacement, not another index register
      for (int v = 0; v < NV; ++v) sum[a][v] += sv[v] * load_vec<V>(ta + v * kLanes);
    }
  }
  for (int a = 0; a < NA; ++a) {
    for (int v = 0; v < NV; ++v) {
      T* dst = acc + a * acc_stride + v * kLanes;
      const V total = load_vec<V>(dst) + sum[a][v];
      std::memcpy(dst, &total, sizeof(V));
    }
  }
}

// band_block for a run-time row count 1 <= count <= NA (the tail of a blocked loop).
template <typename T, int Bytes, int NA, int NV>
CRL_INLINE void band_block_n(int64_t count, T* acc, int64_t acc_stride, const T* s0,
                             const int64_t* s_off, const T* t0, const int64_t* t_off_a,
                             const int64_t* t_off_b, int64_t nb) {
  if (count == NA) {
    band_block<T, Bytes, NA, NV>(acc, acc_stride, s0, s_off, t0, t_off_a, t_off_b, nb);
  } else if constexpr (NA > 1) {
    band_block_n<T, Bytes, NA - 1, NV>(count, acc, acc_stride, s0, s_off, t0, t_off_a, t_off_b,
                                       nb);
  }
}

// The outer-product (GEMM) inner kernel of the unit-stride Correlation1D forward and backward:
// MR rows of NV vectors,
//
//   out[a * out_stride + v] = sum_{b < nb} a0[a * a_stride + b * a_step] * b0[b * b_step + v]
//
// for v < NV * lanes. Per b it broadcasts MR scalars and loads NV vectors for MR NV fused
// multiply-adds, so it is bound by the multiply-adds, not by (misaligned) loads as
// band_block is; the price is computing a rectangle that is only partly inside the band.
//
// With Add the rectangle is added into `out` instead (unaligned vectors). With out_stride =
// row stride - 1 each row a lands a columns to the left of row a - 1, which turns the
// rectangle's diagonals into rows: the forward's band falls into place.
template <typename T, int Bytes, int MR, int NV, bool Add = false>
CRL_INLINE void outer_block(T* out, int64_t out_stride, const T* a0, int64_t a_stride,
                            int64_t a_step, const T* b0, int64_t b_step, int64_t nb) {
  using V = typename VecOf<T, Bytes>::type;
  constexpr int kLanes = Bytes / sizeof(T);
  V sum[MR][NV];
  for (int a = 0; a < MR; ++a)
    for (int v = 0; v < NV; ++v) sum[a][v] = V{};
  for (int64_t b = 0; b < nb; ++b) {
    const T* ap = a0 + b * a_step;
    const T* bp = b0 + b * b_step;
    V bv[NV];
    for (int v = 0; v < NV; ++v) bv[v] = load_vec<V>(bp + v * kLanes);
    for (int a = 0; a < MR; ++a) {
      const T scalar = ap[a * a_stride];
      for (int v = 0; v < NV; ++v) sum[a][v] += scalar * bv[v];
    }
  }
  for (int a = 0; a < MR; ++a) {
    for (int v = 0; v < NV; ++v) {
      T* dst = out + a * out_stride + v * kLanes;
      V total = sum[a][v];
      if constexpr (Add) total += load_vec<V>(dst);
      std::memcpy(dst, &total, sizeof(V));
    }
  }
}

}  // namespace crl
