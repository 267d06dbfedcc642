"""Sanity pairs: pairs whose disparity is known without any ground-truth file, cut from the
bundled Motorcycle left view (448 x 704 of it).

- "identical": the view beside itself, disparity 0 everywhere;
- "shiftK" (K = 8, 24, 40): the view beside its copy shifted K px, disparity K. Right(x) =
  left(x + K), so left pixel x matches right x - K. The K left columns see no match in the
  right view, and a net's padding reaches a few more, so the truth is left out (NaN) for the
  first K + 8 and the last 8 columns.

A model that does not match at all, or one that never saw zero disparity, is far off on them
(`crl evaluate --dataset sanity`).
"""

from __future__ import annotations

import torch
from torch.utils.data import Dataset

from crl.data.registry import register_dataset

SHIFTS = (8, 24, 40)
MARGIN = 8  # px left out at both sides of a shifted pair, past the K unmatched columns
CUT = (slice(20, 468), slice(20, 724))  # rows, columns of the Motorcycle left view


class SanityPairs(Dataset):
    """Identical views, then one shifted pair per shift in `shifts` (px)."""

    def __init__(self, shifts=SHIFTS):
        self.shifts = tuple(int(shift) for shift in shifts)
        self._view = None

    def __len__(self) -> int:
        return 1 + len(self.shifts)

    def view(self) -> torch.Tensor:
        if self._view is None:
            from crl.data.motorcycle import load_motorcycle

            self._view = load_motorcycle()["left"][:, CUT[0], CUT[1]].contiguous()
        return self._view

    def __getitem__(self, index: int) -> dict:
        if not 0 <= index < len(self):
            raise IndexError(f"sanity pairs: index {index} out of 0..{len(self) - 1}")
        view = self.view()
        if index == 0:
            return {"name": "identical", "left": view.clone(), "right": view.clone(),
                    "disparity": torch.zeros((1, *view.shape[1:]))}
        shift = self.shifts[index - 1]
        left, right = view[:, :, :-shift].clone(), view[:, :, shift:].clone()
        truth = torch.full((1, *left.shape[1:]), float("nan"))
        truth[:, :, shift + MARGIN:-MARGIN] = float(shift)
        return {"name": f"shift{shift}", "left": left, "right": right, "disparity": truth}


@register_dataset("sanity")
def _make_sanity(root, split):
    if split != "all":
        raise ValueError(f"sanity: split must be 'all', got {split!r}")
    return SanityPairs()
