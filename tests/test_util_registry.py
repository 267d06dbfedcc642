"""The one registry class behind crl.layers' LAYERS and crl.data's datasets: register by
decorator, a duplicate named with who holds it, a miss left to the owner to report."""

import pytest

from crl.data.registry import dataset_names, make_dataset, register_dataset
from crl.util.registry import Registry


def test_register_find_and_reject_a_duplicate():
    registry = Registry("thing", duplicate_error=KeyError, owner=lambda entry: entry[0])
    maker = registry.register("a", entry=lambda function: ("first", function))(len)
    assert maker is len and registry.find("a") == ("first", len) and registry.find("b") is None
    assert "a" in registry and registry.names() == ["a"]
    with pytest.raises(KeyError, match="thing 'a' is already registered \\(by first\\)"):
        registry.register("a")(len)


def test_datasets_keep_their_messages():
    with pytest.raises(KeyError, match="unknown dataset 'nope'; known datasets: flyingthings3d, "):
        make_dataset("nope")
    with pytest.raises(KeyError, match="dataset 'synthetic' is already registered \\(by <function"):
        register_dataset("synthetic")(lambda **kwargs: None)
    assert "synthetic" in dataset_names()
