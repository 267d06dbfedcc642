"""crl.metrics.paired (a paired tile bootstrap of two maps' errors) and tools/stage_gain.py."""

import numpy as np
import pytest

from crl.metrics.paired import paired_difference
from inference_fixtures import write_checkpoint
from tool_scripts import load_tool


def _truth(height=64, width=96):
    rows, columns = np.mgrid[:height, :width]
    return (10.0 + 0.1 * columns + 0.05 * rows).astype(np.float32)


def test_a_map_against_itself_differs_by_nothing():
    truth = _truth()
    read = truth + np.random.default_rng(1).normal(0, 2, truth.shape).astype(np.float32)
    change = paired_difference(read, read, truth, tile=16, resamples=200)
    assert change.epe == 0.0 and change.three_pe == 0.0
    assert change.epe_interval == (0.0, 0.0) and change.share_b_better == 0.0
    assert change.tiles == 4 * 6


def test_the_observed_difference_is_the_pooled_one_and_lies_in_its_interval():
    truth = _truth()
    noise = np.random.default_rng(2).normal(0, 3, truth.shape).astype(np.float32)
    a, b = truth + noise, truth + 0.5 * noise
    change = paired_difference(a, b, truth, tile=16, resamples=500)
    epe = np.abs(b - truth).mean() - np.abs(a - truth).mean()
    three_pe = 100 * ((np.abs(b - truth) > 3).mean() - (np.abs(a - truth) > 3).mean())
    assert change.epe == pytest.approx(epe) and change.three_pe == pytest.approx(three_pe)
    assert change.epe_interval[0] <= change.epe <= change.epe_interval[1] < 0.0
    assert change.share_b_better == 1.0


def test_a_gain_in_one_tile_only_is_not_sure():
    truth = _truth()
    rng = np.random.default_rng(3)
    a = truth + rng.normal(0, 2, truth.shape).astype(np.float32)
    b = truth + rng.normal(0, 2, truth.shape).astype(np.float32)
    b[:16, :16] = truth[:16, :16]  # b is right in one tile of 24, as noisy as a elsewhere
    change = paired_difference(a, b, truth, tile=16, resamples=1000)
    assert change.epe < 0.0
    assert change.epe_interval[0] < change.epe < 0.0 < change.epe_interval[1]  # the interval holds 0
    assert change.share_b_better < 0.975


def test_the_same_seed_gives_the_same_interval_and_pixels_without_truth_are_left_out():
    truth = _truth()
    a = truth + 1.0
    b = truth.copy()
    b[::2] += 2.0
    truth_with_holes = truth.copy()
    truth_with_holes[:, :10] = np.inf
    b_bad_in_holes = b.copy()
    b_bad_in_holes[:, :10] += 100.0
    first = paired_difference(a, b, truth_with_holes, tile=8, resamples=300, seed=5)
    assert paired_difference(a, b, truth_with_holes, tile=8, resamples=300, seed=5) == first
    assert paired_difference(a, b_bad_in_holes, truth_with_holes, tile=8, resamples=300, seed=5) == first


@pytest.mark.parametrize("kwargs, words", [
    ({"tile": 0}, "tile >= 1"),
    ({"resamples": 0}, "resamples >= 1"),
    ({"confidence": 1.0}, "confidence"),
])
def test_bad_arguments_are_refused(kwargs, words):
    truth = _truth(16, 16)
    with pytest.raises(ValueError, match=words):
        paired_difference(truth, truth, truth, **kwargs)


def test_pairs_pool_their_tiles():
    # Two pairs of other sizes: pooled, the difference is that of all their pixels together.
    rng = np.random.default_rng(3)
    truths = [_truth(16, 24), _truth(32, 16)]
    a = [truth + rng.normal(0, 1, truth.shape) for truth in truths]
    b = [truth + rng.normal(0, 2, truth.shape) for truth in truths]
    change = paired_difference(a, b, truths, tile=8, resamples=300)
    errors = [np.concatenate([np.abs(m - t).ravel() for m, t in zip(maps, truths)]) for maps in (a, b)]
    assert change.epe == pytest.approx(errors[1].mean() - errors[0].mean())
    assert change.tiles == 2 * 3 + 4 * 2
    assert change.epe_interval[0] > 0
    with pytest.raises(ValueError, match="as many maps"):
        paired_difference(a[:1], b, truths)


def test_maps_of_another_size_or_a_truth_without_disparities_are_refused():
    truth = _truth(16, 16)
    with pytest.raises(ValueError, match="differ in size"):
        paired_difference(truth[:, :8], truth, truth)
    with pytest.raises(ValueError, match="no pixel with a disparity"):
        paired_difference(truth, truth, np.zeros_like(truth))


def _tool():
    return load_tool("stage_gain")


def test_the_tool_compares_the_shipped_cascade_with_its_stage1(capsys):
    assert _tool().main(["--resamples", "200"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "motorcycle: Motorcycle"
    assert lines[1].startswith("| model | stage 1 EPE / 3PE | cascade EPE / 3PE |")
    cells = [cell.strip() for cell in lines[3].split("|")[1:-1]]
    assert cells[0] == "default.pt"
    stage1, cascade = (float(cell.split("/")[0]) for cell in cells[1:3])
    change = float(cells[3].split()[0])
    assert 0.5 < stage1 < 10.0 and 0.5 < cascade < 10.0
    assert change == pytest.approx(cascade - stage1, abs=2e-3)
    low, high = (float(part) for part in cells[3].split("(")[1].rstrip(")").split(" to "))
    assert low <= change <= high


def test_the_tool_refuses_a_missing_file_or_a_single_net(tmp_path, capsys):
    with pytest.raises(SystemExit):
        _tool().main([str(tmp_path / "nothing.pt")])
    assert "no such file" in capsys.readouterr().err
    one_net = write_checkpoint(tmp_path / "stage1.pt", stages=("dispfulnet",))
    with pytest.raises(SystemExit):
        _tool().main([str(one_net)])
    assert "not a cascade" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        _tool().main(["--tile", "0"])
    assert "positive whole number" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        _tool().main(["--dataset", "middlebury0506", "--root", str(tmp_path / "nowhere")])
    assert "nowhere: no such folder" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        _tool().main(["--dataset", "middlebury0506"])
    assert "needs root=" in capsys.readouterr().err


def test_the_tool_pools_a_datasets_validation_pairs(tmp_path, capsys):
    import cv2

    rng = np.random.default_rng(0)
    for name in ("Bowling2", "Moebius", "Cloth1"):  # two validation families, one training one
        folder = tmp_path / name
        folder.mkdir()
        left = rng.integers(0, 256, (370, 128, 3), dtype=np.uint8)
        truth = np.full((370, 128), 24, np.uint8)  # 8 px at third size
        for file, image in (("view1.png", left), ("view5.png", np.roll(left, -8, axis=1)),
                            ("disp1.png", truth), ("disp5.png", truth)):
            cv2.imwrite(str(folder / file), image)
    assert _tool().main(["--dataset", "middlebury0506", "--root", str(tmp_path), "--resamples", "100"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "middlebury0506: Bowling2, Moebius"
    cells = [cell.strip() for cell in lines[3].split("|")[1:-1]]
    stage1, cascade = (float(cell.split("/")[0]) for cell in cells[1:3])
    assert float(cells[3].split()[0]) == pytest.approx(cascade - stage1, abs=2e-3)
