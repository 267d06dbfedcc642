// Schema of crl::winograd_conv3x3 (CPU implementation: csrc/cpu/winograd_kernel.cpp) and its
// argument checks. The transform and shapes: csrc/winograd.h.
#include "winograd.h"

#include <torch/library.h>

#include "checks.h"

namespace crl {

void check_winograd_arguments(const char* op, const at::Tensor& input,
                              const at::Tensor& transformed_weight,
                              const std::optional<at::Tensor>& bias, int64_t pad_h, int64_t pad_w) {
  check_ndim(op, input, "input", 4, "N x C x H x W");
  check_ndim(op, transformed_weight, "transformed_weight", 3, "36 x C x K");
  TORCH_CHECK(input.scalar_type() == at::kFloat || input.scalar_type() == at::kDouble, op,
              ": argument 'input' must be a float32 or float64 tensor, got ", input.scalar_type());
  check_same_dtype(op, input, "input", transformed_weight, "transformed_weight");
  check_same_device(op, input, "input", transformed_weight, "transformed_weight");
  TORCH_CHECK(transformed_weight.size(0) == 36 && transformed_weight.size(1) == input.size(1), op,
              ": argument 'transformed_weight' must be 36 x C x K with C = input's ",
              input.size(1), " channels, got shape ", transformed_weight.sizes());
  if (bias.has_value()) {
    check_ndim(op, *bias, "bias", 1, "K");
    check_same_dtype(op, input, "input", *bias, "bias");
    TORCH_CHECK(bias->size(0) == transformed_weight.size(2), op, ": argument 'bias' must have ",
                transformed_weight.size(2), " entries (K), got ", bias->size(0));
  }
  check_non_negative(op, pad_h, "pad_h");
  check_non_negative(op, pad_w, "pad_w");
  TORCH_CHECK(input.size(2) + 2 * pad_h >= 3 && input.size(3) + 2 * pad_w >= 3, op,
              ": the padded input must be at least 3 x 3, got ", input.size(2), " x ",
              input.size(3), " with pad ", pad_h, ", ", pad_w);
}

}  // namespace crl

TORCH_LIBRARY_FRAGMENT(crl, m) {
  // transformed_weight: U = G g G^T, 36 x C x K (crl.ops.winograd.winograd_weight).
  // negative_slope: a leaky ReLU on the output, applied in the output transform.
  m.def("winograd_conv3x3(Tensor input, Tensor transformed_weight, Tensor? bias, int pad_h, "
        "int pad_w, float? negative_slope=None) -> Tensor");
}
