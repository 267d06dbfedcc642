"""Recursive-descent parser for the protobuf text format (what Caffe prototxts are written in).

Grammar, as protobuf's TextFormat accepts it:
    message := { field [',' | ';'] }
    field   := name ':' scalar | name ':' '[' scalar {',' scalar} ']'
             | name [':'] ( '{' message '}' | '<' message '>' ) | name [':'] '[' messages ']'
Adjacent quoted strings concatenate ("a" "b" is "ab"), as in protobuf.

Messages nest at most MAX_DEPTH deep, the default recursion limit of protobuf's parsers
(CodedInputStream::kDefaultRecursionLimit); Caffe's prototxts nest four deep. Deeper text is
refused at the brace that crosses the limit, rather than by a RecursionError.
"""

import math
import os
import re
from pathlib import Path

from crl.proto import tokenizer
from crl.proto.errors import ProtoTextError
from crl.proto.message import Enum, Field, Message
from crl.proto.tokenizer import EOF, IDENT, NUMBER, PUNCT, STRING, Token, tokenize, unescape

_CLOSERS = {"{": "}", "<": ">"}
_BOOLEANS = {"true": True, "True": True, "t": True, "false": False, "False": False, "f": False}
_FLOAT_WORDS = {"inf": math.inf, "infinity": math.inf, "nan": math.nan}
# Every prototxt field is `name: value` or `name { ... }`, so text without a newline or a
# brace starts with a field name and a colon.
_LEADING_FIELD = re.compile(r"\s*[A-Za-z_][A-Za-z0-9_]*\s*:")
MAX_DEPTH = 100


class _Parser:
    def __init__(self, text: str, filename: str):
        self.filename = filename
        self.tokens = tokenize(text, filename)
        self.pos = 0
        self.depth = 0

    @property
    def peek(self) -> Token:
        return self.tokens[self.pos]

    def advance(self) -> Token:
        token = self.tokens[self.pos]
        self.pos += 1
        return token

    def error(self, token: Token, expected: str) -> ProtoTextError:
        return ProtoTextError(self.filename, token.line, token.col,
                              f"expected {expected}, found {token.describe()}")

    def at(self, text: str) -> bool:
        return self.peek.kind == PUNCT and self.peek.text == text

    def expect(self, text: str, expected: str = None) -> Token:
        if not self.at(text):
            raise self.error(self.peek, expected or f"'{text}'")
        return self.advance()

    def parse_message(self, closer: str, start: Token) -> Message:
        """Fields up to `closer` ('}' / '>', or EOF for the top level), `start` its opener."""
        if start is None:
            return self.parse_fields(closer, start)
        if self.depth == MAX_DEPTH:
            raise ProtoTextError(self.filename, start.line, start.col,
                                 f"expected messages nested at most {MAX_DEPTH} deep, found deeper")
        self.depth += 1
        message = self.parse_fields(closer, start)
        self.depth -= 1
        return message

    def parse_fields(self, closer: str, start: Token) -> Message:
        line, col = (start.line, start.col) if start else (1, 1)
        message = Message(filename=self.filename, line=line, col=col)
        while True:
            token = self.peek
            if closer == EOF and token.kind == EOF:
                return message
            if closer != EOF and self.at(closer):
                self.advance()
                return message
            if token.kind != IDENT or token.text.startswith("-"):
                expected = "a field name" + ("" if closer == EOF else f" or '{closer}'")
                raise self.error(token, expected)
            self.advance()
            self.parse_field_value(token, message)
            if self.at(",") or self.at(";"):
                self.advance()

    def parse_field_value(self, name: Token, message: Message) -> None:
        has_colon = self.at(":")
        if has_colon:
            self.advance()
        if self.peek.kind == PUNCT and self.peek.text in _CLOSERS:
            opener = self.advance()
            value = self.parse_message(_CLOSERS[opener.text], opener)
            message.fields.append(Field(name.text, value, name.line, name.col))
            return
        if self.at("["):
            self.parse_list(name, message)
            return
        if not has_colon:
            raise self.error(self.peek, f"':' or '{{' after field '{name.text}'")
        message.fields.append(Field(name.text, self.parse_scalar(), name.line, name.col))

    def parse_list(self, name: Token, message: Message) -> None:
        """`name: [v1, v2]` or `name [{...}, {...}]`: one Field per element, as if repeated."""
        self.advance()
        if self.at("]"):
            self.advance()
            return
        while True:
            if self.peek.kind == PUNCT and self.peek.text in _CLOSERS:
                opener = self.advance()
                value = self.parse_message(_CLOSERS[opener.text], opener)
            else:
                value = self.parse_scalar()
            message.fields.append(Field(name.text, value, name.line, name.col))
            if self.at("]"):
                self.advance()
                return
            self.expect(",", "',' or ']'")

    def parse_scalar(self):
        token = self.peek
        if token.kind == NUMBER:
            self.advance()
            return _number(token.text)
        if token.kind == STRING:
            parts = []
            while self.peek.kind == STRING:
                parts.append(unescape(self.advance(), self.filename))
            return "".join(parts)
        if token.kind == IDENT:
            self.advance()
            return _identifier(token.text)
        raise self.error(token, "a value (number, string or identifier)")


def _number(text: str):
    body = text.rstrip("fF") if "x" not in text.lower() else text
    if body.lower().lstrip("-").startswith("0x"):
        return int(body, 16)
    if any(c in body for c in ".eE") or body != text:
        return float(body)
    return int(body)


def _identifier(text: str):
    if text in _BOOLEANS:
        return _BOOLEANS[text]
    word = text.lstrip("-").lower()
    if word in _FLOAT_WORDS:
        return -_FLOAT_WORDS[word] if text.startswith("-") else _FLOAT_WORDS[word]
    return Enum(text)


def parse_text(text: str, filename: str = "<string>") -> Message:
    """Parse protobuf text `text` into a Message; errors name `filename:line:col`."""
    return _Parser(text, filename).parse_message(EOF, None)


def parse_file(path) -> Message:
    """Parse the prototxt file at `path` (errors name the path as given)."""
    path = Path(path)
    return parse_text(read_prototxt(path), str(path))


def read_prototxt(path: Path) -> str:
    """The UTF-8 text of `path`, newlines made "\\n" (as read_text does); reads no more than
    tokenizer.MAX_PROTOTXT_BYTES + 1 bytes, so that a huge file is refused unread."""
    limit = tokenizer.MAX_PROTOTXT_BYTES
    with open(path, "rb") as handle:
        data = handle.read(limit + 1)
    if len(data) > limit:
        allowed = data[:limit].decode("utf-8", errors="replace")
        raise tokenizer.over_the_limit(allowed, len(allowed), str(path), unit="bytes")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        valid = data[:error.start].decode("utf-8")
        line, col = tokenizer.line_col(valid, len(valid))
        raise ProtoTextError(str(path), line, col, f"expected UTF-8 text, found byte "
                                                   f"0x{data[error.start]:02x}") from None
    return text.replace("\r\n", "\n").replace("\r", "\n")


def prototxt_path(source):
    """The file a prototxt source names, or None when the source is prototxt text itself.

    The one rule, for every API that takes "a path or text": a Path is a path; a str is a path
    when it names an existing file, else prototxt text when it holds a newline or a brace or
    starts with `field:` (`name: "x"`), else a path. A path with no file behind it raises
    FileNotFoundError naming it (not a parse error), and so does a folder.
    """
    if isinstance(source, str):
        if not source.strip():
            raise ValueError("expected a prototxt path or prototxt text, found an empty string")
        if not os.path.isfile(source) and ("\n" in source or "{" in source
                                           or _LEADING_FIELD.match(source)):
            return None
    elif not isinstance(source, os.PathLike):
        raise TypeError(f"expected a prototxt path or text, found {type(source).__name__}")
    path = Path(source)
    if not path.is_file():
        what = "a folder, not a prototxt file" if path.is_dir() else "no such prototxt file"
        raise FileNotFoundError(f"{path}: {what}")
    return path
