#!/usr/bin/env python
"""Sanity pairs for a model file: identical views (disparity 0 everywhere) and a view beside
its copy shifted by k pixels (disparity k), cut from the bundled Motorcycle left view.

    python tools/sanity_pairs.py crl/models/default.pt

The numbers of docs/model.md; tests/test_model_learns.py asserts bounds on the same pairs.
"""

import argparse
import sys

SHIFTS = (8, 24, 40)


def sanity_pairs(predictor):
    """[(name, mean, median)] of the predicted disparity on each pair (the border that sees
    no match left out)."""
    from crl.data import load_motorcycle

    view = load_motorcycle()["left"][:, 20:468, 20:724]
    same = predictor.predict(view, view).disparity
    rows = [("identical views", float(same.mean()), float(same.median()))]
    for shift in SHIFTS:
        # right(x) = left(x + k): left pixel x matches right x - k.
        disparity = predictor.predict(view[:, :, :-shift], view[:, :, shift:]).disparity
        inner = disparity[0][:, shift + 8:-8]
        rows.append((f"shift {shift}", float(inner.mean()), float(inner.median())))
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model", help="model file (crl/models/default.pt, a model_final.pt)")
    args = parser.parse_args(argv)
    import crl.inference

    predictor = crl.inference.load_predictor(args.model)
    print(f"{'pair':<18}{'mean':>8}{'median':>8}")
    for name, mean, median in sanity_pairs(predictor):
        print(f"{name:<18}{mean:>8.2f}{median:>8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
