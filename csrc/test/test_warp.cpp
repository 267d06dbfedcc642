// C++ test of crl::warp through the dispatcher (as a libtorch user calls it): the shared sample
// math in csrc/warp.h on hand cases, the forward against a direct loop over the formula, the
// image gradient through the adjoint identity sum(G * warp(I, d)) = sum(grad_image * I) (warp
// is linear in I), and the disparity gradient against central differences away from kinks.
#include <ATen/ATen.h>
#include <ATen/core/dispatch/Dispatcher.h>

#include <cmath>
#include <limits>
#include <tuple>

#include "crl_test.h"
#include "warp.h"

namespace {

at::Tensor call_forward(const at::Tensor& image, const at::Tensor& disparity) {
  static auto op = c10::Dispatcher::singleton()
                       .findSchemaOrThrow("crl::warp", "")
                       .typed<at::Tensor(const at::Tensor&, const at::Tensor&)>();
  return op.call(image, disparity);
}

std::tuple<at::Tensor, at::Tensor> call_backward(const at::Tensor& grad, const at::Tensor& image,
                                                 const at::Tensor& disparity) {
  static auto op = c10::Dispatcher::singleton()
                       .findSchemaOrThrow("crl::warp_backward", "")
                       .typed<std::tuple<at::Tensor, at::Tensor>(
                           const at::Tensor&, const at::Tensor&, const at::Tensor&)>();
  return op.call(grad, image, disparity);
}

// The formula, one output element at a time.
at::Tensor direct_forward(const at::Tensor& image, const at::Tensor& disparity) {
  auto out = at::zeros_like(image);
  auto I = image.accessor<double, 4>();
  auto D = disparity.accessor<double, 4>();
  auto O = out.accessor<double, 4>();
  const int64_t width = image.size(3);
  auto read = [&](int64_t n, int64_t c, int64_t y, int64_t x) {
    return x >= 0 && x < width ? I[n][c][y][x] : 0.0;
  };
  for (int64_t n = 0; n < image.size(0); ++n)
    for (int64_t c = 0; c < image.size(1); ++c)
      for (int64_t y = 0; y < image.size(2); ++y)
        for (int64_t x = 0; x < width; ++x) {
          const double p = x - D[n][0][y][x];
          const double x0 = std::floor(p);
          const double a = p - x0;
          const auto i0 = static_cast<int64_t>(x0);
          O[n][c][y][x] = (1 - a) * read(n, c, y, i0) + a * read(n, c, y, i0 + 1);
        }
  return out;
}

}  // namespace

CRL_TEST(warp_sample_hand_cases) {
  int32_t left = 0;
  double frac = crl::warp_sample<double>(0.0, 0.5, 8.0, left);
  CRL_EXPECT(left == -1 && frac == 0.5, "x=0, d=0.5: left ", left, " frac ", frac);
  frac = crl::warp_sample<double>(5.0, 2.0, 8.0, left);
  CRL_EXPECT(left == 3 && frac == 0.0, "integer position: left ", left, " frac ", frac);
  frac = crl::warp_sample<double>(5.0, -2.75, 8.0, left);
  CRL_EXPECT(left == 7 && frac == 0.75, "x=5, d=-2.75: left ", left, " frac ", frac);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  frac = crl::warp_sample<double>(3.0, nan, 8.0, left);
  CRL_EXPECT(left == -2 && frac == 0.0, "NaN disparity goes to -2: left ", left);
  frac = crl::warp_sample<double>(3.0, -1e30, 8.0, left);
  CRL_EXPECT(left == 9 && frac == 0.0, "far right clamps to W + 1: left ", left);
  frac = crl::warp_sample<float>(3.0f, 1e30f, 8.0f, left);
  CRL_EXPECT(left == -2 && frac == 0.0f, "far left clamps to -2: left ", left);
}

CRL_TEST(warp_forward_matches_direct_loop) {
  at::manual_seed(0);
  for (const int64_t width : {1, 7, 16, 45}) {
    const auto image = at::randn({2, 3, 5, width}, at::kDouble);
    const auto disparity = at::rand({2, 1, 5, width}, at::kDouble) * (2.0 * width + 2) - width;
    const double diff = (call_forward(image, disparity) - direct_forward(image, disparity))
                            .abs().max().item<double>();
    CRL_EXPECT(diff < 1e-12, "W = ", width, ": max |ours - direct| = ", diff);
  }
}

CRL_TEST(warp_backward_adjoint_and_finite_differences) {
  at::manual_seed(1);
  const auto image = at::randn({2, 3, 4, 33}, at::kDouble);
  // x - d kept >= 0.2 px from the integers, where d top / d d jumps.
  auto disparity = at::rand({2, 1, 4, 33}, at::kDouble) * 40 - 5;
  disparity = disparity.floor() + 0.2 + 0.6 * (disparity - disparity.floor());
  const auto grad = at::randn({2, 3, 4, 33}, at::kDouble);
  const auto [grad_image, grad_disparity] = call_backward(grad, image, disparity);
  const double lhs = (grad * call_forward(image, disparity)).sum().item<double>();
  const double rhs = (grad_image * image).sum().item<double>();
  CRL_EXPECT(std::abs(lhs - rhs) < 1e-10 * (1 + std::abs(lhs)), "adjoint: ", lhs, " vs ", rhs);
  const double h = 1e-6;
  const auto numeric = ((grad * call_forward(image, disparity + h)).sum({1}, true) -
                        (grad * call_forward(image, disparity - h)).sum({1}, true)) / (2 * h);
  const double diff = (numeric - grad_disparity).abs().max().item<double>();
  CRL_EXPECT(diff < 1e-6, "d / d disparity: max |numeric - ours| = ", diff);
}
