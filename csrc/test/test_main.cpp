// Runs every CRL_TEST case of the csrc/test/*.cpp files; exit status 1 if any check failed.
#include <cstdio>
#include <exception>

#include "crl_test.h"

namespace crl_test {
void report_failure(const char* file, int line, const std::string& what) {
  std::fprintf(stderr, "%s:%d: %s\n", file, line, what.c_str());
  ++failures();
}
}  // namespace crl_test

int main() {
  for (const auto& test_case : crl_test::registry()) {
    const int before = crl_test::failures();
    try {
      test_case.body();
    } catch (const std::exception& error) {
      crl_test::report_failure(test_case.name, 0, std::string("threw: ") + error.what());
    }
    std::printf("%s %s\n", crl_test::failures() == before ? "PASS" : "FAIL", test_case.name);
  }
  std::printf("%zu cases, %d failed checks\n", crl_test::registry().size(), crl_test::failures());
  return crl_test::failures() == 0 ? 0 : 1;
}
