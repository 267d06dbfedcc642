"""crl.metrics.regions and tools/error_regions.py: the four regions of a disparity map's
errors, on a hand-made scene whose regions are known, and the tool on the bundled pair."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from crl.metrics.regions import REGIONS, disparity_bands, errors_by_region, region_masks

ROOT = Path(__file__).resolve().parents[1]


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


def test_region_masks_refuse_views_of_another_size():
    view, truth = _scene()
    with pytest.raises(ValueError, match="differ in size"):
        region_masks(view[:, :90], truth)


def _tool():
    spec = importlib.util.spec_from_file_location("error_regions", ROOT / "tools" / "error_regions.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_tool_scores_the_shipped_model_on_motorcycle(capsys):
    assert _tool().main(["--no-sgbm"]) == 0
    output = capsys.readouterr().out.splitlines()
    lines, bands = output[:output.index("")], output[output.index("") + 1:]
    assert lines[0].startswith("| EPE / 3PE | depth edges (")
    assert [line.split("|")[1].strip() for line in lines[2:]] == ["default.pt pr_s1", "default.pt pr_s2"]
    epes = [float(cell.split("/")[0]) for cell in lines[3].split("|")[2:6]]
    assert all(0.0 < epe < 20.0 for epe in epes)
    assert bands[0].startswith("| EPE / bias, true disparity (px) | < 20 (")
    assert [line.split("|")[1].strip() for line in bands[2:]] == ["default.pt pr_s1", "default.pt pr_s2"]
    # Both tables pool the same pixels: their "all" columns agree.
    assert lines[3].split("|")[-2].split("/")[0] == bands[3].split("|")[-2].split("/")[0]


def test_the_tool_refuses_bands_that_do_not_increase(capsys):
    with pytest.raises(SystemExit):
        _tool().main(["--bands", "40,20"])
    assert "increasing positive disparities" in capsys.readouterr().err


def test_the_tool_refuses_a_missing_checkpoint(tmp_path, capsys):
    with pytest.raises(SystemExit):
        _tool().main(["--checkpoint", str(tmp_path / "nothing.pt")])
    assert "no such file" in capsys.readouterr().err
