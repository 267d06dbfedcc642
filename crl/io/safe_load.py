"""Reading model files and checkpoints without running code from them.

A `.pt` file is a pickle, and unpickling may call any function the file names: a model file
handed around could run a shell command the moment it is loaded. Every crl reader loads with
`torch.load(weights_only=True)`, which rebuilds only tensors, numbers, strings, lists, tuples
and dicts, plus the numpy names that a checkpoint's numpy RNG state needs (an array of
integers rebuilt by numpy, and its dtype; an array's own contents go through the same
allowlist). A file naming
anything else is refused in one line that names the file and the object.
"""

from __future__ import annotations

import pickle
import re
from pathlib import Path

import numpy as np
import torch


class ModelFileError(ValueError):
    """A model file or checkpoint that is missing, unreadable, or holds what it should not."""


# np.random.get_state() pickles as an ndarray of uint32 rebuilt by numpy's _reconstruct.
_NUMPY_CORE = getattr(np, "_core", None) or np.core  # numpy 2 renamed np.core to np._core
_NUMPY_RNG_STATE = [_NUMPY_CORE.multiarray._reconstruct, np.ndarray, np.dtype,
                    type(np.dtype(np.uint32))]

_UNSUPPORTED = re.compile(r"Unsupported global: GLOBAL (\S+)")


def safe_load(path) -> object:
    """The payload of the torch file at `path`, on the CPU, loaded weights-only.

    Raises ModelFileError (one line naming the file) when the file is missing, not a torch
    file, truncated, or names a Python object outside the allowlist.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: no such checkpoint")
    try:
        with torch.serialization.safe_globals(_NUMPY_RNG_STATE):
            return torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, OSError, ValueError) as error:
        found = _UNSUPPORTED.search(str(error))
        if found:
            raise ModelFileError(f"{path}: refused: the file holds a Python object ({found.group(1)}) "
                                 f"that a model file does not need; nothing of it was run (only "
                                 f"tensors, numbers, strings and RNG states are loaded)") from None
        raise ModelFileError(f"{path}: not a readable checkpoint (truncated, or not a torch file: "
                             f"{_first_line(error)})") from None


def _first_line(error: BaseException) -> str:
    """The gist of a library's message: torch's unpickling errors run to a paragraph."""
    text = str(error).split("WeightsUnpickler error:", 1)[-1]
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[0].split(". ")[0][:200] if lines else type(error).__name__
