"""crl.metrics.panel: the demo's one-picture summary (tiles in a grid, colour bar, legend)."""

import numpy as np
import torch

from crl.metrics import panel
from crl.metrics.visualize import ERROR_COLOURS, colourise_disparity


def test_tiles_sit_in_a_grid_with_the_bar_and_the_legend():
    red = np.zeros((40, 60, 3), np.uint8)
    red[..., 0] = 255
    green = np.zeros((40, 60, 3), np.uint8)
    green[..., 1] = 255
    image = panel.compose_panel([[("a", red), ("b", green)], [("c", green)]], 30, 20, top=50.0)
    cell = panel.TITLE_HEIGHT + 20
    assert image.shape[0] == 2 * cell + panel.GAP + 46
    grid_width = 2 * 30 + panel.GAP
    assert image.shape[1] == grid_width + panel.GAP + 70
    tile_a = image[panel.TITLE_HEIGHT:cell, :30]
    tile_b = image[panel.TITLE_HEIGHT:cell, 30 + panel.GAP:grid_width]
    assert (tile_a == [255, 0, 0]).all() and (tile_b == [0, 255, 0]).all()
    missing = image[cell + panel.GAP + panel.TITLE_HEIGHT:2 * cell + panel.GAP, 30 + panel.GAP:grid_width]
    assert (missing == panel.BACKGROUND).all()  # the short second row is filled with a blank
    bar = image[:2 * cell + panel.GAP, grid_width + panel.GAP + 4]
    expected = colourise_disparity(torch.tensor([[50.0, 0.0]]), 50.0)[0]
    np.testing.assert_array_equal(bar[panel.TITLE_HEIGHT], expected[0])  # top of the bar: 50 px
    np.testing.assert_array_equal(bar[2 * cell + panel.GAP - 11], expected[1])  # bottom: 0 px
    legend = image[-46:]
    for colour in ERROR_COLOURS:
        assert (legend == colour).all(axis=-1).any()
