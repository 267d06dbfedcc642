"""The named sets of synthetic scenes the shipped model is trained and tested on.

Each set is a list of `python -m crl.data.synthetic.write` flags (`--scenes NAME` there). The
shipped recipe, tools/train_default_model.sh, trains on first, refined, ground, mixed, lens
and curved, in that order; detail, thin and photos are further kinds of scene that only the
held-out test splits measure (crl.data.held_out renders a split of every set). Each later
set adds to one before it.
"""

_GROUND = ["--far-background", "0.25", "--ground", "0.5"]
_MIXED = _GROUND + ["--objects", "8", "20", "--grain", "0.3"]
_THIN = _MIXED + ["--thin", "0.75"]
_LENS = _THIN + ["--blur", "0.75"]

SCENE_SETS: dict[str, list[str]] = {
    "first": ["--far-background", "0"],  # passes 1-3
    "refined": ["--far-background", "0.25"],  # pass 4
    "detail": ["--far-background", "0.25", "--objects", "12", "30", "--grain", "0.6"],
    "ground": _GROUND,  # pass 5
    "mixed": _MIXED,  # pass 6
    "thin": _THIN,
    "lens": _LENS,  # pass 7
    "photos": _THIN + ["--photos", "0.7"],
    "curved": _LENS + ["--curved", "0.5"],  # passes 8-23, and up to 144 px pass 24's
}


def scene_flags(name: str) -> list[str]:
    """The crl.data.synthetic.write flags of the set NAME (a copy: callers may extend it)."""
    try:
        return list(SCENE_SETS[name])
    except KeyError:
        raise ValueError(f"no scene set {name!r}; the sets are {', '.join(SCENE_SETS)}") from None
