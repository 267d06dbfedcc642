"""The two modes of `crl evaluate` beside scoring one method: --compare A B (two methods on
the same pairs, B minus A with its paired bootstrap interval) and --dataset synthetic-splits
(one row a held-out synthetic test split)."""

import dataclasses
from pathlib import Path

from crl.cli.evaluate import (RESAMPLES, SPLITS_ROOT, TILE, Prefix, build_dataset, heading,
                              num_disparities, reduction, report_head)


def compare_methods(args) -> dict:
    """Both --compare methods' tables, and B minus A with its bootstrap interval."""
    from crl.cli.methods import resolve_method
    from crl.metrics import format_table
    from crl.metrics.evaluation import compare
    from crl.metrics.report import format_difference, format_regions

    dataset, split, scale = build_dataset(args)
    models = {}  # a model named twice (stage1:M and M) is loaded and run once
    names = tuple(args.compare)
    methods = {name: resolve_method(name, num_disparities=num_disparities(args), device=args.device,
                                    models=models) for name in names}
    tile = args.tile or TILE
    resamples = args.resamples or RESAMPLES
    comparison = compare(dataset, methods, max_disparity=args.max_disp, tile=tile, resamples=resamples,
                         progress=not args.no_progress, description=f"{args.dataset}/{split}",
                         regions=args.regions)
    title = heading(args, dataset, split, scale)
    report = {**report_head(args, dataset, split, scale), "methods": list(names), "summary": {},
              "per_image": {}, "tile": tile, "resamples": resamples}
    for name, accumulator in comparison.accumulators.items():
        report["summary"][name] = accumulator.summary(per_image=args.per_image)
        report["per_image"][name] = accumulator.per_image()
        print(format_table(report["summary"][name], f"{title} | method {name} | {reduction(args)}"))
    if comparison.regions is not None:
        report["regions"] = {name: regions.summary() for name, regions in comparison.regions.items()}
        for name, regions in report["regions"].items():
            print(format_regions(regions, f"errors by region | method {name} | pooled over pixels"))
    report["difference"] = dataclasses.asdict(comparison.difference)
    print(format_difference(comparison.difference, *names, tile))
    return report


def score_splits(args) -> dict:
    """One row a held-out synthetic test split (crl.data.held_out), rendered on first use."""
    from crl.cli.methods import resolve_method
    from crl.data import make_dataset
    from crl.data.held_out import COUNT, render_split, split_names
    from crl.metrics import evaluate, format_table

    root = Path(args.root or SPLITS_ROOT)
    names = split_names(args.split)
    count = args.length or COUNT
    size = scene_size(args)
    method = resolve_method(args.method, num_disparities=num_disparities(args), device=args.device)
    summaries, per_image = {}, {}
    for name in names:
        folder = render_split(root, name, count, size)
        dataset = make_dataset("flyingthings3d", str(folder), "test", progress=False)
        if args.limit is not None:
            dataset = Prefix(dataset, args.limit)
        accumulator = evaluate(dataset, method, max_disparity=args.max_disp,
                               progress=not args.no_progress, description=f"{args.dataset}/{name}")
        summaries[name] = accumulator.summary(per_image=args.per_image)["all"]
        per_image[name] = accumulator.per_image()
    scenes = f"{count} scene{'s' if count > 1 else ''}"
    title = (f"synthetic test splits ({scenes} each, {size[0]} x {size[1]}, {root}) | "
             f"method {args.method} | {reduction(args)}")
    print(format_table(summaries, title, order=names, label="split"))
    return {"dataset": args.dataset, "splits": names, "root": str(root), "count": count,
            "size": list(size), "method": args.method, "max_disparity": args.max_disp,
            "reduction": "per_image" if args.per_image else "pooled", "summary": summaries,
            "per_image": per_image}


def scene_size(args) -> tuple[int, int]:
    """synthetic-splits: the scenes' (height, width), from --size HxW."""
    from crl.data.held_out import SIZE
    from crl.util.size_text import parse_size_text

    return SIZE if args.size is None else parse_size_text(args.size, "--size", example="320x640")
