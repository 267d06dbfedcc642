"""What a synthetic scene holds: `SceneOptions`, with its checks and its command-line flags.

`SyntheticStereo(length, seed, split, **knobs)`, `make_dataset("synthetic", ...)` and
`python -m crl.data.synthetic.write` take the same knobs, the fields of SceneOptions (a flag is
its field with hyphens, `--objects` for num_objects); each refuses a bad value with the same
words, naming the keyword or the flag.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass

# The knobs that are a share of scenes, surfaces or objects: each in [0, 1], and at 0 it draws
# nothing, so the scenes are those without it byte for byte.
FRACTIONS = ("far_background", "grain", "ground", "thin", "photos", "blur", "curved")
FLAGS = {"num_objects": "--objects"}  # a flag that is not its field's name with hyphens


@dataclass(frozen=True)
class SceneOptions:
    """The knobs of the random scenes (docs/data.md).

    height, width: the view size (default 384 x 768, DispNet's training crop), at least 8.
    max_disparity: the largest disparity in pixels, above 1.
    num_objects: inclusive range of the number of foreground objects.
    far_background: share of scenes whose background is far (disparity 0 to 2 px).
    grain: share of surfaces whose texture carries fine, pixel-scale grain.
    ground: share of scenes with a ground plane (a floor or road) from a horizon row down.
    thin: chance that each object brings a thin bar, 1.5 to 8 px wide (a spoke, a pole).
    photos: chance that a surface is textured with a patch of a natural photo (None: the
        texture mixture's own 30%).
    blur: share of scenes whose views both pass through the same lens blur (a Gaussian of 0.4
        to 1.0 px), drawn after the scene: the same scenes as blur=0.
    curved: share of objects that bulge toward the camera (domes; rectangles and bars, tubes;
        rings, tori), shaded by one light per scene.
    """

    height: int = 384
    width: int = 768
    max_disparity: float = 128.0
    num_objects: tuple[int, int] = (4, 12)
    far_background: float = 0.25
    grain: float = 0.0
    ground: float = 0.0
    thin: float = 0.0
    photos: float | None = None
    blur: float = 0.0
    curved: float = 0.0

    def __post_init__(self):
        check_scene_options(**dataclasses.asdict(self))
        fix = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen)
        fix("height", int(self.height))
        fix("width", int(self.width))
        fix("max_disparity", float(self.max_disparity))
        fix("num_objects", tuple(int(count) for count in self.num_objects))
        for name in FRACTIONS:
            value = getattr(self, name)
            fix(name, None if value is None else float(value))


def flag_of(name: str) -> str:
    return FLAGS.get(name, "--" + name.replace("_", "-"))


def check_scene_options(*, flags: bool = False, **knobs) -> None:
    """Raises ValueError for a knob out of its range, TypeError for an unknown one.

    `knobs` are any fields of SceneOptions. With `flags`, the message names the command-line
    flag (--far-background) instead of the keyword (far_background).
    """
    known = {field.name for field in dataclasses.fields(SceneOptions)}
    for name, value in knobs.items():
        if name not in known:
            raise TypeError(f"check_scene_options: unknown scene knob {name!r}")
        label = flag_of(name) if flags else name
        if name in FRACTIONS and value is not None and not 0.0 <= value <= 1.0:
            raise ValueError(f"{label} must be in [0, 1], got {value:g}")
        if name in ("height", "width") and value < 8:
            raise ValueError(f"{label} must be at least 8, got {value}")
        if name == "max_disparity" and not value > 1:
            raise ValueError(f"{label} must be above 1, got {value:g}")
    num_objects = knobs.get("num_objects", (0, 0))
    if len(num_objects) != 2 or not 0 <= num_objects[0] <= num_objects[1]:
        if flags:
            raise ValueError(f"--objects needs 0 <= LOW <= HIGH, got {' '.join(map(str, num_objects))}")
        raise ValueError(f"num_objects must be (low, high) with 0 <= low <= high, got {tuple(num_objects)}")


HELP = {
    "height": "view height (default 384)",
    "width": "view width (default 768)",
    "max_disparity": "largest disparity in pixels (default 128)",
    "num_objects": "inclusive range of the number of foreground objects per scene (default 4 12)",
    "far_background": "fraction of scenes whose background is far, at 0 to 2 px disparity (default 0.25)",
    "grain": "fraction of surfaces with fine, pixel-scale grain in their texture (default 0)",
    "ground": "fraction of scenes with a ground plane: a floor or road from a horizon row down (default 0)",
    "thin": "chance that each object brings a thin bar, 1.5 to 8 px wide, like a spoke or a pole (default 0)",
    "photos": "chance that a surface is textured with a patch of a natural photo (default: the texture "
              "mixture's own 30%%)",
    "blur": "fraction of scenes whose views both pass through one lens blur, a Gaussian of 0.4 to 1.0 px "
            "(default 0)",
    "curved": "fraction of objects that bulge toward the camera, a dome, a tube or a torus, shaded by the "
              "scene's light (default 0)",
}


def add_scene_arguments(parser: argparse.ArgumentParser) -> None:
    """One flag per field of SceneOptions, with its default."""
    for field in dataclasses.fields(SceneOptions):
        options = {"default": field.default, "help": HELP[field.name], "dest": field.name}
        if field.name == "num_objects":
            options.update(type=int, nargs=2, metavar=("LOW", "HIGH"))
        else:
            options["type"] = int if field.name in ("height", "width") else float
        parser.add_argument(flag_of(field.name), **options)


def options_from_args(args: argparse.Namespace) -> SceneOptions:
    """The SceneOptions that `add_scene_arguments` parsed; a bad value is refused naming its flag."""
    knobs = {field.name: getattr(args, field.name) for field in dataclasses.fields(SceneOptions)}
    knobs["num_objects"] = tuple(knobs["num_objects"])
    check_scene_options(flags=True, **knobs)
    return SceneOptions(**knobs)
