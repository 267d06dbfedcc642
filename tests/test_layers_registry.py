"""The layer registry: lookup by Caffe type, loud failures, duplicate rejection."""

import pytest

from crl.layers import LAYERS, Built, Registry, build_layer
from crl.proto import ProtoTextError, parse_net

RELEASE_TYPES = ("Input", "Convolution", "Deconvolution", "ReLU", "NegReLU", "Concat", "Eltwise",
                 "AbsVal", "Power", "Slice", "Silence", "Correlation1D", "Warp", "Remap",
                 "Downsample", "Resample", "L1Loss", "DataAugmentation")


def test_every_type_of_our_specs_and_the_releases_is_registered():
    assert set(RELEASE_TYPES) <= set(LAYERS.names())
    assert LAYERS.types["L1Loss"].is_loss and not LAYERS.types["Convolution"].is_loss


def test_unknown_type_lists_known_types_at_line_col():
    layer = parse_net('layer {\n  name: "p"\n  type: "Pooling2" bottom: "x" top: "y" }').layers[0]
    with pytest.raises(ProtoTextError) as info:
        build_layer(layer, [(1, 3, 4, 4)])
    message = str(info.value)
    assert message.startswith("<string>:3:3: layer 'p' (Pooling2): expected a known layer type (")
    assert "Convolution, Correlation1D" in message and "found unknown type 'Pooling2'" in message


def test_duplicate_registration_is_rejected():
    registry = Registry()
    registry.register("Thing")(lambda layer, shapes: Built(None, []))
    with pytest.raises(ValueError, match="'Thing' is already registered"):
        registry.register("Thing")(lambda layer, shapes: Built(None, []))


def test_wrong_top_count_is_reported():
    layer = parse_net('layer { name: "r" type: "ReLU" bottom: "x" top: "y" top: "z" }').layers[0]
    with pytest.raises(ProtoTextError, match=r"<string>:1:53: layer 'r' \(ReLU\): expected 1 "
                                             r"top\(s\), found 2"):
        build_layer(layer, [(1, 3, 4, 4)])
