#!/usr/bin/env python
"""Where a second model is better or worse than a first on the bundled Motorcycle pair
(quarter scale): each model's EPE, the share of pixels with ground truth where the second's
error is over 1 px lower or higher, and a picture of the left view beside the change of
error (red: the second worse, green: better, full brightness at --saturate px or more;
black: no change or no ground truth).

    python tools/error_change.py --after B.pt --out change.png            # against the shipped model
    python tools/error_change.py --before A.pt --after B.pt --out change.jpg --saturate 2
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--before", default=None, metavar="MODEL", help="the first model (default: the shipped one)")
    parser.add_argument("--after", required=True, metavar="MODEL", help="the second model")
    parser.add_argument("--out", required=True, help="picture to write (.png or .jpg)")
    parser.add_argument("--saturate", type=float, default=4.0, metavar="PX",
                        help="change of error (px) shown at full brightness (default 4)")
    args = parser.parse_args(argv)
    from crl.data.images import write_rgb
    from crl.data.motorcycle import load_motorcycle
    from crl.inference import load_predictor
    from crl.metrics import colourise_error_change, valid_mask
    from crl.models import default_model_path

    before = args.before or str(default_model_path())
    for flag, path in (("--before", before), ("--after", args.after)):
        if not Path(path).is_file():
            parser.error(f"{flag} {path}: no such file")
    if not args.saturate > 0:
        parser.error(f"--saturate must be > 0, got {args.saturate:g}")
    if not Path(args.out).resolve().parent.is_dir():
        parser.error(f"--out {args.out}: its folder does not exist")
    sample = load_motorcycle()
    left, right = sample["left"], sample["right"]
    truth = sample["disparity"][0].numpy()
    valid = valid_mask(sample["disparity"][0]).numpy()  # the pixels every crl metric scores
    errors = []
    for path in (before, args.after):
        disparity = load_predictor(path).predict(left, right).disparity[0].numpy()
        error = np.where(valid, np.abs(disparity - truth), np.nan)
        errors.append(error)
        print(f"{path}: EPE {np.nanmean(error):.3f} px")
    change = errors[1][valid] - errors[0][valid]
    print(f"second better by over 1 px on {100 * np.mean(change < -1):.1f}% of the pixels, "
          f"worse on {100 * np.mean(change > 1):.1f}%")
    view = np.round(left.permute(1, 2, 0).numpy() * 255).astype(np.uint8)
    write_rgb(args.out, np.concatenate([view, colourise_error_change(*errors, args.saturate)], axis=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
