"""The calibration of a rectified stereo pair, and Middlebury 2014's calib.txt that holds one.

calib.txt has one `key=value` per line:

    cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]
    cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]
    doffs=131.111      # x difference of the principal points, cx1 - cx0
    baseline=193.001   # mm
    width=2964
    height=1988
    ndisp=280          # a bound on the disparity range
    isint=0
    vmin=31
    vmax=257
    dyavg=0.918
    dymax=1.516

Depth in mm is Z = baseline * f / (d + doffs) (Scharstein et al., GCPR 2014).
"""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np

from crl.data.errors import StereoDataError

# The calib.txt keys StereoCalibration is made from; every other key is ignored.
_MIDDLEBURY_KEYS = ("cam0", "cam1", "doffs", "baseline", "width", "height", "ndisp")
_INTEGER_KEYS = ("width", "height", "ndisp")


@dataclasses.dataclass(frozen=True)
class StereoCalibration:
    """What depth and point clouds need of a rectified pair (crl.inference.pointcloud).

    focal: pixels; baseline: the unit depth comes out in (Middlebury: mm); doffs: the
    x-difference of the principal points, cx1 - cx0 (0 for KITTI); cx, cy: the left view's
    principal point (None: the image centre). width, height and ndisp (a bound on the
    disparity range) are the image's when the calibration names them (Middlebury), else None.
    """

    focal: float
    baseline: float
    doffs: float = 0.0
    cx: float | None = None
    cy: float | None = None
    width: int | None = None
    height: int | None = None
    ndisp: int | None = None

    def __post_init__(self):
        if not (self.focal > 0 and self.baseline > 0):
            raise ValueError(f"focal length and baseline must be positive, got focal={self.focal}, "
                             f"baseline={self.baseline}")

    @classmethod
    def from_middlebury(cls, path: str | os.PathLike) -> "StereoCalibration":
        """Reads a Middlebury 2014 calib.txt. A missing file, a malformed line or value, or a
        missing required key raises StereoDataError naming the file (file:line:col where
        there is a line)."""
        path = os.fspath(path)
        fields = _read_middlebury_fields(path)
        cam0 = fields["cam0"]
        try:
            return cls(focal=float(cam0[0, 0]), baseline=fields["baseline"], doffs=fields["doffs"],
                       cx=float(cam0[0, 2]), cy=float(cam0[1, 2]), width=fields["width"],
                       height=fields["height"], ndisp=fields["ndisp"])
        except ValueError as error:
            raise StereoDataError(f"{path}: {error}") from error

    def scaled(self, factor: float) -> "StereoCalibration":
        """The calibration of the same cameras with the images resized by `factor` (0.25 for
        quarter scale): lengths in pixels scale, the baseline does not."""
        def times(value):
            return None if value is None else value * factor

        return dataclasses.replace(
            self, focal=self.focal * factor, doffs=self.doffs * factor, cx=times(self.cx),
            cy=times(self.cy),
            width=None if self.width is None else int(round(self.width * factor)),
            height=None if self.height is None else int(round(self.height * factor)),
            ndisp=None if self.ndisp is None else int(math.ceil(self.ndisp * factor)))


def _read_middlebury_fields(path: str) -> dict:
    """{key: parsed value} of the _MIDDLEBURY_KEYS in calib.txt at `path`."""
    if not os.path.isfile(path):
        raise StereoDataError(f"{path}: no such Middlebury calib.txt file")
    try:
        with open(path, encoding="ascii") as handle:
            lines = handle.read().splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise StereoDataError(f"{path}: cannot read Middlebury calib.txt ({error})") from error
    fields = {}
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        key, sep, value = line.partition("=")
        key = key.strip()
        if not sep:
            raise StereoDataError(f"{path}:{number}:1: expected key=value, got {line!r}")
        if key in _MIDDLEBURY_KEYS:
            column = line.index("=") + 2
            fields[key] = _parse_value(key, value, f"{path}:{number}:{column}")
    missing = [key for key in _MIDDLEBURY_KEYS if key not in fields]
    if missing:
        raise StereoDataError(f"{path}: calib.txt lacks required field(s) {', '.join(missing)}")
    return fields


def _parse_matrix(text: str, where: str) -> np.ndarray:
    body = text.strip()
    if not (body.startswith("[") and body.endswith("]")):
        raise StereoDataError(f"{where}: expected a matrix like [f 0 cx; 0 f cy; 0 0 1], got {text!r}")
    try:
        rows = [[float(v) for v in row.split()] for row in body[1:-1].split(";")]
        matrix = np.array(rows, dtype=np.float64)
    except ValueError as error:
        raise StereoDataError(f"{where}: malformed matrix {text!r}") from error
    if matrix.shape != (3, 3):
        raise StereoDataError(f"{where}: expected a 3 x 3 matrix, got shape {matrix.shape}")
    return matrix


def _parse_value(key: str, text: str, where: str):
    if key in ("cam0", "cam1"):
        return _parse_matrix(text, where)
    try:
        if key in _INTEGER_KEYS:
            return int(float(text))
        return float(text)
    except ValueError as error:
        raise StereoDataError(f"{where}: expected a number for {key!r}, got {text!r}") from error
