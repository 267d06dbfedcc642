"""The caffemodel reader against files written to break it: each is refused in one line that
names the file, in memory bounded by the file's size, without recursion."""

import struct
import tracemalloc

import numpy as np
import pytest

from crl.caffe import CaffeModelError, read_caffemodel
from crl.caffe import caffemodel, wire


def layer_with_blob(blob, name=b"conv1"):
    return wire.length_field(100, wire.length_field(1, name) + wire.length_field(7, blob))


def shape_field(dims):
    return wire.length_field(7, wire.length_field(1, b"".join(wire.write_varint(d) for d in dims)))


def refused(path, *fragments, peak_bytes=16 << 20):
    """The one-line CaffeModelError reading `path` gives; reading it allocates under
    `peak_bytes`."""
    tracemalloc.start()
    try:
        with pytest.raises(CaffeModelError) as caught:
            read_caffemodel(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    message = str(caught.value)
    assert message.startswith(f"{path}: not a valid caffemodel: ") and "\n" not in message
    for fragment in fragments:
        assert fragment in message
    assert peak < peak_bytes
    return message


def test_a_blob_shape_claiming_a_trillion_floats(tmp_path):
    path = tmp_path / "huge_shape.caffemodel"
    blob = shape_field([10**6, 10**6]) + wire.length_field(5, np.ones(4, "<f4").tobytes())
    path.write_bytes(layer_with_blob(blob))
    refused(path, "layer 'conv1', blob 0: blob of shape [1000000, 1000000] claims "
                  "1000000000000 values; Caffe's blobs hold 0 to 2147483647")


def test_a_shape_whose_product_wraps_around_in_int64(tmp_path):
    path = tmp_path / "wrap.caffemodel"
    path.write_bytes(layer_with_blob(shape_field([2**32, 2**32]) + wire.length_field(5, b"")))
    refused(path, "claims 18446744073709551616 values")


def test_negative_and_too_many_dims(tmp_path):
    path = tmp_path / "negative.caffemodel"
    path.write_bytes(layer_with_blob(shape_field([-4, 2]) + wire.length_field(5, b"")))
    refused(path, "blob of shape [-4, 2] claims -8 values")
    path.write_bytes(layer_with_blob(shape_field([1] * 33)))
    refused(path, "more than 32 axes")
    path.write_bytes(layer_with_blob(wire.length_field(7, wire.length_field(1, b"\x01" * 10**6))))
    refused(path, "blob shape of 1000000 bytes: more than 32 axes")


def test_a_data_field_claiming_four_terabytes(tmp_path):
    path = tmp_path / "huge_data.caffemodel"
    claim = wire.key(5, wire.LENGTH) + wire.write_varint(4 * 10**12) + b"\0" * 16
    path.write_bytes(layer_with_blob(shape_field([4]) + claim))
    refused(path, "field 5 at byte", "claims 4000000000000 bytes, but its message has 16 left")


def test_a_length_past_the_end_of_the_file(tmp_path):
    path = tmp_path / "past_end.caffemodel"
    path.write_bytes(wire.key(100, wire.LENGTH) + wire.write_varint(10**9) + b"\x0a\x01x")
    refused(path, "field 100 at byte 0 claims 1000000000 bytes, but its message has 3 left "
                  "(it ends at byte 10)")


def nested(depth, number):
    """`depth` LENGTH fields numbered `number`, each the only field of the one around it,
    built from the inside out in linear time."""
    prefixes, size = [], 0
    for _ in range(depth):
        prefix = wire.key(number, wire.LENGTH) + wire.write_varint(size)
        prefixes.append(prefix)
        size += len(prefix)
    return b"".join(reversed(prefixes))


def test_messages_nested_a_hundred_thousand_deep(tmp_path):
    # Inside a blob, field 7 is its shape, and field 7 inside a shape is unknown: skipped
    # unread, so the depth costs nothing and the blob has no shape left to fit its values.
    path = tmp_path / "deep.caffemodel"
    path.write_bytes(layer_with_blob(nested(10**5, 7)))
    refused(path, "layer 'conv1', blob 0: blob of shape [] holds 0 values, expected 1")
    # Deep nesting in a field the reader does not decode is skipped like any unknown field.
    path.write_bytes(wire.length_field(100, wire.length_field(1, b"relu") + nested(10**5, 50)))
    (layer,) = read_caffemodel(path).layers
    assert layer.name == "relu" and layer.blobs == []


def test_a_file_over_caffes_two_gigabytes(tmp_path):
    path = tmp_path / "sparse.caffemodel"
    with open(path, "wb") as handle:  # sparse: no disk is written
        handle.truncate(caffemodel.MAX_FILE_BYTES + 1)
    refused(path, "2147483648 bytes, more than the 2147483647 Caffe reads", peak_bytes=1 << 20)


def test_unpacked_floats_cost_their_bytes(tmp_path):
    count = 200_000
    values = b"".join(wire.key(5, wire.FIXED32) + struct.pack("<f", v) for v in range(count))
    path = tmp_path / "unpacked.caffemodel"
    path.write_bytes(layer_with_blob(shape_field([count]) + values))
    tracemalloc.start()
    try:
        (layer,) = read_caffemodel(path).layers
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    np.testing.assert_array_equal(layer.blobs[0], np.arange(count, dtype=np.float32))
    assert peak < 8 * len(path.read_bytes())  # an array per value would take some 100 bytes each


def test_data_that_is_not_whole_floats(tmp_path):
    path = tmp_path / "ragged.caffemodel"
    path.write_bytes(layer_with_blob(shape_field([1]) + wire.length_field(5, b"\0" * 6)))
    refused(path, "blob data of 6 bytes is not a whole number of 4-byte values")
