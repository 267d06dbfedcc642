"""Lexer for the protobuf text format as Caffe prototxt files use it.

Tokens: identifiers (field names, enum values, true/false), numbers (ints, hex ints, floats
such as `1e-4`, `.5`, `-0.5`, `1.0f`), quoted strings (single or double quotes, C escapes),
and the punctuation `{ } < > [ ] : , ;`. `#` starts a comment that runs to the end of the line.

A text longer than MAX_PROTOTXT_BYTES is refused where it crosses the limit: its tokens and
fields take up to two hundred times its size in memory, so the limit is what bounds a hostile
file's cost (a 1 GB line included), while the largest net prototxt here is 21 KB.
"""

import re
from dataclasses import dataclass

from crl.proto.errors import ProtoTextError

IDENT, NUMBER, STRING, PUNCT, EOF = "identifier", "number", "string", "punctuation", "end of file"

MAX_PROTOTXT_BYTES = 1 << 20

_TOKEN_RE = re.compile(
    r"""
    (?P<space>[ \t\r\f\v]+)
  | (?P<newline>\n)
  | (?P<comment>\#[^\n]*)
  | (?P<number>-?(?:0[xX][0-9a-fA-F]+|(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?[fF]?)(?![A-Za-z_0-9.]))
  | (?P<ident>-?[A-Za-z_][A-Za-z_0-9]*)
  | (?P<string>"(?:[^"\\\n]|\\.)*"|'(?:[^'\\\n]|\\.)*')
  | (?P<punct>[{}<>\[\]:,;])
    """,
    re.VERBOSE,
)

_SIMPLE_ESCAPES = {
    "n": "\n", "t": "\t", "r": "\r", "a": "\a", "b": "\b", "f": "\f", "v": "\v",
    "\\": "\\", "'": "'", '"': '"', "?": "?",
}
_ESCAPE_RE = re.compile(r"\\(x[0-9a-fA-F]{1,2}|[0-7]{1,3}|.)")


@dataclass(frozen=True, slots=True)
class Token:
    """One lexeme: its kind (IDENT, NUMBER, STRING, PUNCT or EOF), source text and position."""

    kind: str
    text: str
    line: int
    col: int

    def describe(self) -> str:
        """How an error message names this token: `'}'`, `identifier 'conv1'`, `end of file`."""
        if self.kind == EOF:
            return EOF
        if self.kind == PUNCT:
            return f"'{self.text}'"
        return f"{self.kind} {self.text}" if self.kind == STRING else f"{self.kind} '{self.text}'"


def unescape(token: Token, filename: str) -> str:
    """The value of a quoted string token, with C escapes (`\\n`, `\\x41`, `\\101`) decoded."""
    body = token.text[1:-1]

    def replace(match: re.Match) -> str:
        code = match.group(1)
        if code[0] == "x":
            return chr(int(code[1:], 16))
        if code[0] in "01234567":
            return chr(int(code, 8))
        if code in _SIMPLE_ESCAPES:
            return _SIMPLE_ESCAPES[code]
        offset = match.start() + 1  # +1 for the opening quote
        raise ProtoTextError(filename, token.line, token.col + offset,
                             f"expected a valid escape sequence, found '\\{code}'")

    return _ESCAPE_RE.sub(replace, body)


def line_col(text: str, offset: int) -> tuple[int, int]:
    """The 1-based line and column of character `offset` of `text`."""
    line_start = text.rfind("\n", 0, offset) + 1
    return text.count("\n", 0, offset) + 1, offset - line_start + 1


def over_the_limit(text: str, offset: int, filename: str,
                   unit: str = "characters") -> ProtoTextError:
    """The error for a text longer than MAX_PROTOTXT_BYTES, at `offset`: its first character
    past the limit."""
    line, col = line_col(text, offset)
    return ProtoTextError(filename, line, col, f"expected a prototxt of at most "
                                               f"{MAX_PROTOTXT_BYTES} {unit}, found more")


def tokenize(text: str, filename: str = "<string>") -> list[Token]:
    """Split `text` into tokens, ending with one EOF token; raises ProtoTextError on a bad
    character or a text longer than MAX_PROTOTXT_BYTES characters."""
    if len(text) > MAX_PROTOTXT_BYTES:
        raise over_the_limit(text, MAX_PROTOTXT_BYTES, filename)
    tokens = []
    line, line_start, pos = 1, 0, 0
    while pos < len(text):
        match = _TOKEN_RE.match(text, pos)
        col = pos - line_start + 1
        if match is None:
            found = text[pos]
            what = "an unterminated string" if found in "\"'" else f"'{found}'"
            raise ProtoTextError(filename, line, col, f"expected a token, found {what}")
        kind = match.lastgroup
        if kind == "newline":
            line, line_start = line + 1, match.end()
        elif kind in ("number", "ident", "string", "punct"):
            token_kind = {"number": NUMBER, "ident": IDENT, "string": STRING, "punct": PUNCT}[kind]
            tokens.append(Token(token_kind, match.group(), line, col))
        pos = match.end()
    tokens.append(Token(EOF, "", line, pos - line_start + 1))
    return tokens
