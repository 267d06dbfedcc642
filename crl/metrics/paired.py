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


@dataclass(frozen=True)
class PairedDifference:
    """b minus a: EPE (px) and 3PE (points), each with its bootstrap interval (low, high)."""

    epe: float
    epe_interval: tuple[float, float]
    three_pe: float
    three_pe_interval: tuple[float, float]
    share_b_better: float  # of the resamples, those where b's EPE is lower
    tiles: int


def _tile_sums(a: np.ndarray, b: np.ndarray, truth: np.ndarray, tile: int) -> np.ndarray:
    """tiles x 5: pixels with ground truth, a's and b's summed errors, a's and b's pixels over 3 px."""
    valid = np.isfinite(truth) & (truth > 0)
    error_a = np.abs(a.astype(np.float64) - np.nan_to_num(truth))
    error_b = np.abs(b.astype(np.float64) - np.nan_to_num(truth))
    rows = []
    height, width = truth.shape
    for top in range(0, height, tile):
        for left in range(0, width, tile):
            window = (slice(top, top + tile), slice(left, left + tile))
            mask = valid[window]
            if mask.any():
                ea, eb = error_a[window][mask], error_b[window][mask]
                rows.append((mask.sum(), ea.sum(), eb.sum(), (ea > 3.0).sum(), (eb > 3.0).sum()))
    return np.asarray(rows, np.float64)


def _differences(rows: np.ndarray) -> np.ndarray:
    """(EPE of b - EPE of a, 3PE of b - 3PE of a in points) pooled over the rows' pixels;
    rows may carry a leading resample axis."""
    pixels = rows[..., 0].sum(-1)
    return np.stack([(rows[..., 2].sum(-1) - rows[..., 1].sum(-1)) / pixels,
                     100.0 * (rows[..., 4].sum(-1) - rows[..., 3].sum(-1)) / pixels], -1)


def paired_difference(a, b, truth, tile: int = 32, resamples: int = 2000, confidence: float = 0.95,
                      seed: int = 0) -> PairedDifference:
    """b's error minus a's on the pixels with ground truth (H x W each), with a percentile
    interval from `resamples` draws of the tiles (tile x tile px) with replacement.

    a, b and truth may also be sequences of maps, one per pair (each pair its own size): the
    tiles of all pairs are pooled, and so are the figures."""
    if isinstance(truth, np.ndarray):
        a, b, truth = [a], [b], [truth]
    if not len(a) == len(b) == len(truth) or not len(truth):
        raise ValueError(f"paired_difference: expected as many maps of a and b as truths, got "
                         f"{len(a)}, {len(b)} and {len(truth)}")
    if tile < 1 or resamples < 1 or not 0.0 < confidence < 1.0:
        raise ValueError(f"paired_difference: expected tile >= 1, resamples >= 1 and a confidence "
                         f"in (0, 1), got {tile}, {resamples}, {confidence}")
    for one, two, gt in zip(a, b, truth):
        if one.shape != gt.shape or two.shape != gt.shape:
            raise ValueError(f"paired_difference: the maps {one.shape} and {two.shape} and the truth "
                             f"{gt.shape} differ in size")
    rows = np.concatenate([_tile_sums(one, two, gt, tile).reshape(-1, 5)
                           for one, two, gt in zip(a, b, truth)])
    if len(rows) == 0:
        raise ValueError("paired_difference: the truth has no pixel with a disparity")
    observed = _differences(rows)
    draws = np.random.default_rng(seed).integers(0, len(rows), (resamples, len(rows)))
    resampled = _differences(rows[draws])
    tail = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(resampled, [tail, 100.0 - tail], axis=0)
    return PairedDifference(
        epe=float(observed[0]), epe_interval=(float(low[0]), float(high[0])),
        three_pe=float(observed[1]), three_pe_interval=(float(low[1]), float(high[1])),
        share_b_better=float((resampled[:, 0] < 0).mean()), tiles=len(rows))
