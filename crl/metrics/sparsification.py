"""How informative a confidence map is: the error of the pixels it trusts most, as the share
kept shrinks (a sparsification curve), and the share of the large errors among the pixels it
trusts least. Pooled over every pixel with ground truth of every image, as the devkit pools."""

from __future__ import annotations

import torch

from crl.metrics.accumulator import pooled_epe, pooled_rate
from crl.metrics.errors import THREE_PE, scored_errors, valid_mask

KEPT_SHARES = (1.0, 0.8, 0.6, 0.4, 0.2)
LEAST_TRUSTED = 0.2


class ConfidenceCurve:
    """Collects (error, confidence) over scored pixels; `summary` gives the curve."""

    def __init__(self, threshold: float = THREE_PE):
        self.threshold = threshold
        self._errors, self._trust = [], []

    def update(self, prediction: torch.Tensor, gt: torch.Tensor, confidence: torch.Tensor) -> None:
        """prediction, gt, confidence: the same shape (1 x H x W); NaN gt is not scored."""
        if not prediction.shape == gt.shape == confidence.shape:
            raise ValueError(f"prediction {tuple(prediction.shape)}, ground truth "
                             f"{tuple(gt.shape)} and confidence {tuple(confidence.shape)} differ")
        error, _ = scored_errors(prediction, gt)  # the pixels and |error| every table scores
        self._errors.append(error)
        self._trust.append(confidence[valid_mask(gt)].double())

    def summary(self) -> dict:
        """{"least_trusted_share_of_bad": share of the errors over `threshold` that fall in the
        LEAST_TRUSTED share of pixels the map trusts least, "curve": [{kept, epe, bad}]}."""
        errors, trust = torch.cat(self._errors), torch.cat(self._trust)
        if errors.numel() == 0:
            raise ValueError("confidence curve: no pixel with ground truth was scored")
        order = torch.argsort(trust, stable=True)  # least trusted first
        errors = errors[order]
        bad = errors > self.threshold
        count = errors.numel()
        least = bad[: int(LEAST_TRUSTED * count)].sum()
        curve = []
        for kept in KEPT_SHARES:
            top = errors[count - max(1, int(round(kept * count))):]
            curve.append({"kept": kept, "epe": pooled_epe(float(top.sum()), top.numel()),
                          "bad": pooled_rate(int((top > self.threshold).sum()), top.numel())})
        share = float(least / bad.sum()) if bad.any() else float("nan")
        return {"least_trusted_share_of_bad": share, "threshold": self.threshold, "curve": curve}


def format_curve(summary: dict) -> str:
    """The curve as lines of text."""
    lines = [f"{'kept (most trusted)':<22}{'EPE':>8}{'bad':>9}"]
    for point in summary["curve"]:
        lines.append(f"{100 * point['kept']:>20.0f}%{point['epe']:>8.3f}{point['bad']:>8.2f}%")
    lines.append(f"the {100 * LEAST_TRUSTED:.0f}% least trusted pixels hold "
                 f"{100 * summary['least_trusted_share_of_bad']:.1f}% of the errors over "
                 f"{summary['threshold']:g} px")
    return "\n".join(lines)
