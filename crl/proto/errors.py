"""The one error type of the prototxt front end, formatted `file:line:col: message`."""


class ProtoTextError(ValueError):
    """A malformed or invalid prototxt, located by file, line and column (both 1-based).

    The message reads `file:line:col: expected X, found Y` (the form compilers use), so an
    editor can jump to it.
    """

    def __init__(self, filename: str, line: int, col: int, message: str):
        self.filename = filename
        self.line = line
        self.col = col
        self.message = message
        super().__init__(f"{filename}:{line}:{col}: {message}")
