// Run-time choice of the CPU instruction set for the hot loops, so one build is portable
// (no -march=native) and still uses AVX-512 / AVX2+FMA where the machine has them.
//
// A kernel is written once as an always-inline template over its vector width; small
// wrappers carrying CRL_TARGET_AVX512 / CRL_TARGET_AVX2 instantiate it for each ISA, and the
// tensor-level code picks one with cpu_isa(). The environment variable CRL_CPU_ISA
// (= avx512 | avx2 | default) forces a choice, e.g. to test every path on one machine; a
// forced ISA the CPU lacks falls back to the best one it has.
#pragma once

#include <cstdlib>
#include <cstring>

namespace crl {

enum class CpuIsa { kDefault, kAvx2, kAvx512 };

#if defined(__x86_64__) && defined(__GNUC__)
#define CRL_HAS_X86_ISA_DISPATCH 1
#define CRL_TARGET_AVX512 __attribute__((target("avx512f")))
#define CRL_TARGET_AVX2 __attribute__((target("avx2,fma")))
#else
#define CRL_HAS_X86_ISA_DISPATCH 0
#endif

inline CpuIsa detect_cpu_isa() {
#if CRL_HAS_X86_ISA_DISPATCH
  __builtin_cpu_init();
  CpuIsa best = CpuIsa::kDefault;
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) best = CpuIsa::kAvx2;
  if (__builtin_cpu_supports("avx512f")) best = CpuIsa::kAvx512;
  const char* forced = std::getenv("CRL_CPU_ISA");
  if (forced == nullptr) return best;
  CpuIsa want = best;
  if (std::strcmp(forced, "default") == 0) want = CpuIsa::kDefault;
  if (std::strcmp(forced, "avx2") == 0) want = CpuIsa::kAvx2;
  if (std::strcmp(forced, "avx512") == 0) want = CpuIsa::kAvx512;
  return static_cast<int>(want) <= static_cast<int>(best) ? want : best;
#else
  return CpuIsa::kDefault;
#endif
}

// Decided once per process, at the first call.
inline CpuIsa cpu_isa() {
  static const CpuIsa isa = detect_cpu_isa();
  return isa;
}

inline const char* cpu_isa_name(CpuIsa isa) {
  switch (isa) {
    case CpuIsa::kAvx512:
      return "avx512";
    case CpuIsa::kAvx2:
      return "avx2";
    default:
      return "default";
  }
}

}  // namespace crl
