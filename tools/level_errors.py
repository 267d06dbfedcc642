#!/usr/bin/env python
"""How much each refinement level of a model adds: EPE and 3PE of every prediction it makes
(stage 1's pr_s1_64 ... pr_s1, then stage 2's), each upsampled bilinearly to the images'
size, beside the ground truth itself averaged to that level's size and upsampled the same
way (about the best a map of that size can score). Pooled over every pixel with ground
truth. A level that scores far above its own truth row has not matched; a finer level that
scores no better than a coarser one adds nothing the coarser did not have.

    python tools/level_errors.py                         # the shipped model on Motorcycle
    python tools/level_errors.py --checkpoint runs/crl/2_2F/model_final.pt
    python tools/level_errors.py --root SCENES --limit 16    # a FlyingThings3D-layout test split
    python tools/level_errors.py --truth-to-stage2           # stage 2 handed the truth

With --truth-to-stage2 (a cascade only), stage 2 is handed the ground truth as stage 1's
answer (stage 1's own where the truth is unknown): a stage 2 that has learned to correct
only what is wrong scores near the truth's own row; what it scores above that is what it
moves a right answer by.
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def pooled_cell(accumulator) -> str:
    """EPE / 3PE pooled over every pixel a crl.metrics.MetricAccumulator has scored."""
    figures = accumulator.summary()["all"]
    if not figures["pixels"]:
        return "no ground truth"
    return f"{figures['epe']:.3f} / {figures['bad3']:.2f}%"


def samples(args):
    """(left, right, 1 x H x W truth) of Motorcycle, or of the first --limit test pairs under
    --root. The folder is read here, so that a bad one fails before any pass runs."""
    if args.root is None:
        from crl.data.motorcycle import load_motorcycle

        return [load_motorcycle()]
    from crl.data import make_dataset

    dataset = make_dataset("flyingthings3d", args.root, args.split, progress=False)
    return (dataset[index] for index in range(min(len(dataset), args.limit or len(dataset))))


def level_table(predictor, pairs, truth_to_stage2=False) -> list:
    """[(level, its size in the net, its MetricAccumulator, the truth at that size's)]."""
    from crl.inference.levels import predict_levels
    from crl.metrics import MetricAccumulator
    from crl.metrics.resolution import truth_at_resolution

    rows = {}
    for sample in pairs:
        truth = sample["disparity"][0]
        image_height, image_width = truth.shape
        levels = predict_levels(predictor, sample["left"], sample["right"],
                                stage1_truth=sample["disparity"] if truth_to_stage2 else None)
        full_size = levels[next(reversed(levels))][1]
        for name, (disparity, size) in levels.items():
            model, floor = rows.setdefault(
                name, (size, MetricAccumulator(thresholds=(3.0,)), MetricAccumulator(thresholds=(3.0,))))[1:]
            model.update(disparity[0], truth)
            # The level's share of the net's grid, on the images' own grid.
            height = max(1, round(image_height * size[0] / full_size[0]))
            width = max(1, round(image_width * size[1] / full_size[1]))
            floor.update(truth_at_resolution(truth, height, width), truth)
    return [(name, size, model, floor) for name, (size, model, floor) in rows.items()]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", metavar="MODEL", help="model file (default: the shipped model)")
    parser.add_argument("--root", help="a FlyingThings3D-layout folder (default: the bundled Motorcycle pair)")
    parser.add_argument("--split", default="test", help="with --root: the split (default test)")
    parser.add_argument("--limit", type=int, help="with --root: only the first N pairs")
    parser.add_argument("--truth-to-stage2", action="store_true",
                        help="hand stage 2 the ground truth as stage 1's answer (a cascade only)")
    args = parser.parse_args(argv)
    if args.limit is not None and args.limit < 1:
        parser.error(f"--limit {args.limit}: expected a positive number of pairs")
    if args.root is not None and not Path(args.root).is_dir():
        parser.error(f"--root {args.root}: no such folder")
    from crl.inference import load_predictor
    from crl.models import default_model_path

    checkpoint = args.checkpoint or str(default_model_path())
    if not Path(checkpoint).is_file():
        parser.error(f"--checkpoint {checkpoint}: no such file")
    from crl.data.errors import StereoDataError

    try:
        pairs = samples(args)
    except StereoDataError as error:
        parser.error(f"--root: {error}")
    predictor = load_predictor(checkpoint)
    if args.truth_to_stage2 and getattr(predictor.network, "stages", None) is None:
        parser.error(f"--truth-to-stage2: {checkpoint} holds one net, not a cascade")
    rows = level_table(predictor, pairs, args.truth_to_stage2)
    given = ", stage 2 handed the truth" if args.truth_to_stage2 else ""
    print(f"| {Path(checkpoint).name}{given} | size in the net | EPE / 3PE | the truth at that size |")
    print("|---|---|---:|---:|")
    for name, size, model, floor in rows:
        print(f"| {name} | {size[0]} x {size[1]} | {pooled_cell(model)} | {pooled_cell(floor)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
