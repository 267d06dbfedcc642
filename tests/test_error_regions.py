"""crl.metrics.regions and `crl evaluate --regions`: the four regions of a disparity map's
errors and the border bands, on a hand-made scene whose regions are known, and the regions
pooled over a dataset by the command."""

import json

import numpy as np
import pytest
import skimage.data

from crl.cli import main
from crl.metrics.regions import REGIONS, border_bands, edge_distance, errors_by_region, region_masks


def _scene():
    """64 x 96: a top half textured pixel by pixel with an edge at column 48 (10 px | 20 px), a flat grey
    bottom-left quarter, and a bottom-right quarter on a floor rising 0.5 px a row."""
    ys, xs = np.mgrid[:64, :96]
    view = np.repeat((0.2 + 0.6 * ((xs + ys) % 2))[:, :, None], 3, axis=2).astype(np.float32)
    view[32:, :40] = 0.5
    truth = np.full((64, 96), 10.0, np.float32)
    truth[:32, 48:] = 20.0
    truth[32:, 56:] = 20.0 + 0.5 * np.arange(32, dtype=np.float32)[:, None]
    truth[0, 0] = np.nan  # no ground truth
    return view, truth


def test_regions_are_disjoint_cover_the_ground_truth_and_find_what_was_drawn():
    view, truth = _scene()
    masks = region_masks(view, truth)
    assert list(masks) == list(REGIONS)
    stacked = np.stack(list(masks.values())).sum(axis=0)
    assert np.array_equal(stacked, np.isfinite(truth).astype(stacked.dtype))
    assert masks["depth edges"][10, 46:50].all() and not masks["depth edges"][10, 40:44].any()
    assert masks["steep in y"][40:60, 62:90].all()
    assert masks["weak texture"][40:60, 5:35].all()
    assert masks["rest"][5:25, 5:40].all() and not masks["rest"][0, 0]


def test_errors_by_region_reports_each_region_on_its_own():
    view, truth = _scene()
    masks = region_masks(view, truth)
    predicted = truth.copy()
    predicted[masks["steep in y"]] += 4.0
    figures = errors_by_region(predicted, truth, masks)
    assert figures["steep in y"]["epe"] == pytest.approx(4.0) and figures["steep in y"]["bad3"] == 100.0
    assert figures["rest"]["epe"] == 0.0 and figures["weak texture"]["bad3"] == 0.0
    assert sum(f["share"] for f in figures.values()) == pytest.approx(1.0)


def test_border_bands_split_by_the_nearest_side_and_the_distance_from_it():
    _, truth = _scene()  # 64 x 96, no ground truth at (0, 0)
    bands = border_bands(truth, [4, 8])
    assert list(bands) == [f"{side} {band}" for side in ("top", "bottom", "left", "right")
                           for band in ("< 4", "4-8")] + ["inner"]
    stacked = np.stack(list(bands.values())).sum(axis=0)
    assert np.array_equal(stacked, np.isfinite(truth).astype(stacked.dtype))
    assert bands["top < 4"][0, 40] and bands["top 4-8"][7, 40] and bands["inner"][8, 40]
    assert bands["bottom < 4"][63, 40] and bands["bottom 4-8"][56, 40] and bands["inner"][55, 40]
    assert bands["left < 4"][30, 3] and bands["right 4-8"][30, 88] and bands["inner"][30, 87]
    assert bands["top < 4"][2, 2]  # a corner's tie goes to the first side
    assert not any(band[0, 0] for band in bands.values())  # no ground truth there


def test_a_bias_at_one_side_shows_in_that_sides_bands_only():
    truth = np.full((40, 60), 20.0, np.float32)
    read = truth.copy()
    read[-5:] += 2.0  # the bottom 5 rows read nearer
    figures = errors_by_region(read, truth, border_bands(truth, [5, 10]))
    assert figures["bottom < 5"]["bias"] > 1.5  # its corners' pixels nearer a side go to that side
    assert 0.0 < figures["left < 5"]["bias"] < 0.5 and 0.0 < figures["right < 5"]["bias"] < 0.5
    untouched = ["top < 5", "top 5-10", "bottom 5-10", "left 5-10", "right 5-10", "inner"]
    assert all(figures[name]["bias"] == 0.0 for name in untouched)


@pytest.mark.parametrize("edges", [[], [0, 4], [8, 4]])
def test_border_bands_refuse_edges_that_do_not_increase(edges):
    with pytest.raises(ValueError, match="border_bands: expected increasing positive edges"):
        border_bands(np.ones((4, 4), np.float32), edges)


def test_region_masks_refuse_views_of_another_size():
    view, truth = _scene()
    with pytest.raises(ValueError, match="differ in size"):
        region_masks(view[:, :90], truth)


def test_edge_distance_measures_from_the_nearest_depth_edge():
    _, truth = _scene()
    distance = edge_distance(truth)
    assert distance[10, 47] < 2 and distance[10, 48] < 2  # the two sides of the step at column 48
    assert 2 <= distance[10, 44] < 5 and 5 <= distance[10, 40] < 10 and distance[10, 20] >= 10
    assert (edge_distance(np.full((16, 24), 12.0, np.float32)) == 24).all()  # no edge at all


def test_bias_is_the_signed_mean_error_of_each_region():
    view, truth = _scene()
    masks = region_masks(view, truth)
    predicted = np.where(masks["rest"], truth + 2.0, truth - 1.0)
    figures = errors_by_region(predicted, truth, masks)
    assert figures["rest"]["bias"] == pytest.approx(2.0) and figures["rest"]["epe"] == pytest.approx(2.0)
    assert figures["weak texture"]["bias"] == pytest.approx(-1.0)


def _evaluate(argv, tmp_path):
    report = tmp_path / "report.json"
    assert main(["evaluate", *argv, "--no-progress", "--json", str(report)]) == 0
    return json.loads(report.read_text())


def test_the_command_pools_every_region_group_over_the_dataset(tmp_path, capsys):
    report = _evaluate(["--dataset", "synthetic", "--length", "2", "--method", "sgbm", "--regions"],
                       tmp_path)
    regions, overall = report["regions"], report["summary"]["all"]
    assert list(regions) == ["structure", "border", "occlusion"]  # synthetic scenes mark occlusions
    assert list(regions["structure"]) == list(REGIONS)
    assert list(regions["occlusion"]) == ["occluded", "non-occluded"]
    for group in regions.values():
        # Each group splits the pixels the table scores; pooled back, it gives the table's EPE.
        assert sum(row["pixels"] for row in group.values()) == overall["pixels"]
        assert sum(row["share"] for row in group.values()) == pytest.approx(1.0)
        pooled = sum(row["epe"] * row["pixels"] for row in group.values() if row["pixels"]) / overall["pixels"]
        assert pooled == pytest.approx(overall["epe"], rel=1e-9)
    assert regions["occlusion"]["non-occluded"]["epe"] == pytest.approx(report["summary"]["noc"]["epe"])
    printed = capsys.readouterr().out
    assert "errors by region | method sgbm" in printed and "\ndepth edges " in printed
    assert "\nbottom < 16 " in printed and "\noccluded " in printed


def test_a_dataset_without_occlusion_masks_has_no_occlusion_rows(tmp_path):
    from crl.data import write_pfm

    predictions = tmp_path / "preds"
    predictions.mkdir()
    truth = skimage.data.stereo_motorcycle()[2]
    write_pfm(predictions / "Motorcycle.pfm", np.where(np.isfinite(truth), truth, 0).astype(np.float32))
    report = _evaluate(["--dataset", "motorcycle", "--method", str(predictions), "--regions"], tmp_path)
    assert list(report["regions"]) == ["structure", "border"]
    assert all(row["epe"] == 0.0 for group in report["regions"].values() for row in group.values())


def test_the_command_refuses_regions_of_the_synthetic_splits(tmp_path, capsys):
    assert main(["evaluate", "--dataset", "synthetic-splits", "--root", str(tmp_path), "--method",
                 "sgbm", "--regions"]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1
    assert "--regions: not with --dataset synthetic-splits" in error
