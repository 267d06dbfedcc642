"""A released deploy prototxt as a blob graph, read without a schema (torch-free).

The releases' deploy files carry layers this project does not build (ImageData, PFMWriter)
and template variables ($TARGET_WIDTH); what the converter needs from them is the wiring:
which layer writes a blob that another reads, through which sign flips, scalings, mean
subtractions and absolute values. `ReleaseGraph.trace` answers that by walking back from a
blob to the layer that made its value, through the layers that only rescale or resample it.
"""

import re
from dataclasses import dataclass, field

from crl.proto.message import Message
from crl.proto.text_format import parse_text

TEMPLATE_VARIABLE = re.compile(r"\$([A-Z_][A-Z0-9_]*)")
# Layers that feed images (DummyData makes constants, not inputs).
DATA_TYPES = ("Input", "ImageData", "Data", "HDF5Data", "MemoryData")
# Layers a value passes through unchanged but for a factor (sign, scale), a mean, a resampling
# or a clamp: tracing goes on through their first bottom.
PASS_THROUGH = ("ReLU", "NegReLU", "Power", "Eltwise", "DataAugmentation", "Resample",
                "Downsample", "Split", "Dropout", "AbsVal")


@dataclass
class Layer:
    index: int
    name: str
    type: str
    bottoms: list
    tops: list
    message: Message


@dataclass
class Trace:
    """Where a blob's value comes from: `root` (the first layer that is not a pass-through,
    or the data layer), `top` (which of its tops), `factor` (the product of the scalings on the
    way: Eltwise coefficients, Power scales), `means` (DataAugmentation layers passed), `absolute`
    (an AbsVal was passed)."""

    root: Layer
    top: str
    factor: float = 1.0
    means: list = field(default_factory=list)
    absolute: bool = False


def substitute_template(text: str, values: dict) -> str:
    """Replace `$NAME` template variables (the releases' deploy.tpl.prototxt files) by values;
    every variable the text uses must be given."""
    missing = sorted(set(TEMPLATE_VARIABLE.findall(text)) - set(values))
    if missing:
        raise ValueError(f"template variables without a value: {', '.join(missing)}")
    return TEMPLATE_VARIABLE.sub(lambda m: str(values[m.group(1)]), text)


class ReleaseGraph:
    """The layers of a net prototxt in file order (those of `phase` when given: a layer whose
    `include { phase }` names another phase, or whose `exclude` names this one, is left out)."""

    def __init__(self, text: str, filename: str = "<string>", phase: str = None):
        self.filename = filename
        if TEMPLATE_VARIABLE.search(text):
            # Structure does not depend on the sizes the template leaves open.
            text = TEMPLATE_VARIABLE.sub("64", text)
        self.message = parse_text(text, filename)
        self.layers = []
        for entry in self.message:
            if entry.name in ("layer", "layers") and isinstance(entry.value, Message):
                value = entry.value
                if phase is not None and not _in_phase(value, phase):
                    continue
                self.layers.append(Layer(len(self.layers), str(value.get("name", "")),
                                         str(value.get("type", "")),
                                         [str(b) for b in value.get_all("bottom")],
                                         [str(t) for t in value.get_all("top")], value))
        self.by_name = {layer.name: layer for layer in self.layers}

    def writer(self, blob: str, before: int) -> Layer:
        """The last layer before position `before` that writes `blob`."""
        for layer in reversed(self.layers[:before]):
            if blob in layer.tops:
                return layer
        raise ValueError(f"{self.filename}: no layer writes blob '{blob}' (read by layer "
                         f"{self._name_at(before)})")

    def _name_at(self, index):
        return repr(self.layers[index].name) if index < len(self.layers) else "at the end"

    def trace(self, blob: str, before: int) -> Trace:
        """Trace the value of `blob` as the layer at position `before` reads it."""
        factor, means, absolute = 1.0, [], False
        layer = self.writer(blob, before)
        while layer.type in PASS_THROUGH and self._passes(layer):
            factor *= _scale(layer)
            if layer.type == "DataAugmentation":
                means.append(layer)
            absolute = absolute or layer.type == "AbsVal"
            blob = layer.bottoms[0]
            layer = self.writer(blob, layer.index)
        return Trace(layer, blob, factor, means, absolute)

    @staticmethod
    def _passes(layer):
        if layer.type == "Eltwise":
            return len(layer.bottoms) == 1
        return bool(layer.bottoms)

    def data_tops(self):
        """The image blobs the net is fed, in file order: the first top of each data layer and
        the net-level `input:` names."""
        tops = [str(name) for name in self.message.get_all("input")]
        tops += [layer.tops[0] for layer in self.layers if layer.type in DATA_TYPES and layer.tops]
        return tops


def _in_phase(layer: Message, phase: str) -> bool:
    included = [rule.get("phase") for rule in layer.get_all("include") if rule.has("phase")]
    excluded = [rule.get("phase") for rule in layer.get_all("exclude") if rule.has("phase")]
    return (not included or phase in included) and phase not in excluded


def _scale(layer: Layer) -> float:
    """The factor a pass-through layer applies (1 for the layers that do not scale)."""
    if layer.type == "Eltwise":
        block = layer.message.get("eltwise_param")
        coeffs = block.get_all("coeff") if block is not None else []
        return float(coeffs[0]) if coeffs else 1.0
    if layer.type == "Power":
        block = layer.message.get("power_param")
        if block is not None and (block.get("power", 1.0) != 1.0 or block.get("shift", 0.0) != 0.0):
            raise ValueError(f"layer '{layer.name}': a Power with power or shift is not a scaling")
        return float(block.get("scale", 1.0)) if block is not None else 1.0
    return 1.0


def eltwise_coeffs(layer: Layer) -> list:
    """An Eltwise SUM's coefficients, one per bottom (1 where the file gives none)."""
    block = layer.message.get("eltwise_param")
    operation = block.get("operation", "SUM") if block is not None else "SUM"
    if operation != "SUM":
        raise ValueError(f"layer '{layer.name}': expected an Eltwise SUM, found {operation}")
    coeffs = [float(c) for c in block.get_all("coeff")] if block is not None else []
    return coeffs or [1.0] * len(layer.bottoms)
