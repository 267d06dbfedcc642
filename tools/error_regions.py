#!/usr/bin/env python
"""Where a model goes wrong on the bundled Motorcycle pair (quarter scale): EPE and 3PE in
four regions of the pixels with ground truth (depth edges, surfaces steep in y, weak
texture, the rest; crl.metrics.regions) and over all of them, per stage of each model and
for SGBM; then EPE and the mean signed error (bias: positive reads nearer than the truth)
in bands of true disparity, far to near; then EPE and 3PE by distance from the nearest
depth edge; then the disparity bands again over the pixels away from every depth edge
(a bias that is gone there came from smoothing across the edges); then EPE and bias by the
image side a pixel is nearest and its distance from it (a bias at one side is something the
net learned of scenes' borders, not of this one).

    python tools/error_regions.py                        # the shipped model and SGBM
    python tools/error_regions.py --checkpoint A.pt --checkpoint B.pt --no-sgbm
    python tools/error_regions.py --bands 15,30,45       # other disparity bands (px)
    python tools/error_regions.py --edge-distances 3,10 --away 30
    python tools/error_regions.py --border-distances 8,16,32
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def format_row(name: str, figures: dict, cell) -> str:
    return "| " + " | ".join([name, *(cell(figures[region]) for region in figures)]) + " |"


def region_cell(figures: dict) -> str:
    return f"{figures['epe']:.2f} / {figures['three_pe']:.1f}%"


def band_cell(figures: dict) -> str:
    return f"{figures['epe']:.2f} / {figures['bias']:+.2f}"


def scores(disparity, truth, masks) -> dict:
    """The masks' figures, then all of them pooled ("all")."""
    from crl.metrics.regions import errors_by_region

    figures = errors_by_region(disparity, truth, masks)
    union = {"all": np.logical_or.reduce(list(masks.values()))}
    return {**figures, **errors_by_region(disparity, truth, union)}


def print_table(title: str, rows, truth, masks, cell) -> None:
    shares = scores(truth, truth, masks)
    print(f"| {title} | " + " | ".join(f"{name} ({100 * shares[name]['share']:.0f}%)" for name in masks)
          + " | all |")
    print("|---" + "|---:" * (len(masks) + 1) + "|")
    for name, disparity in rows:
        print(format_row(name, scores(disparity, truth, masks), cell))


def band_edges(what: str):
    """An argparse type: comma-separated increasing positive numbers of `what` (disparities, distances)."""
    def parse(text: str) -> list:
        from crl.metrics.regions import valid_band_edges

        try:
            edges = [float(part) for part in text.split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated {what}, got {text!r}")
        if not valid_band_edges(edges):
            raise argparse.ArgumentTypeError(f"expected increasing positive {what}, got {text!r}")
        return edges
    return parse


def positive_distance(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive distance (px), got {text!r}")
    return value


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", action="append", default=None, metavar="MODEL",
                        help="model file, repeatable (default: the shipped model)")
    parser.add_argument("--no-sgbm", action="store_true", help="leave out the SGBM row")
    parser.add_argument("--bands", type=band_edges("disparities"), default=[20.0, 40.0], metavar="D1,D2,...",
                        help="true disparities (px) that split the second table's bands "
                             "(default 20,40: the pair's disparities run from 7 to 60)")
    parser.add_argument("--edge-distances", type=band_edges("distances"), default=[2.0, 5.0, 10.0, 20.0, 40.0],
                        metavar="R1,R2,...",
                        help="distances (px) from the nearest depth edge that split the third table "
                             "(default 2,5,10,20,40)")
    parser.add_argument("--away", type=positive_distance, default=20.0, metavar="R",
                        help="the last table keeps the pixels at least R px from every depth edge (default 20)")
    parser.add_argument("--border-distances", type=band_edges("distances"), default=[16.0, 32.0],
                        metavar="R1,R2,...",
                        help="distances (px) from the nearest image side that split the fifth table "
                             "(default 16,32)")
    args = parser.parse_args(argv)
    from crl.baselines import SGBM
    from crl.data.motorcycle import load_motorcycle
    from crl.inference import load_predictor
    from crl.metrics.regions import (border_bands, disparity_bands, edge_distance, edge_distance_bands,
                                      region_masks)
    from crl.models import default_model_path

    checkpoints = args.checkpoint or [str(default_model_path())]
    missing = [path for path in checkpoints if not Path(path).is_file()]
    if missing:
        parser.error(f"--checkpoint {missing[0]}: no such file")
    sample = load_motorcycle()
    left, right = sample["left"], sample["right"]
    truth = sample["disparity"][0].numpy()
    rows = []
    for path in checkpoints:
        prediction = load_predictor(path).predict(left, right)
        for blob, disparity in prediction.stages.items():
            rows.append((f"{Path(path).name} {blob}", disparity[0].numpy()))
    if not args.no_sgbm:
        rows.append(("SGBM (OpenCV)", SGBM()(left, right)[0].numpy()))
    print_table("EPE / 3PE", rows, truth, region_masks(left.permute(1, 2, 0).numpy(), truth), region_cell)
    print()
    bands = disparity_bands(truth, args.bands)
    print_table("EPE / bias, true disparity (px)", rows, truth, bands, band_cell)
    print()
    print_table("EPE / 3PE, px from a depth edge", rows, truth, edge_distance_bands(truth, args.edge_distances),
                region_cell)
    print()
    away = edge_distance(truth) >= args.away
    print_table(f"EPE / bias, true disparity (px), >= {args.away:g} px from edges", rows, truth,
                {name: mask & away for name, mask in bands.items()}, band_cell)
    print()
    print_table("EPE / bias, px from the nearest side", rows, truth, border_bands(truth, args.border_distances),
                band_cell)
    return 0


if __name__ == "__main__":
    sys.exit(main())
