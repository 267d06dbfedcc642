"""Input fitting (DispNet resize protocol, or padding) and depth / point-cloud output."""

import numpy as np
import pytest
import torch

from crl.inference.pointcloud import (StereoCalibration, depth_to_points, disparity_to_depth,
                                      write_ply)
from crl.util.input_fit import InputFit, fit_pair, next_multiple


def test_next_multiple():
    assert [next_multiple(v) for v in (1, 64, 65, 375, 1242)] == [64, 64, 128, 384, 1280]


def test_resize_rescales_disparity_by_width_ratio():
    left = torch.rand(3, 375, 1242)
    net_left, net_right, fit = fit_pair(left, left.clone())
    assert net_left.shape == (1, 3, 384, 1280) and net_right.shape == net_left.shape
    disparity = torch.full((1, 1, 384, 1280), 10.0)  # 10 px at net resolution
    back = fit.from_net(disparity)
    assert back.shape == (1, 1, 375, 1242)
    torch.testing.assert_close(back, torch.full_like(back, 10.0 * 1242 / 1280))


def test_resize_accepts_a_coarser_prediction():
    fit = InputFit.for_size(100, 200)
    half = torch.full((1, 1, 64, 128), 4.0)  # a 1/2-resolution output, values in net pixels
    torch.testing.assert_close(fit.from_net(half), torch.full((1, 1, 100, 200), 4.0 * 200 / 256))


def test_pad_keeps_pixels_and_crops_back():
    left = torch.rand(1, 3, 70, 130)
    net_left, _, fit = fit_pair(left, left, mode="pad")
    assert net_left.shape == (1, 3, 128, 192)
    torch.testing.assert_close(net_left[..., :70, :130], left)
    torch.testing.assert_close(net_left[..., 100, 150], left[..., 69, 129])  # replicated border
    disparity = torch.arange(128 * 192, dtype=torch.float32).reshape(1, 1, 128, 192)
    torch.testing.assert_close(fit.from_net(disparity), disparity[..., :70, :130])


def test_pair_size_mismatch_is_reported():
    with pytest.raises(ValueError, match=r"differ in shape: \(1, 3, 10, 20\) vs \(1, 3, 10, 21\)"):
        fit_pair(torch.rand(3, 10, 20), torch.rand(3, 10, 21))


def test_bad_mode_and_size():
    with pytest.raises(ValueError, match="'resize' or 'pad'"):
        InputFit.for_size(10, 10, mode="crop")
    with pytest.raises(ValueError, match="positive"):
        InputFit.for_size(0, 10)


def test_depth_from_disparity_and_points(tmp_path):
    calib = StereoCalibration(focal=1000.0, baseline=100.0, doffs=10.0)
    disparity = np.array([[90.0, np.nan], [-20.0, 40.0]])
    depth = disparity_to_depth(disparity, calib)
    np.testing.assert_allclose(depth[0, 0], 1000.0 * 100.0 / 100.0)
    np.testing.assert_allclose(depth[1, 1], 1000.0 * 100.0 / 50.0)
    assert np.isnan(depth[0, 1]) and np.isnan(depth[1, 0])
    points, valid = depth_to_points(depth, calib)
    assert points.shape == (2, 3) and valid.sum() == 2
    # The pixel at the principal point's column offset -0.5 lies left of the optical axis.
    np.testing.assert_allclose(points[0], [-0.5 * 1000.0 / 1000.0, -0.5, 1000.0])
    path = tmp_path / "cloud.ply"
    write_ply(path, points, np.array([[255, 0, 0], [0, 255, 0]], np.uint8))
    data = path.read_bytes()
    header, body = data.split(b"end_header\n")
    assert b"element vertex 2" in header
    assert len(body) == 2 * (3 * 4 + 3)


def test_calibration_scaling_and_validation():
    scaled = StereoCalibration(focal=3979.9, baseline=193.0, doffs=124.3).scaled(0.25)
    assert scaled.focal == pytest.approx(994.975) and scaled.doffs == pytest.approx(31.075)
    assert scaled.baseline == 193.0 and scaled.cx is None and scaled.width is None
    with pytest.raises(ValueError, match="positive"):
        StereoCalibration(focal=0.0, baseline=1.0)


def test_a_map_with_holes_goes_to_the_net_in_net_pixels_and_marks_what_is_known():
    fit = InputFit.for_size(100, 150)  # resized to 128 x 192
    disparity = torch.full((1, 1, 100, 150), 6.0)
    disparity[..., 40:60, 70:80] = float("nan")
    disparity[..., 0, 0] = float("inf")
    net, known = fit.disparity_to_net(disparity)
    assert net.shape == known.shape == (1, 1, 128, 192) and known.dtype == torch.bool
    # Known values keep the map's value, scaled to net pixels; holes are not smeared into it.
    torch.testing.assert_close(net[known], torch.full_like(net[known], 6.0 * 192 / 150))
    assert not known[..., 64, 96] and known[..., 10, 10] and not known[..., 0, 0]
    assert 0.9 < known.float().mean() < 0.99
    # Back through from_net, the known part reads as it was.
    back = fit.from_net(torch.where(known, net, torch.zeros_like(net)))
    torch.testing.assert_close(back[..., 5:30, 5:60], disparity[..., 5:30, 5:60])


def test_a_padded_map_leaves_the_border_unknown():
    fit = InputFit.for_size(70, 130, mode="pad")
    disparity = torch.rand(1, 1, 70, 130) * 20
    net, known = fit.disparity_to_net(disparity)
    assert net.shape == (1, 1, 128, 192)
    torch.testing.assert_close(net[..., :70, :130], disparity)
    assert bool(known[..., :70, :130].all()) and not bool(known[..., 70:, :].any())
    assert not bool(known[..., :, 130:].any())
