#!/usr/bin/env python
"""Whether a cascade's stage 2 improves on its stage 1 on the bundled Motorcycle pair (quarter
scale): the cascade's EPE and 3PE minus stage 1's, with a 95% interval from a paired bootstrap
over 32 x 32 tiles of the pair (crl.metrics.paired). An interval that holds only negative
numbers says the gain is not an accident of which parts of this picture were scored; it does
not say another training run would gain as much.

    python tools/stage_gain.py                          # the shipped model
    python tools/stage_gain.py A.pt B.pt --tile 64
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive whole number, got {text!r}")
    return value


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="*", metavar="MODEL", help="cascade model files (default: the shipped model)")
    parser.add_argument("--tile", type=positive_int, default=32, help="tile side in px (default 32)")
    parser.add_argument("--resamples", type=positive_int, default=2000, help="bootstrap draws (default 2000)")
    args = parser.parse_args(argv)
    from crl.data.motorcycle import load_motorcycle
    from crl.inference import load_predictor
    from crl.metrics.paired import paired_difference
    from crl.metrics.regions import errors_by_region
    from crl.models import default_model_path

    models = args.models or [str(default_model_path())]
    missing = [path for path in models if not Path(path).is_file()]
    if missing:
        parser.error(f"{missing[0]}: no such file")
    sample = load_motorcycle()
    truth = sample["disparity"][0].numpy()
    scored = {"all": np.isfinite(truth) & (truth > 0)}
    print("| model | stage 1 EPE / 3PE | cascade EPE / 3PE | EPE change (95%) | 3PE change (95%) |")
    print("|---|---:|---:|---:|---:|")
    for path in models:
        stages = load_predictor(path).predict(sample["left"], sample["right"]).stages
        if "pr_s2" not in stages:
            parser.error(f"{path}: one net, not a cascade; it has no stage 2 to compare")
        stage1, cascade = stages["pr_s1"][0].numpy(), stages["pr_s2"][0].numpy()
        change = paired_difference(stage1, cascade, truth, tile=args.tile, resamples=args.resamples)
        one, two = (errors_by_region(disparity, truth, scored)["all"] for disparity in (stage1, cascade))
        low, high = change.epe_interval
        low3, high3 = change.three_pe_interval
        print(f"| {Path(path).name} | {one['epe']:.3f} / {one['three_pe']:.2f}% | {two['epe']:.3f} / "
              f"{two['three_pe']:.2f}% | {change.epe:+.3f} ({low:+.3f} to {high:+.3f}) | "
              f"{change.three_pe:+.2f} ({low3:+.2f} to {high3:+.2f}) |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
