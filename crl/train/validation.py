"""Periodic validation on a held-out split: EPE and 3PE (docs/conventions.md §5).

Each pair is brought to the net's input size by the DispNet protocol (resize to the next
multiple of 64, disparity rescaled by the width ratio, crl.util.input_fit), predicted, and
compared with its ground truth at the original size. EPE and 3PE are pooled over all valid
pixels of the samples seen.
"""

import torch

from crl.util.input_fit import fit_pair

BAD_THRESHOLD = 3.0  # px; the paper's 3PE


def pooled_errors(prediction, ground_truth):
    """(sum of |error|, count of errors > 3 px, valid pixel count) over non-NaN GT."""
    valid = torch.isfinite(ground_truth)
    error = (prediction - ground_truth).abs()[valid]
    return float(error.sum()), int((error > BAD_THRESHOLD).sum()), int(valid.sum())


class Validator:
    """Callable `(model, iteration) -> {"epe", "three_pe", "pixels", "samples"}`.

    `model.predict(left, right)` (crl.train.model.SegmentModel) gives the final disparity for
    N x 3 x H x W views at net size. `max_samples` caps how many samples are used (0: all).
    """

    def __init__(self, dataset, max_samples=0, device=torch.device("cpu")):
        self.dataset, self.device = dataset, device
        count = len(dataset)
        self.indices = range(min(count, max_samples) if max_samples else count)
        if not self.indices:
            raise ValueError("the validation split is empty")

    def __call__(self, model, iteration):
        abs_sum, bad, pixels = 0.0, 0, 0
        for index in self.indices:
            sample = self.dataset[index]
            left, right, fit = fit_pair(sample["left"], sample["right"])
            prediction = model.predict(left.to(self.device), right.to(self.device))
            prediction = fit.from_net(prediction.float().cpu())
            a, b, c = pooled_errors(prediction[0], sample["disparity"])
            abs_sum, bad, pixels = abs_sum + a, bad + b, pixels + c
        if pixels == 0:
            raise ValueError(f"iteration {iteration}: the validation samples have no valid "
                             f"ground-truth pixel")
        return {"epe": abs_sum / pixels, "three_pe": 100.0 * bad / pixels, "pixels": pixels,
                "samples": len(self.indices)}


class ValidatorSet:
    """Several validators as one: `{prefix: Validator}` -> one result dict whose keys carry
    each validator's prefix ("" for the main split, e.g. "motorcycle_" for a real pair)."""

    def __init__(self, validators):
        self.validators = dict(validators)

    def __call__(self, model, iteration):
        result = {}
        for prefix, validator in self.validators.items():
            result.update({f"{prefix}{key}": value
                           for key, value in validator(model, iteration).items()})
        return result
