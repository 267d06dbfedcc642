"""Each Caffe layer adapter against its formula: shapes, values, fillers and errors."""

import math

import pytest
import torch
import torch.nn.functional as F

from crl.layers import build_layer
from crl.proto import ProtoTextError, parse_net


def built(text: str, *shapes):
    """Build the single layer in `text` for bottoms of the given shapes."""
    return build_layer(parse_net(f"layer {{ {text} }}").layers[0], list(shapes))


def conv_text(kind="Convolution", bottoms=("x",), tops=("y",), param=""):
    blobs = " ".join(f'bottom: "{b}"' for b in bottoms) + " " + " ".join(f'top: "{t}"' for t in tops)
    return f'name: "c" type: "{kind}" {blobs} convolution_param {{ {param} }}'


def test_convolution_shares_weights_across_bottoms_and_matches_conv2d():
    layer = built(conv_text(bottoms=("a", "b"), tops=("ya", "yb"),
                            param="num_output: 6 kernel_size: 3 stride: 2 pad: 1 "
                                  'weight_filler { type: "gaussian" std: 0.1 }'),
                  (2, 4, 9, 11), (2, 4, 9, 11))
    assert layer.top_shapes == [(2, 6, 5, 6)] * 2
    assert layer.learnable == ("weight", "bias")
    assert layer.module.weight.shape == (6, 4, 3, 3)
    a, b = torch.randn(2, 4, 9, 11), torch.randn(2, 4, 9, 11)
    ya, yb = layer.module(a, b)
    torch.testing.assert_close(ya, F.conv2d(a, layer.module.weight, layer.module.bias, 2, 1))
    torch.testing.assert_close(yb, F.conv2d(b, layer.module.weight, layer.module.bias, 2, 1))
    assert layer.macs == 2 * (2 * 6 * 5 * 6) * (4 * 3 * 3)


def test_convolution_per_axis_group_dilation_and_no_bias():
    layer = built(conv_text(param="num_output: 4 kernel_h: 3 kernel_w: 1 pad_h: 2 pad_w: 0 "
                                  "dilation: 2 group: 2 bias_term: false"), (1, 6, 8, 8))
    assert layer.module.bias is None and layer.learnable == ("weight",)
    assert layer.module.weight.shape == (4, 3, 3, 1)
    assert layer.top_shapes == [(1, 4, 8, 8)]  # (8 + 4 - 2*2 - 1) + 1 = 8 rows; 8 columns
    x = torch.randn(1, 6, 8, 8)
    expected = F.conv2d(x, layer.module.weight, None, 1, (2, 0), 2, 2)
    torch.testing.assert_close(layer.module(x), expected)


def test_deconvolution_shape_layout_and_value():
    layer = built(conv_text("Deconvolution", param="num_output: 5 kernel_size: 4 stride: 2 pad: 1"),
                  (1, 3, 6, 7))
    assert layer.top_shapes == [(1, 5, 12, 14)]            # 2 (H - 1) + 4 - 2
    assert layer.module.weight.shape == (3, 5, 4, 4)        # Caffe: (C_in, C_out, k, k)
    x = torch.randn(1, 3, 6, 7)
    torch.testing.assert_close(layer.module(x), F.conv_transpose2d(x, layer.module.weight,
                                                                    layer.module.bias, 2, 1))


@pytest.mark.parametrize("kind, fan_in", [("Convolution", 64 * 3 * 3), ("Deconvolution", 32 * 4 * 4)])
def test_msra_filler_uses_caffe_fan_in(kind, fan_in):
    torch.manual_seed(0)
    kernel = 3 if kind == "Convolution" else 4
    layer = built(conv_text(kind, param=f"num_output: 32 kernel_size: {kernel} "
                                        'weight_filler { type: "msra" }'), (1, 64, 8, 8))
    std = layer.module.weight.std().item()
    assert std == pytest.approx(math.sqrt(2.0 / fan_in), rel=0.05)
    assert torch.count_nonzero(layer.module.bias) == 0


def test_other_fillers():
    torch.manual_seed(0)
    const = built(conv_text(param='num_output: 2 kernel_size: 1 weight_filler { type: "constant" '
                                  'value: 0.5 } bias_filler { type: "constant" value: 2 }'),
                  (1, 3, 2, 2))
    assert torch.all(const.module.weight == 0.5) and torch.all(const.module.bias == 2)
    xavier = built(conv_text(param='num_output: 16 kernel_size: 3 weight_filler { type: "xavier" }'),
                   (1, 8, 4, 4))
    bound = math.sqrt(3.0 / (8 * 9))
    assert xavier.module.weight.abs().max() <= bound and xavier.module.weight.abs().max() > 0.9 * bound
    bilinear = built(conv_text("Deconvolution", param='num_output: 1 kernel_size: 4 stride: 2 '
                                                      'weight_filler { type: "bilinear" }'),
                     (1, 1, 2, 2))
    row = torch.tensor([0.25, 0.75, 0.75, 0.25])
    torch.testing.assert_close(bilinear.module.weight[0, 0], row[:, None] * row[None, :])
    with pytest.raises(ProtoTextError, match="expected a filler type"):
        built(conv_text(param='num_output: 1 kernel_size: 1 weight_filler { type: "magic" }'),
              (1, 1, 2, 2))


def test_convolution_errors_name_the_field():
    with pytest.raises(ProtoTextError, match="expected num_output, found none"):
        built(conv_text(param="kernel_size: 3"), (1, 3, 8, 8))
    with pytest.raises(ProtoTextError, match=r"expected group to divide the input channels \(3\)"):
        built(conv_text(param="num_output: 4 kernel_size: 1 group: 2"), (1, 3, 8, 8))
    with pytest.raises(ProtoTextError, match="expected a positive output size"):
        built(conv_text(param="num_output: 4 kernel_size: 9"), (1, 3, 4, 4))
    with pytest.raises(ProtoTextError, match="expected all bottoms .* same shape"):
        built(conv_text(bottoms=("a", "b"), tops=("c", "d"), param="num_output: 1 kernel_size: 1"),
              (1, 3, 4, 4), (1, 3, 4, 5))


def test_relu_negrelu_absval_power():
    x = torch.tensor([[-2.0, -0.5, 0.0, 1.5]]).view(1, 1, 1, 4)
    leaky = built('name: "r" type: "ReLU" bottom: "x" top: "x" relu_param { negative_slope: 0.1 }',
                  x.shape)
    torch.testing.assert_close(leaky.module(x), torch.tensor([-0.2, -0.05, 0.0, 1.5]).view(1, 1, 1, 4))
    plain = built('name: "r" type: "ReLU" bottom: "x" top: "x"', x.shape)
    torch.testing.assert_close(plain.module(x), x.clamp(min=0))
    neg = built('name: "n" type: "NegReLU" bottom: "x" top: "y"', x.shape)
    torch.testing.assert_close(neg.module(x), x.clamp(max=0))
    absval = built('name: "a" type: "AbsVal" bottom: "x" top: "y"', x.shape)
    torch.testing.assert_close(absval.module(x), x.abs())
    power = built('name: "p" type: "Power" bottom: "x" top: "y" '
                  'power_param { power: 2 scale: 0.5 shift: 1 }', x.shape)
    torch.testing.assert_close(power.module(x), (1 + 0.5 * x) ** 2)


def test_eltwise_sum_with_coeff_single_bottom_prod_and_max():
    a, b = torch.randn(2, 3, 4, 4), torch.randn(2, 3, 4, 4)
    diff = built('name: "e" type: "Eltwise" bottom: "a" bottom: "b" top: "d" '
                 'eltwise_param { operation: SUM coeff: 1 coeff: -1 }', a.shape, b.shape)
    torch.testing.assert_close(diff.module(a, b), a - b)
    scale = built('name: "e" type: "Eltwise" bottom: "a" top: "s" eltwise_param { coeff: 0.25 }',
                  a.shape)
    torch.testing.assert_close(scale.module(a), 0.25 * a)
    prod = built('name: "e" type: "Eltwise" bottom: "a" bottom: "b" top: "p" '
                 'eltwise_param { operation: PROD }', a.shape, b.shape)
    torch.testing.assert_close(prod.module(a, b), a * b)
    top = built('name: "e" type: "Eltwise" bottom: "a" bottom: "b" top: "m" '
                'eltwise_param { operation: MAX }', a.shape, b.shape)
    torch.testing.assert_close(top.module(a, b), torch.maximum(a, b))
    with pytest.raises(ProtoTextError, match=r"expected one coeff per bottom \(2\), found 1"):
        built('name: "e" type: "Eltwise" bottom: "a" bottom: "b" top: "d" '
              'eltwise_param { coeff: 1 }', a.shape, b.shape)


def test_concat_and_slice():
    concat = built('name: "c" type: "Concat" bottom: "a" bottom: "b" top: "c"',
                   (1, 2, 4, 4), (1, 3, 4, 4))
    assert concat.top_shapes == [(1, 5, 4, 4)]
    with pytest.raises(ProtoTextError, match="expected bottoms equal in all axes but 1"):
        built('name: "c" type: "Concat" bottom: "a" bottom: "b" top: "c"', (1, 2, 4, 4), (1, 3, 4, 5))
    cut = built('name: "s" type: "Slice" bottom: "x" top: "a" top: "b" top: "c" '
                'slice_param { axis: 1 slice_point: 1 slice_point: 4 }', (1, 6, 2, 2))
    assert cut.top_shapes == [(1, 1, 2, 2), (1, 3, 2, 2), (1, 2, 2, 2)]
    x = torch.randn(1, 6, 2, 2)
    pieces = cut.module(x)
    torch.testing.assert_close(torch.cat(pieces, 1), x)
    halves = built('name: "s" type: "Slice" bottom: "x" top: "a" top: "b"', (1, 6, 2, 2))
    assert halves.top_shapes == [(1, 3, 2, 2)] * 2


def test_l1_loss_masks_nan_and_normalizes():
    prediction = torch.tensor([1.0, 2.0, 3.0, 4.0]).view(1, 1, 2, 2)
    target = torch.tensor([0.0, math.nan, 5.0, 4.5]).view(1, 1, 2, 2)
    mean = built('name: "l" type: "L1Loss" bottom: "p" bottom: "g" top: "l" '
                 'l1_loss_param { normalize_by_num_entries: true }', (1, 1, 2, 2), (1, 1, 2, 2))
    assert mean.top_shapes == [()]
    assert mean.module(prediction, target).item() == pytest.approx((1 + 2 + 0.5) / 3)
    per_batch = built('name: "l" type: "L1Loss" bottom: "p" bottom: "g" top: "l"',
                      (2, 1, 2, 2), (2, 1, 2, 2))
    both_p, both_t = prediction.repeat(2, 1, 1, 1), target.repeat(2, 1, 1, 1)
    assert per_batch.module(both_p, both_t).item() == pytest.approx(2 * 3.5 / 2)
    l2 = built('name: "l" type: "L1Loss" bottom: "p" bottom: "g" top: "l" '
               'l1_loss_param { l2_per_location: true epsilon: 0 }', (1, 2, 1, 1), (1, 2, 1, 1))
    assert l2.module(torch.tensor([3.0, 4.0]).view(1, 2, 1, 1),
                     torch.zeros(1, 2, 1, 1)).item() == pytest.approx(5.0)
    empty = mean.module(prediction, torch.full_like(target, math.nan))
    assert empty.item() == 0.0
    prediction.requires_grad_(True)
    mean.module(prediction, target).backward()
    assert prediction.grad.view(-1).tolist() == pytest.approx([1 / 3, 0.0, -1 / 3, -1 / 3])


def test_data_augmentation_recomputes_the_mean_then_freezes():
    layer = built('name: "a" type: "DataAugmentation" bottom: "x" top: "x" '
                  'augmentation_param { recompute_mean: 2 mean_per_pixel: false }', (1, 3, 4, 4))
    module = layer.module.train()
    first = torch.rand(2, 3, 4, 4)
    second = torch.rand(2, 3, 4, 4) + 1
    out = module(first)
    torch.testing.assert_close(module.mean, first.mean(dim=(0, 2, 3)))
    torch.testing.assert_close(out, first - first.mean(dim=(0, 2, 3)).view(1, 3, 1, 1))
    module(second)
    expected = (first.mean(dim=(0, 2, 3)) + second.mean(dim=(0, 2, 3))) / 2
    torch.testing.assert_close(module.mean, expected)
    module(torch.rand(2, 3, 4, 4) + 5)   # third batch: frozen
    torch.testing.assert_close(module.mean, expected)
    assert int(module.batches_seen) == 2
    assert set(module.state_dict()) == {"mean", "batches_seen"}
    fresh = built('name: "a" type: "DataAugmentation" bottom: "x" top: "x" '
                  'augmentation_param { recompute_mean: 5 mean_per_pixel: false }', (1, 3, 4, 4))
    fresh.module.eval()(torch.rand(1, 3, 4, 4))
    assert int(fresh.module.batches_seen) == 0 and torch.count_nonzero(fresh.module.mean) == 0
    with pytest.raises(ProtoTextError, match="expected mean_per_pixel: false"):
        built('name: "a" type: "DataAugmentation" bottom: "x" top: "x" '
              'augmentation_param { recompute_mean: 5 }', (1, 3, 4, 4))


def caffe_resample_linear(x, height, width, antialias=False):
    """Caffe's Resample LINEAR kernel written out: triangle taps around (t + 0.5) * f - 0.5,
    f = size_in / size_out, widened by f when shrinking with antialias, renormalised over
    the taps inside the image."""
    _, _, h_in, w_in = x.shape
    fy, fx = h_in / height, w_in / width
    ay, ax = (1 / fy, 1 / fx) if antialias else (1.0, 1.0)
    ry = 2 if fy < 1 else math.ceil(2 / ay)
    rx = 2 if fx < 1 else math.ceil(2 / ax)
    out = torch.zeros(x.shape[0], x.shape[1], height, width, dtype=x.dtype)
    for yo in range(height):
        for xo in range(width):
            yi, xi = (yo + 0.5) * fy - 0.5, (xo + 0.5) * fx - 0.5
            total, weight = 0.0, 0.0
            for y in range(round(yi) - ry, round(yi) + ry + 1):
                for xx in range(round(xi) - rx, round(xi) + rx + 1):
                    if 0 <= y < h_in and 0 <= xx < w_in:
                        w = (max(0.0, 1 - abs(ax * (xi - xx))) * max(0.0, 1 - abs(ay * (yi - y))))
                        total, weight = total + w * x[:, :, y, xx], weight + w
            out[:, :, yo, xo] = total / weight
    return out


def test_resample_linear_matches_caffe_kernel_and_reference_bottom():
    x = torch.randn(1, 2, 3, 5, dtype=torch.float64)
    fixed = built('name: "r" type: "Resample" bottom: "x" top: "y" '
                  'resample_param { width: 11 height: 7 type: LINEAR }', x.shape)
    assert fixed.top_shapes == [(1, 2, 7, 11)]
    torch.testing.assert_close(fixed.module(x), caffe_resample_linear(x, 7, 11))
    by_reference = built('name: "r" type: "Resample" bottom: "x" bottom: "ref" top: "y"',
                         x.shape, (1, 1, 6, 10))
    assert by_reference.top_shapes == [(1, 2, 6, 10)]
    torch.testing.assert_close(by_reference.module(x, torch.zeros(1, 1, 6, 10)),
                               caffe_resample_linear(x, 6, 10))
    nearest = built('name: "r" type: "Resample" bottom: "x" top: "y" '
                    'resample_param { width: 10 height: 6 type: NEAREST }', x.shape)
    torch.testing.assert_close(nearest.module(x), x.repeat_interleave(2, 2).repeat_interleave(2, 3))
    big = torch.randn(1, 1, 12, 20, dtype=torch.float64)
    for antialias in ("true", "false"):
        shrink = built('name: "r" type: "Resample" bottom: "x" top: "y" resample_param '
                       f'{{ width: 5 height: 4 antialias: {antialias} }}', big.shape)
        torch.testing.assert_close(shrink.module(big),
                                   caffe_resample_linear(big, 4, 5, antialias == "true"))
    with pytest.raises(ProtoTextError, match="expected type LINEAR or NEAREST, found CUBIC"):
        built('name: "r" type: "Resample" bottom: "x" top: "y" '
              'resample_param { width: 4 height: 4 type: CUBIC }', x.shape)


def test_remap_samples_absolute_coordinates_with_zeros_outside():
    image = torch.arange(12, dtype=torch.float64).view(1, 1, 3, 4)
    coords = torch.tensor([[0.5, 3.0, 4.0], [1.0, 2.0, 0.0]], dtype=torch.float64)  # (x, y) rows
    layer = built('name: "r" type: "Remap" bottom: "img" bottom: "xy" top: "out"',
                  image.shape, (1, 2, 1, 3))
    out = layer.module(image, coords.view(1, 2, 1, 3))
    # (0.5, 1): halfway between 4 and 5; (3, 2): 11; (4, 0): one column past the edge -> 0.
    torch.testing.assert_close(out.view(-1), torch.tensor([4.5, 11.0, 0.0], dtype=torch.float64))
