"""crl: Cascade Residual Learning (Pang et al., ICCV 2017 workshops) in PyTorch.

The package root stays torch-free so that `crl.proto` (the prototxt parser)
can be used without torch; heavier entry points load on first use.
"""

__version__ = "0.1.0"

_LAZY = {
    "build_net": ("crl.net", "build_net"),
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'crl' has no attribute {name!r}")
