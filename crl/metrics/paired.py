"""How sure a difference between two disparity maps of the same pair is: a paired bootstrap
over square tiles of the image.

One real pair gives one EPE per map, and neighbouring pixels' errors are far from
independent (a map smoothed across an edge is off along the whole edge), so a per-pixel
test would claim far too much. Resampling whole tiles, the same tiles for both maps, keeps
that correlation inside each tile and asks whether the difference holds up when the picture's
parts are drawn again. It says nothing of the noise of training: another training run gives
other maps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from crl.metrics.accumulator import count_errors, pooled_epe, pooled_rate
from crl.metrics.errors import THREE_PE

DRAWN_TILES_AT_ONCE = 1 << 20  # resamples x tiles held in memory at a time


@dataclass(frozen=True)
class PairedDifference:
    """b minus a: EPE (px) and 3PE (bad3, points), each with its bootstrap interval (low, high)."""

    epe: float
    epe_interval: tuple[float, float]
    bad3: float
    bad3_interval: tuple[float, float]
    share_b_better: float  # of the resamples, those where b's EPE is lower
    tiles: int


class PairedTiles:
    """The tiles of the pairs two methods were scored on: per tile x tile square, the pixels
    with ground truth, a's and b's summed |error| and a's and b's pixels over 3 px (as
    count_errors counts them for every other figure)."""

    def __init__(self, tile: int = 32, max_disparity: float | None = None):
        if tile < 1:
            raise ValueError(f"paired tiles: expected a tile side >= 1, got {tile}")
        self.tile, self.max_disparity = tile, max_disparity
        self.rows: list[tuple] = []

    def update(self, a, b, truth) -> None:
        """a, b, truth: one pair's maps of the same shape (H x W or 1 x H x W; arrays or
        tensors); NaN or inf truth is not scored."""
        a, b, truth = (torch.as_tensor(np.asarray(value)) for value in (a, b, truth))
        if a.shape != truth.shape or b.shape != truth.shape:
            raise ValueError(f"paired_difference: the maps {tuple(a.shape)} and {tuple(b.shape)} and "
                             f"the truth {tuple(truth.shape)} differ in size")
        height, width = truth.shape[-2:]
        for top in range(0, height, self.tile):
            for left in range(0, width, self.tile):
                window = (..., slice(top, top + self.tile), slice(left, left + self.tile))
                one, two = (count_errors(m[window], truth[window], None, (THREE_PE,), self.max_disparity)
                            for m in (a, b))
                if one.pixels:
                    self.rows.append((one.pixels, one.abs_error, two.abs_error,
                                      one.bad[THREE_PE], two.bad[THREE_PE]))

    def difference(self, resamples: int = 2000, confidence: float = 0.95, seed: int = 0) -> PairedDifference:
        """b's figures minus a's, with a percentile interval from `resamples` draws of the
        tiles with replacement."""
        if resamples < 1 or not 0.0 < confidence < 1.0:
            raise ValueError(f"paired_difference: expected resamples >= 1 and a confidence in (0, 1), "
                             f"got {resamples}, {confidence}")
        if not self.rows:
            raise ValueError("paired_difference: the truth has no pixel with a disparity")
        rows = np.asarray(self.rows, np.float64)
        observed = _differences(rows.sum(0))
        rng = np.random.default_rng(seed)
        chunk = max(1, DRAWN_TILES_AT_ONCE // len(rows))
        resampled = np.concatenate([
            _differences(rows[rng.integers(0, len(rows), (min(chunk, resamples - done), len(rows)))].sum(1))
            for done in range(0, resamples, chunk)])
        tail = 100.0 * (1.0 - confidence) / 2.0
        low, high = np.percentile(resampled, [tail, 100.0 - tail], axis=0)
        return PairedDifference(
            epe=float(observed[0]), epe_interval=(float(low[0]), float(high[0])),
            bad3=float(observed[1]), bad3_interval=(float(low[1]), float(high[1])),
            share_b_better=float((resampled[:, 0] < 0).mean()), tiles=len(rows))


def _differences(sums: np.ndarray) -> np.ndarray:
    """(EPE of b - EPE of a, 3PE of b - 3PE of a in points) of tile sums (..., 5)."""
    pixels = sums[..., 0]
    return np.stack([pooled_epe(sums[..., 2], pixels) - pooled_epe(sums[..., 1], pixels),
                     pooled_rate(sums[..., 4], pixels) - pooled_rate(sums[..., 3], pixels)], -1)


def paired_difference(a, b, truth, tile: int = 32, resamples: int = 2000, confidence: float = 0.95,
                      seed: int = 0, max_disparity: float | None = None) -> PairedDifference:
    """b's error minus a's on the pixels with ground truth (H x W each), with a percentile
    interval from `resamples` draws of the tiles (tile x tile px) with replacement.

    a, b and truth may also be sequences of maps, one per pair (each pair its own size): the
    tiles of all pairs are pooled, and so are the figures."""
    if isinstance(truth, (np.ndarray, torch.Tensor)):
        a, b, truth = [a], [b], [truth]
    if not len(a) == len(b) == len(truth) or not len(truth):
        raise ValueError(f"paired_difference: expected as many maps of a and b as truths, got "
                         f"{len(a)}, {len(b)} and {len(truth)}")
    if tile < 1 or resamples < 1 or not 0.0 < confidence < 1.0:
        raise ValueError(f"paired_difference: expected tile >= 1, resamples >= 1 and a confidence "
                         f"in (0, 1), got {tile}, {resamples}, {confidence}")
    tiles = PairedTiles(tile, max_disparity)
    for one, two, gt in zip(a, b, truth):
        tiles.update(one, two, gt)
    return tiles.difference(resamples, confidence, seed)
