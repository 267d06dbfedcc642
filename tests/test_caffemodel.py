"""The caffemodel reader against files the test writes: V2 (packed, BlobShape) and
legacy V1 (enum type, num/channels/height/width, unpacked floats) encodings."""

import struct

import numpy as np
import pytest

from crl.caffe import CaffeModelError, read_caffemodel, write_caffemodel
from crl.caffe import wire


def test_v2_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    weight = rng.standard_normal((8, 3, 3, 3)).astype(np.float32)
    bias = rng.standard_normal(8).astype(np.float32)
    path = tmp_path / "net.caffemodel"
    write_caffemodel(path, [("conv1", "Convolution", [weight, bias]), ("relu1", "ReLU", [])], name="n")
    model = read_caffemodel(path)
    assert model.name == "n"
    assert [layer.name for layer in model.layers] == ["conv1", "relu1"]
    conv = model.by_name()["conv1"]
    assert conv.type == "Convolution"
    np.testing.assert_array_equal(conv.blobs[0], weight)
    np.testing.assert_array_equal(conv.blobs[1], bias)
    assert model.by_name()["relu1"].blobs == []


def _v1_blob(values, dims):
    payload = b"".join(wire.varint_field(n, d) for n, d in zip((1, 2, 3, 4), dims))
    for value in values:  # unpacked repeated float: one fixed32 field per value
        payload += wire.key(5, wire.FIXED32) + struct.pack("<f", value)
    return payload


def test_v1_layers_with_legacy_shape(tmp_path):
    values = np.arange(6, dtype=np.float32)
    layer = wire.length_field(4, b"conv_old") + wire.varint_field(5, 4)
    layer += wire.length_field(6, _v1_blob(values, (1, 1, 2, 3)))
    layer += wire.varint_field(99, 7)  # an unknown field is skipped
    path = tmp_path / "v1.caffemodel"
    path.write_bytes(wire.length_field(2, layer))
    (model_layer,) = read_caffemodel(path).layers
    assert model_layer.name == "conv_old"
    assert model_layer.type == "V1:4"
    np.testing.assert_array_equal(model_layer.blobs[0], values.reshape(1, 1, 2, 3))


def test_truncated_file_names_the_path(tmp_path):
    path = tmp_path / "cut.caffemodel"
    write_caffemodel(path, [("conv1", "Convolution", [np.ones((4, 4), np.float32)])])
    path.write_bytes(path.read_bytes()[:-5])
    with pytest.raises(CaffeModelError, match="cut.caffemodel"):
        read_caffemodel(path)


def test_missing_file(tmp_path):
    with pytest.raises(CaffeModelError, match="cannot read"):
        read_caffemodel(tmp_path / "absent.caffemodel")


def test_shape_and_data_disagree(tmp_path):
    shape = wire.length_field(1, wire.write_varint(5))
    blob = wire.length_field(7, shape) + wire.length_field(5, np.ones(4, "<f4").tobytes())
    layer = wire.length_field(1, b"x") + wire.length_field(7, blob)
    path = tmp_path / "bad.caffemodel"
    path.write_bytes(wire.length_field(100, layer))
    with pytest.raises(CaffeModelError, match="expected 5"):
        read_caffemodel(path)
