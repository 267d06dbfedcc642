"""Adapters of CRL's custom ops: Correlation1D, Warp, Downsample (they call crl.ops)."""

import math

import pytest
import torch

from crl.layers import build_layer
from crl.ops import reference
from crl.proto import ProtoTextError, parse_net

ops = pytest.importorskip("crl.ops")


def built(text: str, *shapes):
    return build_layer(parse_net(f"layer {{ {text} }}").layers[0], list(shapes))


def needs(name: str):
    return pytest.mark.skipif(not hasattr(ops, name), reason=f"crl.ops.{name} has not landed yet")


CORR = ('name: "corr" type: "Correlation1D" bottom: "a" bottom: "b" top: "corr" '
        'correlation_param {{ pad: {pad} kernel_size: {k} max_displacement: {d} stride_1: {s1} '
        'stride_2: {s2} single_direction: {sd} }}')


@pytest.mark.parametrize("pad, k, d, s1, s2, sd, expected", [
    (40, 1, 40, 1, 1, 0, (2, 81, 8, 96)),    # CRL's settings: 81 channels, same H x W
    (4, 3, 4, 2, 2, 0, (2, 5, 3, 47)),       # ceil((96 + 8 - 2 * 5) / 2), ceil((8 - 2) / 2)
    (4, 1, 4, 1, 1, -1, (2, 5, 8, 96)),      # one direction: r + 1 channels
])
def test_correlation1d_top_shape_follows_spec(pad, k, d, s1, s2, sd, expected):
    layer = built(CORR.format(pad=pad, k=k, d=d, s1=s1, s2=s2, sd=sd), (2, 16, 8, 96), (2, 16, 8, 96))
    assert layer.top_shapes == [expected]
    left, right = torch.randn(2, 16, 8, 96), torch.randn(2, 16, 8, 96)
    assert tuple(layer.module(left, right).shape) == expected


def test_correlation1d_channel_40_minus_d_matches_disparity_d():
    layer = built(CORR.format(pad=40, k=1, d=40, s1=1, s2=1, sd=0), (1, 8, 4, 64), (1, 8, 4, 64))
    torch.manual_seed(0)
    right = torch.nn.functional.normalize(torch.randn(1, 8, 4, 64), dim=1)  # unit features
    disparity = 5
    left = torch.zeros_like(right)
    left[..., disparity:] = right[..., :-disparity]   # left x matches right x - d
    volume = layer.module(left, right)  # the true match is the largest product (Cauchy-Schwarz)
    assert torch.all(volume[0, :, :, 20:60].argmax(0) == 40 - disparity)


def test_correlation1d_rejects_unsupported_settings():
    with pytest.raises(ProtoTextError, match="expected kernel_size an odd number"):
        built(CORR.format(pad=1, k=2, d=1, s1=1, s2=1, sd=0), (1, 1, 4, 8), (1, 1, 4, 8))
    with pytest.raises(ProtoTextError, match="expected single_direction -1, 0 or 1"):
        built(CORR.format(pad=1, k=1, d=1, s1=1, s2=1, sd=2), (1, 1, 4, 8), (1, 1, 4, 8))


@needs("warp")
def test_warp_adapter_matches_reference():
    image = torch.randn(2, 3, 5, 9)
    disparity = torch.rand(2, 1, 5, 9) * 4 + 0.3
    layer = built('name: "w" type: "Warp" bottom: "img" bottom: "d" top: "w"', image.shape,
                  disparity.shape)
    assert layer.top_shapes == [(2, 3, 5, 9)]
    torch.testing.assert_close(layer.module(image, disparity), reference.warp(image, disparity))
    with pytest.raises(ProtoTextError, match="expected disparity 'd' N x 1 x H x W"):
        built('name: "w" type: "Warp" bottom: "img" bottom: "d" top: "w"', image.shape,
              (2, 2, 5, 9))


@needs("downsample")
def test_downsample_adapter_by_reference_bottom_and_fixed_size():
    gt = torch.rand(1, 1, 16, 32) * 50
    gt[0, 0, 3:6, 4:9] = math.nan
    by_reference = built('name: "g" type: "Downsample" bottom: "gt" bottom: "p" top: "g"',
                         gt.shape, (1, 1, 4, 8))
    assert by_reference.top_shapes == [(1, 1, 4, 8)]
    torch.testing.assert_close(by_reference.module(gt, torch.zeros(1, 1, 4, 8)),
                               reference.downsample(gt, (4, 8)), equal_nan=True)
    fixed = built('name: "g" type: "Downsample" bottom: "gt" top: "g" '
                  'downsample_param { top_height: 8 top_width: 16 }', gt.shape)
    torch.testing.assert_close(fixed.module(gt), reference.downsample(gt, (8, 16)), equal_nan=True)
    with pytest.raises(ProtoTextError, match="expected a reference bottom or top_height"):
        built('name: "g" type: "Downsample" bottom: "gt" top: "g"', gt.shape)
