// Schemas of crl::warp and its backward (implementations: csrc/cpu, csrc/cuda), and the
// argument checks they share. Formula and shapes: csrc/warp.h.
#include "warp.h"

#include <torch/library.h>

#include "checks.h"

namespace crl {

namespace {
constexpr const char* kImageLayout = "N x C x H x W";
constexpr const char* kDisparityLayout = "N x 1 x H x W";
}  // namespace

void check_warp_inputs(const char* op, const at::Tensor& image, const at::Tensor& disparity) {
  check_ndim(op, image, "image", 4, kImageLayout);
  check_ndim(op, disparity, "disparity", 4, kDisparityLayout);
  check_floating(op, image, "image");
  check_same_dtype(op, image, "image", disparity, "disparity");
  check_same_device(op, image, "image", disparity, "disparity");
  TORCH_CHECK(disparity.size(1) == 1, op,
              ": argument 'disparity' must have 1 channel (N x 1 x H x W), got shape ",
              disparity.sizes());
  check_same_size(op, image, "image", disparity, "disparity", 0, "N", kDisparityLayout);
  check_same_size(op, image, "image", disparity, "disparity", 2, "H", kDisparityLayout);
  check_same_size(op, image, "image", disparity, "disparity", 3, "W", kDisparityLayout);
  TORCH_CHECK(image.size(3) <= (int64_t(1) << 30), op,
              ": argument 'image' may have at most 2^30 columns (W), got shape ", image.sizes());
}

void check_warp_grad(const char* op, const at::Tensor& grad_output, const at::Tensor& image) {
  check_same_dtype(op, image, "image", grad_output, "grad_output");
  check_same_device(op, image, "image", grad_output, "grad_output");
  check_shape(op, grad_output, "grad_output", image.sizes(), kImageLayout);
}

}  // namespace crl

TORCH_LIBRARY_FRAGMENT(crl, m) {
  m.def("warp(Tensor image, Tensor disparity) -> Tensor");
  // Returns (grad_image, grad_disparity); either is computed even if unused (one pass).
  m.def("warp_backward(Tensor grad_output, Tensor image, Tensor disparity) -> (Tensor, Tensor)");
}
