// Schemas of crl::downsample and its backward (implementations: csrc/cpu, csrc/cuda), and the
// argument checks they share. Formula, shapes and the degenerate cases: csrc/downsample.h.
#include "downsample.h"

#include <torch/library.h>

#include "checks.h"

namespace crl {

namespace {
constexpr const char* kLayout = "N x C x H x W";
}  // namespace

void check_downsample_input(const char* op, const at::Tensor& input, int64_t height,
                            int64_t width) {
  check_ndim(op, input, "input", 4, kLayout);
  check_floating(op, input, "input");
  check_positive(op, height, "height");
  check_positive(op, width, "width");
  TORCH_CHECK(input.size(2) > 0 && input.size(3) > 0, op,
              ": argument 'input' must have H > 0 and W > 0 (N x C x H x W), got shape ",
              input.sizes());
}

void check_downsample_grad(const char* op, const at::Tensor& grad_output,
                           const at::Tensor& input) {
  check_ndim(op, grad_output, "grad_output", 4, kLayout);
  check_same_dtype(op, input, "input", grad_output, "grad_output");
  check_same_device(op, input, "input", grad_output, "grad_output");
  check_same_size(op, input, "input", grad_output, "grad_output", 0, "N", kLayout);
  check_same_size(op, input, "input", grad_output, "grad_output", 1, "C", kLayout);
}

}  // namespace crl

TORCH_LIBRARY_FRAGMENT(crl, m) {
  // height, width: the output size (Caffe's top blob shape).
  m.def("downsample(Tensor input, SymInt height, SymInt width) -> Tensor");
  // The output size is grad_output's.
  m.def("downsample_backward(Tensor grad_output, Tensor input) -> Tensor");
}
