"""Text edits that make a variant of a net spec: Concat bottoms in another order, the CRL
release's signed error. Like `crl.proto.narrow`, each edit is made in the text at the
positions the parser recorded, so comments and layout survive.
"""

from crl.proto.message import Message
from crl.proto.text_format import parse_text


def layer_messages(message: Message):
    """The `layer { }` (or legacy `layers { }`) messages of a parsed net, in file order."""
    return [entry for entry in message if entry.name in ("layer", "layers")
            and isinstance(entry.value, Message)]


def concat_bottoms(text: str, filename: str = "<string>") -> dict:
    """{Concat layer name: [bottom names in order]} of a spec (the last of a repeated name
    wins, as both phases of our specs share their Concats)."""
    found = {}
    for entry in layer_messages(parse_text(text, filename)):
        layer = entry.value
        if layer.get("type") == "Concat":
            found[layer.get("name")] = list(layer.get_all("bottom"))
    return found


def reorder_concats(text: str, orders: dict, filename: str = "<string>") -> str:
    """Spec text -> the same text with the bottoms of each Concat named in `orders`
    ({layer name: [bottoms]}) rewritten in that order; the new order must hold the same
    bottoms."""
    lines = text.splitlines(keepends=True)
    for entry in layer_messages(parse_text(text, filename)):
        layer = entry.value
        name = layer.get("name")
        if layer.get("type") != "Concat" or name not in orders:
            continue
        fields = [f for f in layer if f.name == "bottom"]
        new = list(orders[name])
        if sorted(new) != sorted(f.value for f in fields):
            raise ValueError(f"{filename}:{layer.line}:{layer.col}: Concat '{name}' has bottoms "
                             f"{[f.value for f in fields]}, cannot put them in the order {new}")
        # Right to left within a line, so earlier columns stay valid.
        for field, bottom in sorted(zip(fields, new), key=lambda p: (p[0].line, -p[0].col)):
            line = lines[field.line - 1]
            start = line.index('"', field.col - 1)
            end = line.index('"', start + 1)
            lines[field.line - 1] = f'{line[:start]}"{bottom}"{line[end + 1:]}'
    return "".join(lines)


def signed_error(text: str, filename: str = "<string>") -> str:
    """DispResNet / DispNetS text -> the CRL release's variant: err = left - left_s, signed.

    Drops the AbsVal layer that works on `err` in place (the paper's |left - left_s|);
    nothing else changes, so the weights of one variant fit the other.
    """
    lines = text.splitlines(keepends=True)
    targets = [entry for entry in layer_messages(parse_text(text, filename))
               if entry.value.get("type") == "AbsVal" and entry.value.get_all("bottom") == ["err"]]
    if len(targets) != 1:
        raise ValueError(f"{filename}: expected one AbsVal layer on 'err' (a DispResNet or "
                         f"DispNetS spec), found {len(targets)}")
    first, last = _block_lines(lines, targets[0].line - 1)
    while last + 1 < len(lines) and not lines[last + 1].strip():
        last += 1  # the blank line after the block goes with it
    return "".join(lines[:first] + lines[last + 1:])


def _block_lines(lines, first):
    """(first, last) line indices of the brace block that starts on line index `first`."""
    depth = 0
    for index in range(first, len(lines)):
        code = lines[index].split("#", 1)[0]
        depth += code.count("{") - code.count("}")
        if depth == 0 and "}" in code:
            return first, index
    raise ValueError(f"unbalanced braces from line {first + 1}")
