// CPU implementation of crl::winograd_conv3x3 (the transform: csrc/winograd.h).
//
// The tiles go in chunks that bound the scratch memory. Per chunk: the input transform writes
// V (36 x tiles x C, channels contiguous), one batched matrix product gives M = V U
// (36 x tiles x K), and the output transform writes the chunk's 4 x 4 outputs into the NHWC
// result. Both transforms run across a block of channels at a time, which NHWC keeps
// contiguous, so their loops vectorise; they are split over tiles with at::parallel_for and
// the product is at::bmm's (MKL). The scratch buffers are reused from chunk to chunk: a fresh
// allocation of that size pays a page fault per 4 KiB on its first touch.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <algorithm>
#include <vector>

#include "cpu/isa.h"
#include "winograd.h"

namespace crl {
namespace {

constexpr int kBlock = 16;                      // channels per transform step
constexpr int64_t kScratchBytes = 16 << 20;     // V or M of one chunk, at most

struct Tiling {
  int64_t channels, out_channels, height, width, out_height, out_width, pad_h, pad_w;
  int64_t tiles_h, tiles_w;

  // Image n and the tile's top-left output pixel (oy, ox) of global tile index p.
  void locate(int64_t p, int64_t& n, int64_t& oy, int64_t& ox) const {
    n = p / (tiles_h * tiles_w);
    const int64_t rest = p % (tiles_h * tiles_w);
    oy = rest / tiles_w * 4;
    ox = rest % tiles_w * 4;
  }
};

// One block of W channels of one tile: V = B^T d B from the 36 pixels' channel rows `src`,
// stored at dst[(i * 6 + k) * stride + e]. W is a compile-time width, so the loops vectorise.
template <int W, typename T>
CRL_INLINE void input_block(const T* const* src, int64_t c, T* dst, int64_t stride) {
  T t[36][W];
  for (int j = 0; j < 6; ++j) {  // B^T down each column of the tile
    const T *s0 = src[j] + c, *s1 = src[6 + j] + c, *s2 = src[12 + j] + c;
    const T *s3 = src[18 + j] + c, *s4 = src[24 + j] + c, *s5 = src[30 + j] + c;
#pragma omp simd
    for (int e = 0; e < W; ++e) {
      winograd_input_rows(s0[e], s1[e], s2[e], s3[e], s4[e], s5[e], t[j][e], t[6 + j][e],
                          t[12 + j][e], t[18 + j][e], t[24 + j][e], t[30 + j][e]);
    }
  }
  for (int i = 0; i < 6; ++i) {  // then B^T along each row (the product with B)
    const T(*row)[W] = t + i * 6;
    T* out = dst + i * 6 * stride;
#pragma omp simd
    for (int e = 0; e < W; ++e) {
      winograd_input_rows(row[0][e], row[1][e], row[2][e], row[3][e], row[4][e], row[5][e],
                          out[e], out[stride + e], out[2 * stride + e], out[3 * stride + e],
                          out[4 * stride + e], out[5 * stride + e]);
    }
  }
}

// V[k][q][c] for the chunk's tiles [begin, end) (q = p - first), from NHWC input.
template <typename T>
CRL_INLINE void input_tiles(const T* input, const T* zeros, T* v, const Tiling& t, int64_t first,
                            int64_t chunk, int64_t begin, int64_t end) {
  const int64_t channels = t.channels, stride = chunk * channels;
  const T* src[36];
  for (int64_t p = begin; p < end; ++p) {
    int64_t n = 0, oy = 0, ox = 0;
    t.locate(p, n, oy, ox);
    for (int i = 0; i < 6; ++i) {
      const int64_t y = oy - t.pad_h + i;
      for (int j = 0; j < 6; ++j) {
        const int64_t x = ox - t.pad_w + j;
        const bool inside = y >= 0 && y < t.height && x >= 0 && x < t.width;
        src[i * 6 + j] = inside ? input + ((n * t.height + y) * t.width + x) * channels : zeros;
      }
    }
    T* dst = v + (p - first) * channels;
    int64_t c = 0;
    for (; c + kBlock <= channels; c += kBlock) input_block<kBlock>(src, c, dst + c, stride);
    for (; c < channels; ++c) input_block<1>(src, c, dst + c, stride);
  }
}

// The epilogue of the output transform: bias, then a leaky ReLU where `rectify` (the layer's
// following ReLU, applied while the values are in registers instead of in another pass).
template <typename T>
struct Epilogue {
  const T* bias;
  bool rectify;
  T slope;
};

// One block of W output channels of one tile: Y = A^T M A from the 36 products at
// src[k * stride + e], plus the bias (and the ReLU), into the tile's rows of NHWC output
// (`valid_h` x `valid_w` of its 4 x 4 lie inside the image; `pixel_stride` is K, `row_stride`
// W_out K). `bias` is the epilogue's, offset to the block.
template <int W, typename T>
CRL_INLINE void output_block(const T* src, int64_t stride, const T* bias, bool rectify, T slope,
                             T* out, int64_t pixel_stride, int64_t row_stride, int64_t valid_h,
                             int64_t valid_w) {
  T t[24][W];
  for (int j = 0; j < 6; ++j) {  // A^T down each column
    const T* s = src + j * stride;
#pragma omp simd
    for (int e = 0; e < W; ++e) {
      winograd_output_rows(s[e], s[6 * stride + e], s[12 * stride + e], s[18 * stride + e],
                           s[24 * stride + e], s[30 * stride + e], t[j][e], t[6 + j][e],
                           t[12 + j][e], t[18 + j][e]);
    }
  }
  for (int i = 0; i < valid_h; ++i) {  // then along each row
    const T(*row)[W] = t + i * 6;
    T* line = out + i * row_stride;
    T y[4][W];
#pragma omp simd
    for (int e = 0; e < W; ++e) {
      winograd_output_rows(row[0][e], row[1][e], row[2][e], row[3][e], row[4][e], row[5][e],
                           y[0][e], y[1][e], y[2][e], y[3][e]);
    }
    for (int l = 0; l < valid_w; ++l) {
#pragma omp simd
      for (int e = 0; e < W; ++e) {
        const T value = y[l][e] + (bias ? bias[e] : T(0));
        line[l * pixel_stride + e] = rectify && value < T(0) ? value * slope : value;
      }
    }
  }
}

// The chunk's tiles [begin, end) of NHWC output from M[k][q][c], plus the epilogue.
template <typename T>
CRL_INLINE void output_tiles(const T* m, const Epilogue<T>& epilogue, T* output, const Tiling& t,
                             int64_t first, int64_t chunk, int64_t begin, int64_t end) {
  const T* bias = epilogue.bias;
  const int64_t channels = t.out_channels, stride = chunk * channels;
  for (int64_t p = begin; p < end; ++p) {
    int64_t n = 0, oy = 0, ox = 0;
    t.locate(p, n, oy, ox);
    const T* src = m + (p - first) * channels;
    T* out = output + ((n * t.out_height + oy) * t.out_width + ox) * channels;
    const int64_t valid_h = std::min<int64_t>(4, t.out_height - oy);
    const int64_t valid_w = std::min<int64_t>(4, t.out_width - ox);
    const int64_t row_stride = t.out_width * channels;
    int64_t c = 0;
    for (; c + kBlock <= channels; c += kBlock) {
      output_block<kBlock>(src + c, stride, bias ? bias + c : nullptr, epilogue.rectify,
                           epilogue.slope, out + c, channels, row_stride, valid_h, valid_w);
    }
    for (; c < channels; ++c) {
      output_block<1>(src + c, stride, bias ? bias + c : nullptr, epilogue.rectify,
                      epilogue.slope, out + c, channels, row_stride, valid_h, valid_w);
    }
  }
}

// The tile loops as kernels of run_for_cpu_isa (csrc/cpu/isa.h): one source, compiled for
// AVX-512, AVX2+FMA or baseline, chosen at run time.
struct InputTiles {
  template <CpuIsa, typename... Args>
  static CRL_INLINE void run(const Args&... args) { input_tiles(args...); }
};
struct OutputTiles {
  template <CpuIsa, typename... Args>
  static CRL_INLINE void run(const Args&... args) { output_tiles(args...); }
};

at::Tensor winograd_conv3x3_cpu(const at::Tensor& input_arg, const at::Tensor& weight_arg,
                                const std::optional<at::Tensor>& bias_arg, int64_t pad_h,
                                int64_t pad_w, std::optional<double> negative_slope) {
  constexpr const char* op = "crl::winograd_conv3x3";
  check_winograd_arguments(op, input_arg, weight_arg, bias_arg, pad_h, pad_w);
  const at::Tensor input = input_arg.contiguous(at::MemoryFormat::ChannelsLast);
  const at::Tensor weight = weight_arg.contiguous();
  const at::Tensor bias = bias_arg.has_value() ? bias_arg->contiguous() : at::Tensor();
  Tiling t{};
  t.channels = input.size(1);
  t.out_channels = weight.size(2);
  t.height = input.size(2);
  t.width = input.size(3);
  t.out_height = t.height + 2 * pad_h - 2;
  t.out_width = t.width + 2 * pad_w - 2;
  t.pad_h = pad_h;
  t.pad_w = pad_w;
  t.tiles_h = (t.out_height + 3) / 4;
  t.tiles_w = (t.out_width + 3) / 4;
  const int64_t batch = input.size(0);
  at::Tensor output = at::empty({batch, t.out_channels, t.out_height, t.out_width},
                                input.options().memory_format(at::MemoryFormat::ChannelsLast));
  const int64_t tiles = batch * t.tiles_h * t.tiles_w;
  if (output.numel() == 0) {
    return output;
  }
  if (t.channels == 0) {
    if (bias.defined()) {
      output.copy_(bias.view({1, -1, 1, 1}).expand_as(output));
    } else {
      output.zero_();
    }
    return negative_slope.has_value() ? at::leaky_relu_(output, *negative_slope) : output;
  }
  const int64_t widest = std::max(t.channels, t.out_channels);
  const int64_t chunk = std::clamp<int64_t>(
      kScratchBytes / (36 * widest * static_cast<int64_t>(input.element_size())), 1, tiles);
  at::Tensor v_scratch = at::empty({36 * chunk * t.channels}, input.options());
  at::Tensor m_scratch = at::empty({36 * chunk * t.out_channels}, input.options());
  const at::Tensor zeros = at::zeros({t.channels}, input.options());
  AT_DISPATCH_FLOATING_TYPES(input.scalar_type(), "winograd_conv3x3_cpu", [&] {
    const scalar_t* in = input.const_data_ptr<scalar_t>();
    const scalar_t* zero = zeros.const_data_ptr<scalar_t>();
    const Epilogue<scalar_t> epilogue{bias.defined() ? bias.const_data_ptr<scalar_t>() : nullptr,
                                      negative_slope.has_value(),
                                      static_cast<scalar_t>(negative_slope.value_or(0.0))};
    scalar_t* out = output.mutable_data_ptr<scalar_t>();
    for (int64_t first = 0; first < tiles; first += chunk) {
      const int64_t count = std::min(chunk, tiles - first);
      at::Tensor v = v_scratch.narrow(0, 0, 36 * count * t.channels).view({36, count, t.channels});
      at::Tensor m =
          m_scratch.narrow(0, 0, 36 * count * t.out_channels).view({36, count, t.out_channels});
      scalar_t* v_data = v.mutable_data_ptr<scalar_t>();
      at::parallel_for(first, first + count, 4, [&](int64_t begin, int64_t end) {
        run_for_cpu_isa<InputTiles>(in, zero, v_data, t, first, count, begin, end);
      });
      at::bmm_out(m, v, weight);
      const scalar_t* m_data = m.const_data_ptr<scalar_t>();
      at::parallel_for(first, first + count, 4, [&](int64_t begin, int64_t end) {
        run_for_cpu_isa<OutputTiles>(m_data, epilogue, out, t, first, count, begin, end);
      });
    }
  });
  return output;
}

}  // namespace
}  // namespace crl

TORCH_LIBRARY_IMPL(crl, CPU, m) { m.impl("winograd_conv3x3", &crl::winograd_conv3x3_cpu); }
