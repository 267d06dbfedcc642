"""Two datasets interleaved at a fixed share: real scenes mixed with synthetic ones.

Sixteen real scenes overfit alone; mixed into batches with thousands of synthetic ones
they teach the real domain while the synthetic scenes keep what was learned. The mix is a
plain map-style dataset, so the resumable batch sampler shuffles and splits it like any
other and a resumed run sees the same batches.
"""

from __future__ import annotations

import math
from fractions import Fraction

from torch.utils.data import Dataset


class MixedDataset(Dataset):
    """Slot i holds a `secondary` sample when floor((i + 1) s) > floor(i s), s = `share`, and a
    `primary` one otherwise: any run of slots holds the share s of secondary samples to within
    one. Each dataset is cycled through in order; the mix is long enough to hold every sample of
    both at least once.

    Args:
        primary: the dataset the segment is about (e.g. middlebury0506 train).
        secondary: the dataset mixed in (e.g. rendered synthetic scenes).
        share: the share of slots that are `secondary`'s, 0 < share < 1.
    """

    def __init__(self, primary: Dataset, secondary: Dataset, share: float):
        if not 0 < share < 1:
            raise ValueError(f"the mixed-in share must be strictly between 0 and 1, got {share}")
        if len(primary) == 0 or len(secondary) == 0:
            raise ValueError(f"cannot mix an empty dataset ({len(primary)} and {len(secondary)} samples)")
        self.primary, self.secondary = primary, secondary
        self.share = Fraction(share).limit_denominator(10_000)
        self.length = max(math.ceil(len(primary) / (1 - self.share)),
                          math.ceil(len(secondary) / self.share))

    def __len__(self) -> int:
        return self.length

    def locate(self, index: int) -> tuple[Dataset, int]:
        """(the dataset, its index) that slot `index` reads."""
        if not 0 <= index < self.length:
            raise IndexError(f"index {index} is outside the mix of {self.length} slots")
        secondary_before = math.floor(index * self.share)
        if math.floor((index + 1) * self.share) > secondary_before:
            return self.secondary, secondary_before % len(self.secondary)
        return self.primary, (index - secondary_before) % len(self.primary)

    def __getitem__(self, index: int) -> dict:
        dataset, inner = self.locate(index)
        return dataset[inner]
