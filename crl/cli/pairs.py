"""Finding stereo pairs from --left / --right (a file, a folder or a glob pattern each) and
naming their outputs so that `crl evaluate` finds them.

An output is named after its left image relative to the folder the user named: the file's
own folder, the folder given, or the part of a glob before its first wildcard. When every
left image has the same file name and its right image beside it in the same folder
(Middlebury's `Scene/im0.png`, `Scene/im1.png`), the folder is the name:

    --left im0.png                                  -> im0
    --left 'kitti/training/image_2/*_10.png'        -> 000000_10, 000001_10, ...
    --left 'MiddEval3/trainingQ/*/im0.png'          -> Adirondack, ArtL, ...
    --left 'things/frames_cleanpass/TEST/*/*/left/*.png'
                                                    -> A/0000/left/0006, ...
"""

import glob
from pathlib import Path, PurePosixPath

IMAGE_ENDINGS = (".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".bmp", ".tif", ".tiff", ".webp")
WILDCARDS = "*?["


def glob_base(pattern: str) -> Path:
    """The folder part of a glob before its first wildcard: 'mb/*/im0.png' -> 'mb'."""
    parts = Path(pattern).parts
    fixed = []
    for part in parts[:-1]:
        if any(char in part for char in WILDCARDS):
            break
        fixed.append(part)
    return Path(*fixed) if fixed else Path(".")


def expand(pattern: str, argument: str):
    """A file, a folder (its images, sorted) or a glob -> (sorted image paths, base folder).
    Nothing found is a FileNotFoundError that says what was looked at."""
    path = Path(pattern)
    if path.is_file():
        return [path], path.parent
    if path.is_dir():
        images = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_ENDINGS)
        if not images:
            contents = "is empty" if not any(path.iterdir()) else "holds no images"
            raise FileNotFoundError(f"{argument} {pattern}: the folder {contents} (looked for "
                                    f"{', '.join(IMAGE_ENDINGS)})")
        return images, path
    images = sorted(Path(p) for p in glob.glob(pattern) if Path(p).is_file())
    if not images:
        what = "no file matches the pattern" if any(c in pattern for c in WILDCARDS) \
            else "no such file or folder"
        raise FileNotFoundError(f"{argument} {pattern}: {what}")
    return images, glob_base(pattern)


def output_names(lefts, rights, base: Path) -> list:
    """Output names (posix, no suffix) for the left images `lefts` found under `base`."""
    relative = [PurePosixPath(p.relative_to(base).as_posix()) for p in lefts]
    one_pair_a_folder = (len({r.name for r in relative}) == 1
                         and all(len(r.parts) > 1 for r in relative)
                         and all(left.parent == right.parent for left, right in zip(lefts, rights)))
    if one_pair_a_folder:
        return [str(r.parent) for r in relative]
    return [str(r.with_suffix("")) for r in relative]


def find_pairs(left: str, right: str):
    """-> [(output name, left path, right path)], matched in sorted order; errors name both
    arguments."""
    lefts, base = expand(left, "--left")
    rights, _ = expand(right, "--right")
    if len(lefts) != len(rights):
        raise ValueError(f"--left {left} gives {len(lefts)} images but --right {right} gives "
                         f"{len(rights)}; pairs are matched in sorted order, so the counts must agree")
    names = output_names(lefts, rights, base)
    if len(set(names)) != len(names):
        repeated = sorted({name for name in names if names.count(name) > 1})
        raise ValueError(f"--left {left}: several images would write the same output "
                         f"{repeated[0]!r}; give a glob or folder whose images differ by name "
                         f"or by folder")
    return list(zip(names, lefts, rights))
