// A minimal test harness for the C++ kernel tests in csrc/test/ (built by CMakeLists.txt and
// run by ctest). Each test file defines cases with CRL_TEST(name) { ... } and checks with
// CRL_EXPECT(cond, message...); csrc/test/test_main.cpp runs every registered case.
#pragma once

#include <functional>
#include <sstream>
#include <string>
#include <vector>

namespace crl_test {

struct Case {
  const char* name;
  std::function<void()> body;
};

inline std::vector<Case>& registry() {
  static std::vector<Case> cases;
  return cases;
}

inline int& failures() {
  static int count = 0;
  return count;
}

struct Registrar {
  Registrar(const char* name, std::function<void()> body) {
    registry().push_back({name, std::move(body)});
  }
};

template <typename... Parts>
std::string concat(const Parts&... parts) {
  std::ostringstream out;
  (out << ... << parts);
  return out.str();
}

void report_failure(const char* file, int line, const std::string& what);

}  // namespace crl_test

#define CRL_TEST(name)                                                      \
  static void crl_test_##name();                                            \
  static const crl_test::Registrar crl_test_registrar_##name(#name, crl_test_##name); \
  static void crl_test_##name()

// Records a failure (with file:line and the message parts) and carries on with the case.
#define CRL_EXPECT(cond, ...)                                                          \
  do {                                                                                 \
    if (!(cond)) {                                                                     \
      crl_test::report_failure(__FILE__, __LINE__,                                     \
                               crl_test::concat("expected " #cond ": ", __VA_ARGS__)); \
    }                                                                                  \
  } while (0)
