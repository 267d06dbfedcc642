"""Reduced-width copies of net specs: every num_output > 1 divided by a factor.

The one-channel layers (disparity predictions, residuals, their upsampling deconvolutions)
keep one channel, and the cost volume keeps its displacements, so the result is the same
architecture, layer for layer and blob for blob, with thinner feature maps; Concat channel
counts follow by shape inference. The edit is made in the text, so comments and layout
survive.
"""

import re

from crl.proto.message import Message
from crl.proto.text_format import parse_text

NUM_OUTPUT = re.compile(r"num_output\s*:\s*(\d+)")


def num_output_fields(message):
    """Every num_output Field in the tree, depth first."""
    for entry in message:
        if entry.name == "num_output":
            yield entry
        elif isinstance(entry.value, Message):
            yield from num_output_fields(entry.value)


def narrowed_width(width, divide, min_channels=1):
    """`width` / `divide`, but not below `min_channels` (nor above `width`): a floor keeps the
    thin full-resolution layers (16 and 32 channels at full width) from becoming 2 or 4."""
    return max(int(width // divide), min(width, min_channels))


def narrow(text, divide, filename="<string>", min_channels=1):
    """Spec text -> the same text with num_output > 1 divided by `divide` (exactly), each at
    least `min_channels`."""
    lines = text.splitlines(keepends=True)
    for entry in sorted(num_output_fields(parse_text(text, filename)),
                        key=lambda f: (f.line, -f.col)):
        if entry.value <= 1:
            continue
        if entry.value % divide:
            what = (f"divisible by {divide}" if divide == int(divide)
                    else f"a whole number of channels at {1 / divide} width")
            raise ValueError(f"{filename}:{entry.line}:{entry.col}: num_output {entry.value} is not {what}")
        line, start = lines[entry.line - 1], entry.col - 1
        match = NUM_OUTPUT.match(line, start)
        new = f"num_output: {narrowed_width(entry.value, divide, min_channels)}"
        lines[entry.line - 1] = line[:start] + new + line[match.end():]
    return "".join(lines)
