"""The layer registry: Caffe type string -> adapter that builds a torch module for a LayerSpec.

As in Caffe's LayerRegistry and detectron2's Registry: adapters register by decorator,
a duplicate type is rejected, and an unknown type fails with the list of known ones.
An adapter takes (LayerSpec, bottom shapes) and returns a `Built`: the module plus the top
shapes it infers, the names of its learnable blobs in Caffe order, and its multiply-accumulates.
"""

from dataclasses import dataclass
from typing import Callable, Optional

import torch.nn as nn

from crl.proto import LayerSpec
from crl.util import registry

Shape = tuple


@dataclass
class Built:
    """What an adapter returns.

    module: called as module(*bottoms) -> one tensor (one top) or a tuple (several, or none);
        None only for Input layers, whose tops the net receives from its caller.
    top_shapes: one shape per top, inferred from the bottom shapes.
    learnable: attribute names of the module's parameter blobs in Caffe order (weight, bias),
        which `param { }` entries of the layer refer to by position.
    macs: multiply-accumulates of one forward pass at these shapes (0 where negligible).
    """

    module: Optional[nn.Module]
    top_shapes: list
    learnable: tuple = ()
    macs: int = 0


@dataclass(frozen=True)
class LayerType:
    """A registered Caffe layer type. `is_loss`: its first top gets loss_weight 1 by default
    (Caffe's LossLayer)."""

    name: str
    build: Callable[[LayerSpec, list], Built]
    is_loss: bool = False


class Registry(registry.Registry):
    """Caffe type string -> LayerType (crl.util.registry: duplicates rejected by name)."""

    def __init__(self):
        super().__init__("layer type", owner=lambda entry: entry.build.__module__)

    @property
    def types(self) -> dict:
        return self.entries

    def register(self, type_name: str, *, is_loss: bool = False):
        """Decorator registering an adapter `build(layer, bottom_shapes) -> Built`."""
        return super().register(type_name, lambda build: LayerType(type_name, build, is_loss))

    def get(self, layer: LayerSpec) -> LayerType:
        """The LayerType for `layer.type`; an unknown type is a ProtoTextError at the layer."""
        entry = self.find(layer.type)
        if entry is None:
            raise layer.error(f"expected a known layer type ({', '.join(self.names())}), "
                              f"found unknown type {layer.type!r}", "type")
        return entry


LAYERS = Registry()


def build_layer(layer: LayerSpec, bottom_shapes: list) -> Built:
    """Build `layer` for the given bottom shapes; checks the adapter's top count."""
    built = LAYERS.get(layer).build(layer, list(bottom_shapes))
    if len(built.top_shapes) != len(layer.tops):
        raise layer.error(f"expected {len(built.top_shapes)} top(s), found {len(layer.tops)}")
    return built
