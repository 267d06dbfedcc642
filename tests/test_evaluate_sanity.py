"""crl.data.sanity and `crl evaluate --dataset sanity`: pairs whose disparity is known by
construction, and what a method reads on each."""

import json

import numpy as np
import pytest
import torch

from crl.cli import main
from crl.data import make_dataset, write_pfm
from crl.data.sanity import MARGIN, SHIFTS


@pytest.fixture(scope="module")
def pairs():
    return make_dataset("sanity", None, "all")


def test_each_left_pixel_with_a_truth_is_its_right_pixel_that_far_left(pairs):
    assert [pairs[index]["name"] for index in range(len(pairs))] == ["identical", "shift8", "shift24", "shift40"]
    same = pairs[0]
    assert torch.equal(same["left"], same["right"]) and (same["disparity"] == 0).all()
    for index, shift in enumerate(SHIFTS, start=1):
        sample = pairs[index]
        truth = sample["disparity"][0]
        columns = torch.nonzero(torch.isfinite(truth[0]))[:, 0]
        assert int(columns[0]) == shift + MARGIN and int(columns[-1]) == truth.shape[1] - MARGIN - 1
        assert (truth[:, columns] == shift).all()
        # Left x matches right x - d, the contract of every dataset.
        assert torch.equal(sample["left"][:, :, columns], sample["right"][:, :, columns - shift])


def test_a_method_that_reads_the_truth_scores_zero_and_reads_each_shift(pairs, tmp_path, capsys):
    predictions = tmp_path / "preds"
    predictions.mkdir()
    for index in range(len(pairs)):
        sample = pairs[index]
        write_pfm(predictions / f"{sample['name']}.pfm", np.nan_to_num(sample["disparity"][0].numpy()))
    report = tmp_path / "report.json"
    assert main(["evaluate", "--dataset", "sanity", "--method", str(predictions), "--no-progress",
                 "--json", str(report)]) == 0
    written = json.loads(report.read_text())
    assert written["summary"]["all"]["epe"] == 0.0
    assert [(row["name"], row["truth"], row["mean"], row["median"]) for row in written["readings"]] == [
        ("identical", 0.0, 0.0, 0.0), *((f"shift{k}", k, k, k) for k in SHIFTS)]
    printed = capsys.readouterr().out
    assert "pair                 truth    mean  median" in printed
    assert "shift24              24.00   24.00   24.00" in printed


def test_the_sanity_pairs_have_one_split(capsys):
    assert main(["evaluate", "--dataset", "sanity", "--split", "val", "--method", "sgbm", "--no-progress"]) == 2
    error = capsys.readouterr().err
    assert error == "crl evaluate: error: sanity: split must be 'all', got 'val'\n"
