"""Middlebury 2014 calib.txt: one `key=value` per line.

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
import os

import numpy as np

from crl.data.errors import StereoDataError

_REQUIRED = ("cam0", "cam1", "doffs", "baseline", "width", "height", "ndisp")


@dataclasses.dataclass(frozen=True)
class MiddleburyCalib:
    """The fields of a Middlebury 2014 calib.txt (cam matrices are 3 x 3)."""

    cam0: np.ndarray
    cam1: np.ndarray
    doffs: float
    baseline: float
    width: int
    height: int
    ndisp: int
    isint: int = 0
    vmin: float | None = None
    vmax: float | None = None
    dyavg: float | None = None
    dymax: float | None = None

    @property
    def focal_length(self) -> float:
        """f in pixels (cam0[0, 0])."""
        return float(self.cam0[0, 0])

    def scaled(self, factor: float) -> "MiddleburyCalib":
        """The calibration of the image resized by `factor` (e.g. 0.25 for quarter scale)."""
        scale = np.diag([factor, factor, 1.0])
        optional = {
            k: None if getattr(self, k) is None else getattr(self, k) * factor for k in ("vmin", "vmax")
        }
        return dataclasses.replace(
            self,
            cam0=scale @ self.cam0,
            cam1=scale @ self.cam1,
            doffs=self.doffs * factor,
            width=int(round(self.width * factor)),
            height=int(round(self.height * factor)),
            ndisp=int(np.ceil(self.ndisp * factor)),
            **optional,
        )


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
        if key in ("width", "height", "ndisp", "isint"):
            return int(float(text))
        return float(text)
    except ValueError as error:
        raise StereoDataError(f"{where}: expected a number for {key!r}, got {text!r}") from error


def read_middlebury_calib(path: str | os.PathLike) -> MiddleburyCalib:
    """Parses calib.txt; unknown keys are ignored, missing required keys are an error."""
    path = os.fspath(path)
    try:
        with open(path, encoding="ascii") as handle:
            lines = handle.read().splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise StereoDataError(f"{path}: cannot read Middlebury calib.txt ({error})") from error
    fields = {}
    known = {field.name for field in dataclasses.fields(MiddleburyCalib)}
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        key, sep, value = line.partition("=")
        key = key.strip()
        if not sep:
            raise StereoDataError(f"{path}:{number}:1: expected key=value, got {line!r}")
        if key in known:
            column = line.index("=") + 2
            fields[key] = _parse_value(key, value, f"{path}:{number}:{column}")
    missing = [key for key in _REQUIRED if key not in fields]
    if missing:
        raise StereoDataError(f"{path}: calib.txt lacks required field(s) {', '.join(missing)}")
    return MiddleburyCalib(**fields)
