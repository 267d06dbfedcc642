// Correlation1D schemas (crl::correlation1d and its backward) and the argument checks that
// the CPU and CUDA implementations share. Formula and shapes: correlation1d.h.
#include "correlation1d.h"

#include <torch/library.h>

#include "checks.h"

namespace crl {

namespace {
constexpr const char* kLayout = "N x C x H x W";
}

Correlation1DGeometry check_correlation1d_args(const char* op, const at::Tensor& left,
                                               const at::Tensor& right, int64_t pad,
                                               int64_t kernel_size, int64_t max_displacement,
                                               int64_t stride_1, int64_t stride_2,
                                               int64_t single_direction) {
  check_ndim(op, left, "left", 4, kLayout);
  check_ndim(op, right, "right", 4, kLayout);
  check_floating(op, left, "left");
  check_same_dtype(op, left, "left", right, "right");
  check_same_device(op, left, "left", right, "right");
  const char* dim_names[] = {"N", "C", "H", "W"};
  for (int64_t dim = 0; dim < 4; ++dim) {
    check_same_size(op, left, "left", right, "right", dim, dim_names[dim], kLayout);
  }
  check_non_negative(op, pad, "pad");
  check_positive(op, kernel_size, "kernel_size");
  TORCH_CHECK(kernel_size % 2 == 1, op, ": argument 'kernel_size' must be odd, got ",
              kernel_size);
  check_non_negative(op, max_displacement, "max_displacement");
  check_positive(op, stride_1, "stride_1");
  check_positive(op, stride_2, "stride_2");
  TORCH_CHECK(single_direction >= -1 && single_direction <= 1, op,
              ": argument 'single_direction' must be -1, 0 or 1, got ", single_direction);
  TORCH_CHECK(left.size(1) > 0, op, ": argument 'left' must have at least one channel (C > 0), ",
              "got shape ", left.sizes());
  const auto g = make_correlation1d_geometry(left.size(1), left.size(2), left.size(3), pad,
                                             kernel_size, max_displacement, stride_1, stride_2,
                                             single_direction);
  TORCH_CHECK(g.out_height > 0 && g.out_width > 0, op, ": input ", left.sizes(),
              " is too small for kernel_size ", kernel_size, ", max_displacement ",
              max_displacement, " and pad ", pad, ": need W + 2 pad > 2 (max_displacement + ",
              "(kernel_size - 1) / 2) and H > kernel_size - 1, which gives an output of ",
              g.out_height, " x ", g.out_width);
  return g;
}

Correlation1DGeometry check_correlation1d_backward_args(
    const at::Tensor& grad_output, const at::Tensor& left, const at::Tensor& right, int64_t pad,
    int64_t kernel_size, int64_t max_displacement, int64_t stride_1, int64_t stride_2,
    int64_t single_direction) {
  const char* op = "crl::correlation1d_backward";
  const auto g = check_correlation1d_args(op, left, right, pad, kernel_size, max_displacement,
                                          stride_1, stride_2, single_direction);
  check_same_dtype(op, left, "left", grad_output, "grad_output");
  check_same_device(op, left, "left", grad_output, "grad_output");
  check_shape(op, grad_output, "grad_output",
              {left.size(0), g.out_channels, g.out_height, g.out_width}, "N x D x H_out x W_out");
  return g;
}

}  // namespace crl

TORCH_LIBRARY_FRAGMENT(crl, m) {
  m.def(
      "correlation1d(Tensor left, Tensor right, int pad, int kernel_size, int max_displacement, "
      "int stride_1, int stride_2, int single_direction) -> Tensor");
  m.def(
      "correlation1d_backward(Tensor grad_output, Tensor left, Tensor right, int pad, "
      "int kernel_size, int max_displacement, int stride_1, int stride_2, "
      "int single_direction) -> (Tensor grad_left, Tensor grad_right)");
}
