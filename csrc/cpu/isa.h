// Run-time choice of the CPU instruction set for the hot loops, so one build is portable
// (no -march=native) and still uses AVX-512 / AVX2+FMA where the machine has them.
//
// A kernel is a struct with an always-inline `template <CpuIsa Isa> static run(args...)`;
// run_for_cpu_isa<Kernel>(args...) calls it from a wrapper compiled for the chosen ISA
// (CRL_TARGET_AVX512 / CRL_TARGET_AVX2), into which the kernel and everything it inlines
// compile as zmm, ymm or baseline code. The environment variable CRL_CPU_ISA
// (= avx512 | avx2 | default) forces a choice, e.g. to test every path on one machine; a
// forced ISA the CPU lacks falls back to the best one it has. torch.ops.crl._cpu_isa()
// (isa.cpp) names the choice.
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

// The CRL_CPU_ISA spelling of `isa`.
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

// The per-ISA wrappers of run_for_cpu_isa. Arguments go by const reference (pointers as
// `T* const&`), so nothing is copied on the way in. (Functions, not lambdas: a lambda does
// not take its enclosing function's target attribute.)
#if CRL_HAS_X86_ISA_DISPATCH
template <typename Kernel, typename... Args>
CRL_TARGET_AVX512 void run_avx512(const Args&... args) {
  Kernel::template run<CpuIsa::kAvx512>(args...);
}
template <typename Kernel, typename... Args>
CRL_TARGET_AVX2 void run_avx2(const Args&... args) {
  Kernel::template run<CpuIsa::kAvx2>(args...);
}
#endif

// Kernel::run<cpu_isa()>(args...), compiled for that instruction set.
template <typename Kernel, typename... Args>
void run_for_cpu_isa(const Args&... args) {
#if CRL_HAS_X86_ISA_DISPATCH
  switch (cpu_isa()) {
    case CpuIsa::kAvx512:
      return run_avx512<Kernel>(args...);
    case CpuIsa::kAvx2:
      return run_avx2<Kernel>(args...);
    default:
      break;
  }
#endif
  Kernel::template run<CpuIsa::kDefault>(args...);
}

}  // namespace crl
