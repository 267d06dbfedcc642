"""Score a stereo method on a dataset and print the paper-style table (EPE, 3PE, D1).

--method is `sgbm` (OpenCV StereoSGBM), a checkpoint file (scored through
crl.inference.load_predictor), or a folder of disparity files written beforehand, by
`crl infer` or any other method (KITTI 16-bit PNG or PFM). A prediction is found under the
sample's name or any trailing part of it: FOLDER/NAME.png, .pfm, FOLDER/disp_0/NAME.png
(KITTI submission layout) or FOLDER/NAME/disp0.pfm (Middlebury SDK layout). Figures are
pooled over all pixels of all images as the KITTI devkit does; --per-image averages per
image instead. Middlebury 2014 is scored at quarter scale unless --downscale says otherwise.
"""

import json
import math
from pathlib import Path

DATASETS = ("flyingthings3d", "kitti2015", "middlebury0506", "middlebury2014", "motorcycle", "synthetic")
# The split each dataset is evaluated on unless --split says otherwise.
DEFAULT_SPLITS = {
    "flyingthings3d": "test",
    "kitti2015": "val",
    "middlebury0506": "val",
    "middlebury2014": "all",
    "motorcycle": "all",
    "synthetic": "test",
}
NEEDS_ROOT = ("flyingthings3d", "kitti2015", "middlebury0506", "middlebury2014")

HELP = "score a method (sgbm, a model, a folder of maps) on a dataset"
EPILOG = """examples:
  crl evaluate --dataset motorcycle --method sgbm
  crl evaluate --dataset middlebury0506 --root ../shared/data/middlebury0506 --method sgbm
  crl evaluate --dataset kitti2015 --root /data/kitti2015 --method runs/crl/5_0K/model_final.pt
  crl infer --left 'MiddEval3/trainingQ/*/im0.png' --right 'MiddEval3/trainingQ/*/im1.png' --output preds/
  crl evaluate --dataset middlebury2014 --root MiddEval3/trainingQ --method preds/
"""


def add_arguments(parser):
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
        help="middlebury2014: score at 1/N of full resolution (default 4, the paper's quarter "
        "scale); MiddEval3 trainingH / trainingQ folders count as already at 1/2, 1/4",
    )
    parser.add_argument(
        "--render-pass", default="cleanpass", choices=("cleanpass", "finalpass"), help="flyingthings3d pass"
    )
    parser.add_argument("--length", type=int, default=100, help="synthetic: number of samples")
    parser.add_argument("--seed", type=int, default=0, help="synthetic: seed")
    parser.add_argument("--limit", type=int, help="score only the first N samples")
    parser.add_argument("--confidence", action="store_true",
                        help="with a PREDICTIONS_DIR from crl infer --confidence: also the "
                             "error of the pixels the <name>_confidence.npy maps trust most, as "
                             "the share kept shrinks")
    parser.add_argument("--device", default="cpu", help="device for checkpoint methods")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def check_arguments(args):
    """ValueError for what the flags cannot mean together, before any data are read."""
    from crl.cli.outputs import check_output_file, check_output_folder

    if args.dataset in NEEDS_ROOT and not args.root:
        raise ValueError(f"--dataset {args.dataset} needs --root")
    if args.root and not Path(args.root).is_dir():
        what = "is a file, not a folder" if Path(args.root).exists() else "no such folder"
        raise ValueError(f"--root {args.root}: {what}")
    if args.json:
        check_output_file(args.json, "--json")
    if args.save_maps:
        check_output_folder(args.save_maps, "--save-maps")
    if args.confidence and not Path(args.method).is_dir():
        raise ValueError(f"--confidence: needs --method PREDICTIONS_DIR written by crl infer "
                         f"--confidence, found {args.method}")


def build_dataset(args):
    from crl.data import make_dataset

    split = args.split or DEFAULT_SPLITS[args.dataset]
    options = {
        "flyingthings3d": {"render_pass": args.render_pass, "progress": not args.no_progress},
        "middlebury2014": {"downscale": args.downscale},
        "synthetic": {"length": args.length, "seed": args.seed},
    }.get(args.dataset, {})
    dataset = make_dataset(args.dataset, args.root, split, **options)
    # Middlebury says which scale it is scored at (and whether the files were already so).
    scale = dataset.describe_scale() if hasattr(dataset, "describe_scale") else None
    if args.limit is not None:
        dataset = _Prefix(dataset, args.limit)
    return dataset, split, scale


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


def score(args) -> dict:
    """Score args.method on the dataset, print the table (and write --json); the report."""
    check_arguments(args)
    from crl.baselines import resolve_method
    from crl.metrics import evaluate, format_table

    dataset, split, scale = build_dataset(args)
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
    at = f", {scale}" if scale else ""
    title = f"{args.dataset} ({split}, {len(dataset)} images{at}) | method {args.method} | {reduction}"
    print(format_table(summary, title))
    report = {
        "dataset": args.dataset,
        "split": split,
        "method": args.method,
        "images": len(dataset),
        "max_disparity": args.max_disp,
        "scale": scale,
        "reduction": "per_image" if args.per_image else "pooled",
        "summary": summary,
        "per_image": accumulator.per_image(),
    }
    if args.confidence:
        from crl.metrics.sparsification import format_curve

        report["confidence"] = confidence_curve(dataset, method, args.max_disp)
        print(format_curve(report["confidence"]))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(_json_safe(report), handle, indent=2)
    return report


def confidence_curve(dataset, predictions, max_disparity=None) -> dict:
    """The sparsification summary of the confidence maps beside the predictions in a
    PredictionsDirectory (<name>_confidence.npy, as crl infer --confidence writes them)."""
    import numpy as np
    import torch

    from crl.data.errors import StereoDataError
    from crl.metrics.sparsification import ConfidenceCurve

    curve = ConfidenceCurve()
    for index in range(len(dataset)):
        sample = dataset[index]
        path = Path(predictions.find(sample["name"]))
        trust_path = path.with_name(path.stem + "_confidence.npy")
        if not trust_path.is_file():
            raise StereoDataError(f"{trust_path}: no confidence map beside {path} (crl infer "
                                  f"--confidence writes one)")
        trust = torch.from_numpy(np.load(trust_path, allow_pickle=False)).float()[None]
        gt = sample["disparity"]
        if max_disparity is not None:
            gt = torch.where(gt <= max_disparity, gt, torch.full_like(gt, float("nan")))
        curve.update(predictions(sample), gt, trust)
    return curve.summary()


def run(args):
    score(args)
    return 0
