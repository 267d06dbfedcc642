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
