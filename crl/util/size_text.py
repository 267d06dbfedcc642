"""`HxW` text from a command line (`--size 384x1280`, `--crop 320x768`) -> (H, W).

One parser for every command that takes an image size, so each refuses the same bad
input with the same kind of message: the flag, what was expected and what was found.
"""
import argparse

from crl.util.input_fit import NET_MULTIPLE


class SizeTextError(argparse.ArgumentTypeError, ValueError):
    """Bad `HxW` text. argparse prints an ArgumentTypeError's message as it stands when the
    parser is a `type=`; a caller by hand catches it as the ValueError it also is."""


def parse_size_text(text: str, flag: str | None = "--size", multiple: int = 1,
                    example: str = "384x1280") -> tuple[int, int]:
    """`HxW` (any case of x) -> (H, W), both positive and multiples of `multiple`.

    Raises SizeTextError naming `flag` (unless None), with `example` as a well-formed size.
    """
    prefix = f"{flag}: " if flag else ""
    try:
        height, width = (int(side) for side in text.lower().split("x"))
    except ValueError:
        raise SizeTextError(f"{prefix}expected HxW, e.g. {example}, found {text!r}") from None
    if height <= 0 or width <= 0:
        raise SizeTextError(f"{prefix}expected HxW with positive sides, found {text!r}")
    if height % multiple or width % multiple:
        why = " (the net's six stride-2 levels)" if multiple == NET_MULTIPLE else ""
        raise SizeTextError(f"{prefix}sides must be multiples of {multiple}{why}, "
                            f"found {height}x{width}")
    return height, width


def size_type(multiple: int = 1, example: str = "384x1280"):
    """parse_size_text for argparse's `type=`: the message leaves the flag out, since argparse
    puts `argument --flag:` before it."""
    def parse(text: str) -> tuple[int, int]:
        return parse_size_text(text, None, multiple, example)
    parse.__name__ = "size"  # how argparse names the type in its own messages
    return parse
