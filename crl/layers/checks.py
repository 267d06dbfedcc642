"""Argument checks shared by the adapters; each failure is a ProtoTextError at the layer."""

import math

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
