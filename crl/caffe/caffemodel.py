"""`.caffemodel` files: the learned blobs of a Caffe net, by layer name.

Field numbers are those of Caffe's caffe.proto:
  NetParameter:      name 1, layers 2 (V1LayerParameter, legacy), layer 100 (LayerParameter)
  LayerParameter:    name 1, type 2 (string), blobs 7
  V1LayerParameter:  name 4, type 5 (enum), blobs 6
  BlobProto:         num 1, channels 2, height 3, width 4 (legacy 4-D shape),
                     data 5 (packed float), double_data 8, shape 7 (BlobShape)
  BlobShape:         dim 1 (packed int64)
Only what weight loading needs is decoded; every other field is skipped.

Hostile bytes cost no more than the file's size: the reader decodes a fixed depth (net,
layer, blob, shape) and skips any other field unread, so deep nesting recurses nowhere; every
length is checked against what is left of its message (crl.caffe.wire); and Caffe's own
limits bound the rest: a file of at most INT_MAX bytes (kProtoReadBytesLimit in
caffe/util/io.cpp), a blob of at most 32 axes and INT_MAX values (kMaxBlobAxes and the count
check of Blob::Reshape).
"""

import math
import os
from dataclasses import dataclass, field

import numpy as np

from . import wire

NET_NAME, NET_V1_LAYERS, NET_LAYER = 1, 2, 100
LAYER_NAME, LAYER_TYPE, LAYER_BLOBS = 1, 2, 7
V1_NAME, V1_TYPE, V1_BLOBS = 4, 5, 6
BLOB_LEGACY_DIMS = (1, 2, 3, 4)
BLOB_DATA, BLOB_SHAPE, BLOB_DOUBLE_DATA = 5, 7, 8
SHAPE_DIM = 1

INT_MAX = 2**31 - 1
MAX_FILE_BYTES = INT_MAX
MAX_BLOB_AXES = 32
MAX_VARINT_BYTES = 10


class CaffeModelError(ValueError):
    """A caffemodel that cannot be read; the message names the file."""


@dataclass
class CaffeLayerBlobs:
    """One layer's learned blobs, in Caffe's order (e.g. [weight, bias])."""

    name: str
    type: str
    blobs: list = field(default_factory=list)


@dataclass
class CaffeModel:
    name: str
    layers: list

    def by_name(self):
        return {layer.name: layer for layer in self.layers}


def read_caffemodel(path):
    """Read a binary NetParameter. Returns a CaffeModel of float32 arrays."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as handle:
            size = os.fstat(handle.fileno()).st_size
            if size > MAX_FILE_BYTES:
                raise CaffeModelError(f"{path}: not a valid caffemodel: {size} bytes, more than "
                                      f"the {MAX_FILE_BYTES} Caffe reads")
            data = memoryview(_read_at_most(handle, MAX_FILE_BYTES))
    except OSError as error:
        raise CaffeModelError(f"{path}: cannot read caffemodel: {error.strerror}") from error
    if len(data) > MAX_FILE_BYTES:  # a pipe or special file, whose size fstat does not know
        raise CaffeModelError(f"{path}: not a valid caffemodel: more than the "
                              f"{MAX_FILE_BYTES} bytes Caffe reads")
    try:
        return _parse_net(data)
    except (wire.WireError, ValueError) as error:
        raise CaffeModelError(f"{path}: not a valid caffemodel: {error}") from error


def _read_at_most(handle, limit, chunk=1 << 20):
    """Up to `limit` + 1 bytes of `handle`, read in chunks: read(n) would allocate n bytes
    up front, however short the file."""
    data = bytearray()
    while len(data) <= limit:
        block = handle.read(min(chunk, limit + 1 - len(data)))
        if not block:
            break
        data += block
    return data


def _parse_net(data):
    name, layers = "", []
    for number, wire_type, value in wire.iter_fields(data):
        if number == NET_NAME and wire_type == wire.LENGTH:
            name = bytes(value).decode("utf-8")
        elif number == NET_LAYER and wire_type == wire.LENGTH:
            layers.append(_parse_layer(value, LAYER_NAME, LAYER_TYPE, LAYER_BLOBS))
        elif number == NET_V1_LAYERS and wire_type == wire.LENGTH:
            layers.append(_parse_layer(value, V1_NAME, V1_TYPE, V1_BLOBS))
    return CaffeModel(name=name, layers=layers)


def _parse_layer(data, name_field, type_field, blobs_field):
    layer = CaffeLayerBlobs(name="", type="")
    for number, wire_type, value in wire.iter_fields(data):
        if number == name_field and wire_type == wire.LENGTH:
            layer.name = bytes(value).decode("utf-8")
        elif number == type_field:
            # V2 stores the type string; V1 an enum number, kept as "V1:<n>".
            layer.type = bytes(value).decode("utf-8") if wire_type == wire.LENGTH else f"V1:{value}"
        elif number == blobs_field and wire_type == wire.LENGTH:
            try:
                layer.blobs.append(_parse_blob(value))
            except ValueError as error:
                raise ValueError(f"layer '{layer.name}', blob {len(layer.blobs)}: {error}") \
                    from error
    return layer


def _parse_blob(data):
    # Raw bytes, not an array per field: a million unpacked floats cost 4 MB, not a million
    # arrays.
    dims, legacy, floats, doubles = None, {}, bytearray(), bytearray()
    for number, wire_type, value in wire.iter_fields(data):
        if number == BLOB_SHAPE and wire_type == wire.LENGTH:
            dims = _parse_shape(value)
        elif number in BLOB_LEGACY_DIMS and wire_type == wire.VARINT:
            legacy[number] = value
        elif number == BLOB_DATA:
            floats += _float_bytes(value, wire_type, wire.FIXED32)
        elif number == BLOB_DOUBLE_DATA:
            doubles += _float_bytes(value, wire_type, wire.FIXED64)
    values = np.concatenate([_floats(floats, "<f4"), _floats(doubles, "<f8")])
    if dims is None:
        dims = [legacy.get(n, 0) for n in BLOB_LEGACY_DIMS] if legacy else [values.size]
    expected = _checked_count(dims)
    if expected != values.size:
        raise ValueError(f"blob of shape {dims} holds {values.size} values, expected {expected}")
    return values.reshape(dims)


def _checked_count(dims):
    """The number of values a blob of shape `dims` holds, within Caffe's limits.

    Dims are int64 on the wire, so a varint of 2**63 or more is a negative dim."""
    dims[:] = [d - 2**64 if d >= 2**63 else d for d in dims]
    count = math.prod(dims)  # Python ints: a hostile shape cannot wrap around
    if any(d < 0 for d in dims) or any(d > INT_MAX for d in dims) or count > INT_MAX:
        raise ValueError(f"blob of shape {dims} claims {count} values; Caffe's blobs hold "
                         f"0 to {INT_MAX}")
    return count


def _parse_shape(data):
    dims = []
    for number, wire_type, value in wire.iter_fields(data):
        if number != SHAPE_DIM:
            continue
        # A varint takes at most 10 bytes, so a longer payload holds too many axes for sure:
        # refused before it becomes a list of Python ints many times its size.
        if wire_type == wire.LENGTH and len(value) > MAX_BLOB_AXES * MAX_VARINT_BYTES:
            raise ValueError(f"blob shape of {len(value)} bytes: more than {MAX_BLOB_AXES} axes")
        dims.extend(wire.packed_varints(value) if wire_type == wire.LENGTH else [value])
        if len(dims) > MAX_BLOB_AXES:
            raise ValueError(f"blob shape with more than {MAX_BLOB_AXES} axes")
    return dims


def _float_bytes(value, wire_type, unpacked_type):
    """Packed repeated floats arrive as one LENGTH field, unpacked ones one by one."""
    if wire_type not in (wire.LENGTH, unpacked_type):
        raise ValueError(f"blob data with unexpected wire type {wire_type}")
    return value


def _floats(raw, dtype):
    size = np.dtype(dtype).itemsize
    if len(raw) % size:
        raise ValueError(f"blob data of {len(raw)} bytes is not a whole number of {size}-byte "
                         f"values")
    return np.frombuffer(raw, dtype=dtype).astype(np.float32)


def write_caffemodel(path, layers, name=""):
    """Write layers ([(name, type, [arrays])]) as a V2 NetParameter, atomically."""
    out = bytearray(wire.length_field(NET_NAME, name.encode("utf-8")))
    for layer_name, layer_type, blobs in layers:
        payload = bytearray(wire.length_field(LAYER_NAME, layer_name.encode("utf-8")))
        payload += wire.length_field(LAYER_TYPE, layer_type.encode("utf-8"))
        for blob in blobs:
            payload += wire.length_field(LAYER_BLOBS, _encode_blob(np.asarray(blob, np.float32)))
        out += wire.length_field(NET_LAYER, payload)
    path = os.fspath(path)
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "wb") as handle:
        handle.write(out)
    os.replace(tmp, path)


def _encode_blob(array):
    dims = b"".join(wire.write_varint(int(d)) for d in array.shape)
    shape = wire.length_field(SHAPE_DIM, dims)
    data = array.astype("<f4").tobytes()
    return wire.length_field(BLOB_SHAPE, shape) + wire.length_field(BLOB_DATA, data)
