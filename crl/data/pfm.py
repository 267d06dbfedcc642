"""Portable Float Map (PFM) read/write.

Format (as written by the SceneFlow / Middlebury 2014 tools): an ASCII header of
three whitespace-separated fields -- "PF" (3 channels) or "Pf" (1 channel), then
"width height", then a scale whose sign gives the byte order (negative = little
endian) -- followed by one whitespace byte and width*height*channels float32
values stored row by row from the BOTTOM row to the top row.
"""

from __future__ import annotations

import os

import numpy as np

from crl.data.errors import StereoDataError

_CHANNELS = {b"PF": 3, b"Pf": 1}
_HEADER_FIELDS = 4  # magic, width, height, scale


def _split_header(blob: bytes, path: str) -> tuple[list[bytes], int]:
    """Returns the four header tokens and the offset where the pixel data starts."""
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < _HEADER_FIELDS:
        while pos < len(blob) and blob[pos : pos + 1].isspace():
            pos += 1
        start = pos
        while pos < len(blob) and not blob[pos : pos + 1].isspace():
            pos += 1
        if start == pos:
            raise StereoDataError(f"{path}: truncated PFM header (found {len(tokens)} of 4 fields)")
        tokens.append(blob[start:pos])
    # Exactly one whitespace byte separates the scale from the binary data.
    return tokens, pos + 1


def read_pfm(path: str | os.PathLike) -> np.ndarray:
    """Reads a PFM file.

    Returns:
        float32 array, H x W for "Pf" files or H x W x 3 for "PF" files, rows top
        to bottom (the file's bottom-to-top order is undone). Values are returned
        as stored (inf stays inf; the Middlebury convention for "unknown").
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as handle:
            blob = handle.read()
    except OSError as error:
        raise StereoDataError(f"{path}: cannot read PFM file ({error.strerror})") from error
    tokens, offset = _split_header(blob, path)
    magic, width_token, height_token, scale_token = tokens
    if magic not in _CHANNELS:
        raise StereoDataError(f"{path}: not a PFM file (magic {magic[:8]!r}, expected b'PF' or b'Pf')")
    try:
        width, height, scale = int(width_token), int(height_token), float(scale_token)
    except ValueError as error:
        raise StereoDataError(f"{path}: malformed PFM header {b' '.join(tokens)!r}") from error
    if width <= 0 or height <= 0 or scale == 0.0:
        raise StereoDataError(f"{path}: invalid PFM header (width {width}, height {height}, scale {scale})")
    channels = _CHANNELS[magic]
    expected = width * height * channels * 4
    available = len(blob) - offset
    if available < expected:
        raise StereoDataError(
            f"{path}: truncated PFM data ({available} bytes, expected {expected} for "
            f"{width} x {height} x {channels} float32)"
        )
    dtype = np.dtype("<f4" if scale < 0 else ">f4")
    data = np.frombuffer(blob, dtype=dtype, count=width * height * channels, offset=offset)
    shape = (height, width, channels) if channels == 3 else (height, width)
    return np.ascontiguousarray(data.reshape(shape)[::-1]).astype(np.float32, copy=False)


def write_pfm(path: str | os.PathLike, array: np.ndarray, *, little_endian: bool = True) -> None:
    """Writes an H x W (or H x W x 1) or H x W x 3 array as PFM, bottom row first."""
    array = np.asarray(array, dtype=np.float32)
    if array.ndim == 3 and array.shape[2] == 1:
        array = array[:, :, 0]
    if array.ndim == 2:
        magic = b"Pf"
    elif array.ndim == 3 and array.shape[2] == 3:
        magic = b"PF"
    else:
        raise ValueError(f"write_pfm: array must be H x W or H x W x 3, got shape {tuple(array.shape)}")
    height, width = array.shape[:2]
    dtype = np.dtype("<f4" if little_endian else ">f4")
    scale = b"-1.0" if little_endian else b"1.0"
    header = magic + b"\n" + f"{width} {height}".encode() + b"\n" + scale + b"\n"
    with open(os.fspath(path), "wb") as handle:
        handle.write(header)
        handle.write(np.ascontiguousarray(array[::-1]).astype(dtype).tobytes())
