"""Score a stereo method on a dataset and print the paper-style table (EPE, 3PE, D1).

--method is `sgbm` (OpenCV StereoSGBM), a checkpoint file (scored through
crl.inference.load_predictor), or a folder of disparity files written beforehand, by
`crl infer` or any other method (KITTI 16-bit PNG or PFM). A prediction is found under the
sample's name or any trailing part of it: FOLDER/NAME.png, .pfm, FOLDER/disp_0/NAME.png
(KITTI submission layout) or FOLDER/NAME/disp0.pfm (Middlebury SDK layout). Figures are
pooled over all pixels of all images as the KITTI devkit does; --per-image averages per
image instead. Middlebury 2014 is scored at quarter scale unless --downscale says otherwise.

`default` names the shipped model and `stage1:MODEL` stage 1's map of a cascade (MODEL a
file or `default`). --compare A B scores two methods on the same pairs and prints B minus A
(EPE, 3PE) with a 95% interval from a paired bootstrap over square tiles of the pairs
(crl.metrics.paired): the same tiles for both, so the interval speaks of which parts of
these pictures were scored, not of another training run. --regions adds the error by region:
depth edges, surfaces steep in y, weak texture and the rest (crl.metrics.regions), the image
borders by side, and the occluded pixels where the dataset marks them. --dataset sanity
scores pairs whose disparity is known by construction (identical views, a view beside its
copy shifted 8, 24, 40 px; crl.data.sanity). --dataset synthetic-splits scores the nine
held-out synthetic test splits (crl.data.held_out), rendered into --root on first use.
"""

import json
import math
from pathlib import Path

DATASETS = ("flyingthings3d", "kitti2015", "middlebury0506", "middlebury2014", "motorcycle", "sanity",
            "synthetic", "synthetic-splits")
# The split each dataset is evaluated on unless --split says otherwise.
DEFAULT_SPLITS = {
    "flyingthings3d": "test",
    "kitti2015": "val",
    "middlebury0506": "val",
    "middlebury2014": "all",
    "motorcycle": "all",
    "sanity": "all",
    "synthetic": "test",
    "synthetic-splits": "all nine",
}
SPLITS_ROOT = "runs/test_splits"  # synthetic-splits: where they are rendered unless --root says
TILE, RESAMPLES = 32, 2000
NEEDS_ROOT = ("flyingthings3d", "kitti2015", "middlebury0506", "middlebury2014")

HELP = "score a method (sgbm, a model, a folder of maps) on a dataset"
EPILOG = """examples:
  crl evaluate --dataset motorcycle --method sgbm
  crl evaluate --dataset middlebury0506 --root ../shared/data/middlebury0506 --method sgbm
  crl evaluate --dataset kitti2015 --root /data/kitti2015 --method runs/crl/5_0K/model_final.pt
  crl infer --left 'MiddEval3/trainingQ/*/im0.png' --right 'MiddEval3/trainingQ/*/im1.png' --output preds/
  crl evaluate --dataset middlebury2014 --root MiddEval3/trainingQ --method preds/
  crl evaluate --dataset motorcycle --method default --regions
  crl evaluate --dataset motorcycle --compare stage1:default default
  crl evaluate --dataset middlebury0506 --root ../shared/data/middlebury0506 --compare sgbm default --tile 64
  crl evaluate --dataset sanity --method default
  crl evaluate --dataset synthetic-splits --method default --split first,curved
"""


def add_arguments(parser):
    parser.add_argument("--dataset", required=True, choices=DATASETS)
    parser.add_argument("--root", help="dataset directory (not needed for motorcycle, sanity and "
                                       f"synthetic; synthetic-splits: where the splits are rendered, "
                                       f"default {SPLITS_ROOT})")
    parser.add_argument(
        "--split",
        help="dataset split (default: " + ", ".join(f"{k} {v}" for k, v in DEFAULT_SPLITS.items())
        + "); synthetic-splits: comma-separated split names, e.g. first,curved",
    )
    parser.add_argument("--method", help="sgbm | CHECKPOINT | default | stage1:MODEL | PREDICTIONS_DIR")
    parser.add_argument("--compare", nargs=2, metavar=("A", "B"),
                        help="instead of --method: score two methods on the same pairs and print B "
                             "minus A with its paired bootstrap interval")
    parser.add_argument("--tile", type=int, help=f"--compare: tile side in px (default {TILE})")
    parser.add_argument("--resamples", type=int,
                        help=f"--compare: bootstrap draws of the tiles (default {RESAMPLES})")
    parser.add_argument("--regions", action="store_true",
                        help="also the error by region: depth edges, steep in y, weak texture, the "
                             "rest; the image borders; occlusions where the dataset has them")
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
    parser.add_argument("--length", type=int,
                        help="synthetic: number of samples (default 100); synthetic-splits: scenes a "
                             "split (default 16)")
    parser.add_argument("--size", metavar="HxW",
                        help="synthetic-splits: HEIGHTxWIDTH of the scenes (default 320x640)")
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

    if (args.method is None) == (args.compare is None):
        raise ValueError("give --method M or --compare A B, one of the two")
    if args.dataset in NEEDS_ROOT and not args.root:
        raise ValueError(f"--dataset {args.dataset} needs --root")
    if args.root and not Path(args.root).is_dir():
        what = "is a file, not a folder" if Path(args.root).exists() else "no such folder"
        if args.dataset != "synthetic-splits" or Path(args.root).exists():  # splits: made on first use
            raise ValueError(f"--root {args.root}: {what}")
    for flag, value in (("--tile", args.tile), ("--resamples", args.resamples)):
        if value is not None and args.compare is None:
            raise ValueError(f"{flag}: only with --compare A B")
        if value is not None and value < 1:
            raise ValueError(f"{flag} {value}: expected a positive whole number")
    for flag, value in (("--length", args.length), ("--limit", args.limit)):
        if value is not None and value < 1:
            raise ValueError(f"{flag} {value}: expected at least 1")
    if args.size is not None and args.dataset != "synthetic-splits":
        raise ValueError(f"--size: only with --dataset synthetic-splits, not {args.dataset}")
    check_mode(args)
    if args.json:
        check_output_file(args.json, "--json")
    if args.save_maps:
        check_output_folder(args.save_maps, "--save-maps")
    if args.confidence and not (args.method and Path(args.method).is_dir()):
        raise ValueError(f"--confidence: needs --method PREDICTIONS_DIR written by crl infer "
                         f"--confidence, found {args.method or '--compare'}")


def check_mode(args):
    """What --compare and --dataset synthetic-splits cannot be combined with."""
    if args.compare is not None and args.compare[0] == args.compare[1]:
        raise ValueError(f"--compare {args.compare[0]} {args.compare[1]}: the same method twice")
    if args.compare is not None and args.save_maps:
        raise ValueError("--save-maps: one method's maps at a time, not with --compare")
    if args.dataset != "synthetic-splits":
        return
    from crl.data.held_out import split_names

    from crl.cli.evaluate_modes import scene_size

    split_names(args.split)  # names a bad split before anything is rendered
    scene_size(args)
    for flag, given in (("--compare", args.compare), ("--regions", args.regions),
                        ("--save-maps", args.save_maps), ("--confidence", args.confidence)):
        if given:
            raise ValueError(f"{flag}: not with --dataset synthetic-splits; score one split's folder "
                             f"with --dataset flyingthings3d --root SPLITS/NAME --split test")


def build_dataset(args):
    from crl.data import make_dataset

    split = args.split or DEFAULT_SPLITS[args.dataset]
    options = {
        "flyingthings3d": {"render_pass": args.render_pass, "progress": not args.no_progress},
        "middlebury2014": {"downscale": args.downscale},
        "synthetic": {"length": 100 if args.length is None else args.length, "seed": args.seed},
    }.get(args.dataset, {})
    dataset = make_dataset(args.dataset, args.root, split, **options)
    # Middlebury says which scale it is scored at (and whether the files were already so).
    scale = dataset.describe_scale() if hasattr(dataset, "describe_scale") else None
    if args.limit is not None:
        dataset = Prefix(dataset, args.limit)
    return dataset, split, scale


class Prefix:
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
    """Score args.method (or both --compare methods) on the dataset, print the tables (and
    write --json); the report."""
    check_arguments(args)
    from crl.cli.evaluate_modes import compare_methods, score_splits

    if args.dataset == "synthetic-splits":
        report = score_splits(args)
    elif args.compare is not None:
        report = compare_methods(args)
    else:
        report = score_method(args)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(_json_safe(report), handle, indent=2)
    return report


def num_disparities(args):
    return None if args.max_disp is None else int(math.ceil(args.max_disp))


def reduction(args):
    return "mean over images" if args.per_image else "pooled over pixels"


def heading(args, dataset, split, scale):
    at = f", {scale}" if scale else ""
    return f"{args.dataset} ({split}, {len(dataset)} images{at})"


def report_head(args, dataset, split, scale):
    return {"dataset": args.dataset, "split": split, "images": len(dataset),
            "max_disparity": args.max_disp, "scale": scale,
            "reduction": "per_image" if args.per_image else "pooled"}


def score_method(args) -> dict:
    """The table of one --method (with --regions, --confidence and the sanity readings)."""
    from crl.cli.methods import resolve_method
    from crl.metrics import evaluate, format_table
    from crl.metrics.readings import Readings, format_readings
    from crl.metrics.regions import RegionErrors
    from crl.metrics.report import format_regions

    dataset, split, scale = build_dataset(args)
    method = resolve_method(args.method, num_disparities=num_disparities(args), device=args.device)
    regions = RegionErrors(args.max_disp) if args.regions else None
    readings = Readings() if args.dataset == "sanity" else None
    accumulator = evaluate(
        dataset,
        method,
        max_disparity=args.max_disp,
        maps_dir=args.save_maps,
        progress=not args.no_progress,
        description=f"{args.dataset}/{split}",
        observers=[observer for observer in (regions, readings) if observer is not None],
    )
    summary = accumulator.summary(per_image=args.per_image)
    title = heading(args, dataset, split, scale)
    print(format_table(summary, f"{title} | method {args.method} | {reduction(args)}"))
    report = {**report_head(args, dataset, split, scale), "method": args.method, "summary": summary,
              "per_image": accumulator.per_image()}
    if readings is not None:
        report["readings"] = readings.rows
        print(format_readings(readings.rows))
    if regions is not None:
        report["regions"] = regions.summary()
        print(format_regions(report["regions"], f"errors by region | method {args.method} | pooled over pixels"))
    if args.confidence:
        from crl.metrics.sparsification import format_curve

        report["confidence"] = confidence_curve(dataset, method, args.max_disp)
        print(format_curve(report["confidence"]))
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
