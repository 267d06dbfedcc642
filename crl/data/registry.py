"""Dataset registry: `make_dataset(name, root, split, **kw)`.

Datasets register a factory by decorator (crl.util.registry, the fvcore habit): duplicates
are rejected and an unknown name fails listing the known ones.
"""

from __future__ import annotations

from torch.utils.data import Dataset

from crl.util.registry import Registry

_FACTORIES = Registry("dataset", duplicate_error=KeyError)  # name -> factory(root, split, **kw)


def register_dataset(name: str):
    """Decorator registering `factory(root, split, **kw) -> Dataset` under `name`."""
    return _FACTORIES.register(name)


def dataset_names() -> list[str]:
    """The registered dataset names, sorted."""
    return _FACTORIES.names()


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
    factory = _FACTORIES.find(name)
    if factory is None:
        raise KeyError(f"unknown dataset {name!r}; known datasets: {', '.join(dataset_names())}")
    return factory(root=root, split=split, **kwargs)
