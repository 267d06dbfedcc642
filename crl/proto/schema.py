"""Typed views of generic Messages: field schemas, validation, and defaults.

A `MessageSchema` lists the fields a protobuf message may hold (type, repeated, default, enum
values), mirroring a `message` block of Caffe's caffe.proto. `validate` checks a parsed Message
against it (unknown field, wrong type, a singular field given twice: all are ProtoTextErrors at
the field's file:line:col) and coerces scalars (an int where a float is expected becomes float).
`ParamBlock` then reads fields by attribute with the schema's defaults.
"""

from dataclasses import dataclass, field
from typing import Optional

from crl.proto.message import Enum, Field, Message

INT, UINT, FLOAT, BOOL, STRING, ENUM, MESSAGE = "int", "uint", "float", "bool", "string", "enum", "message"


@dataclass(frozen=True)
class FieldSpec:
    """One field of a schema. `message` is the nested schema (None for an opaque block)."""

    kind: str
    default: object = None
    repeated: bool = False
    enum_values: tuple = ()
    message: Optional["MessageSchema"] = None


@dataclass
class MessageSchema:
    """A protobuf message type: its name (for errors) and its fields by name."""

    name: str
    fields: dict = field(default_factory=dict)

    def describe_known(self) -> str:
        return ", ".join(sorted(self.fields))


def opt(kind: str, default=None, **extra) -> FieldSpec:
    """An optional (singular) field."""
    return FieldSpec(kind, default, **extra)


def rep(kind: str, **extra) -> FieldSpec:
    """A repeated field (its default is the empty list)."""
    return FieldSpec(kind, None, repeated=True, **extra)


def enum(default, *values, repeated=False) -> FieldSpec:
    """An enum field whose identifiers are `values`."""
    return FieldSpec(ENUM, default, repeated=repeated, enum_values=tuple(values))


def message(schema: Optional[MessageSchema], repeated=False) -> FieldSpec:
    """A nested message field; `schema=None` accepts any content unchecked (a Caffe block we
    parse but never interpret)."""
    return FieldSpec(MESSAGE, None, repeated=repeated, message=schema)


def _show(value) -> str:
    """A value as the prototxt spells it: TRAIN, "conv1", 0.5, or a block."""
    if isinstance(value, Message):
        return "a '{ ... }' block"
    if isinstance(value, Enum):
        return str(value)
    return f'"{value}"' if isinstance(value, str) else repr(value)


def _coerce(entry: Field, spec: FieldSpec, owner: Message, schema: MessageSchema):
    value = entry.value
    where = f"field '{entry.name}' of {schema.name}"
    if spec.kind == MESSAGE:
        if not isinstance(value, Message):
            raise owner.error(f"expected a '{{ ... }}' block for {where}, found {_show(value)}",
                              entry)
        if spec.message is not None:
            validate(value, spec.message)
        return value
    if isinstance(value, Message):
        raise owner.error(f"expected a {spec.kind} value for {where}, found a '{{ ... }}' block", entry)
    if spec.kind in (INT, UINT):
        if isinstance(value, bool) or not isinstance(value, int):
            raise owner.error(f"expected an integer for {where}, found {_show(value)}", entry)
        if spec.kind == UINT and value < 0:
            raise owner.error(f"expected a non-negative integer for {where}, found {value}", entry)
        return value
    if spec.kind == FLOAT:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise owner.error(f"expected a number for {where}, found {_show(value)}", entry)
        return float(value)
    if spec.kind == BOOL:
        if isinstance(value, bool):
            return value
        if isinstance(value, int) and value in (0, 1):
            return bool(value)
        raise owner.error(f"expected true or false for {where}, found {_show(value)}", entry)
    if spec.kind == STRING:
        if not isinstance(value, str) or isinstance(value, Enum):
            raise owner.error(f"expected a quoted string for {where}, found {_show(value)}", entry)
        return value
    if not isinstance(value, Enum) or value not in spec.enum_values:
        raise owner.error(f"expected one of {', '.join(spec.enum_values)} for {where}, "
                          f"found {_show(value)}", entry)
    return value


def validate(msg: Message, schema: MessageSchema) -> Message:
    """Check `msg` against `schema` recursively, coercing scalars in place; returns `msg`."""
    seen = {}
    for entry in msg.fields:
        spec = schema.fields.get(entry.name)
        if spec is None:
            raise msg.error(f"expected a field of {schema.name} ({schema.describe_known()}), "
                            f"found unknown field '{entry.name}'", entry)
        if not spec.repeated and entry.name in seen:
            first = seen[entry.name]
            raise msg.error(f"expected field '{entry.name}' of {schema.name} once, found it "
                            f"again (first at line {first.line}:{first.col})", entry)
        seen[entry.name] = entry
        entry.value = _coerce(entry, spec, msg, schema)
    return msg


class ParamBlock:
    """Attribute access to a validated Message with the schema's defaults.

    `block.kernel_size` is the value (or the default, or [] for an absent repeated field);
    `block.has("pad")` tells whether it was written; `block.error(text, "pad")` locates an error
    at that field (or at the block when the field is absent).
    """

    def __init__(self, msg: Optional[Message], schema: MessageSchema, filename: str = "<string>",
                 line: int = 1, col: int = 1):
        self.message = msg if msg is not None else Message(filename=filename, line=line, col=col)
        self.schema = schema

    def __getattr__(self, name: str):
        if name.startswith("__") or name in ("message", "schema"):
            raise AttributeError(name)  # copy / pickle probe dunders before __init__ has run
        spec = self.schema.fields.get(name)
        if spec is None:
            raise AttributeError(f"{self.schema.name} has no field {name!r}")
        if spec.repeated:
            return self.message.get_all(name)
        value = self.message.get(name)
        if value is None and spec.kind == MESSAGE and spec.message is not None:
            return ParamBlock(None, spec.message, self.message.filename, self.message.line,
                              self.message.col)
        if isinstance(value, Message) and spec.message is not None:
            return ParamBlock(value, spec.message)
        return spec.default if value is None else value

    def has(self, name: str) -> bool:
        return self.message.has(name)

    def error(self, text: str, name: str = None):
        """A ProtoTextError at field `name` if written, else at the block."""
        entry = self.message.field(name, None) if name else None
        return self.message.error(text, entry)
