"""Layers that route blobs: Input, Concat, Slice, Silence."""

import torch
import torch.nn as nn

from crl.layers.checks import UNBOUNDED, expect_bottoms, expect_tops
from crl.layers.registry import LAYERS, Built
from crl.proto import LayerSpec


class Concat(nn.Module):
    """Caffe Concat: bottoms joined along `axis` (1 = channels).

    `feeds_convolutions_only` (set by the builder when every reader of the top is a
    convolution) makes it join in the autocast type inside an autocast region. Autocast
    promotes a join of bfloat16 and float32 blobs (a deconvolution's output beside the
    images or a correlation) to float32, and the next convolution casts it straight back:
    two full copies of the widest blobs per pass. Cast first, the values are the same bits
    (the convolution would round them alike) and the gradients too.
    """

    def __init__(self, axis: int):
        super().__init__()
        self.axis = axis
        self.feeds_convolutions_only = False

    def forward(self, *bottoms: torch.Tensor) -> torch.Tensor:
        device = bottoms[0].device.type
        if self.feeds_convolutions_only and torch.is_autocast_enabled(device):
            dtype = torch.get_autocast_dtype(device)
            bottoms = [b.to(dtype) if b.is_floating_point() else b for b in bottoms]
        return torch.cat(bottoms, self.axis)

    def extra_repr(self) -> str:
        return f"axis={self.axis}"


class Slice(nn.Module):
    """Caffe Slice: one bottom cut along `axis` into pieces of the given sizes."""

    def __init__(self, axis: int, sizes: tuple):
        super().__init__()
        self.axis, self.sizes = axis, tuple(sizes)

    def forward(self, x: torch.Tensor) -> torch.Tensor | tuple[torch.Tensor, ...]:
        pieces = torch.split(x, self.sizes, self.axis)
        return pieces[0] if len(pieces) == 1 else pieces

    def extra_repr(self) -> str:
        return f"axis={self.axis}, sizes={self.sizes}"


class Silence(nn.Module):
    """Caffe Silence: consumes its bottoms (so they are not net outputs), produces nothing."""

    def forward(self, *bottoms: torch.Tensor) -> tuple:
        return ()


def _axis(layer, block, name: str, ndim: int) -> int:
    axis = getattr(block, name)
    if not -ndim <= axis < ndim:
        raise block.error(f"layer '{layer.name}': expected {name} in [{-ndim}, {ndim - 1}], "
                          f"found {axis}", name)
    return axis % ndim


@LAYERS.register("Input")
def build_input(layer: LayerSpec, bottom_shapes: list) -> Built:
    """Caffe Input (input_param.shape: one shape for all tops, or one per top). The net feeds
    these tops from its caller; the shapes are only defaults for shape inference."""
    if bottom_shapes:
        raise layer.error(f"expected no bottoms, found {len(bottom_shapes)}", "bottom")
    shapes = [tuple(shape.get_all("dim")) for shape in layer.block("input_param").shape]
    for shape in layer.block("input_param").shape:
        for entry in shape:
            if entry.value < 1:
                raise shape.error(f"layer '{layer.name}' (Input): expected dimensions of at "
                                  f"least 1, found {entry.value}", entry)
    if len(shapes) not in (0, 1, len(layer.tops)):
        raise layer.error(f"expected 1 or {len(layer.tops)} input_param shapes (one per top), "
                          f"found {len(shapes)}", "input_param")
    if len(shapes) == 1:
        shapes = shapes * len(layer.tops)
    return Built(None, shapes or [None] * len(layer.tops))


@LAYERS.register("Concat")
def build_concat(layer: LayerSpec, bottom_shapes: list) -> Built:
    """Caffe Concat (concat_param.axis, or the legacy concat_dim)."""
    expect_bottoms(layer, bottom_shapes, 1, UNBOUNDED)
    expect_tops(layer, 1)
    block = layer.block("concat_param")
    axis = block.concat_dim if block.has("concat_dim") else _axis(layer, block, "axis", 4)
    first = bottom_shapes[0]
    for name, shape in zip(layer.bottoms, bottom_shapes):
        if any(a != b for i, (a, b) in enumerate(zip(shape, first)) if i != axis):
            listing = ", ".join(f"'{n}' {tuple(s)}" for n, s in zip(layer.bottoms, bottom_shapes))
            raise layer.error(f"expected bottoms equal in all axes but {axis}, found {listing}",
                              "bottom")
    top = list(first)
    top[axis] = sum(shape[axis] for shape in bottom_shapes)
    return Built(Concat(axis), [tuple(top)])


@LAYERS.register("Slice")
def build_slice(layer: LayerSpec, bottom_shapes: list) -> Built:
    """Caffe Slice (slice_param: axis, slice_point; equal pieces when no slice_point)."""
    expect_bottoms(layer, bottom_shapes, 1)
    block = layer.block("slice_param")
    axis = block.slice_dim if block.has("slice_dim") else _axis(layer, block, "axis", 4)
    size = bottom_shapes[0][axis]
    points = block.slice_point
    if points:
        if len(points) != len(layer.tops) - 1:
            raise block.error(f"layer '{layer.name}': expected {len(layer.tops) - 1} slice_point "
                              f"(tops - 1), found {len(points)}", "slice_point")
        bounds = [0, *points, size]
        if any(a >= b for a, b in zip(bounds, bounds[1:])):
            raise block.error(f"layer '{layer.name}': expected increasing slice_point inside "
                              f"(0, {size}), found {points}", "slice_point")
        sizes = [b - a for a, b in zip(bounds, bounds[1:])]
    else:
        if size % len(layer.tops):
            raise layer.error(f"expected axis {axis} ({size}) to split evenly into "
                              f"{len(layer.tops)} tops", "top")
        sizes = [size // len(layer.tops)] * len(layer.tops)
    tops = []
    for piece in sizes:
        shape = list(bottom_shapes[0])
        shape[axis] = piece
        tops.append(tuple(shape))
    return Built(Slice(axis, sizes), tops)


@LAYERS.register("Silence")
def build_silence(layer: LayerSpec, bottom_shapes: list) -> Built:
    """Caffe Silence: no tops."""
    expect_tops(layer, 0)
    return Built(Silence(), [])
