"""Finding stereo pairs from --left / --right: a file, a folder or a glob pattern each."""

import glob
from pathlib import Path

IMAGE_ENDINGS = (".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".bmp", ".tif", ".tiff", ".webp")


def expand(pattern):
    """A file, a folder (its images, sorted) or a glob -> sorted list of image paths."""
    path = Path(pattern)
    if path.is_file():
        return [path]
    if path.is_dir():
        return sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_ENDINGS)
    return sorted(Path(p) for p in glob.glob(pattern) if Path(p).is_file())


def find_pairs(left, right):
    """-> [(left path, right path)], matched in sorted order; errors name both arguments."""
    lefts, rights = expand(left), expand(right)
    if not lefts:
        raise FileNotFoundError(f"--left {left}: no image file, folder of images or matching glob")
    if not rights:
        raise FileNotFoundError(f"--right {right}: no image file, folder of images or matching glob")
    if len(lefts) != len(rights):
        raise ValueError(f"--left {left} gives {len(lefts)} images but --right {right} gives "
                         f"{len(rights)}; pairs are matched in sorted order, so the counts must agree")
    stems = [p.stem for p in lefts]
    if len(set(stems)) != len(stems):
        raise ValueError(f"--left {left}: left images must have distinct names (outputs are named "
                         f"after them)")
    return list(zip(lefts, rights))
