// Argument checks shared by the tensor-level functions of every op. Each message names the
// op, the argument and what was expected, e.g.
//   "crl::correlation1d: argument 'right' must have the same H as 'left' (dim 2 of N x C x H x W),
//    got left [1, 8, 5, 7] and right [1, 8, 6, 7]".
#pragma once

#include <ATen/ATen.h>

#include <string>

namespace crl {

// `layout` names the dimensions, e.g. "N x C x H x W".
inline void check_ndim(const char* op, const at::Tensor& t, const char* name, int64_t ndim,
                       const char* layout) {
  TORCH_CHECK(t.dim() == ndim, op, ": argument '", name, "' must be a ", ndim, "-D tensor (",
              layout, "), got a ", t.dim(), "-D tensor of shape ", t.sizes());
}

inline void check_same_dtype(const char* op, const at::Tensor& a, const char* a_name,
                             const at::Tensor& b, const char* b_name) {
  TORCH_CHECK(a.scalar_type() == b.scalar_type(), op, ": arguments '", a_name, "' and '", b_name,
              "' must have the same dtype, got ", a.scalar_type(), " and ", b.scalar_type());
}

inline void check_same_device(const char* op, const at::Tensor& a, const char* a_name,
                              const at::Tensor& b, const char* b_name) {
  TORCH_CHECK(a.device() == b.device(), op, ": arguments '", a_name, "' and '", b_name,
              "' must be on the same device, got ", a.device(), " and ", b.device());
}

// Checks that dimension `dim` (called `dim_name`, e.g. "H") of `b` equals that of `a`.
inline void check_same_size(const char* op, const at::Tensor& a, const char* a_name,
                            const at::Tensor& b, const char* b_name, int64_t dim,
                            const char* dim_name, const char* layout) {
  TORCH_CHECK(a.size(dim) == b.size(dim), op, ": argument '", b_name, "' must have the same ",
              dim_name, " as '", a_name, "' (dim ", dim, " of ", layout, "), got ", a_name, " ",
              a.sizes(), " and ", b_name, " ", b.sizes());
}

// Checks that `t` has exactly the shape `expected` (used for incoming gradients).
inline void check_shape(const char* op, const at::Tensor& t, const char* name,
                        at::IntArrayRef expected, const char* layout) {
  TORCH_CHECK(t.sizes() == expected, op, ": argument '", name, "' must have shape ", expected,
              " (", layout, "), got ", t.sizes());
}

// Floating dtypes the ops accept: float32 and float64 natively, float16 and bfloat16 with
// float32 accumulation.
inline void check_floating(const char* op, const at::Tensor& t, const char* name) {
  const auto s = t.scalar_type();
  TORCH_CHECK(s == at::kFloat || s == at::kDouble || s == at::kHalf || s == at::kBFloat16, op,
              ": argument '", name,
              "' must be a float32, float64, float16 or bfloat16 tensor, got ", s);
}

inline void check_positive(const char* op, int64_t value, const char* name) {
  TORCH_CHECK(value > 0, op, ": argument '", name, "' must be > 0, got ", value);
}

inline void check_non_negative(const char* op, int64_t value, const char* name) {
  TORCH_CHECK(value >= 0, op, ": argument '", name, "' must be >= 0, got ", value);
}

}  // namespace crl
