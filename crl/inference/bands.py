"""Inference in horizontal bands, for pairs whose whole-image pass would not fit in memory.

A pass holds the widest cut of the net's blob graph, which grows with the pixel count
(`crl bench inference --scaling` measures how fast), so past some size a pair does not
fit in memory in one pass. The net then runs on windows of `window` rows at the full width,
and each window supplies the rows of the output that lie at least `halo` rows inside it (or
at the image's own top and bottom edge).

Why full-width windows: stereo matching searches along x (Correlation1D's 81 offsets at 1/4
scale reach 160 pixels), so cutting columns would cut the search; cutting rows only takes
away vertical context, which the halo gives back. Why multiples of 64: a window that starts
on a multiple of 64 sees the same stride-2 sampling grids as the whole image, so inside the
halo a window computes what the whole image does, up to the far-reaching context of the
coarsest levels and Downsample's corner-aligned grid, which spans the window instead of the
image (tests/test_inference_bands.py measures the difference on a real pair).

Every window has the same height, so a compiled net compiles once for all of them.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch

from crl.util.input_fit import NET_MULTIPLE

# Rows of context kept above and below each band's own rows: 128 net-input pixels are two
# cells of the coarsest (1/64) level.
BAND_HALO = 2 * NET_MULTIPLE


@dataclass(frozen=True)
class Band:
    """A window of input rows [start, start + window) that supplies output rows
    [keep_start, keep_stop)."""

    start: int
    keep_start: int
    keep_stop: int


def window_rows(max_pixels: float, width: int, halo: int = BAND_HALO) -> int:
    """The most rows (a multiple of 64) a window of `width` columns can have within
    `max_pixels`; ValueError when that leaves no band between the two halos."""
    rows = int(max_pixels // width) // NET_MULTIPLE * NET_MULTIPLE
    least = 2 * halo + NET_MULTIPLE
    if rows < least:
        raise ValueError(f"max_megapixels: {max_pixels / 1e6:g} MP allows {rows} rows at the net "
                         f"width {width}; a band needs at least {least} (two halos of {halo} "
                         f"and {NET_MULTIPLE} of its own): allow at least "
                         f"{least * width / 1e6:.2f} MP")
    return rows


def plan_bands(height: int, window: int, halo: int = BAND_HALO) -> list:
    """Bands covering rows [0, height) with windows of `window` rows (all multiples of 64).

    The fewest windows whose consecutive starts are at most `window - 2 halo` apart, spread
    evenly from the top to the bottom; each boundary between two bands lies at least `halo`
    rows inside both windows. One band when the window holds the whole height.
    """
    for name, value in (("height", height), ("window", window), ("halo", halo)):
        if value < 0 or value % NET_MULTIPLE:
            raise ValueError(f"{name}: expected a multiple of {NET_MULTIPLE}, found {value}")
    if window >= height:
        return [Band(0, 0, height)]
    step = window - 2 * halo
    if step < NET_MULTIPLE:
        raise ValueError(f"window: expected more than 2 halo = {2 * halo} rows, found {window}")
    count = 1 + math.ceil((height - window) / step)
    cells = (height - window) // NET_MULTIPLE
    starts = [NET_MULTIPLE * round(cells * index / (count - 1)) for index in range(count)]
    while max(b - a for a, b in zip(starts, starts[1:])) > step:  # rounding widened a gap
        count += 1
        starts = [NET_MULTIPLE * round(cells * index / (count - 1)) for index in range(count)]
    bounds = [0]
    for first, second in zip(starts, starts[1:]):
        overlap = first + window - second
        bounds.append(second + overlap // (2 * NET_MULTIPLE) * NET_MULTIPLE)
    bounds.append(height)
    return [Band(start, keep_start, keep_stop)
            for start, keep_start, keep_stop in zip(starts, bounds, bounds[1:])]


def run_in_bands(forward: Callable[[torch.Tensor, torch.Tensor], dict], left: torch.Tensor,
                 right: torch.Tensor, window: int, halo: int = BAND_HALO) -> dict:
    """forward(left, right) -> {blob: N x C x h x w} run band by band on N x 3 x H x W
    inputs; returns each blob as the whole image's, its bands' own rows stacked. A blob at
    a coarser scale than the input (h = window / f) keeps rows by the same factor."""
    height = left.shape[-2]
    pieces: dict = {}
    for band in plan_bands(height, min(window, height), halo):
        rows = slice(band.start, band.start + min(window, height))
        outputs = forward(left[..., rows, :], right[..., rows, :])
        for name, value in outputs.items():
            factor = min(window, height) // value.shape[-2]
            kept = value[..., (band.keep_start - band.start) // factor:
                         (band.keep_stop - band.start) // factor, :]
            pieces.setdefault(name, []).append(kept)
    return {name: torch.cat(parts, dim=-2) for name, parts in pieces.items()}
