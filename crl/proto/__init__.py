"""Torch-free Caffe prototxt front end: protobuf text parsing and typed net specs.

`parse_text` / `parse_file` give a generic Message tree (any prototxt, nets and solvers alike);
`parse_net` validates a net prototxt against caffe.proto's schemas and yields a NetSpec.
"""

from crl.proto.errors import ProtoTextError
from crl.proto.message import Enum, Field, Message
from crl.proto.net_spec import LayerSpec, NetSpec, ParamSpec, StateRule, parse_net
from crl.proto.schema import MessageSchema, ParamBlock, validate
from crl.proto.text_format import parse_file, parse_text, prototxt_path

__all__ = [
    "Enum", "Field", "LayerSpec", "Message", "MessageSchema", "NetSpec", "ParamBlock", "ParamSpec",
    "ProtoTextError", "StateRule", "parse_file", "parse_net", "parse_text", "prototxt_path",
    "validate",
]
