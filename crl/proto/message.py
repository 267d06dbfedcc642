"""The generic protobuf-text tree: a Message is an ordered list of Fields.

No schema is needed to read one, so the same tree serves net prototxts and solver prototxts.
Scalar values are Python `int`, `float`, `bool`, `str` (quoted strings) or `Enum` (bare
identifiers such as `TRAIN` or `LINEAR`, a `str` subclass so comparisons with plain strings work).
"""

from dataclasses import dataclass, field
from typing import Iterator, Union

from crl.proto.errors import ProtoTextError


class Enum(str):
    """A bare identifier value (`phase: TRAIN`), kept apart from the quoted string `"TRAIN"`."""

    def __repr__(self) -> str:
        return f"Enum({str.__repr__(self)})"


Scalar = Union[int, float, bool, str]
_MISSING = object()


@dataclass
class Field:
    """One `name: value` or `name { ... }` entry, with the 1-based position of its name."""

    name: str
    value: Union[Scalar, "Message"]
    line: int
    col: int


@dataclass
class Message:
    """An ordered collection of fields; repeated fields simply occur several times.

    `filename`, `line` and `col` locate the message (its opening brace, or 1:1 for a file), so
    errors about a missing field can point at it.
    """

    fields: list[Field] = field(default_factory=list)
    filename: str = "<string>"
    line: int = 1
    col: int = 1

    def get(self, name: str, default=None):
        """The value of field `name`, or `default` when absent.

        When the field occurs several times the last occurrence wins, as in protobuf's merge
        semantics; use `get_all` for repeated fields.
        """
        for entry in reversed(self.fields):
            if entry.name == name:
                return entry.value
        return default

    def get_all(self, name: str) -> list:
        """The values of every occurrence of field `name`, in file order (empty if absent)."""
        return [entry.value for entry in self.fields if entry.name == name]

    def has(self, name: str) -> bool:
        """Whether field `name` occurs at least once."""
        return any(entry.name == name for entry in self.fields)

    def field(self, name: str, default=_MISSING) -> Field:
        """The last Field named `name` (with its position); raises ProtoTextError when absent."""
        for entry in reversed(self.fields):
            if entry.name == name:
                return entry
        if default is not _MISSING:
            return default
        raise self.error(f"expected field '{name}', found none")

    def require(self, name: str):
        """The value of field `name`; raises ProtoTextError at this message when it is absent."""
        return self.field(name).value

    def error(self, message: str, at: Field = None) -> ProtoTextError:
        """A ProtoTextError located at field `at`, or at this message when `at` is None."""
        line, col = (at.line, at.col) if at is not None else (self.line, self.col)
        return ProtoTextError(self.filename, line, col, message)

    def names(self) -> list[str]:
        """The distinct field names, in order of first occurrence."""
        return list(dict.fromkeys(entry.name for entry in self.fields))

    def __iter__(self) -> Iterator[Field]:
        return iter(self.fields)

    def __len__(self) -> int:
        return len(self.fields)

    def to_dict(self) -> dict:
        """Plain nested dicts; a field that occurs more than once becomes a list."""
        result = {}
        for name in self.names():
            values = [v.to_dict() if isinstance(v, Message) else v for v in self.get_all(name)]
            result[name] = values[0] if len(values) == 1 else values
        return result
