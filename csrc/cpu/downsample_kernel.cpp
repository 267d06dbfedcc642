// CPU implementation of crl::downsample and crl::downsample_backward (formula: csrc/downsample.h).
//
// Separable, in two passes per output row: a vertical pass sums the row's input rows with
// their y weights into Wb-long accumulators (contiguous, vectorised), then a horizontal pass
// sums those with the x weights. NaN taps are masked in the vertical pass, so the weights of
// valid and NaN taps are carried alongside the weighted values. The backward runs the
// transpose as two gathers: per output row, scatter the scaled gradient over its x taps within
// the row (sequential, so deterministic); then per input row, gather the output rows that read
// it. Both passes are split over rows with at::parallel_for; no atomics, bitwise deterministic.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/OpMathType.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <algorithm>
#include <vector>

#include "cpu/isa.h"
#include "downsample.h"

namespace crl {
namespace {

// One axis's taps as a table, in the dtype the loops accumulate in: index t reads indices
// first[t] .. first[t] + count[t] - 1 with weights weight[offset[t] + k].
template <typename acc_t>
struct AxisTable {
  std::vector<int64_t> first, count, offset;
  std::vector<acc_t> weight;

  // Appends index t's run [lo, hi] with weights weight_of(k) for k in [lo, hi].
  template <typename WeightOf>
  void add(int64_t lo, int64_t hi, const WeightOf& weight_of) {
    first.push_back(lo);
    count.push_back(hi - lo + 1);
    offset.push_back(static_cast<int64_t>(weight.size()));
    for (int64_t k = lo; k <= hi; ++k) weight.push_back(static_cast<acc_t>(weight_of(k)));
  }
};

// Output index t reads the input taps downsample_weighted_taps gives (downsample.h).
template <typename acc_t>
AxisTable<acc_t> forward_table(const DownsampleAxis& axis) {
  AxisTable<acc_t> table;
  for (int64_t t = 0; t < axis.size_out; ++t) {
    int64_t lo = 0, hi = 0;
    downsample_weighted_taps(axis, t, lo, hi);
    table.add(lo, hi, [&](int64_t i) { return downsample_weight(axis, t, i); });
  }
  return table;
}

// The transpose: input index i is read by the output indices downsample_weighted_sources
// gives, with the same weights.
template <typename acc_t>
AxisTable<acc_t> backward_table(const DownsampleAxis& axis) {
  AxisTable<acc_t> table;
  for (int64_t i = 0; i < axis.size_in; ++i) {
    int64_t lo = 0, hi = 0;
    downsample_weighted_sources(axis, i, lo, hi);
    table.add(lo, hi, [&](int64_t t) { return downsample_weight(axis, t, i); });
  }
  return table;
}

// Pointers (contiguous) and sizes of one call; planes = N x C.
template <typename scalar_t>
struct DownsampleArgs {
  const scalar_t* input;     // planes x Hb x Wb
  const scalar_t* grad_top;  // backward: planes x Ht x Wt
  scalar_t* top;             // forward: planes x Ht x Wt
  scalar_t* grad_input;      // backward: planes x Hb x Wb
  int64_t in_height, in_width, out_height, out_width;
};

// The vertical pass of output row yt of one plane: for every input column x,
//   value[x] = sum_k wy_k v(y_k, x) over valid taps, valid[x] / nan[x] = their weight sums.
// `value` may be null (the backward needs the weights only).
template <typename scalar_t, typename acc_t>
CRL_INLINE void vertical_pass(const scalar_t* plane, const AxisTable<acc_t>& ty, int64_t yt,
                              int64_t width, acc_t* value, acc_t* valid, acc_t* nan) {
  if (value != nullptr) std::fill(value, value + width, acc_t(0));
  std::fill(valid, valid + width, acc_t(0));
  std::fill(nan, nan + width, acc_t(0));
  const acc_t* wy = ty.weight.data() + ty.offset[yt];
  for (int64_t k = 0; k < ty.count[yt]; ++k) {
    const scalar_t* src = plane + (ty.first[yt] + k) * width;
    const acc_t w = wy[k];
    if (value != nullptr) {
#pragma omp simd
      for (int64_t x = 0; x < width; ++x) {
        const acc_t v = static_cast<acc_t>(src[x]);
        const bool is_nan = v != v;
        value[x] += w * (is_nan ? acc_t(0) : v);
        valid[x] += is_nan ? acc_t(0) : w;
        nan[x] += is_nan ? w : acc_t(0);
      }
    } else {
#pragma omp simd
      for (int64_t x = 0; x < width; ++x) {
        const acc_t v = static_cast<acc_t>(src[x]);
        const bool is_nan = v != v;
        valid[x] += is_nan ? acc_t(0) : w;
        nan[x] += is_nan ? w : acc_t(0);
      }
    }
  }
}

// sum_k wx_k row[x_k] for output column xt.
template <typename acc_t>
CRL_INLINE acc_t horizontal_sum(const acc_t* row, const AxisTable<acc_t>& tx, int64_t xt) {
  const acc_t* wx = tx.weight.data() + tx.offset[xt];
  const acc_t* src = row + tx.first[xt];
  acc_t sum = acc_t(0);
  for (int64_t k = 0; k < tx.count[xt]; ++k) {
    sum += wx[k] * src[k];
  }
  return sum;
}

// Output rows [begin, end) of the flattened planes x Ht row index.
template <typename scalar_t>
CRL_INLINE void forward_rows(const DownsampleArgs<scalar_t>& args, const AxisTable<at::opmath_type<scalar_t>>& ty,
                             const AxisTable<at::opmath_type<scalar_t>>& tx, int64_t begin,
                             int64_t end) {
  using acc_t = at::opmath_type<scalar_t>;
  const int64_t wb = args.in_width;
  std::vector<acc_t> value(wb), valid(wb), nan(wb);
  for (int64_t r = begin; r < end; ++r) {
    const int64_t plane = r / args.out_height, yt = r % args.out_height;
    vertical_pass(args.input + plane * args.in_height * wb, ty, yt, wb, value.data(),
                  valid.data(), nan.data());
    scalar_t* out = args.top + r * args.out_width;
    for (int64_t xt = 0; xt < args.out_width; ++xt) {
      out[xt] = static_cast<scalar_t>(downsample_combine(horizontal_sum(value.data(), tx, xt),
                                                         horizontal_sum(valid.data(), tx, xt),
                                                         horizontal_sum(nan.data(), tx, xt)));
    }
  }
}

// Backward step 1, output rows [begin, end): spread[r, x] = sum over xt of wx(xt, x) g'(xt)
// with g' = grad_top / valid_weight (0 at NaN outputs), scattered in column order.
template <typename scalar_t>
CRL_INLINE void spread_rows(const DownsampleArgs<scalar_t>& args,
                            const AxisTable<at::opmath_type<scalar_t>>& ty,
                            const AxisTable<at::opmath_type<scalar_t>>& tx,
                            at::opmath_type<scalar_t>* spread, int64_t begin, int64_t end) {
  using acc_t = at::opmath_type<scalar_t>;
  const int64_t wb = args.in_width;
  std::vector<acc_t> valid(wb), nan(wb);
  for (int64_t r = begin; r < end; ++r) {
    const int64_t plane = r / args.out_height, yt = r % args.out_height;
    vertical_pass<scalar_t, acc_t>(args.input + plane * args.in_height * wb, ty, yt, wb, nullptr,
                                   valid.data(), nan.data());
    const scalar_t* g = args.grad_top + r * args.out_width;
    acc_t* dst = spread + r * wb;
    std::fill(dst, dst + wb, acc_t(0));
    for (int64_t xt = 0; xt < args.out_width; ++xt) {
      const acc_t scaled = static_cast<acc_t>(g[xt]) *
                           downsample_grad_scale(horizontal_sum(valid.data(), tx, xt),
                                                 horizontal_sum(nan.data(), tx, xt));
      const acc_t* wx = tx.weight.data() + tx.offset[xt];
      acc_t* d = dst + tx.first[xt];
#pragma omp simd
      for (int64_t k = 0; k < tx.count[xt]; ++k) {
        d[k] += wx[k] * scaled;  // distinct k: no conflict inside one output column
      }
    }
  }
}

// Backward step 2, input rows [begin, end) of the flattened planes x Hb index:
// grad_input[i, x] = sum over the output rows yt reading row i of wy(yt, i) spread[yt, x],
// and 0 at NaN inputs.
template <typename scalar_t>
CRL_INLINE void gather_rows(const DownsampleArgs<scalar_t>& args,
                            const AxisTable<at::opmath_type<scalar_t>>& inverse_y,
                            const at::opmath_type<scalar_t>* spread, int64_t begin,
                            int64_t end) {
  using acc_t = at::opmath_type<scalar_t>;
  const int64_t wb = args.in_width;
  std::vector<acc_t> sum(wb);
  for (int64_t r = begin; r < end; ++r) {
    const int64_t plane = r / args.in_height, i = r % args.in_height;
    std::fill(sum.begin(), sum.end(), acc_t(0));
    const acc_t* wy = inverse_y.weight.data() + inverse_y.offset[i];
    for (int64_t k = 0; k < inverse_y.count[i]; ++k) {
      const acc_t* src = spread + (plane * args.out_height + inverse_y.first[i] + k) * wb;
      const acc_t w = wy[k];
#pragma omp simd
      for (int64_t x = 0; x < wb; ++x) {
        sum[x] += w * src[x];
      }
    }
    const scalar_t* in = args.input + r * wb;
    scalar_t* out = args.grad_input + r * wb;
#pragma omp simd
    for (int64_t x = 0; x < wb; ++x) {
      const acc_t v = static_cast<acc_t>(in[x]);
      out[x] = static_cast<scalar_t>(v != v ? acc_t(0) : sum[x]);
    }
  }
}

// The row loops as kernels of run_for_cpu_isa (csrc/cpu/isa.h): compiled for AVX-512,
// AVX2+FMA or baseline, chosen at run time. The loops are the same source for every ISA.
struct ForwardRows {
  template <CpuIsa, typename... Args>
  static CRL_INLINE void run(const Args&... args) { forward_rows(args...); }
};
struct SpreadRows {
  template <CpuIsa, typename... Args>
  static CRL_INLINE void run(const Args&... args) { spread_rows(args...); }
};
struct GatherRows {
  template <CpuIsa, typename... Args>
  static CRL_INLINE void run(const Args&... args) { gather_rows(args...); }
};

// Rows per parallel task: about 32k input elements read, to amortise the task's setup.
int64_t grain_rows(int64_t taps, int64_t width) {
  return std::max<int64_t>(1, 32768 / std::max<int64_t>(1, taps * width));
}

int64_t max_count(const std::vector<int64_t>& count) {
  return count.empty() ? 1 : *std::max_element(count.begin(), count.end());
}

at::Tensor downsample_cpu(const at::Tensor& input_arg, int64_t height, int64_t width) {
  constexpr const char* op = "crl::downsample";
  check_downsample_input(op, input_arg, height, width);
  const at::Tensor input = input_arg.contiguous();
  at::Tensor top = at::empty({input.size(0), input.size(1), height, width}, input.options());
  if (top.numel() == 0) {
    return top;
  }
  AT_DISPATCH_FLOATING_TYPES_AND2(
      at::kHalf, at::kBFloat16, input.scalar_type(), "downsample_cpu", [&] {
        using acc_t = at::opmath_type<scalar_t>;
        DownsampleArgs<scalar_t> args{};
        args.input = input.const_data_ptr<scalar_t>();
        args.top = top.mutable_data_ptr<scalar_t>();
        args.in_height = input.size(2);
        args.in_width = input.size(3);
        args.out_height = height;
        args.out_width = width;
        const auto ty = forward_table<acc_t>(downsample_axis(args.in_height, height));
        const auto tx = forward_table<acc_t>(downsample_axis(args.in_width, width));
        const int64_t rows = input.size(0) * input.size(1) * height;
        at::parallel_for(0, rows, grain_rows(max_count(ty.count), args.in_width),
                         [&](int64_t begin, int64_t end) {
                           run_for_cpu_isa<ForwardRows>(args, ty, tx, begin, end);
                         });
      });
  return top;
}

at::Tensor downsample_backward_cpu(const at::Tensor& grad_output_arg, const at::Tensor& input_arg) {
  constexpr const char* op = "crl::downsample_backward";
  check_downsample_grad(op, grad_output_arg, input_arg);
  check_downsample_input(op, input_arg, grad_output_arg.size(2), grad_output_arg.size(3));
  const at::Tensor grad_output = grad_output_arg.contiguous();
  const at::Tensor input = input_arg.contiguous();
  at::Tensor grad_input = at::empty_like(input, at::MemoryFormat::Contiguous);
  if (input.numel() == 0) {
    return grad_input;
  }
  AT_DISPATCH_FLOATING_TYPES_AND2(
      at::kHalf, at::kBFloat16, input.scalar_type(), "downsample_backward_cpu", [&] {
        using acc_t = at::opmath_type<scalar_t>;
        DownsampleArgs<scalar_t> args{};
        args.input = input.const_data_ptr<scalar_t>();
        args.grad_top = grad_output.const_data_ptr<scalar_t>();
        args.grad_input = grad_input.mutable_data_ptr<scalar_t>();
        args.in_height = input.size(2);
        args.in_width = input.size(3);
        args.out_height = grad_output.size(2);
        args.out_width = grad_output.size(3);
        const DownsampleAxis axis_y = downsample_axis(args.in_height, args.out_height);
        const auto ty = forward_table<acc_t>(axis_y);
        const auto tx = forward_table<acc_t>(downsample_axis(args.in_width, args.out_width));
        const auto inverse_y = backward_table<acc_t>(axis_y);
        const int64_t planes = input.size(0) * input.size(1);
        // planes x Ht x Wb: each output row's gradient spread over the input columns.
        std::vector<acc_t> spread(planes * args.out_height * args.in_width);
        at::parallel_for(0, planes * args.out_height,
                         grain_rows(max_count(ty.count), args.in_width),
                         [&](int64_t begin, int64_t end) {
                           run_for_cpu_isa<SpreadRows>(args, ty, tx, spread.data(), begin, end);
                         });
        at::parallel_for(0, planes * args.in_height,
                         grain_rows(max_count(inverse_y.count), args.in_width),
                         [&](int64_t begin, int64_t end) {
                           run_for_cpu_isa<GatherRows>(
                               args, inverse_y, static_cast<const acc_t*>(spread.data()), begin,
                               end);
                         });
      });
  return grad_input;
}

}  // namespace
}  // namespace crl

TORCH_LIBRARY_IMPL(crl, CPU, m) {
  m.impl("downsample", &crl::downsample_cpu);
  m.impl("downsample_backward", &crl::downsample_backward_cpu);
}
