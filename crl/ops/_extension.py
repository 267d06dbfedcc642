"""Loads the compiled extension `crl._C`, which registers the ops as `torch.ops.crl.*`."""

import importlib
from types import ModuleType

import torch  # noqa: F401  (the extension links against libtorch, which must be loaded first)

_INSTALL_HINT = (
    "crl's C++ extension `crl._C` is not built. From the repository root run\n"
    "    pip install --no-build-isolation -e .\n"
    "(after `pip install torch==2.13.0`), or `bash tools/setup.sh` on a fresh machine."
)


def load() -> ModuleType:
    """Imports `crl._C` once; raises ImportError with the build command when it is missing."""
    try:
        return importlib.import_module("crl._C")
    except ImportError as error:
        raise ImportError(f"{_INSTALL_HINT}\n(import error: {error})") from error


_C = load()
