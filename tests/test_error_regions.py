"""crl.metrics.regions and tools/error_regions.py: the four regions of a disparity map's
errors, on a hand-made scene whose regions are known, and the tool on the bundled pair."""

import numpy as np
import pytest

from crl.metrics.regions import (
    REGIONS,
    border_bands,
    disparity_bands,
    edge_distance_bands,
    errors_by_region,
    region_masks,
)
from tool_scripts import load_tool


def _scene():
    """64 x 96: a top half textured pixel by pixel with an edge at column 48 (10 px | 20 px), a flat grey
    bottom-left quarter, and a bottom-right quarter on a floor rising 0.5 px a row."""
    ys, xs = np.mgrid[:64, :96]
    view = np.repeat((0.2 + 0.6 * ((xs + ys) % 2))[:, :, None], 3, axis=2).astype(np.float32)
    view[32:, :40] = 0.5
    truth = np.full((64, 96), 10.0, np.float32)
    truth[:32, 48:] = 20.0
    truth[32:, 56:] = 20.0 + 0.5 * np.arange(32, dtype=np.float32)[:, None]
    truth[0, 0] = 0.0  # no ground truth
    return view, truth


def test_regions_are_disjoint_cover_the_ground_truth_and_find_what_was_drawn():
    view, truth = _scene()
    masks = region_masks(view, truth)
    assert list(masks) == list(REGIONS)
    stacked = np.stack(list(masks.values())).sum(axis=0)
    assert np.array_equal(stacked, (truth > 0).astype(stacked.dtype))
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
    assert figures["steep in y"]["epe"] == pytest.approx(4.0) and figures["steep in y"]["three_pe"] == 100.0
    assert figures["rest"]["epe"] == 0.0 and figures["weak texture"]["three_pe"] == 0.0
    assert sum(f["share"] for f in figures.values()) == pytest.approx(1.0)


def test_disparity_bands_split_the_ground_truth_far_to_near():
    _, truth = _scene()
    bands = disparity_bands(truth, [15, 25])
    assert list(bands) == ["< 15", "15-25", ">= 25"]
    stacked = np.stack(list(bands.values())).sum(axis=0)
    assert np.array_equal(stacked, (truth > 0).astype(stacked.dtype))
    assert bands["< 15"][40, 10] and bands["15-25"][10, 60] and bands[">= 25"][63, 80]
    assert not bands["< 15"][0, 0]  # no ground truth there


def test_bias_is_the_signed_mean_error_of_each_band():
    _, truth = _scene()
    bands = disparity_bands(truth, [15])
    predicted = np.where(truth < 15, truth + 2.0, truth - 1.0)
    figures = errors_by_region(predicted, truth, bands)
    assert figures["< 15"]["bias"] == pytest.approx(2.0) and figures["< 15"]["epe"] == pytest.approx(2.0)
    assert figures[">= 15"]["bias"] == pytest.approx(-1.0) and figures[">= 15"]["epe"] == pytest.approx(1.0)


@pytest.mark.parametrize("edges", [[], [20, 10], [0, 10], [10, 10]])
def test_disparity_bands_refuse_edges_that_do_not_increase(edges):
    _, truth = _scene()
    with pytest.raises(ValueError, match="increasing positive edges"):
        disparity_bands(truth, edges)


def test_edge_distance_bands_measure_from_the_nearest_depth_edge():
    _, truth = _scene()
    bands = edge_distance_bands(truth, [2, 5, 10])
    assert list(bands) == ["< 2", "2-5", "5-10", ">= 10"]
    stacked = np.stack(list(bands.values())).sum(axis=0)
    assert np.array_equal(stacked, (truth > 0).astype(stacked.dtype))
    assert bands["< 2"][10, 47] and bands["< 2"][10, 48]  # the two sides of the step at column 48
    assert bands["2-5"][10, 44] and bands["5-10"][10, 40] and bands[">= 10"][10, 20]


def test_a_map_smoothed_across_its_edges_is_off_only_near_them():
    import cv2

    truth = np.full((32, 96), 10.0, np.float32)
    truth[:, 48:] = 30.0
    truth[20:, 70:80] = 50.0
    smoothed = cv2.blur(truth, (7, 7), borderType=cv2.BORDER_REPLICATE)  # reaches 3 px
    figures = errors_by_region(smoothed, truth, edge_distance_bands(truth, [2, 4]))
    assert figures["< 2"]["epe"] > 1.0
    assert figures[">= 4"]["epe"] < 1e-4


def test_an_edgeless_map_is_all_far_from_edges():
    truth = np.full((16, 24), 12.0, np.float32)
    bands = edge_distance_bands(truth, [2, 5])
    assert bands[">= 5"].all() and not bands["< 2"].any()


@pytest.mark.parametrize("edges", [[], [0, 4], [5, 5]])
def test_edge_distance_bands_refuse_edges_that_do_not_increase(edges):
    with pytest.raises(ValueError, match="edge_distance_bands: expected increasing positive edges"):
        edge_distance_bands(np.ones((4, 4), np.float32), edges)


def test_border_bands_split_by_the_nearest_side_and_the_distance_from_it():
    _, truth = _scene()  # 64 x 96, no ground truth at (0, 0)
    bands = border_bands(truth, [4, 8])
    assert list(bands) == [f"{side} {band}" for side in ("top", "bottom", "left", "right")
                           for band in ("< 4", "4-8")] + ["inner"]
    stacked = np.stack(list(bands.values())).sum(axis=0)
    assert np.array_equal(stacked, (truth > 0).astype(stacked.dtype))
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


def _tool():
    return load_tool("error_regions")


def test_the_tool_scores_the_shipped_model_on_motorcycle(capsys):
    assert _tool().main(["--no-sgbm"]) == 0
    output = capsys.readouterr().out.splitlines()
    tables = "\n".join(output).split("\n\n")
    lines, bands, distances, away, sides = (table.splitlines() for table in tables)
    assert lines[0].startswith("| EPE / 3PE | depth edges (")
    assert [line.split("|")[1].strip() for line in lines[2:]] == ["default.pt pr_s1", "default.pt pr_s2"]
    epes = [float(cell.split("/")[0]) for cell in lines[3].split("|")[2:6]]
    assert all(0.0 < epe < 20.0 for epe in epes)
    assert bands[0].startswith("| EPE / bias, true disparity (px) | < 20 (")
    assert distances[0].startswith("| EPE / 3PE, px from a depth edge | < 2 (")
    assert away[0].startswith("| EPE / bias, true disparity (px), >= 20 px from edges | < 20 (")
    assert sides[0].startswith("| EPE / bias, px from the nearest side | top < 16 (")
    assert "| inner (" in sides[0]
    for table in (bands, distances, away, sides):
        assert [line.split("|")[1].strip() for line in table[2:]] == ["default.pt pr_s1", "default.pt pr_s2"]
    # The first three tables pool the same pixels: their "all" columns agree.
    def overall(table):
        return table[3].split("|")[-2].split("/")[0]
    assert overall(lines) == overall(bands) == overall(distances) == overall(sides)
    # The pixels far from edges are a subset, and the easier part of the pair.
    assert float(overall(away)) < float(overall(lines))


def test_the_tool_refuses_bands_that_do_not_increase(capsys):
    with pytest.raises(SystemExit):
        _tool().main(["--bands", "40,20"])
    assert "increasing positive disparities" in capsys.readouterr().err


@pytest.mark.parametrize("argv, words", [
    (["--edge-distances", "10,5"], "increasing positive distances"),
    (["--edge-distances", "near"], "comma-separated distances"),
    (["--away", "0"], "a positive distance"),
    (["--away", "far"], "a positive distance"),
    (["--border-distances", "32,16"], "increasing positive distances"),
])
def test_the_tool_refuses_bad_distances(argv, words, capsys):
    with pytest.raises(SystemExit):
        _tool().main(argv)
    assert words in capsys.readouterr().err


def test_the_tool_refuses_a_missing_checkpoint(tmp_path, capsys):
    with pytest.raises(SystemExit):
        _tool().main(["--checkpoint", str(tmp_path / "nothing.pt")])
    assert "no such file" in capsys.readouterr().err
