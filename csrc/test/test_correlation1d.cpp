// C++ test of crl::correlation1d through the dispatcher (as a libtorch user calls it):
// forward against a direct loop over the formula in csrc/correlation1d.h, and the backward
// through the adjoint identities sum(G * F(L, R)) = sum(grad_left * L) = sum(grad_right * R),
// which hold exactly because F is linear in each input.
#include <ATen/ATen.h>
#include <ATen/core/dispatch/Dispatcher.h>

#include <cmath>
#include <tuple>

#include "correlation1d.h"
#include "crl_test.h"

namespace {

struct Params {
  int64_t pad, kernel_size, max_displacement, stride_1, stride_2, single_direction;
};

at::Tensor call_forward(const at::Tensor& l, const at::Tensor& r, const Params& p) {
  static auto op = c10::Dispatcher::singleton()
                       .findSchemaOrThrow("crl::correlation1d", "")
                       .typed<at::Tensor(const at::Tensor&, const at::Tensor&, int64_t, int64_t,
                                         int64_t, int64_t, int64_t, int64_t)>();
  return op.call(l, r, p.pad, p.kernel_size, p.max_displacement, p.stride_1, p.stride_2,
                 p.single_direction);
}

std::tuple<at::Tensor, at::Tensor> call_backward(const at::Tensor& g, const at::Tensor& l,
                                                 const at::Tensor& r, const Params& p) {
  static auto op = c10::Dispatcher::singleton()
                       .findSchemaOrThrow("crl::correlation1d_backward", "")
                       .typed<std::tuple<at::Tensor, at::Tensor>(
                           const at::Tensor&, const at::Tensor&, const at::Tensor&, int64_t,
                           int64_t, int64_t, int64_t, int64_t, int64_t)>();
  return op.call(g, l, r, p.pad, p.kernel_size, p.max_displacement, p.stride_1, p.stride_2,
                 p.single_direction);
}

// The formula, one output element at a time.
at::Tensor direct_forward(const at::Tensor& l, const at::Tensor& r, const Params& p) {
  const auto g = crl::make_correlation1d_geometry(l.size(1), l.size(2), l.size(3), p.pad,
                                                  p.kernel_size, p.max_displacement, p.stride_1,
                                                  p.stride_2, p.single_direction);
  auto out = at::zeros({l.size(0), g.out_channels, g.out_height, g.out_width}, l.options());
  auto L = l.accessor<double, 4>();
  auto R = r.accessor<double, 4>();
  auto O = out.accessor<double, 4>();
  for (int64_t n = 0; n < l.size(0); ++n)
    for (int64_t d = 0; d < g.out_channels; ++d)
      for (int64_t y = 0; y < g.out_height; ++y)
        for (int64_t x = 0; x < g.out_width; ++x) {
          double sum = 0;
          for (int64_t j = 0; j < g.kernel_size; ++j)
            for (int64_t i = 0; i < g.kernel_size; ++i)
              for (int64_t c = 0; c < g.channels; ++c) {
                const int64_t row = crl::correlation1d_window_y(g, y) + j;
                const int64_t lc = crl::correlation1d_window_x(g, x) + i;
                const int64_t rc = lc + crl::correlation1d_offset(g, d);
                if (lc >= 0 && lc < g.width && rc >= 0 && rc < g.width)
                  sum += L[n][c][row][lc] * R[n][c][row][rc];
              }
          O[n][d][y][x] = sum * crl::correlation1d_scale(g);
        }
  return out;
}

const Params kParams[] = {
    {0, 1, 1, 1, 1, 0}, {3, 1, 3, 1, 1, 0},  {2, 3, 2, 1, 2, -1},
    {4, 3, 4, 2, 1, 1}, {1, 1, 2, 2, 2, -1}, {40, 1, 40, 1, 1, 0},
};

}  // namespace

CRL_TEST(correlation1d_forward_matches_direct_loop) {
  at::manual_seed(0);
  for (const auto& p : kParams) {
    const auto l = at::randn({2, 3, 6, 45}, at::kDouble);
    const auto r = at::randn({2, 3, 6, 45}, at::kDouble);
    const auto out = call_forward(l, r, p);
    const auto expected = direct_forward(l, r, p);
    CRL_EXPECT(out.sizes() == expected.sizes(), "shape ", out.sizes(), " vs ", expected.sizes());
    if (out.sizes() == expected.sizes()) {
      const double err = (out - expected).abs().max().item<double>();
      CRL_EXPECT(err < 1e-12, "max |error| ", err, " for pad ", p.pad, " k ", p.kernel_size,
                 " md ", p.max_displacement, " s1 ", p.stride_1, " s2 ", p.stride_2);
    }
  }
}

CRL_TEST(correlation1d_backward_satisfies_adjoint_identities) {
  at::manual_seed(1);
  for (const auto& p : kParams) {
    const auto l = at::randn({2, 4, 7, 43}, at::kDouble);
    const auto r = at::randn({2, 4, 7, 43}, at::kDouble);
    const auto out = call_forward(l, r, p);
    const auto g = at::randn_like(out);
    const auto [grad_left, grad_right] = call_backward(g, l, r, p);
    const double value = (g * out).sum().item<double>();
    const double via_left = (grad_left * l).sum().item<double>();
    const double via_right = (grad_right * r).sum().item<double>();
    const double tol = 1e-10 * (1 + std::abs(value));
    CRL_EXPECT(std::abs(value - via_left) < tol, value, " vs ", via_left);
    CRL_EXPECT(std::abs(value - via_right) < tol, value, " vs ", via_right);
  }
}

CRL_TEST(correlation1d_rejects_even_kernel_size) {
  const auto l = at::randn({1, 2, 5, 20}, at::kDouble);
  bool threw = false;
  try {
    call_forward(l, l, {1, 2, 1, 1, 1, 0});
  } catch (const c10::Error& error) {
    threw = std::string(error.what()).find("'kernel_size' must be odd") != std::string::npos;
  }
  CRL_EXPECT(threw, "expected the error to name kernel_size");
}
