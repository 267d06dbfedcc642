// crl::_cpu_isa(): which vector path the CPU kernels run (cpu/isa.h), e.g. "avx512", so that
// tests can check that CRL_CPU_ISA took effect and say when the CPU lacks a path.
#include <torch/library.h>

#include <string>

#include "cpu/isa.h"

namespace crl {
namespace {

std::string cpu_isa_op() { return cpu_isa_name(cpu_isa()); }

}  // namespace
}  // namespace crl

TORCH_LIBRARY_FRAGMENT(crl, m) {
  // No tensor arguments, so one kernel for every dispatch key.
  m.def("_cpu_isa() -> str", &crl::cpu_isa_op);
}
