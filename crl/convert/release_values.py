"""What a blob holds, in a form two nets can be compared by: a release's deploy and our spec.

`Value.key` names the quantity independently of how each net computes or names it (an input
image, a learned layer's output under our layer name, a correlation, a warp, a weighted sum of
such); `coeff` is the factor by which the blob holds it relative to our convention (-1 where
the release carries d <= 0, 255 for an image the release reads in 0-255); `bgr` says the
colour channels are reversed; `absolute` that an AbsVal was passed; `means` the
DataAugmentation layers whose stored mean was subtracted on the way.
"""

from dataclasses import dataclass, field

from crl.convert.release_graph import DATA_TYPES, ReleaseGraph, eltwise_coeffs

WARP_TYPES = ("Warp", "Remap")


@dataclass
class Value:
    key: tuple
    coeff: float = 1.0
    bgr: bool = False
    absolute: bool = False
    means: list = field(default_factory=list)


@dataclass
class Roots:
    """How one net names the roots of its values.

    learned: {layer name: (our stage-qualified layer name, sign of its outputs relative to ours)}
    inputs:  {input blob: Value it holds} (images, or a stage-1 disparity fed to stage 2)
    """

    learned: dict
    inputs: dict


class ValueTracer:
    def __init__(self, graph: ReleaseGraph, roots: Roots):
        self.graph, self.roots = graph, roots

    def value(self, blob: str, before: int) -> Value:
        """The Value of `blob` as the layer at position `before` reads it."""
        trace = self.graph.trace(blob, before)
        root = trace.root
        if root.name in self.roots.learned:
            name, sign = self.roots.learned[root.name]
            value = Value(("learned", name, root.tops.index(trace.top)), sign)
        elif trace.top in self.roots.inputs and root.type in DATA_TYPES:
            base = self.roots.inputs[trace.top]
            value = Value(base.key, base.coeff, base.bgr)
        elif root.type == "Correlation1D":
            value = Value(("corr",) + tuple(self.value(b, root.index).key for b in root.bottoms))
        elif root.type in WARP_TYPES:
            image = self.value(root.bottoms[0], root.index)
            value = Value(("warp", image.key), image.coeff, image.bgr, means=image.means)
        elif root.type == "Eltwise" and len(root.bottoms) > 1:
            value = self._sum(root)
        else:
            value = Value(("layer", root.type, root.name))
        value.coeff *= trace.factor
        value.means = value.means + trace.means
        if trace.absolute:
            value.coeff, value.absolute = abs(value.coeff), True
        return value

    def _sum(self, layer) -> Value:
        """sum_i c_i x_i, keyed by the terms' keys with their weights normalised by the first
        term's (in key order), so that proportional sums share a key."""
        terms = [self.value(b, layer.index) for b in layer.bottoms]
        weights = [c * t.coeff for c, t in zip(eltwise_coeffs(layer), terms)]
        order = sorted(range(len(terms)), key=lambda i: repr(terms[i].key))
        scale = weights[order[0]]
        key = ("sum",) + tuple((terms[i].key, round(weights[i] / scale, 6)) for i in order)
        bgr = {t.bgr for t in terms}
        if len(bgr) > 1:
            raise ValueError(f"layer '{layer.name}' adds colour images to other blobs")
        means = [m for t in terms for m in t.means]
        return Value(key, scale, bgr.pop(), means=means)


def concat_parts(tracer: ValueTracer, blob: str, before: int):
    """(Values of the Concat's bottoms, the Concat layer) if `blob` is (traced to) a Concat,
    else ([its Value], None)."""
    trace = tracer.graph.trace(blob, before)
    if trace.root.type == "Concat" and trace.factor == 1.0 and not trace.means:
        return [tracer.value(b, trace.root.index) for b in trace.root.bottoms], trace.root
    return [tracer.value(blob, before)], None
