"""Caffe layers as torch modules, built through a registry keyed by the Caffe type string.

`LAYERS.get(layer_spec)` finds the adapter; `build_layer(layer_spec, bottom_shapes)` returns
a `Built` (module, top shapes, learnable blob names, multiply-accumulates). Importing this
package registers every adapter below.
"""

from crl.layers import (augmentation, convolution, correlation, elementwise, loss, sampling,  # noqa: F401
                        structure)
from crl.layers.registry import LAYERS, Built, LayerType, Registry, build_layer

__all__ = ["LAYERS", "Built", "LayerType", "Registry", "build_layer"]
