"""The OpenCV SGBM baseline: sane accuracy on Motorcycle, hole filling, argument errors."""

import numpy as np
import pytest
import torch

from crl.baselines import SGBM, fill_background
from crl.data import load_motorcycle
from crl.metrics import bad_pixel_rate, end_point_error


def test_sgbm_on_motorcycle_is_sane():
    sample = load_motorcycle()
    prediction = SGBM()(sample["left"], sample["right"])
    assert prediction.shape == (1, 500, 741) and torch.isfinite(prediction).all()
    epe = float(end_point_error(prediction, sample["disparity"]))
    three_pe = float(bad_pixel_rate(prediction, sample["disparity"], 3.0))
    # Measured: EPE 1.28, 3PE 6.6 (block 3, 3WAY, range 192). A broken matcher or a sign
    # error gives EPE > 10; the best constant guess (the mean) gives 15.
    assert epe < 2.0 and three_pe < 10.0
    zero = float(
        end_point_error(
            torch.full_like(prediction, float(sample["disparity"].nanmean())), sample["disparity"]
        )
    )
    assert epe < zero / 5


def test_fill_background_takes_the_farther_neighbour():
    disparity = np.array([[5.0, -1, -1, 9.0, -1], [-1, -1, -1, -1, -1], [-1, 3.0, -1, -1, -1]], np.float32)
    valid = disparity >= 0
    filled = fill_background(disparity, valid)
    np.testing.assert_array_equal(filled[0], [5, 5, 5, 9, 9])
    np.testing.assert_array_equal(filled[1], [5, 5, 5, 5, 5])  # no valid pixel: median of all valid
    np.testing.assert_array_equal(filled[2], [3, 3, 3, 3, 3])


def test_sgbm_range_and_errors():
    assert SGBM().disparity_range(741) == 192
    assert SGBM().disparity_range(4000) == 256
    assert SGBM(num_disparities=70).disparity_range(741) == 80
    with pytest.raises(ValueError, match="block_size must be a positive odd number"):
        SGBM(block_size=4)
    with pytest.raises(ValueError, match=r"left and right must both be 3 x H x W"):
        SGBM()(torch.zeros(3, 8, 8), torch.zeros(3, 8, 9))
