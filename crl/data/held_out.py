"""The held-out synthetic test splits: one per named scene set (crl.data.scene_sets), from the
plain scenes of the shipped model's first passes to the curved, shaded ones of its last.

Each split is rendered (`python -m crl.data.synthetic.write`, FlyingThings3D layout, seed 0,
disparities up to 96 px) into a folder of its own on first use and read back afterwards. The
folder records the flags it was written with and is refused if they change, so a figure always
speaks of the scenes the flags say. `crl evaluate --dataset synthetic-splits` scores them.
"""

from __future__ import annotations

import sys
from pathlib import Path

from crl.data.scene_sets import SCENE_SETS, scene_flags

SPLITS = {name: scene_flags(name) for name in SCENE_SETS}
MARKER = ".complete_test"  # holds the write_synthetic flags the split was written with
COUNT, SIZE = 16, (320, 640)  # scenes a split; height, width
MAX_DISPARITY = 96


def split_names(text: str | None) -> list[str]:
    """The splits a comma-separated list names (None: all of them, in SPLITS order)."""
    if text is None:
        return list(SPLITS)
    names = [name.strip() for name in text.split(",")]
    unknown = [name for name in names if name not in SPLITS]
    if unknown:
        raise ValueError(f"--split {text}: no test split {unknown[0]!r}; the splits are "
                         f"{', '.join(SPLITS)}")
    return names


def render_split(root, name: str, count: int = COUNT, size: tuple[int, int] = SIZE) -> Path:
    """The folder of split NAME under ROOT, written first if it is not there yet."""
    from crl.data.synthetic import write as write_synthetic

    folder = Path(root) / name
    flags = ["--split", "test", "--count", str(count), "--seed", "0", "--height", str(size[0]),
             "--width", str(size[1]), "--max-disparity", str(MAX_DISPARITY), *SPLITS[name]]
    recorded = " ".join(flags)  # not --root: the folder may be moved
    marker = folder / MARKER
    if marker.is_file():
        found = marker.read_text().strip()
        if found != recorded:
            raise ValueError(f"{folder} was written with other flags ({found}); remove it or pick "
                             f"another --root")
        return folder
    print(f"rendering the {name} split into {folder}", file=sys.stderr)
    write_synthetic.main(["--root", str(folder), *flags])
    marker.write_text(recorded + "\n")
    return folder
