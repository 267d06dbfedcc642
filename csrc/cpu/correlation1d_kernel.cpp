// Correlation1D on the CPU: forward and backward (Caffe ships a CUDA forward / backward only;
// this is ours), registered for the CPU dispatch key. Formula and shapes: csrc/correlation1d.h;
// row buffers: cpu/correlation1d_rows.h; the per-row sums: cpu/correlation1d_terms.h.
//
// Tasks are image rows, handed out one at a time (cpu/parallel_dynamic.h), so batch 1 uses
// every core. The backward gathers per input row (grad_left by output column, grad_right by
// right column): no atomics, and the result does not depend on the thread count.
//
// One forward task is an output row: for each of its kernel_size window rows it copies that
// row of both inputs into row buffers, then adds the terms of each window column into one
// accumulator row, transposed and scaled into the output at the end. One backward task is an
// input row: it copies that row of both inputs once, then for every output row whose window
// holds it copies the grad_output row and adds its terms into two gradient row buffers, which
// are scaled into grad_left and grad_right at the end. Unit strides (CRL's and DispNetC's)
// take the matrix-product terms (forward_gemm_terms, grad_gemm_terms), others the band terms.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/OpMathType.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <vector>

#include "correlation1d.h"
#include "cpu/correlation1d_rows.h"
#include "cpu/correlation1d_terms.h"
#include "cpu/isa.h"
#include "cpu/parallel_dynamic.h"

namespace crl {
namespace correlation1d_kernels {
namespace {

// The per-row steps, each run through run_for_cpu_isa (isa.h) with its ISA's tilings.
struct ForwardStep {
  template <CpuIsa Isa, typename T>
  static CRL_INLINE void run(const RowPlan& p, int64_t i, const T* lb, const T* rb, T* acc) {
    forward_terms<T, typename Tilings<Isa>::Band>(p, i, lb, rb, acc);
  }
};
struct ForwardGemmStep {
  template <CpuIsa Isa, typename T>
  static CRL_INLINE void run(const RowPlan& p, int64_t i, const T* lb, const T* rb, T* acc,
                             bool first) {
    forward_gemm_terms<T, typename Tilings<Isa>::Outer>(p, i, lb, rb, acc, first);
  }
};
struct GradLeftStep {
  template <CpuIsa Isa, typename T>
  static CRL_INLINE void run(const RowPlan& p, int64_t i, const T* grad, const T* rb, T* glb) {
    grad_left_terms<T, typename Tilings<Isa>::Band>(p, i, grad, rb, glb);
  }
};
struct GradRightStep {
  template <CpuIsa Isa, typename T>
  static CRL_INLINE void run(const RowPlan& p, int64_t i, const T* grad, const T* lb, T* grb) {
    grad_right_terms<T, typename Tilings<Isa>::Band>(p, i, grad, lb, grb);
  }
};
struct GradGemmStep {
  template <CpuIsa Isa, typename T>
  static CRL_INLINE void run(const RowPlan& p, int64_t i, const T* gt, const T* h, const T* lb,
                             const T* rb, T* glb, T* grb, bool first) {
    grad_gemm_terms<T, typename Tilings<Isa>::GradOuter>(p, i, gt, h, lb, rb, glb, grb, first);
  }
};

// Forward over all N * H_out output rows. T is the accumulation type (float for half/bf16).
template <typename scalar_t, typename T>
void forward_cpu(const RowPlan& p, const at::Tensor& left, const at::Tensor& right,
                 at::Tensor& out) {
  const auto& g = p.g;
  // Unit strides make the band a plain diagonal band of a matrix product (forward_gemm_terms).
  const bool gemm = g.stride_1 == 1 && g.stride_2 == 1;
  const scalar_t* lp = left.const_data_ptr<scalar_t>();
  const scalar_t* rp = right.const_data_ptr<scalar_t>();
  scalar_t* op = out.mutable_data_ptr<scalar_t>();
  const auto ls = left.strides(), rs = right.strides(), os = out.strides();
  const T scale = static_cast<T>(correlation1d_scale(g));
  parallel_dynamic(left.size(0) * g.out_height, [&] {
    return [&, lbuf = std::vector<T>(p.buffer_alloc()), rbuf = std::vector<T>(p.buffer_alloc()),
            acc = std::vector<T>(gemm ? p.out_len * p.fwd_stride : g.out_channels * p.out_len)](
               int64_t task) mutable {
      const int64_t n = task / g.out_height, y = task % g.out_height;
      if (!gemm) std::fill(acc.begin(), acc.end(), T(0));
      for (int64_t j = 0; j < g.kernel_size; ++j) {
        const int64_t row = correlation1d_window_y(g, y) + j;
        copy_row_to_buffer(p, lp + n * ls[0] + row * ls[2], ls[1], ls[3], lbuf.data());
        copy_row_to_buffer(p, rp + n * rs[0] + row * rs[2], rs[1], rs[3], rbuf.data());
        for (int64_t i = 0; i < g.kernel_size; ++i) {
          const T* lb = lbuf.data() + p.origin;
          const T* rb = rbuf.data() + p.origin;
          if (gemm) {
            run_for_cpu_isa<ForwardGemmStep>(p, i, lb, rb, acc.data(), i == 0 && j == 0);
          } else {
            run_for_cpu_isa<ForwardStep>(p, i, lb, rb, acc.data());
          }
        }
      }
      scalar_t* dst = op + n * os[0] + y * os[2];
      if (gemm) {
        store_transposed(acc.data() + p.fwd_guard, p.fwd_stride, g.out_width, g.out_channels,
                         scale, dst, os[1]);
      } else {
        for (int64_t d = 0; d < g.out_channels; ++d) {
          const T* src = acc.data() + d * p.out_len;
          for (int64_t x = 0; x < g.out_width; ++x) {
            dst[d * os[1] + x] = static_cast<scalar_t>(src[x] * scale);
          }
        }
      }
    };
  });
}

// Backward over all N * H input rows: each gathers from the output rows whose windows hold it.
template <typename scalar_t, typename T>
void backward_cpu(const RowPlan& p, const at::Tensor& grad_out, const at::Tensor& left,
                  const at::Tensor& right, at::Tensor& grad_left, at::Tensor& grad_right) {
  const auto& g = p.g;
  const scalar_t* gp = grad_out.const_data_ptr<scalar_t>();
  const scalar_t* lp = left.const_data_ptr<scalar_t>();
  const scalar_t* rp = right.const_data_ptr<scalar_t>();
  scalar_t* glp = grad_left.mutable_data_ptr<scalar_t>();
  scalar_t* grp = grad_right.mutable_data_ptr<scalar_t>();
  const auto gs = grad_out.strides(), ls = left.strides(), rs = right.strides();
  const auto os = grad_left.strides();  // grad_left and grad_right are contiguous, alike
  const T scale = static_cast<T>(correlation1d_scale(g));
  const bool gemm = g.stride_1 == 1 && g.stride_2 == 1;  // as in forward_cpu
  // Whether the first grad_gemm call of a row writes every column store_row_buffer reads
  // (true for pad >= max_displacement, e.g. CRL's and DispNetC's), so the row buffers need
  // no zeroing first.
  const int64_t read_lo = g.pad + p.margin, read_hi = read_lo + g.width;
  const int64_t q_left = p.left_off[0], q0 = p.right_off[0];
  const bool gemm_covers_rows = gemm && g.kernel_size == 1 && q_left <= read_lo &&
                                q_left + g.out_width >= read_hi && q0 <= read_lo &&
                                q0 + g.out_width + g.out_channels - 1 >= read_hi;
  parallel_dynamic(left.size(0) * g.height, [&] {
    return [&, lbuf = std::vector<T>(p.buffer_alloc()), rbuf = std::vector<T>(p.buffer_alloc()),
            glbuf = std::vector<T>(p.buffer_alloc()), grbuf = std::vector<T>(p.buffer_alloc()),
            gbuf = std::vector<T>(gemm ? g.out_channels * g.out_width
                                       : g.out_channels * p.grad_len),
            gt = std::vector<T>(gemm ? p.gt_size : 0),
            h = std::vector<T>(gemm ? p.h_size : 0)](int64_t task) mutable {
      const int64_t n = task / g.height, row = task % g.height;
      int64_t first = 0, last = -1;
      correlation1d_rows_using(g, row, &first, &last);
      const T* lb = lbuf.data() + p.origin;
      const T* rb = rbuf.data() + p.origin;
      if (!(first <= last && gemm_covers_rows)) {
        zero_accumulated(p, glbuf.data());
        zero_accumulated(p, grbuf.data());
      }
      if (first <= last) {
        copy_row_to_buffer(p, lp + n * ls[0] + row * ls[2], ls[1], ls[3], lbuf.data());
        copy_row_to_buffer(p, rp + n * rs[0] + row * rs[2], rs[1], rs[3], rbuf.data());
      }
      for (int64_t y = first; y <= last; ++y) {
        if (gemm) {
          copy_grad_skewed(p, gp + n * gs[0] + y * gs[2], gs[1], gs[3], gbuf.data(), gt.data(),
                           h.data());
          for (int64_t i = 0; i < g.kernel_size; ++i) {
            run_for_cpu_isa<GradGemmStep>(p, i, gt.data(), h.data(), lb, rb,
                                          glbuf.data() + p.origin, grbuf.data() + p.origin,
                                          y == first && i == 0);
          }
          continue;
        }
        copy_grad_to_buffer(p, gp + n * gs[0] + y * gs[2], gs[1], gs[3], gbuf.data());
        const T* grad = gbuf.data() + p.grad_origin;
        for (int64_t i = 0; i < g.kernel_size; ++i) {
          run_for_cpu_isa<GradLeftStep>(p, i, grad, rb, glbuf.data() + p.origin);
          run_for_cpu_isa<GradRightStep>(p, i, grad, lb, grbuf.data() + p.origin);
        }
      }
      store_row_buffer(p, glbuf.data(), scale, glp + n * os[0] + row * os[2], os[1]);
      store_row_buffer(p, grbuf.data(), scale, grp + n * os[0] + row * os[2], os[1]);
    };
  });
}

at::Tensor correlation1d_cpu(const at::Tensor& left, const at::Tensor& right, int64_t pad,
                             int64_t kernel_size, int64_t max_displacement, int64_t stride_1,
                             int64_t stride_2, int64_t single_direction) {
  const auto g = check_correlation1d_args("crl::correlation1d", left, right, pad, kernel_size,
                                          max_displacement, stride_1, stride_2, single_direction);
  auto out = at::empty({left.size(0), g.out_channels, g.out_height, g.out_width}, left.options());
  if (out.numel() == 0) return out;
  const RowPlan plan = make_row_plan(g);
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kHalf, at::kBFloat16, left.scalar_type(),
                                  "crl::correlation1d", [&] {
                                    using acc_t = at::opmath_type<scalar_t>;
                                    forward_cpu<scalar_t, acc_t>(plan, left, right, out);
                                  });
  return out;
}

std::tuple<at::Tensor, at::Tensor> correlation1d_backward_cpu(
    const at::Tensor& grad_output, const at::Tensor& left, const at::Tensor& right, int64_t pad,
    int64_t kernel_size, int64_t max_displacement, int64_t stride_1, int64_t stride_2,
    int64_t single_direction) {
  const auto g = check_correlation1d_backward_args(grad_output, left, right, pad, kernel_size,
                                                   max_displacement, stride_1, stride_2,
                                                   single_direction);
  const auto contiguous = left.options().memory_format(at::MemoryFormat::Contiguous);
  auto grad_left = at::empty(left.sizes(), contiguous);
  auto grad_right = at::empty(left.sizes(), contiguous);
  if (grad_left.numel() == 0) return {grad_left, grad_right};
  const RowPlan plan = make_row_plan(g);
  AT_DISPATCH_FLOATING_TYPES_AND2(
      at::kHalf, at::kBFloat16, left.scalar_type(), "crl::correlation1d_backward", [&] {
        using acc_t = at::opmath_type<scalar_t>;
        backward_cpu<scalar_t, acc_t>(plan, grad_output, left, right, grad_left, grad_right);
      });
  return {grad_left, grad_right};
}

}  // namespace
}  // namespace correlation1d_kernels
}  // namespace crl

TORCH_LIBRARY_IMPL(crl, CPU, m) {
  m.impl("correlation1d", &crl::correlation1d_kernels::correlation1d_cpu);
  m.impl("correlation1d_backward", &crl::correlation1d_kernels::correlation1d_backward_cpu);
}
