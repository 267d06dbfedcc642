#!/usr/bin/env python
"""Where a model goes wrong on the bundled Motorcycle pair (quarter scale): EPE and 3PE in
four regions of the pixels with ground truth (depth edges, surfaces steep in y, weak
texture, the rest; crl.metrics.regions) and over all of them, per stage of each model and
for SGBM.

    python tools/error_regions.py                        # the shipped model and SGBM
    python tools/error_regions.py --checkpoint A.pt --checkpoint B.pt --no-sgbm
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def format_row(name: str, figures: dict) -> str:
    cells = [f"{figures[region]['epe']:.2f} / {figures[region]['three_pe']:.1f}%" for region in figures]
    return "| " + " | ".join([name, *cells]) + " |"


def scores(disparity, truth, masks) -> dict:
    """The four regions' figures, then all of them pooled ("all")."""
    from crl.metrics.regions import errors_by_region

    figures = errors_by_region(disparity, truth, masks)
    union = {"all": np.logical_or.reduce(list(masks.values()))}
    return {**figures, **errors_by_region(disparity, truth, union)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", action="append", default=None, metavar="MODEL",
                        help="model file, repeatable (default: the shipped model)")
    parser.add_argument("--no-sgbm", action="store_true", help="leave out the SGBM row")
    args = parser.parse_args(argv)
    from crl.baselines import SGBM
    from crl.data.motorcycle import load_motorcycle
    from crl.inference import load_predictor
    from crl.metrics.regions import REGIONS, region_masks
    from crl.models import default_model_path

    checkpoints = args.checkpoint or [str(default_model_path())]
    missing = [path for path in checkpoints if not Path(path).is_file()]
    if missing:
        parser.error(f"--checkpoint {missing[0]}: no such file")
    sample = load_motorcycle()
    left, right = sample["left"], sample["right"]
    truth = sample["disparity"][0].numpy()
    masks = region_masks(left.permute(1, 2, 0).numpy(), truth)
    rows = []
    for path in checkpoints:
        prediction = load_predictor(path).predict(left, right)
        for blob, disparity in prediction.stages.items():
            rows.append((f"{Path(path).name} {blob}", scores(disparity[0].numpy(), truth, masks)))
    if not args.no_sgbm:
        rows.append(("SGBM (OpenCV)", scores(SGBM()(left, right)[0].numpy(), truth, masks)))
    shares = scores(truth, truth, masks)
    print("| EPE / 3PE | " + " | ".join(f"{r} ({100 * shares[r]['share']:.0f}%)" for r in REGIONS) + " | all |")
    print("|---" + "|---:" * (len(REGIONS) + 1) + "|")
    for name, figures in rows:
        print(format_row(name, figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
