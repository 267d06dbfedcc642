#!/usr/bin/env python
"""Whether a cascade's stage 2 improves on its stage 1 on the bundled Motorcycle pair (quarter
scale) or on a dataset's pairs: the cascade's EPE and 3PE minus stage 1's, pooled over every
pixel with ground truth, with a 95% interval from a paired bootstrap over 32 x 32 tiles of the
pairs (crl.metrics.paired). An interval that holds only negative numbers says the gain is not
an accident of which parts of these pictures were scored; it does not say another training
run would gain as much.

    python tools/stage_gain.py                          # the shipped model on Motorcycle
    python tools/stage_gain.py A.pt B.pt --tile 64
    python tools/stage_gain.py --dataset middlebury0506 --root ../shared/data/middlebury0506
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


def pooled_errors(maps, truths) -> dict:
    """EPE and 3PE pooled over every pixel with a (positive) ground truth of all pairs, the
    pixels crl.metrics.paired scores."""
    import torch

    from crl.metrics import MetricAccumulator

    accumulator = MetricAccumulator(thresholds=(3.0,))
    for disparity, truth in zip(maps, truths):
        scored = np.where(np.isfinite(truth) & (truth > 0), truth, np.nan)
        accumulator.update(torch.from_numpy(disparity), torch.from_numpy(scored))
    figures = accumulator.summary()["all"]
    return {"epe": figures["epe"], "three_pe": figures["bad3"]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="*", metavar="MODEL", help="cascade model files (default: the shipped model)")
    parser.add_argument("--tile", type=positive_int, default=32, help="tile side in px (default 32)")
    parser.add_argument("--resamples", type=positive_int, default=2000, help="bootstrap draws (default 2000)")
    parser.add_argument("--dataset", default="motorcycle",
                        help="score on this dataset's pairs (default motorcycle; e.g. middlebury0506)")
    parser.add_argument("--root", help="the dataset's folder, where it needs one")
    parser.add_argument("--split", default="val", help="the dataset's split (default val; motorcycle: all)")
    args = parser.parse_args(argv)
    from crl.data import StereoDataError, make_dataset
    from crl.inference import load_predictor
    from crl.metrics.paired import paired_difference
    from crl.models import default_model_path

    models = args.models or [str(default_model_path())]
    missing = [path for path in models if not Path(path).is_file()]
    if missing:
        parser.error(f"{missing[0]}: no such file")
    try:
        dataset = make_dataset(args.dataset, args.root, "all" if args.dataset == "motorcycle" else args.split)
    except (KeyError, ValueError, StereoDataError) as error:
        parser.error(str(error).strip("'\""))
    samples = [dataset[index] for index in range(len(dataset))]
    truths = [sample["disparity"][0].numpy() for sample in samples]
    print(f"{args.dataset}: {', '.join(sample['name'] for sample in samples)}")
    print("| model | stage 1 EPE / 3PE | cascade EPE / 3PE | EPE change (95%) | 3PE change (95%) |")
    print("|---|---:|---:|---:|---:|")
    for path in models:
        predictor = load_predictor(path)
        stage1, cascade = [], []
        for sample in samples:
            stages = predictor.predict(sample["left"], sample["right"]).stages
            if "pr_s2" not in stages:
                parser.error(f"{path}: one net, not a cascade; it has no stage 2 to compare")
            stage1.append(stages["pr_s1"][0].numpy())
            cascade.append(stages["pr_s2"][0].numpy())
        change = paired_difference(stage1, cascade, truths, tile=args.tile, resamples=args.resamples)
        one, two = (pooled_errors(maps, truths) for maps in (stage1, cascade))
        low, high = change.epe_interval
        low3, high3 = change.three_pe_interval
        print(f"| {Path(path).name} | {one['epe']:.3f} / {one['three_pe']:.2f}% | {two['epe']:.3f} / "
              f"{two['three_pe']:.2f}% | {change.epe:+.3f} ({low:+.3f} to {high:+.3f}) | "
              f"{change.three_pe:+.2f} ({low3:+.2f} to {high3:+.2f}) |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
