"""Periodic validation on a held-out split: EPE and 3PE (docs/conventions.md §5).

Each pair is brought to the net's input size by the DispNet protocol (resize to the next
multiple of 64, disparity rescaled by the width ratio, crl.util.input_fit), predicted, and
compared with its ground truth at the original size. EPE and 3PE are pooled over all valid
pixels of the samples seen.
"""

import torch

from crl.metrics.accumulator import ErrorCounts, count_errors, pooled_epe, pooled_rate
from crl.metrics.errors import THREE_PE
from crl.util.input_fit import fit_pair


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
        total, finite = ErrorCounts(), True
        for index in self.indices:
            sample = self.dataset[index]
            left, right, fit = fit_pair(sample["left"], sample["right"])
            prediction = model.predict(left.to(self.device), right.to(self.device))
            prediction = fit.from_net(prediction.float().cpu())[0]
            # A net gone non-finite is logged as NaN figures, not an error that ends the run.
            finite = finite and bool(torch.isfinite(prediction).all())
            prediction = torch.nan_to_num(prediction, nan=0.0, posinf=0.0, neginf=0.0)
            total.add(count_errors(prediction, sample["disparity"], None, (THREE_PE,)))
        if total.pixels == 0:
            raise ValueError(f"iteration {iteration}: the validation samples have no valid "
                             f"ground-truth pixel")
        nan = float("nan")
        # "three_pe": the column name of every run's val_log.csv.
        return {"epe": pooled_epe(total.abs_error, total.pixels) if finite else nan,
                "three_pe": pooled_rate(total.bad[THREE_PE], total.pixels) if finite else nan,
                "pixels": total.pixels, "samples": len(self.indices)}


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
