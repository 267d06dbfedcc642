"""Metric values on hand-computed cases, pooling over images, and bad input."""

import math

import pytest
import torch

from crl.metrics import (MetricAccumulator, bad_pixel_rate, d1_error, end_point_error, evaluate,
                         format_table)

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
    assert mean["pixels"] == 5  # a count stays a whole number: the images' total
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


# --- the KITTI 2015 devkit's rules (evaluate_scene_flow / disp_error), case by case ----------

@pytest.mark.parametrize("gt, error, outlier", [
    (10.0, 3.0, False),     # exactly 3 px is not > 3 px
    (10.0, 3.25, True),     # > 3 px and 32.5% of gt
    (50.0, 3.25, True),     # 5% of 50 is 2.5
    (80.0, 3.5, False),     # > 3 px but 5% of 80 is 4
    (100.0, 5.0, False),    # exactly 5% is not > 5%
    (100.0, 5.25, True),
    (200.0, 9.75, False),   # large disparities need more than 3 px
])
def test_d1_needs_more_than_3px_and_more_than_5_percent(gt, error, outlier):
    for sign in (1.0, -1.0):  # over- and under-estimates count alike
        pred = torch.tensor([[gt + sign * error]])
        assert float(d1_error(pred, torch.tensor([[gt]]))) == (100.0 if outlier else 0.0)


def test_inf_ground_truth_is_not_scored():
    gt = torch.tensor([[10.0, math.inf, -math.inf, 20.0]])
    pred = torch.tensor([[11.0, 0.0, 0.0, 23.0]])
    assert float(end_point_error(pred, gt)) == pytest.approx(2.0)


def _two_kitti_images():
    """Two images with gt everywhere ("all" = KITTI's disp_occ), a noc mask (disp_noc) and a
    foreground mask (obj_map > 0), errors chosen so that each pixel is a D1 outlier or not:
        image a (6 px): gt 10, errors  8  0  8  0  0  8;  noc  1 1 1 1 0 0;  fg  1 1 0 0 0 0
        image b (2 px): gt 40, errors  0  6;              noc  1 0;          fg  0 1
    """
    gt_a = torch.full((1, 1, 6), 10.0)
    pred_a = gt_a + torch.tensor([[[8.0, 0.0, 8.0, 0.0, 0.0, 8.0]]])
    noc_a = torch.tensor([[[True, True, True, True, False, False]]])
    fg_a = torch.tensor([[[True, True, False, False, False, False]]])
    gt_b = torch.full((1, 1, 2), 40.0)
    pred_b = gt_b + torch.tensor([[[0.0, 6.0]]])
    noc_b = torch.tensor([[[True, False]]])
    fg_b = torch.tensor([[[False, True]]])
    return (pred_a, gt_a, noc_a, fg_a), (pred_b, gt_b, noc_b, fg_b)


def test_kitti_regions_and_parts_pool_counts_over_images():
    accumulator = MetricAccumulator(thresholds=(3.0,))
    for pred, gt, noc, fg in _two_kitti_images():
        accumulator.update(pred, gt, noc_mask=noc, fg_mask=fg)
    summary = accumulator.summary()
    # all: outliers a {0, 2, 5}, b {1}: 4 of 8. bg: a {2, 5} of 4, b {} of 1 -> 2 / 5;
    # fg: a {0} of 2, b {1} of 1 -> 2 / 3.
    assert summary["all"]["pixels"] == 8
    assert summary["all"]["d1"] == pytest.approx(100 * 4 / 8)
    assert summary["all"]["d1_bg"] == pytest.approx(100 * 2 / 5)
    assert summary["all"]["d1_fg"] == pytest.approx(100 * 2 / 3)
    assert summary["all"]["epe"] == pytest.approx((3 * 8 + 6) / 8)
    # noc: a {0, 2} of 4, b {} of 1 -> 2 / 5; bg: a {2} of 2 + b 0 of 1 -> 1 / 3; fg: a {0} of 2.
    assert summary["noc"]["pixels"] == 5
    assert summary["noc"]["d1"] == pytest.approx(100 * 2 / 5)
    assert summary["noc"]["d1_bg"] == pytest.approx(100 * 1 / 3)
    assert summary["noc"]["d1_fg"] == pytest.approx(100 * 1 / 2)
    # Pooling is not the mean of the images' rates (a: 50%, b: 50% all; a: 50%, b: 0% noc).
    per_image = accumulator.summary(per_image=True)
    assert per_image["noc"]["d1"] == pytest.approx((50.0 + 0.0) / 2)
    assert per_image["noc"]["d1_fg"] == pytest.approx(50.0)  # image b has no noc foreground


def test_evaluate_reads_noc_mask_and_obj_map_from_the_samples():
    samples = []
    for index, (pred, gt, noc, fg) in enumerate(_two_kitti_images()):
        samples.append({"name": f"{index:06d}_10", "disparity": gt, "noc_mask": noc,
                        "obj_map": fg.to(torch.uint8) * 3, "prediction": pred})
    accumulator = evaluate(samples, lambda sample: sample["prediction"], thresholds=(3.0,),
                           progress=False)
    summary = accumulator.summary()
    assert summary["all"]["d1_fg"] == pytest.approx(100 * 2 / 3)
    assert summary["noc"]["d1_bg"] == pytest.approx(100 * 1 / 3)
    assert [row["name"] for row in accumulator.per_image()] == ["000000_10", "000001_10"]


def test_pooled_bad_tau_and_epe_weigh_images_by_their_pixels():
    accumulator = MetricAccumulator(thresholds=(1.0, 3.0))
    accumulator.update(torch.full((1, 3), 2.0), torch.zeros(1, 3))   # 3 px, error 2
    accumulator.update(torch.full((1, 1), 10.0), torch.zeros(1, 1))  # 1 px, error 10
    pooled = accumulator.summary()["all"]
    assert pooled["epe"] == pytest.approx((3 * 2 + 10) / 4)
    assert pooled["bad1"] == pytest.approx(100.0) and pooled["bad3"] == pytest.approx(25.0)
    mean = accumulator.summary(per_image=True)["all"]
    assert mean["epe"] == pytest.approx((2 + 10) / 2) and mean["bad3"] == pytest.approx(50.0)
