"""crl.inference.levels, crl.metrics.resolution and tools/level_errors.py: every prediction
level of a model brought to the images' size, the truth at each level's size, and the tool's
table on the bundled pair and on a FlyingThings3D-layout folder."""

import math

import pytest
import torch

from crl.inference import Predictor, fit_pair, load_predictor
from crl.inference.levels import level_blobs, predict_levels
from crl.metrics.resolution import truth_at_resolution
from crl.models import default_model_path
from inference_fixtures import write_checkpoint
from tool_scripts import load_tool

STAGE1 = ["pr_s1_64", "pr_s1_32", "pr_s1_16", "pr_s1_8", "pr_s1_4", "pr_s1_2", "pr_s1"]
STAGE2 = ["pr_s2_16", "pr_s2_8", "pr_s2_4", "pr_s2_2", "pr_s2"]


def test_the_shipped_cascade_lists_its_own_levels_coarse_to_fine_stage_by_stage():
    network = load_predictor(default_model_path()).network
    assert level_blobs(network) == [f"0:{name}" for name in STAGE1] + [f"1:{name}" for name in STAGE2]


def test_one_net_lists_its_levels_without_a_stage_prefix(tmp_path):
    path = write_checkpoint(tmp_path / "stage1.pt", stages=("dispfulnet",))
    assert level_blobs(Predictor.from_checkpoint(path).network) == STAGE1


def test_a_net_without_prediction_blobs_is_refused():
    class Plain:
        blob_shapes = {"conv1": (1, 8, 4, 4), "pr_flow": (1, 1, 4, 4)}

    with pytest.raises(ValueError, match="no prediction blobs"):
        level_blobs(Plain())


def test_the_finest_level_of_each_stage_is_the_predictors_answer(tmp_path):
    predictor = Predictor.from_checkpoint(write_checkpoint(tmp_path / "cascade.pt", seed=3))
    torch.manual_seed(0)
    left, right = torch.rand(3, 100, 150), torch.rand(3, 100, 150)
    levels = predict_levels(predictor, left, right)
    assert list(levels) == STAGE1 + STAGE2
    answer = predictor.predict(left, right).stages
    assert torch.equal(levels["pr_s1"][0], answer["pr_s1"])
    assert torch.equal(levels["pr_s2"][0], answer["pr_s2"])
    # The pair is resized to 128 x 192 for the net: each level's size is its share of that.
    assert levels["pr_s1_64"][1] == (2, 3) and levels["pr_s2_16"][1] == (8, 12)
    assert levels["pr_s1"][1] == (128, 192)
    for disparity, _ in levels.values():
        assert disparity.shape == (1, 100, 150) and bool((disparity >= 0).all())


def test_predict_levels_refuses_views_of_different_sizes(tmp_path):
    predictor = Predictor.from_checkpoint(write_checkpoint(tmp_path / "cascade.pt"))
    with pytest.raises(ValueError, match="differ in shape"):
        predict_levels(predictor, torch.rand(3, 64, 128), torch.rand(3, 64, 120))


def test_the_truth_at_its_own_size_is_itself():
    truth = torch.rand(12, 20) * 40
    truth[3, 4] = float("nan")
    result = truth_at_resolution(truth, 12, 20)
    valid = torch.isfinite(truth)
    assert torch.allclose(result[valid], truth[valid], atol=1e-5)


def test_cells_without_ground_truth_add_nothing():
    truth = torch.full((16, 16), 7.5)
    truth[:8, :8] = float("nan")  # one whole cell of the 2 x 2 grid
    truth[10, 3] = float("inf")
    result = truth_at_resolution(truth, 2, 2)
    valid = torch.isfinite(truth)
    assert torch.allclose(result[valid], torch.full_like(result[valid], 7.5))


def test_a_step_inside_a_cell_is_blurred_and_far_cells_stay_exact():
    truth = torch.full((8, 64), 10.0)
    truth[:, 36:] = 30.0  # inside the third of four 16-px cells
    result = truth_at_resolution(truth, 1, 4)
    assert result[0, 0] == pytest.approx(10.0) and result[0, 63] == pytest.approx(30.0)
    assert 10.0 < float(result[0, 36]) < 30.0
    # The coarser the grid, the farther from the truth.
    errors = [float((truth_at_resolution(truth, 1, cells) - truth).abs().mean()) for cells in (64, 16, 4)]
    assert errors[0] < 1e-5 < errors[1] < errors[2]


@pytest.mark.parametrize("shape, size, words", [
    ((8, 8), (0, 4), "expected 1..8 x 1..8"),
    ((8, 8), (4, 9), "expected 1..8 x 1..8"),
    ((1, 8, 8), (4, 4), "expected H x W"),
])
def test_truth_at_resolution_refuses_bad_sizes(shape, size, words):
    with pytest.raises(ValueError, match=words):
        truth_at_resolution(torch.ones(shape), *size)


def _tool():
    return load_tool("level_errors")


def _rows(output: str) -> dict:
    """{level: (EPE, 3PE, the truth's EPE)} from the tool's table."""
    rows = {}
    for line in output.splitlines()[2:]:
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        epe, three_pe = cells[2].split(" / ")
        rows[cells[0]] = (float(epe), float(three_pe.rstrip("%")), float(cells[3].split(" / ")[0]))
    return rows


def test_the_tool_tables_every_level_of_the_shipped_model_on_motorcycle(capsys):
    assert _tool().main([]) == 0
    output = capsys.readouterr().out
    assert output.splitlines()[0].startswith("| default.pt | size in the net | EPE / 3PE |")
    rows = _rows(output)
    assert list(rows) == STAGE1 + STAGE2
    # The answer's row is the one crl demo scores (same pixels, same map).
    from crl.data.motorcycle import load_motorcycle
    from crl.metrics import end_point_error

    sample = load_motorcycle()
    answer = load_predictor(default_model_path()).predict(sample["left"], sample["right"]).disparity
    assert rows["pr_s2"][0] == pytest.approx(float(end_point_error(answer, sample["disparity"])), abs=1e-3)
    assert rows["pr_s1"][2] == rows["pr_s2"][2] == 0.0
    floors = [rows[name][2] for name in STAGE1]
    assert floors == sorted(floors, reverse=True) and floors[0] > 1.0
    for name in STAGE1 + STAGE2:
        assert rows[name][0] >= rows[name][2] and 0.0 <= rows[name][1] <= 100.0


def _scenes(root):
    from crl.data.write_synthetic import main as write_synthetic

    write_synthetic(["--root", str(root), "--count", "2", "--split", "test", "--height", "96",
                     "--width", "160", "--max-disparity", "24"])
    return root


def test_the_tool_reads_a_flyingthings3d_layout_folder(tmp_path, capsys):
    checkpoint = write_checkpoint(tmp_path / "cascade.pt")
    root = _scenes(tmp_path / "scenes")
    assert _tool().main(["--checkpoint", str(checkpoint), "--root", str(root)]) == 0
    both = _rows(capsys.readouterr().out)
    assert _tool().main(["--checkpoint", str(checkpoint), "--root", str(root), "--limit", "1"]) == 0
    first = _rows(capsys.readouterr().out)
    assert list(both) == list(first) == STAGE1 + STAGE2
    assert all(math.isfinite(value) for row in both.values() for value in row)
    assert both != first  # two pairs pooled are not the first alone


@pytest.mark.parametrize("argv, words", [
    (["--checkpoint", "{tmp}/nothing.pt"], "no such file"),
    (["--root", "{tmp}/nowhere"], "no such folder"),
    (["--limit", "0"], "a positive number of pairs"),
])
def test_the_tool_refuses_bad_arguments(argv, words, tmp_path, capsys):
    with pytest.raises(SystemExit):
        _tool().main([arg.format(tmp=tmp_path) for arg in argv])
    assert words in capsys.readouterr().err


def test_the_tool_refuses_a_folder_without_pairs(tmp_path, capsys):
    with pytest.raises(SystemExit):
        _tool().main(["--root", str(tmp_path)])
    assert "no FlyingThings3D samples found" in capsys.readouterr().err


def test_stage2_handed_the_truth_sees_it_where_known_and_stage1s_answer_elsewhere(tmp_path):
    predictor = Predictor.from_checkpoint(write_checkpoint(tmp_path / "cascade.pt", seed=3))
    torch.manual_seed(0)
    left, right = torch.rand(3, 100, 150), torch.rand(3, 100, 150)
    truth = torch.full((1, 100, 150), 5.0)
    truth[:, :, :20] = float("nan")  # the left border unknown, as in a real pair
    plain = predict_levels(predictor, left, right)
    handed = predict_levels(predictor, left, right, stage1_truth=truth)
    assert list(handed) == STAGE1 + STAGE2
    for name in STAGE1:  # stage 1's own levels either way
        assert torch.equal(handed[name][0], plain[name][0])
    # What stage 2 saw: the truth in net pixels where known, stage 1's answer elsewhere.
    network = predictor.network
    net_left, net_right, fit = fit_pair(left, right)
    with torch.no_grad():
        stage1 = network(left=net_left, right=net_right)["pr_s1"]
        net_truth, known = fit.disparity_to_net(truth[None])
        given = torch.where(known, net_truth, stage1)
        expected = network.stages[1](left=net_left, right=net_right, pr_s1=given)["pr_s2"]
    torch.testing.assert_close(handed["pr_s2"][0], fit.from_net(expected).clamp_min(0)[0])
    assert not torch.equal(handed["pr_s2"][0], plain["pr_s2"][0])


def test_only_a_cascade_can_be_handed_the_truth(tmp_path, capsys):
    path = write_checkpoint(tmp_path / "stage1.pt", stages=("dispfulnet",))
    with pytest.raises(ValueError, match="not a cascade"):
        predict_levels(Predictor.from_checkpoint(path), torch.rand(3, 64, 128), torch.rand(3, 64, 128),
                       stage1_truth=torch.ones(1, 64, 128))
    with pytest.raises(SystemExit):
        _tool().main(["--checkpoint", str(path), "--truth-to-stage2"])
    assert "holds one net, not a cascade" in capsys.readouterr().err


def test_refine_takes_stage2_blobs_only(tmp_path):
    network = Predictor.from_checkpoint(write_checkpoint(tmp_path / "cascade.pt")).network
    views = {"left": torch.rand(1, 3, 64, 128), "right": torch.rand(1, 3, 64, 128)}
    with torch.no_grad():
        outputs = network.refine(torch.full((1, 1, 64, 128), 3.0), blobs=["1:pr_s2_16"], **views)
        assert outputs["1:pr_s2_16"].shape == (1, 1, 4, 8) and outputs["pr_s2"].shape == (1, 1, 64, 128)
        with pytest.raises(KeyError, match="stage 2 only"):
            network.refine(torch.zeros(1, 1, 64, 128), blobs=["0:pr_s1"], **views)


def test_the_tool_hands_the_shipped_stage2_the_truth_on_a_folder(tmp_path, capsys):
    root = _scenes(tmp_path / "scenes")
    assert _tool().main(["--root", str(root), "--truth-to-stage2"]) == 0
    output = capsys.readouterr().out
    assert "stage 2 handed the truth" in output.splitlines()[0]
    rows = _rows(output)
    assert list(rows) == STAGE1 + STAGE2
    # Handed the exact truth of synthetic scenes, stage 2 ends far nearer it than stage 1 does.
    assert rows["pr_s2"][0] < rows["pr_s1"][0]
