"""The named sets of synthetic scenes the shipped model's recipe trains and is tested on.

Each set is a list of `python -m crl.data.write_synthetic` flags, named by the training
mode of tools/train_default_model.sh that renders it (`--scenes NAME` there and in
write_synthetic). crl.data.held_out renders the held-out test splits from the same
sets, so a split tests the scenes its mode trained on. Each later set adds to one before it.
"""

_GROUND = ["--far-background", "0.25", "--ground", "0.5"]
_MIXED = _GROUND + ["--objects", "8", "20", "--grain", "0.3"]
_THIN = _MIXED + ["--thin", "0.75"]
_LENS = _THIN + ["--blur", "0.75"]

SCENE_SETS: dict[str, list[str]] = {
    "first": ["--far-background", "0"],  # the scratch, --continue and --widen modes
    "refined": ["--far-background", "0.25"],
    "detail": ["--far-background", "0.25", "--objects", "12", "30", "--grain", "0.6"],
    "ground": _GROUND,
    "mixed": _MIXED,
    "tilted": _MIXED + ["--tilt", "0.75"],
    "thin": _THIN,
    "lens": _LENS,
    "photos": _THIN + ["--photos", "0.7"],
    "curved": _LENS + ["--curved", "0.5"],  # also --long's
}


def scene_flags(name: str) -> list[str]:
    """The write_synthetic flags of the set NAME (a copy: callers may extend it)."""
    try:
        return list(SCENE_SETS[name])
    except KeyError:
        raise ValueError(f"no scene set {name!r}; the sets are {', '.join(SCENE_SETS)}") from None
