"""Training's validation figures: EPE and 3PE pooled over the held-out pixels by the metrics
core, NaN figures (not an error) when the net has gone non-finite."""

import math

import pytest
import torch

from crl.train.validation import Validator


def sample():
    truth = torch.full((1, 64, 128), 10.0)
    truth[0, :8] = float("nan")  # no ground truth in the top rows
    return {"left": torch.rand(3, 64, 128), "right": torch.rand(3, 64, 128),
            "disparity": truth}


class ShiftedTruth:
    """predict() answers the truth plus a fixed error (the views are at net size already)."""

    def __init__(self, error):
        self.error = error

    def predict(self, left, right):
        return torch.full((left.shape[0], 1, *left.shape[-2:]), 10.0 + self.error)


def test_figures_are_pooled_over_the_pixels_with_truth():
    data = [sample(), sample()]
    result = Validator(data)(ShiftedTruth(1.0), iteration=5)
    assert result["epe"] == pytest.approx(1.0)
    assert result["three_pe"] == 0.0
    assert result["pixels"] == 2 * 56 * 128 and result["samples"] == 2
    assert Validator(data, max_samples=1)(ShiftedTruth(-4.0), 5)["three_pe"] == 100.0


def test_a_non_finite_net_logs_nan_figures():
    result = Validator([sample()])(ShiftedTruth(float("nan")), iteration=7)
    assert math.isnan(result["epe"]) and math.isnan(result["three_pe"])


def test_an_empty_split_or_one_without_truth_is_refused():
    with pytest.raises(ValueError, match="the validation split is empty"):
        Validator([])
    blank = sample()
    blank["disparity"][:] = float("nan")
    with pytest.raises(ValueError, match="iteration 3: the validation samples have no valid"):
        Validator([blank])(ShiftedTruth(0.0), iteration=3)
