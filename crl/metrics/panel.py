"""One picture of a stereo result: titled tiles in a grid, with the colour keys beside them.

Drawn with OpenCV and numpy only. Disparity tiles share one magma scale (0 .. top pixels),
shown by a vertical bar; error tiles use the KITTI devkit's colours, shown by a legend whose
bins are the error relative to the D1 outlier threshold (1 = an outlier: > 3 px and > 5%).
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from crl.metrics.visualize import ERROR_BINS, ERROR_COLOURS, colourise_disparity

BACKGROUND = 255
TEXT = (0, 0, 0)
FONT = cv2.FONT_HERSHEY_SIMPLEX
TITLE_HEIGHT = 26
GAP = 6


def _text(image: np.ndarray, text: str, origin: tuple, scale: float = 0.45) -> None:
    cv2.putText(image, text, origin, FONT, scale, TEXT, 1, cv2.LINE_AA)


def titled(tile: np.ndarray, title: str, width: int, height: int) -> np.ndarray:
    """H x W x 3 uint8 -> the tile resized to width x height under a title line."""
    canvas = np.full((TITLE_HEIGHT + height, width, 3), BACKGROUND, np.uint8)
    canvas[TITLE_HEIGHT:] = cv2.resize(tile, (width, height), interpolation=cv2.INTER_AREA)
    _text(canvas, title, (4, TITLE_HEIGHT - 8))
    return canvas


def disparity_bar(height: int, top: float, width: int = 70) -> np.ndarray:
    """A vertical magma bar from `top` px (upper end) to 0 px, with three labels."""
    canvas = np.full((height, width, 3), BACKGROUND, np.uint8)
    bar_top, bar_bottom = TITLE_HEIGHT, height - 10
    ramp = np.linspace(top, 0.0, bar_bottom - bar_top)[:, None].repeat(16, axis=1)
    canvas[bar_top:bar_bottom, 4:20] = colourise_disparity(torch.from_numpy(ramp), top)
    _text(canvas, "px", (4, TITLE_HEIGHT - 8))
    for fraction in (0.0, 0.5, 1.0):
        y = int(bar_top + (1 - fraction) * (bar_bottom - bar_top - 1))
        _text(canvas, f"{fraction * top:.0f}", (24, min(max(y + 4, bar_top + 8), bar_bottom)))
    return canvas


def error_legend(width: int) -> np.ndarray:
    """A horizontal strip of the error colours, each bin labelled with its lower edge."""
    canvas = np.full((46, width, 3), BACKGROUND, np.uint8)
    _text(canvas, "error / D1 threshold (1 = outlier: > 3 px and > 5%)", (4, 14))
    count = len(ERROR_COLOURS)
    cell = max(1, (width - 8) // count)
    for index, colour in enumerate(ERROR_COLOURS):
        x = 4 + index * cell
        canvas[18:32, x:x + cell - 1] = colour
        edge = ERROR_BINS[index]
        label = "0" if edge == 0 else (f"1/{1 / edge:.0f}" if edge < 1 else f"{edge:.0f}")
        _text(canvas, label, (x, 44), 0.4)
    return canvas


def _blank(height: int, width: int) -> np.ndarray:
    return np.full((height, width, 3), BACKGROUND, np.uint8)


def _join(parts: list, axis: int) -> np.ndarray:
    """Images side by side (axis 1) or stacked (axis 0), GAP white pixels between them."""
    spaced = []
    for part in parts:
        if spaced:
            size = part.shape[0] if axis == 1 else part.shape[1]
            spaced.append(_blank(size, GAP) if axis == 1 else _blank(GAP, size))
        spaced.append(part)
    return np.concatenate(spaced, axis=axis)


def compose_panel(rows: list, tile_width: int, tile_height: int, top: float) -> np.ndarray:
    """rows: [[(title, H x W x 3 uint8 RGB), ...], ...] -> one RGB image: the tiles in a grid
    (a short row is filled with blanks), the disparity bar (0 .. top px) at the right and the
    error legend below."""
    columns = max(len(row) for row in rows)
    blank = _blank(TITLE_HEIGHT + tile_height, tile_width)
    grid = _join([_join([titled(tile, title, tile_width, tile_height) for title, tile in row]
                        + [blank] * (columns - len(row)), axis=1) for row in rows], axis=0)
    body = _join([grid, disparity_bar(grid.shape[0], top)], axis=1)
    return np.concatenate([body, error_legend(body.shape[1])])
