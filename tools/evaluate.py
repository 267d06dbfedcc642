#!/usr/bin/env python
"""Score a stereo method on a dataset and print the paper-style table (EPE, 3PE, D1).

    python tools/evaluate.py --dataset motorcycle --method sgbm
    python tools/evaluate.py --dataset kitti2015 --root /data/kitti2015 --split val \\
        --method runs/0K/final.pt --json kitti_val.json --save-maps maps/
    python tools/evaluate.py --dataset middlebury2014 --root /data/mb2014 --method preds/

--method is `sgbm` (OpenCV StereoSGBM), a checkpoint file (scored through
crl.inference.load_predictor), or a directory of precomputed disparity files (KITTI
16-bit PNG or PFM, named like the dataset's left images). Figures are pooled over all
pixels of all images as the KITTI devkit does; --per-image averages per image instead.
"""

import argparse
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from crl.baselines import resolve_method  # noqa: E402
from crl.data import make_dataset  # noqa: E402
from crl.metrics import evaluate, format_table  # noqa: E402

DATASETS = ("flyingthings3d", "kitti2015", "middlebury2014", "motorcycle", "synthetic")
# The split each dataset is evaluated on unless --split says otherwise.
DEFAULT_SPLITS = {
    "flyingthings3d": "test",
    "kitti2015": "val",
    "middlebury2014": "all",
    "motorcycle": "all",
    "synthetic": "test",
}
NEEDS_ROOT = ("flyingthings3d", "kitti2015", "middlebury2014")


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset", required=True, choices=DATASETS)
    parser.add_argument("--root", help="dataset directory (not needed for motorcycle and synthetic)")
    parser.add_argument(
        "--split",
        help="dataset split (default: " + ", ".join(f"{k} {v}" for k, v in DEFAULT_SPLITS.items()) + ")",
    )
    parser.add_argument("--method", required=True, help="sgbm | CHECKPOINT | PREDICTIONS_DIR")
    parser.add_argument("--json", help="write the figures (pooled and per image) to this JSON file")
    parser.add_argument(
        "--save-maps", metavar="DIR", help="write colourised disparity, gt and error maps here"
    )
    parser.add_argument("--max-disp", type=float, help="score only gt <= D; also SGBM's disparity range")
    parser.add_argument(
        "--per-image", action="store_true", help="average per-image figures instead of pooling"
    )
    parser.add_argument(
        "--downscale",
        type=int,
        default=4,
        help="middlebury2014 scale divisor (4 = the paper's quarter scale)",
    )
    parser.add_argument(
        "--render-pass", default="cleanpass", choices=("cleanpass", "finalpass"), help="flyingthings3d pass"
    )
    parser.add_argument("--length", type=int, default=100, help="synthetic: number of samples")
    parser.add_argument("--seed", type=int, default=0, help="synthetic: seed")
    parser.add_argument("--limit", type=int, help="score only the first N samples")
    parser.add_argument("--device", default="cpu", help="device for checkpoint methods")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args = parser.parse_args(argv)
    if args.dataset in NEEDS_ROOT and not args.root:
        parser.error(f"--dataset {args.dataset} needs --root")
    return args


def build_dataset(args):
    split = args.split or DEFAULT_SPLITS[args.dataset]
    options = {
        "flyingthings3d": {"render_pass": args.render_pass, "progress": not args.no_progress},
        "middlebury2014": {"downscale": args.downscale},
        "synthetic": {"length": args.length, "seed": args.seed},
    }.get(args.dataset, {})
    dataset = make_dataset(args.dataset, args.root, split, **options)
    if args.limit is not None:
        dataset = _Prefix(dataset, args.limit)
    return dataset, split


class _Prefix:
    """The first `count` samples of a dataset."""

    def __init__(self, dataset, count):
        self.dataset, self.count = dataset, min(count, len(dataset))

    def __len__(self):
        return self.count

    def __getitem__(self, index):
        if not 0 <= index < self.count:
            raise IndexError(index)
        return self.dataset[index]


def _json_safe(value):
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {key: _json_safe(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_json_safe(item) for item in value]
    return value


def main(argv=None) -> dict:
    args = parse_args(argv)
    dataset, split = build_dataset(args)
    num_disparities = None if args.max_disp is None else int(math.ceil(args.max_disp))
    method = resolve_method(args.method, num_disparities=num_disparities, device=args.device)
    accumulator = evaluate(
        dataset,
        method,
        max_disparity=args.max_disp,
        maps_dir=args.save_maps,
        progress=not args.no_progress,
        description=f"{args.dataset}/{split}",
    )
    summary = accumulator.summary(per_image=args.per_image)
    reduction = "mean over images" if args.per_image else "pooled over pixels"
    title = f"{args.dataset} ({split}, {len(dataset)} images) | method {args.method} | {reduction}"
    print(format_table(summary, title))
    report = {
        "dataset": args.dataset,
        "split": split,
        "method": args.method,
        "images": len(dataset),
        "max_disparity": args.max_disp,
        "reduction": "per_image" if args.per_image else "pooled",
        "summary": summary,
        "per_image": accumulator.per_image(),
    }
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(_json_safe(report), handle, indent=2)
    return report


if __name__ == "__main__":
    try:
        main()
    except (RuntimeError, ValueError, OSError) as error:
        sys.exit(f"evaluate.py: error: {error}")
