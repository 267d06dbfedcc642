"""The ops inside torch.autocast: half-precision inputs from the convolutions around them are
cast to float32 (crl/ops/_autocast.py), in the forward and through the backward."""

import pytest
import torch

from crl.ops import correlation1d, downsample, reference, warp


def test_warp_takes_a_bfloat16_disparity_beside_a_float32_image():
    image = torch.rand(1, 3, 6, 20, requires_grad=True)
    disparity = (torch.rand(1, 1, 6, 20) * 5).bfloat16().requires_grad_()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = warp(image, disparity)
    assert out.dtype == torch.float32
    torch.testing.assert_close(out, reference.warp(image.detach(), disparity.detach().float()))
    out.sum().backward()
    assert image.grad.dtype == torch.float32 and disparity.grad.dtype == torch.bfloat16
    assert torch.isfinite(disparity.grad.float()).all() and disparity.grad.float().abs().sum() > 0


def test_correlation1d_and_downsample_run_in_float32_under_autocast():
    left, right = (torch.randn(1, 8, 5, 24).bfloat16() for _ in range(2))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        volume = correlation1d(left, right, pad=3, max_displacement=3)
        small = downsample(left, (3, 12))
    assert volume.dtype == small.dtype == torch.float32
    torch.testing.assert_close(volume, reference.correlation1d(
        left.float(), right.float(), pad=3, max_displacement=3))
    torch.testing.assert_close(small, reference.downsample(left.float(), (3, 12)))


def test_outside_autocast_mismatched_dtypes_are_still_refused():
    with pytest.raises(RuntimeError, match="same dtype"):
        warp(torch.rand(1, 3, 4, 8), torch.rand(1, 1, 4, 8).bfloat16())
