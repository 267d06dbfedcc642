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
            value = Value(("warp", image.key, self._shift(root)), image.coeff, image.bgr,
                          means=image.means)
        elif root.type == "Eltwise" and len(root.bottoms) > 1:
            value = self._sum(root)
        else:
            value = Value(("layer", root.type, root.name))
        value.coeff *= trace.factor
        value.means = value.means + trace.means
        if trace.absolute:
            value.coeff, value.absolute = abs(value.coeff), True
        return value

    def _shift(self, layer):
        """(key, w): a warp samples each row at x + w q, q the quantity `key` names in our
        convention (a blob holds coeff q).
        Warp samples at x - d. Remap samples at its coordinates, which must be a pixel-grid
        input plus the concat (horizontal shift, vertical-shift input) that the CRL release
        builds (coord_map = (d, zero) + coord_canon)."""
        if layer.type == "Warp":
            disparity = self.value(layer.bottoms[1], layer.index)
            return disparity.key, round(-disparity.coeff, 6)
        where = f"{self.graph.filename}: Remap '{layer.name}'"
        coords = self.graph.trace(layer.bottoms[1], layer.index)
        sum_layer = coords.root
        if sum_layer.type != "Eltwise" or len(sum_layer.bottoms) != 2:
            raise ValueError(f"{where}: expected its coordinates to be an Eltwise SUM of a pixel "
                             f"grid and a displacement, found {sum_layer.type} '{sum_layer.name}'")
        parts = [self.graph.trace(b, sum_layer.index) for b in sum_layer.bottoms]
        coeffs = [coords.factor * c * p.factor for c, p in zip(eltwise_coeffs(sum_layer), parts)]
        kinds = ["grid" if p.root.type in DATA_TYPES else p.root.type for p in parts]
        if sorted(kinds) != ["Concat", "grid"]:
            raise ValueError(f"{where}: expected its coordinates to be a pixel-grid input plus a "
                             f"Concat of the displacements, found {' + '.join(kinds)}")
        grid, shift = (0, 1) if kinds[0] == "grid" else (1, 0)
        concat = parts[shift].root
        if abs(coeffs[grid] - 1.0) > 1e-6 or len(concat.bottoms) != 2 or \
                self.graph.trace(concat.bottoms[1], concat.index).root.type not in DATA_TYPES:
            raise ValueError(f"{where}: expected coordinates 1 x grid + (horizontal shift, "
                             f"vertical-shift input) from Concat '{concat.name}'")
        horizontal = self.value(concat.bottoms[0], concat.index)
        return horizontal.key, round(coeffs[shift] * horizontal.coeff, 6)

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
