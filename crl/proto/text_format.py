"""Recursive-descent parser for the protobuf text format (what Caffe prototxts are written in).

Grammar, as protobuf's TextFormat accepts it:
    message := { field [',' | ';'] }
    field   := name ':' scalar | name ':' '[' scalar {',' scalar} ']'
             | name [':'] ( '{' message '}' | '<' message '>' ) | name [':'] '[' messages ']'
Adjacent quoted strings concatenate ("a" "b" is "ab"), as in protobuf.
"""

import math
from pathlib import Path

from crl.proto.errors import ProtoTextError
from crl.proto.message import Enum, Field, Message
from crl.proto.tokenizer import EOF, IDENT, NUMBER, PUNCT, STRING, Token, tokenize, unescape

_CLOSERS = {"{": "}", "<": ">"}
_BOOLEANS = {"true": True, "True": True, "t": True, "false": False, "False": False, "f": False}
_FLOAT_WORDS = {"inf": math.inf, "infinity": math.inf, "nan": math.nan}


class _Parser:
    def __init__(self, text: str, filename: str):
        self.filename = filename
        self.tokens = tokenize(text, filename)
        self.pos = 0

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
        """Fields up to `closer` ('}' / '>', or EOF for the top level)."""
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
    return parse_text(path.read_text(encoding="utf-8"), str(path))
