"""What a method reads on each image, beside its error: the mean and median of its map over
the pixels with ground truth. On the sanity pairs, whose truth is one number a pair, that
says at once which way and how far a model is off."""

from __future__ import annotations

import torch

from crl.util.text_table import format_table


class Readings:
    """[{"name", "truth", "mean", "median"}] per image (`update` once per image)."""

    def __init__(self):
        self.rows: list[dict] = []

    def update(self, sample: dict, prediction: torch.Tensor) -> None:
        """prediction: 1 x H x W, the shape of sample["disparity"] (NaN there: not read)."""
        valid = torch.isfinite(sample["disparity"])
        values, truth = prediction[valid].double(), sample["disparity"][valid].double()
        nan = float("nan")
        self.rows.append({"name": sample["name"],
                          "truth": float(truth.median()) if truth.numel() else nan,
                          "mean": float(values.mean()) if values.numel() else nan,
                          "median": float(values.median()) if values.numel() else nan})


def format_readings(rows: list[dict]) -> str:
    """The readings as lines of text."""
    cells = [[row["name"], *(f"{row[key]:.2f}" for key in ("truth", "mean", "median"))]
             for row in rows]
    return format_table(["pair", "truth", "mean", "median"], cells, (18, 8, 8, 8))
