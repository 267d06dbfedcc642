#!/usr/bin/env python
"""How the synthetic training scenes compare with a real pair: disparity distribution,
texture, depth edges. Prints one row for the bundled Motorcycle pair (quarter scale) and one
for each --far-background fraction of synthetic scenes.

    python tools/scene_statistics.py --count 200 --far-background 0 0.25
    python tools/scene_statistics.py --count 200 --far-background 0.25 --objects 12 30 --grain 0.6
    python tools/scene_statistics.py --count 200 --far-background 0.25 --ground 0.5
    python tools/scene_statistics.py --count 200 --far-background 0.25 --ground 0.5 --tilt 0.5

Weak texture is a grey-level gradient under 2/255 per pixel (where matching has nothing to
hold on to); depth edges are the share of horizontal neighbours with ground truth whose
disparities differ by over 1 px; steep in y is the share of vertical neighbours whose
disparities differ by 0.1 to 1 px (one surface that comes nearer row by row: a floor, a road).
The thresholds are those of crl.metrics.regions, which tools/error_regions.py uses too.
"""

import argparse
import sys

import numpy as np

COLUMNS = ("pixels", "d p1", "d p50", "d p99", "d < 2 px", "weak texture", "depth edges", "steep in y")


def statistics(views: list[np.ndarray], disparities: list[np.ndarray]) -> dict:
    """Pooled figures over (H, W, 3) float views in [0, 1] and (H, W) disparities (NaN or
    non-finite where there is no ground truth)."""
    from crl.metrics.regions import EDGE_STEP, STEEP_RISE, WEAK_GRADIENT, grey_gradient

    values, weak, gradients, edges, pairs, pixels = [], 0, 0, 0, 0, 0
    steep, vertical_pairs = 0, 0
    for view, disparity in zip(views, disparities):
        gradient = grey_gradient(view)[:-1, :-1]
        weak += int((gradient < WEAK_GRADIENT).sum())
        gradients += gradient.size
        valid = np.isfinite(disparity)
        step = np.abs(np.diff(disparity, axis=1))
        both = valid[:, 1:] & valid[:, :-1]
        edges += int((step[both] > EDGE_STEP).sum())
        pairs += int(both.sum())
        # Floors and roads: one surface (no edge) whose disparity changes by over 0.1 px a row.
        rise = np.abs(np.diff(disparity, axis=0))
        above = valid[1:, :] & valid[:-1, :]
        steep += int(((rise[above] > STEEP_RISE) & (rise[above] <= EDGE_STEP)).sum())
        vertical_pairs += int(above.sum())
        values.append(disparity[valid])
        pixels += disparity.size
    values = np.concatenate(values)
    return {
        "pixels": pixels,
        "d p1": float(np.percentile(values, 1)),
        "d p50": float(np.percentile(values, 50)),
        "d p99": float(np.percentile(values, 99)),
        "d < 2 px": float((values < 2.0).mean()),
        "weak texture": weak / gradients,
        "depth edges": edges / pairs,
        "steep in y": steep / vertical_pairs,
    }


def motorcycle_row() -> dict:
    from crl.data import load_motorcycle

    sample = load_motorcycle()
    view = sample["left"].permute(1, 2, 0).numpy()
    disparity = sample["disparity"][0].numpy().copy()
    disparity[~(disparity > 0)] = np.nan  # 0 marks pixels without ground truth
    return statistics([view], [disparity])


def synthetic_row(count: int, far_background: float, **knobs) -> dict:
    """Statistics of `count` training scenes; `knobs` are SyntheticStereo's other scene keywords."""
    from crl.data import SyntheticStereo

    scenes = SyntheticStereo(
        count, seed=0, split="train", height=320, width=640, max_disparity=96, far_background=far_background, **knobs
    )
    renderings = [scenes.rendering(i) for i in range(count)]
    return statistics([r.left for r in renderings], [r.disparity for r in renderings])


def format_row(name: str, row: dict) -> str:
    cells = [f"{row['pixels']:,}"]
    cells += [f"{row[key]:.2f}" for key in ("d p1", "d p50", "d p99")]
    cells += [f"{100 * row[key]:.1f}%" for key in ("d < 2 px", "weak texture", "depth edges", "steep in y")]
    return "| " + " | ".join([name, *cells]) + " |"


def main(argv=None) -> int:
    from crl.data.scene_options import add_scene_arguments, check_scene_options, scene_knobs

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--count", type=int, default=200, help="synthetic scenes per row (default 200)")
    parser.add_argument(
        "--far-background", type=float, nargs="+", default=[0.0, 0.25],
        help="synthetic rows, one per fraction of far backgrounds (default: 0 0.25)",
    )
    add_scene_arguments(parser)
    args = parser.parse_args(argv)
    if args.count < 1:
        parser.error(f"--count must be at least 1, got {args.count}")
    try:
        for fraction in args.far_background:
            check_scene_options(flags=True, far_background=fraction, **scene_knobs(args))
    except ValueError as error:
        parser.error(str(error))
    print("| scenes | " + " | ".join(COLUMNS) + " |")
    print("|---" + "|---:" * len(COLUMNS) + "|")
    print(format_row("Motorcycle (quarter scale)", motorcycle_row()))
    scenes = f"{args.objects[0]}-{args.objects[1]} objects, grain {args.grain:g}"
    # The knobs that change the scenes, by name: any but 0, and photos whenever given (its
    # unset None keeps the texture mixture's own share; 0 is a change).
    for knob in ("ground", "tilt", "thin", "photos", "blur", "curved"):
        value = getattr(args, knob)
        if value is not None and (value or knob == "photos"):
            scenes += f", {knob} {value:g}"
    for fraction in args.far_background:
        row = synthetic_row(args.count, fraction, **scene_knobs(args))
        print(format_row(f"synthetic, {args.count} scenes, {scenes}, far background {fraction:g}", row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
