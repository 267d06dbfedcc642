"""The protobuf binary wire format, just as much as a `.caffemodel` needs.

A caffemodel is a serialised `caffe.NetParameter`. Rather than depend on
protoc-generated classes for caffe.proto, we walk the wire format directly:
every field is a (field number, wire type) key followed by a varint, a fixed
32/64-bit value or a length-delimited payload (strings, sub-messages and
packed repeated numbers). Unknown fields are skipped, as protobuf does.
"""

import struct

VARINT, FIXED64, LENGTH, FIXED32 = 0, 1, 2, 5


class WireError(ValueError):
    """Malformed protobuf bytes; the message says at which byte offset."""


def read_varint(data, pos):
    """Decode a base-128 varint at `pos`; returns (value, next position)."""
    value = shift = 0
    while True:
        if pos >= len(data):
            raise WireError(f"truncated varint at byte {pos}")
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, pos
        shift += 7
        if shift > 63:
            raise WireError(f"varint longer than 10 bytes at byte {pos}")


def iter_fields(data, start=0, end=None):
    """Yield (field_number, wire_type, value) for a message's bytes.

    `value` is an int for VARINT, raw bytes (a memoryview) for LENGTH, FIXED32
    and FIXED64, so that callers decide how to interpret each field.
    """
    end = len(data) if end is None else end
    pos = start
    while pos < end:
        key_at = pos
        key, pos = read_varint(data, pos)
        number, wire_type = key >> 3, key & 7
        if wire_type == VARINT:
            value, pos = read_varint(data, pos)
        elif wire_type == LENGTH:
            size, pos = read_varint(data, pos)
            # Checked before slicing, so that a size claimed by hostile bytes is named as such
            # rather than read as a shorter payload.
            if size > end - pos:
                raise WireError(f"field {number} at byte {key_at} claims {size} bytes, but its "
                                f"message has {end - pos} left (it ends at byte {end})")
            value = data[pos:pos + size]
            pos += size
        elif wire_type == FIXED32:
            value, pos = data[pos:pos + 4], pos + 4
        elif wire_type == FIXED64:
            value, pos = data[pos:pos + 8], pos + 8
        else:
            raise WireError(f"unsupported wire type {wire_type} for field {number} at byte {key_at}")
        if pos > end:
            raise WireError(f"field {number} at byte {key_at} runs past the end of its message ({end})")
        yield number, wire_type, value


def write_varint(value):
    """Encode a non-negative int (or a negative int64 as protobuf does) as a varint."""
    if value < 0:
        value += 1 << 64
    out = bytearray()
    while True:
        low = value & 0x7F
        value >>= 7
        if value:
            out.append(low | 0x80)
        else:
            out.append(low)
            return bytes(out)


def key(number, wire_type):
    return write_varint((number << 3) | wire_type)


def length_field(number, payload):
    """A length-delimited field: a string, a sub-message or a packed array."""
    return key(number, LENGTH) + write_varint(len(payload)) + bytes(payload)


def varint_field(number, value):
    return key(number, VARINT) + write_varint(value)


def packed_varints(payload):
    """Decode a packed repeated int field."""
    values, pos = [], 0
    while pos < len(payload):
        value, pos = read_varint(payload, pos)
        values.append(value)
    return values


def fixed32_float(raw):
    return struct.unpack("<f", raw)[0]


def fixed64_double(raw):
    return struct.unpack("<d", raw)[0]
