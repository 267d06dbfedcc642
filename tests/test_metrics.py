"""Metric values on hand-computed cases, pooling over images, and bad input."""

import math

import pytest
import torch

from crl.metrics import MetricAccumulator, bad_pixel_rate, d1_error, end_point_error, format_table

NAN = float("nan")


def test_epe_bad_and_d1_by_hand():
    gt = torch.tensor([[[10.0, 100.0, NAN, 20.0, 50.0]]])
    pred = torch.tensor([[[10.5, 104.0, 0.0, 24.0, 51.0]]])
    # errors on valid pixels: 0.5, 4, 4, 1 -> EPE 2.375
    assert float(end_point_error(pred, gt)) == pytest.approx(2.375)
    assert float(bad_pixel_rate(pred, gt, 1.0)) == pytest.approx(50.0)  # 4, 4 (1.0 is not > 1)
    assert float(bad_pixel_rate(pred, gt, 3.0)) == pytest.approx(50.0)
    # D1 needs > 3 px AND > 5% of gt: 4 px at gt 100 is only 4% -> not an outlier; 4 px at 20 is.
    assert float(d1_error(pred, gt)) == pytest.approx(25.0)
    mask = torch.tensor([[[True, True, True, False, False]]])
    assert float(end_point_error(pred, gt, mask)) == pytest.approx(2.25)
    assert float(end_point_error(pred, gt, max_disparity=60.0)) == pytest.approx((0.5 + 4 + 1) / 3)


def test_no_scored_pixels_gives_nan_and_bad_input_is_explained():
    gt = torch.full((1, 2, 2), NAN)
    assert math.isnan(float(end_point_error(torch.zeros(1, 2, 2), gt)))
    with pytest.raises(ValueError, match=r"pred has shape \(1, 2, 3\) but gt has shape \(1, 2, 2\)"):
        end_point_error(torch.zeros(1, 2, 3), gt)
    with pytest.raises(ValueError, match="pred is NaN or inf at 1 scored pixel"):
        end_point_error(torch.tensor([[1.0, NAN]]), torch.tensor([[1.0, 2.0]]))
    with pytest.raises(ValueError, match="mask must be a bool tensor"):
        end_point_error(torch.zeros(2), torch.zeros(2), torch.ones(2))


def test_accumulator_pools_counts_like_the_devkit_and_can_average_per_image():
    accumulator = MetricAccumulator()
    # Image A: 4 px, one D1 outlier (error 10 at gt 10). Image B: 1 px, no outlier.
    accumulator.update(torch.tensor([[20.0, 10.0, 10.0, 10.0]]), torch.full((1, 4), 10.0), name="a")
    accumulator.update(torch.tensor([[5.0]]), torch.tensor([[5.0]]), name="b")
    pooled = accumulator.summary()["all"]
    assert pooled["d1"] == pytest.approx(100 * 1 / 5) and pooled["epe"] == pytest.approx(10 / 5)
    assert pooled["bad3"] == pytest.approx(20.0) and pooled["pixels"] == 5
    mean = accumulator.summary(per_image=True)["all"]
    assert mean["d1"] == pytest.approx((25.0 + 0.0) / 2) and mean["epe"] == pytest.approx((2.5 + 0) / 2)
    assert [row["name"] for row in accumulator.per_image()] == ["a", "b"]


def test_accumulator_splits_noc_and_background_foreground():
    gt = torch.tensor([[[10.0, 10.0, 10.0, 10.0, NAN]]])
    pred = torch.tensor([[[20.0, 10.0, 20.0, 10.0, 3.0]]])
    noc = torch.tensor([[[True, True, False, False, False]]])
    fg = torch.tensor([[[True, False, False, False, False]]])
    accumulator = MetricAccumulator(max_disparity=None)
    per_image = accumulator.update(pred, gt, noc_mask=noc, fg_mask=fg)
    assert per_image["all"]["d1"] == pytest.approx(50.0)
    assert per_image["all"]["d1_fg"] == pytest.approx(100.0) and per_image["all"]["d1_bg"] == pytest.approx(
        100 / 3
    )
    assert per_image["noc"]["d1"] == pytest.approx(50.0) and per_image["noc"]["pixels"] == 2
    assert per_image["noc"]["d1_bg"] == pytest.approx(0.0)
    table = format_table(accumulator.summary(), "title")
    assert "D1-fg" in table and "3PE" in table and table.splitlines()[3].startswith("all")


def test_max_disparity_mask_applies_to_the_accumulator():
    accumulator = MetricAccumulator(max_disparity=50)
    accumulator.update(torch.tensor([[0.0, 60.0]]), torch.tensor([[100.0, 40.0]]))
    assert accumulator.summary()["all"]["pixels"] == 1 and accumulator.summary()["all"][
        "epe"
    ] == pytest.approx(20.0)
