"""Dataset registry: `make_dataset(name, root, split, **kw)`.

Datasets register a factory by decorator (the fvcore `Registry` habit): duplicates
are rejected and an unknown name fails listing the known ones.
"""

from __future__ import annotations

from collections.abc import Callable

from torch.utils.data import Dataset

_FACTORIES: dict[str, Callable[..., Dataset]] = {}


def register_dataset(name: str):
    """Decorator registering `factory(root, split, **kw) -> Dataset` under `name`."""

    def decorator(factory):
        if name in _FACTORIES:
            raise KeyError(f"dataset {name!r} is already registered (by {_FACTORIES[name]!r})")
        _FACTORIES[name] = factory
        return factory

    return decorator


def dataset_names() -> list[str]:
    """The registered dataset names, sorted."""
    return sorted(_FACTORIES)


def make_dataset(name: str, root=None, split: str = "train", **kwargs) -> Dataset:
    """Builds a registered dataset.

    Args:
        name: one of `dataset_names()`: flyingthings3d, kitti2015, middlebury0506,
            middlebury2014,
            motorcycle, sanity, synthetic.
        root: the dataset's directory on disk (ignored by motorcycle and synthetic).
        split: "train", "val", "test" or "all" (what each dataset accepts is in
            docs/data.md).
        **kwargs: dataset-specific options (e.g. `passes`, `downscale`, `length`, `seed`).
    """
    if name not in _FACTORIES:
        raise KeyError(f"unknown dataset {name!r}; known datasets: {', '.join(dataset_names())}")
    return _FACTORIES[name](root=root, split=split, **kwargs)
