"""crl.metrics.paired: a paired tile bootstrap of two maps' errors (`crl evaluate --compare`
is tested in tests/test_evaluate_compare.py)."""

import numpy as np
import pytest

from crl.metrics.paired import paired_difference


def _truth(height=64, width=96):
    rows, columns = np.mgrid[:height, :width]
    return (10.0 + 0.1 * columns + 0.05 * rows).astype(np.float32)


def test_a_map_against_itself_differs_by_nothing():
    truth = _truth()
    read = truth + np.random.default_rng(1).normal(0, 2, truth.shape).astype(np.float32)
    change = paired_difference(read, read, truth, tile=16, resamples=200)
    assert change.epe == 0.0 and change.bad3 == 0.0
    assert change.epe_interval == (0.0, 0.0) and change.share_b_better == 0.0
    assert change.tiles == 4 * 6


def test_the_observed_difference_is_the_pooled_one_and_lies_in_its_interval():
    truth = _truth()
    noise = np.random.default_rng(2).normal(0, 3, truth.shape).astype(np.float32)
    a, b = truth + noise, truth + 0.5 * noise
    change = paired_difference(a, b, truth, tile=16, resamples=500)
    epe = np.abs(b - truth).mean() - np.abs(a - truth).mean()
    three_pe = 100 * ((np.abs(b - truth) > 3).mean() - (np.abs(a - truth) > 3).mean())
    assert change.epe == pytest.approx(epe) and change.bad3 == pytest.approx(three_pe)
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
        paired_difference(truth, truth, np.full_like(truth, np.nan))


def test_the_difference_is_that_of_the_evaluation_tables_figures():
    # One core counts every figure: the pooled difference is the table's b minus a's.
    import torch

    from crl.metrics import MetricAccumulator

    rng = np.random.default_rng(4)
    truth = _truth(40, 56)
    truth[:5] = np.nan  # no ground truth there
    a, b = (truth + rng.normal(0, spread, truth.shape) for spread in (3.0, 1.0))
    a, b = np.nan_to_num(a), np.nan_to_num(b)
    change = paired_difference(a, b, truth, tile=8, resamples=50, max_disparity=14.0)
    tables = []
    for read in (a, b):
        accumulator = MetricAccumulator(max_disparity=14.0)
        accumulator.update(torch.from_numpy(read), torch.from_numpy(truth))
        tables.append(accumulator.summary()["all"])
    assert change.epe == pytest.approx(tables[1]["epe"] - tables[0]["epe"], abs=1e-12)
    assert change.bad3 == pytest.approx(tables[1]["bad3"] - tables[0]["bad3"], abs=1e-12)
