"""The synthetic generator's scene knobs: their checks and their command-line flags, in one place.

`SyntheticStereo` and `python -m crl.data.synthetic.write` take the same knobs; each refuses a
bad value with the same words, naming the keyword or the flag.
"""

from __future__ import annotations

import argparse

_FRACTIONS = ("far_background", "grain", "ground", "tilt", "thin", "photos", "blur", "curved")


def check_scene_options(*, num_objects=(4, 12), flags: bool = False, **fractions: float) -> None:
    """Raises ValueError for a fraction outside [0, 1] or a bad objects range.

    `fractions` are any of far_background, grain, ground, tilt, thin, photos, blur and curved (photos
    may be None: the texture mixture's own share). With `flags`, the message names the
    command-line flag (--far-background) instead of the keyword (far_background).
    """
    for name, value in fractions.items():
        if name not in _FRACTIONS:
            raise TypeError(f"check_scene_options: unknown scene knob {name!r}")
        if value is None and name == "photos":
            continue
        if not 0.0 <= value <= 1.0:
            label = "--" + name.replace("_", "-") if flags else name
            raise ValueError(f"{label} must be in [0, 1], got {value:g}")
    if len(num_objects) != 2 or not 0 <= num_objects[0] <= num_objects[1]:
        if flags:
            raise ValueError(f"--objects needs 0 <= LOW <= HIGH, got {' '.join(map(str, num_objects))}")
        raise ValueError(f"num_objects must be (low, high) with 0 <= low <= high, got {tuple(num_objects)}")


def scene_knobs(args: argparse.Namespace) -> dict:
    """The knobs that `add_scene_arguments` parsed, as keywords of SyntheticStereo and random_scene."""
    return {"num_objects": tuple(args.objects), "grain": args.grain, "ground": args.ground, "tilt": args.tilt,
            "thin": args.thin, "photos": args.photos, "blur": args.blur, "curved": args.curved}


def add_scene_arguments(parser: argparse.ArgumentParser) -> None:
    """--objects, --grain, --ground, --tilt, --thin, --photos, --blur and --curved (each CLI adds
    its own --far-background)."""
    parser.add_argument(
        "--objects", type=int, nargs=2, default=(4, 12), metavar=("LOW", "HIGH"),
        help="inclusive range of the number of foreground objects per scene (default 4 12)",
    )
    parser.add_argument(
        "--grain", type=float, default=0.0,
        help="fraction of surfaces with fine, pixel-scale grain in their texture (default 0)",
    )
    parser.add_argument(
        "--ground", type=float, default=0.0,
        help="fraction of scenes with a ground plane: a floor or road from a horizon row down (default 0)",
    )
    parser.add_argument(
        "--tilt", type=float, default=0.0,
        help="fraction of objects tilted steeply in y, 0.1 to 0.6 px a row, like a table top (default 0)",
    )
    parser.add_argument(
        "--thin", type=float, default=0.0,
        help="chance that each object brings a thin bar, 1.5 to 8 px wide, like a spoke or a pole (default 0)",
    )
    parser.add_argument(
        "--photos", type=float, default=None,
        help="chance that a surface is textured with a patch of a natural photo (default: the texture "
             "mixture's own 30%%)",
    )
    parser.add_argument(
        "--blur", type=float, default=0.0,
        help="fraction of scenes whose views both pass through one lens blur, a Gaussian of 0.4 to 1.0 px "
             "(default 0)",
    )
    parser.add_argument(
        "--curved", type=float, default=0.0,
        help="fraction of objects that bulge toward the camera, a dome, a tube or a torus, shaded by the "
             "scene's light (default 0)",
    )
