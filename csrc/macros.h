// Portability macros shared by the CPU and CUDA kernels of every op.
#pragma once

// CRL_HOST_DEVICE marks the small inline geometry / interpolation helpers in csrc/<op>.h
// that both the OpenMP loops and the CUDA kernels call, so the math lives in one place.
#if defined(__CUDACC__) || defined(__HIPCC__)
#define CRL_HOST_DEVICE __host__ __device__
#define CRL_INLINE __forceinline__
#else
#define CRL_HOST_DEVICE
#define CRL_INLINE inline __attribute__((always_inline))
#endif

// CRL_TARGET_CLONES compiles a CPU hot loop for AVX-512, AVX2+FMA and baseline x86-64 and
// picks one at load time (GCC/Clang function multi-versioning), so the wheel stays portable
// without -march=native. Elsewhere (ARM, MSVC) it is empty and the compiler's default ISA
// is used. Put it on non-template functions only: GCC does not clone templates reliably.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__CUDACC__) && defined(__linux__)
#define CRL_TARGET_CLONES __attribute__((target_clones("avx512f", "avx2,fma", "default")))
#else
#define CRL_TARGET_CLONES
#endif
