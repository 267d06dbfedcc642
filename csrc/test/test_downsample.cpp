// C++ test of crl::downsample through the dispatcher (as a libtorch user calls it): the shared
// geometry in csrc/downsample.h on hand cases, the forward against Caffe's per-output loop (the
// whole 2-D window, NaNs included), the backward through the adjoint identity
// sum(G * D(x)) = sum(grad * x) (D is linear in x for a fixed NaN mask), and the backward's
// source ranges covering every tap of the forward.
#include <ATen/ATen.h>
#include <ATen/core/dispatch/Dispatcher.h>

#include <cmath>
#include <limits>

#include "crl_test.h"
#include "downsample.h"

namespace {

at::Tensor call_forward(const at::Tensor& input, int64_t height, int64_t width) {
  static auto op = c10::Dispatcher::singleton()
                       .findSchemaOrThrow("crl::downsample", "")
                       .typed<at::Tensor(const at::Tensor&, c10::SymInt, c10::SymInt)>();
  return op.call(input, height, width);
}

at::Tensor call_backward(const at::Tensor& grad, const at::Tensor& input) {
  static auto op = c10::Dispatcher::singleton()
                       .findSchemaOrThrow("crl::downsample_backward", "")
                       .typed<at::Tensor(const at::Tensor&, const at::Tensor&)>();
  return op.call(grad, input);
}

// Caffe's DownsampleFeatures: each output sums its whole window directly.
at::Tensor direct_forward(const at::Tensor& input, int64_t height, int64_t width) {
  auto out = at::empty({input.size(0), input.size(1), height, width}, input.options());
  const auto ay = crl::downsample_axis(input.size(2), height);
  const auto ax = crl::downsample_axis(input.size(3), width);
  auto I = input.accessor<double, 4>();
  auto O = out.accessor<double, 4>();
  for (int64_t n = 0; n < input.size(0); ++n)
    for (int64_t c = 0; c < input.size(1); ++c)
      for (int64_t yt = 0; yt < height; ++yt)
        for (int64_t xt = 0; xt < width; ++xt) {
          int64_t y0, y1, x0, x1;
          crl::downsample_taps(ay, yt, y0, y1);
          crl::downsample_taps(ax, xt, x0, x1);
          double value = 0, valid = 0, nan = 0;
          for (int64_t y = y0; y <= y1; ++y)
            for (int64_t x = x0; x <= x1; ++x) {
              const double w =
                  crl::downsample_tent(y, crl::downsample_centre(ay, yt), ay.scale) *
                  crl::downsample_tent(x, crl::downsample_centre(ax, xt), ax.scale);
              const double v = I[n][c][y][x];
              if (std::isnan(v)) {
                nan += w;
              } else {
                value += w * v;
                valid += w;
              }
            }
          O[n][c][yt][xt] = crl::downsample_combine(value, valid, nan);
        }
  return out;
}

}  // namespace

CRL_TEST(downsample_geometry_hand_cases) {
  auto axis = crl::downsample_axis(5, 3);
  CRL_EXPECT(axis.scale == 2.0 && axis.radius == 2, "5 -> 3: scale ", axis.scale);
  CRL_EXPECT(crl::downsample_centre(axis, 1) == 2.0, "5 -> 3: centre of t=1");
  CRL_EXPECT(crl::downsample_tent(1, 2.0, 2.0) == 0.5, "tent halfway");
  axis = crl::downsample_axis(767, 384);  // 2x with corners aligned: an exact step of 2
  CRL_EXPECT(crl::downsample_centre(axis, 100) == 200.0, "767 -> 384: centre of t=100");
  axis = crl::downsample_axis(7, 1);
  CRL_EXPECT(crl::downsample_centre(axis, 0) == 3.0 && axis.scale == 4.0,
             "7 -> 1: one tent centred on the axis, scale ", axis.scale);
  axis = crl::downsample_axis(4, 7);
  CRL_EXPECT(axis.scale == 1.0 && axis.radius == 1, "upsampling holds the scale at 1");
  CRL_EXPECT(crl::downsample_is_nan(1.0, 0.5) == false, "a tie is not NaN");
  CRL_EXPECT(crl::downsample_is_nan(1.0, 0.50001) == true, "above half is NaN");
  CRL_EXPECT(crl::downsample_is_nan(0.0, 0.25) == true, "only NaN taps is NaN");
}

CRL_TEST(downsample_sources_cover_every_tap) {
  const int64_t sizes[][2] = {{384, 192}, {384, 6}, {97, 12}, {50, 17}, {9, 20}, {33, 1}, {1, 4}};
  for (const auto& s : sizes) {
    const auto axis = crl::downsample_axis(s[0], s[1]);
    for (int64_t t = 0; t < s[1]; ++t) {
      int64_t first, last;
      crl::downsample_taps(axis, t, first, last);
      for (int64_t i = first; i <= last; ++i) {
        if (crl::downsample_tent(i, crl::downsample_centre(axis, t), axis.scale) == 0.0) continue;
        int64_t lo, hi;
        crl::downsample_sources(axis, i, lo, hi);
        CRL_EXPECT(lo <= t && t <= hi, s[0], " -> ", s[1], ": input ", i, " misses output ", t);
      }
    }
  }
}

CRL_TEST(downsample_forward_matches_caffe_loop) {
  at::manual_seed(2);
  const int64_t cases[][4] = {{48, 64, 24, 32}, {48, 64, 3, 4}, {37, 53, 11, 20},
                              {9, 12, 20, 31}, {33, 45, 1, 1},  {17, 29, 17, 29}};
  for (const auto& k : cases) {
    auto input = at::randn({2, 2, k[0], k[1]}, at::kDouble);
    input.masked_fill_(at::rand_like(input) < 0.3, std::numeric_limits<double>::quiet_NaN());
    const auto ours = call_forward(input, k[2], k[3]);
    const auto direct = direct_forward(input, k[2], k[3]);
    const bool same_nan = at::equal(ours.isnan(), direct.isnan());
    const double diff = (ours.nan_to_num() - direct.nan_to_num()).abs().max().item<double>();
    CRL_EXPECT(same_nan && diff < 1e-12, k[0], "x", k[1], " -> ", k[2], "x", k[3],
               ": NaN masks equal ", same_nan, ", max |diff| ", diff);
  }
}

CRL_TEST(downsample_backward_is_the_adjoint) {
  at::manual_seed(3);
  const int64_t cases[][4] = {{48, 64, 24, 32}, {48, 64, 3, 4}, {37, 53, 11, 20}, {9, 12, 20, 31}};
  for (const auto& k : cases) {
    const auto input = at::randn({1, 3, k[0], k[1]}, at::kDouble);
    const auto grad = at::randn({1, 3, k[2], k[3]}, at::kDouble);
    const double lhs = (grad * call_forward(input, k[2], k[3])).sum().item<double>();
    const double rhs = (call_backward(grad, input) * input).sum().item<double>();
    CRL_EXPECT(std::abs(lhs - rhs) < 1e-10 * (1 + std::abs(lhs)), k[0], "x", k[1], " -> ", k[2],
               "x", k[3], ": ", lhs, " vs ", rhs);
  }
}
