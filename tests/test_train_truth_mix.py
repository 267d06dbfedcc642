"""Training's --stage2-truth-mix: with probability P a sample's stage-1 map is moved a
uniform share of the way to the truth before stage 2 sees it; in training only, the draws
resumable, 0 leaving the paper's training exactly as it was."""

import subprocess
import sys

import pytest
import torch

from crl.io.model_file import read_model_file
from crl.train import checkpoint as ckpt
from crl.train.schedule import parse_schedule
from crl.train.segment import build_segment_model, train_segment
from crl.train.truth_mix import TruthMix, mix_truth_into_stage2

from test_train_schedule import ROOT, rows, segment_options, specs  # noqa: F401 (fixture)


def maps(count=64):
    torch.manual_seed(5)
    disparity = torch.rand(count, 1, 4, 6) * 10
    truth = disparity + 3.0 + torch.rand(count, 1, 4, 6)
    truth[:, :, 0, 0] = float("nan")  # a pixel without ground truth in every sample
    return disparity, truth


def test_each_sample_moves_a_share_of_the_way_toward_the_truth_where_it_is_known():
    disparity, truth = maps()
    given = TruthMix(1.0)(disparity, truth)
    assert torch.equal(TruthMix(1.0)(disparity, truth), given)  # the draws follow the batch
    known = torch.isfinite(truth)
    assert torch.equal(given[~known], disparity[~known])
    share = ((given - disparity) / (truth - disparity))[:, 0, 1:, 1:].flatten(1)
    # One share a sample, the same at every known pixel, spread over [0, 1].
    torch.testing.assert_close(share.min(1).values, share.max(1).values)
    assert 0.0 <= share.min() and share.max() <= 1.0 and share[:, 0].std() > 0.2


def test_probability_sets_the_share_of_samples_that_move():
    disparity, truth = maps(2000)
    assert torch.equal(TruthMix(0.0)(disparity, truth), disparity)
    moved = (TruthMix(0.25)(disparity, truth) != disparity).flatten(1).any(1).float().mean()
    assert 0.2 < moved < 0.3


def test_bad_probabilities_and_sizes_are_refused():
    for value in (-0.1, 1.5):
        with pytest.raises(ValueError, match="a probability in"):
            TruthMix(value)
    with pytest.raises(ValueError, match="must be the same size"):
        TruthMix(0.5)(torch.zeros(1, 1, 4, 6), torch.zeros(1, 1, 8, 12))


def test_the_cascade_mixes_in_training_only(specs):  # noqa: F811
    model = build_segment_model(parse_schedule("2S")[0], *specs)
    model.network.stage1_transform = lambda disparity, truth: torch.nan_to_num(truth)  # the truth itself
    torch.manual_seed(0)
    left, right = torch.rand(2, 3, 64, 128), torch.rand(2, 3, 64, 128)
    truth = torch.rand(2, 1, 64, 128) * 8
    blob = ["1:pr_s2"]
    with torch.no_grad():
        model.train()
        trained = model.network(blobs=blob, left=left, right=right, disp_gt=truth)
        model.eval()
        evaluated = model.network(blobs=blob, left=left, right=right, disp_gt=truth)
        handed = model.network.refine(truth, blobs=blob, left=left, right=right, disp_gt=truth)
        own = model.network.refine(evaluated["pr_s1"], blobs=blob, left=left, right=right, disp_gt=truth)
    torch.testing.assert_close(trained["1:pr_s2"], handed["1:pr_s2"])
    torch.testing.assert_close(evaluated["1:pr_s2"], own["1:pr_s2"])
    assert not torch.allclose(trained["1:pr_s2"], evaluated["1:pr_s2"])
    # The cascade's pr_s1 output stays stage 1's own answer.
    torch.testing.assert_close(trained["pr_s1"], evaluated["pr_s1"])


def test_one_net_has_no_stage2_to_mix_for(specs):  # noqa: F811
    with pytest.raises(ValueError, match="needs a cascade segment"):
        mix_truth_into_stage2(build_segment_model(parse_schedule("1S")[0], *specs), 0.5)


def test_zero_trains_as_without_it_and_a_resumed_run_draws_as_the_whole_one(specs, tmp_path):  # noqa: F811
    def losses(name):
        return [float(r["loss"]) for r in rows(tmp_path / name / "train_log.csv")]

    common = dict(segment="2S", iters=4)
    train_segment(segment_options(specs, tmp_path / "plain", **common))
    train_segment(segment_options(specs, tmp_path / "zero", stage2_truth_mix=0.0, **common))
    train_segment(segment_options(specs, tmp_path / "mixed", stage2_truth_mix=1.0, **common))
    assert losses("zero") == losses("plain") and losses("mixed") != losses("plain")
    train_segment(segment_options(specs, tmp_path / "killed", stage2_truth_mix=1.0, stop_after=2,
                                  snapshot=2, **common))
    train_segment(segment_options(specs, tmp_path / "killed", stage2_truth_mix=1.0,
                                  resume=str(tmp_path / "killed"), **common))
    assert losses("killed") == losses("mixed")
    assert read_model_file(tmp_path / "killed" / ckpt.FINAL_NAME)["iteration"] == 4


@pytest.mark.parametrize("value, message", [("2", "a probability in [0, 1]"), ("half", "expected a probability")])
def test_train_py_refuses_a_bad_truth_mix(specs, tmp_path, value, message):  # noqa: F811
    command = [sys.executable, str(ROOT / "tools/train.py"), "--segment", "2S", "--net1", specs[0],
               "--net2", specs[1], "--solver", str(ROOT / "prototxt/solver_synthetic.prototxt"),
               "--out", str(tmp_path), "--stage2-truth-mix", value]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr
