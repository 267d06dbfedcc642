"""Argument checks shared by the adapters; each failure is a ProtoTextError at the layer."""

import math
import os

from crl.proto import LayerSpec


UNBOUNDED = math.inf


def expect_bottoms(layer: LayerSpec, shapes: list, low: int, high=None) -> None:
    """Between `low` and `high` bottoms (`high` defaults to `low`; UNBOUNDED: no limit), all
    4-D (N x C x H x W)."""
    high = low if high is None else high
    count = len(shapes)
    if not low <= count <= high:
        wanted = (str(low) if low == high else f"at least {low}" if high == UNBOUNDED
                  else f"{low} to {high}")
        raise layer.error(f"expected {wanted} bottom(s), found {count}", "bottom")
    for name, shape in zip(layer.bottoms, shapes):
        if len(shape) != 4:
            raise layer.error(f"expected bottom '{name}' to be N x C x H x W, found shape "
                              f"{tuple(shape)}", "bottom")


def expect_tops(layer: LayerSpec, count: int) -> None:
    """Exactly `count` tops."""
    if len(layer.tops) != count:
        raise layer.error(f"expected {count} top(s), found {len(layer.tops)}", "top")


def expect_same_shapes(layer: LayerSpec, shapes: list, what: str = "all bottoms") -> None:
    """Every bottom has the same shape."""
    if any(tuple(shape) != tuple(shapes[0]) for shape in shapes):
        listing = ", ".join(f"'{n}' {tuple(s)}" for n, s in zip(layer.bottoms, shapes))
        raise layer.error(f"expected {what} to have the same shape, found {listing}", "bottom")


def expect_block_value(layer: LayerSpec, block, name: str, ok: bool, expected: str) -> None:
    """Raise at field `name` of a parameter block when `ok` is false."""
    if not ok:
        raise block.error(f"layer '{layer.name}' ({layer.type}): expected {name} {expected}, "
                          f"found {getattr(block, name)!r}", name)


def expect_at_least(layer: LayerSpec, block, names, low: int = 1) -> None:
    """Each written value of the fields `names` (single or repeated) is at least `low`."""
    for name in names:
        value = getattr(block, name)
        values = value if isinstance(value, list) else [value]
        if any(v is not None and v < low for v in values):
            shown = values[0] if len(values) == 1 else values
            raise block.error(f"layer '{layer.name}' ({layer.type}): expected {name} of at least "
                              f"{low}, found {shown}", name)


BYTES_PER_PARAMETER = 4  # float32


def memory_bytes() -> int:
    """This machine's physical memory: the most a net's parameters may take."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def human_bytes(count: float) -> str:
    """1536 -> '1.5 KiB'; plain bytes below 1 KiB."""
    if count < 1024:
        return f"{int(count)} bytes"
    for unit in ("KiB", "MiB", "GiB", "TiB"):
        count /= 1024
        if count < 1024 or unit == "TiB":
            return f"{count:.1f} {unit}"


def expect_parameters_fit(layer: LayerSpec, block, name: str, shape: tuple) -> None:
    """Refuse, before allocating, a parameter blob of `shape` that would not fit in memory;
    the error points at field `name` of `block`, the value most likely mistyped."""
    count = math.prod(shape)
    budget = memory_bytes()
    if count * BYTES_PER_PARAMETER > budget:
        dims = " x ".join(str(d) for d in shape)
        value = getattr(block, name)
        value = value[0] if isinstance(value, list) and len(value) == 1 else value
        raise block.error(f"layer '{layer.name}' ({layer.type}): expected parameters that fit in "
                          f"memory ({human_bytes(budget)} here), found a {dims} weight "
                          f"({human_bytes(count * BYTES_PER_PARAMETER)}) from {name} {value}", name)
