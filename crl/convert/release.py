"""A released deploy prototxt + caffemodel -> a crl model file for our specs (`crl convert`).

For each of our learned layers the release's counterpart (crl.convert.release_layouts) gives
the blobs; what each of its input channels holds is traced through both nets
(crl.convert.release_values), so that with x_rel = lambda * x_ours per input slice (lambda = -1
for the releases' d <= 0, BGR slices reversed to RGB) and y_rel = s * y_ours (s = -1 for a
disparity-valued layer):

    W_ours[:, slice] = s * lambda * W_rel[:, slice] (channels of a BGR slice reversed),
    b_ours = s * b_rel,

and the same along the first axis of a Deconvolution's (C_in, C_out, k, k) weight. The
stored per-channel means of the release's DataAugmentation layers become our `*_aug.mean`
(reversed to RGB); the 1/255 scaling the release applies to its 0-255 input is our [0, 1].
Our spec must agree with the release on every slice; where they differ (a concat order, a
missing input) the conversion stops and names the layer.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from crl.caffe.caffemodel import read_caffemodel
from crl.convert.release_graph import ReleaseGraph
from crl.convert.release_layouts import Recognition, detect_release, is_disparity_valued
from crl.convert.release_values import Roots, Value, ValueTracer, concat_parts
from crl.io.model_file import model_payload

PROTOTXT = Path(__file__).resolve().parents[2] / "prototxt"
TOLERANCE = 1e-4   # on input factors: the releases write 1/255 as 0.00392156...


def release_roots(graph, release):
    learned = {}
    for index, stage in enumerate(release.stages):
        for ours, theirs in stage.layers.items():
            learned[theirs] = (f"{index}:{ours}", -1.0 if is_disparity_valued(ours) else 1.0)
    images = graph.data_tops()
    if len(images) < 2:
        raise ValueError(f"{graph.filename}: expected two image inputs (left, right), found "
                         f"{images or 'none'}")
    return Roots(learned, {images[0]: Value(("image", 0), 255.0, bgr=True),
                           images[1]: Value(("image", 1), 255.0, bgr=True)})


class OurStage:
    """One of our stages: its spec text, the TEST-phase net and graph, and how it names roots."""

    def __init__(self, index, name, text, stage1_output=None):
        from crl.net import build_net

        self.index, self.name, self.text = index, name, text
        self.net = build_net(text, phase="TEST")
        self.graph = ReleaseGraph(text, f"{name}.prototxt", phase="TEST")
        inputs = {"left": Value(("image", 0)), "right": Value(("image", 1))}
        if stage1_output is not None:
            inputs["pr_s1"] = Value(("learned", stage1_output, 0))
        learned = {e.name: (f"{index}:{e.name}", 1.0) for e in self.net.setup_log
                   if e.type in ("Convolution", "Deconvolution")}
        self.tracer = ValueTracer(self.graph, Roots(learned, inputs))

    def output_layer(self):
        """Stage-qualified name of the layer that makes this stage's disparity."""
        blob = self.net.disparity_blob
        trace = self.graph.trace(blob, len(self.graph.layers))
        return f"{self.index}:{trace.root.name}"


def stage2_spec(graph):
    """Our DispResNet variant for a release: the absolute error if it has an AbsVal layer."""
    return "dispresnet" if any(layer.type == "AbsVal" for layer in graph.layers) else \
        "dispresnet_signed_err"


def our_stages(release, graph, width_divisor):
    from crl.proto.narrow import narrow

    stages, output = [], None
    for index, stage in enumerate(release.stages):
        name = stage.spec if index == 0 else stage2_spec(graph)
        text = (PROTOTXT / f"{name}.prototxt").read_text()
        if width_divisor != 1:
            text = narrow(text, width_divisor, f"{name}.prototxt")
        ours = OurStage(index, name, text, output)
        output = ours.output_layer()
        stages.append(ours)
    return stages


def width_divisor(release, model, source):
    """Our full-width conv1 (64 channels) over the release's: 1 for the releases themselves;
    a narrower release-shaped net (as the tests write) maps onto our narrowed spec."""
    blobs = model.by_name().get(release.stages[0].layers["conv1"])
    if blobs is None or not blobs.blobs:
        raise ValueError(f"{source}: the caffemodel has no blobs for layer 'conv1'")
    channels = blobs.blobs[0].shape[0]
    if channels < 1 or 64 % channels:
        raise ValueError(f"{source}: conv1 has {channels} outputs; expected 64 (or 64 / k)")
    return 64 // channels


@dataclass
class ConversionReport:
    """What `convert_release` recognised and what it left out of the caffemodel."""

    recognition: Recognition
    specs: list        # our spec per stage
    means: dict        # {"left" / "right": the DataAugmentation layer whose mean it takes}
    ignored: list      # caffemodel layers with blobs that the conversion does not read

    @property
    def release(self):
        return self.recognition.release

    def lines(self):
        means = ", ".join(f"{side} from '{layer}'" if layer else f"{side}: none"
                          for side, layer in self.means.items())
        ignored = ", ".join(self.ignored) or "none"
        return self.recognition.lines(self.specs) + [
            f"  image means: {means}", f"  caffemodel layers ignored: {ignored}"]


def convert_release(prototxt, caffemodel):
    """-> (crl model payload, ConversionReport). Raises ValueError naming the file and layer."""
    prototxt, caffemodel = Path(prototxt), Path(caffemodel)
    if not prototxt.is_file():
        raise ValueError(f"{prototxt}: no such prototxt")
    graph = ReleaseGraph(prototxt.read_text(), str(prototxt))
    recognition = detect_release(graph.layers, str(prototxt))
    release = recognition.release
    model = read_caffemodel(caffemodel)
    layers = model.by_name()
    missing = [n for n in release.release_layers() if n not in layers or not layers[n].blobs]
    if missing:
        raise ValueError(f"{caffemodel}: no weights for the {release.title} layers "
                         f"{', '.join(missing)} (is it the caffemodel of {prototxt.name}?)")
    stages = our_stages(release, graph, width_divisor(release, model, caffemodel))
    tracer = ValueTracer(graph, release_roots(graph, release))
    state, prefixes = {}, [""] if len(stages) == 1 else [f"stages.{i}." for i in range(len(stages))]
    means = {}
    for stage, layout, prefix in zip(stages, release.stages, prefixes):
        conversion = StageConversion(stage, layout, graph, tracer, layers, caffemodel)
        state.update({prefix + key: value for key, value in conversion.run().items()})
        means.update(conversion.means)
    payload = {
        **model_payload(state, prefixes, {f"stage{s.index + 1}:{s.name}": s.text for s in stages}),
        "schedule": {}, "iteration": 0,
        "provenance": {"source": caffemodel.name, "weights_dtype": "float32",
                       "note": f"converted from {release.title}: {prototxt.name}, {caffemodel.name}"},
    }
    read = set(release.release_layers()) | set(means.values())
    ignored = [layer.name for layer in model.layers if layer.blobs and layer.name not in read]
    return payload, ConversionReport(recognition, [s.name for s in stages], means, ignored)


class StageConversion:
    def __init__(self, stage, layout, graph, tracer, blobs, source):
        self.stage, self.layout, self.graph, self.tracer = stage, layout, graph, tracer
        self.blobs, self.source = blobs, source
        self.state = {key: value.clone() for key, value in stage.net.state_dict().items()}
        self.means = {}

    def run(self):
        for entry in self.stage.net.setup_log:
            if entry.name in self.layout.layers:
                self.convert_layer(entry)
        self.set_means()
        return self.state

    def convert_layer(self, entry):
        theirs = self.graph.by_name[self.layout.layers[entry.name]]
        if theirs.type != entry.type:
            raise ValueError(f"{self.graph.filename}: the release's '{theirs.name}' is a "
                             f"{theirs.type}, our '{entry.name}' a {entry.type}")
        if len(theirs.bottoms) != len(entry.bottoms):
            raise ValueError(f"{self.source}: the release's '{theirs.name}' reads "
                             f"{len(theirs.bottoms)} blobs, our '{entry.name}' {len(entry.bottoms)}")
        # A layer with several bottoms (the shared-weight towers) applies one weight to each.
        maps = [self._input_map(entry, theirs, ours_bottom, their_bottom)
                for ours_bottom, their_bottom in zip(entry.bottoms, theirs.bottoms)]
        factors, index = maps[0]
        if any(not (torch.equal(f, factors) and torch.equal(i, index)) for f, i in maps[1:]):
            raise ValueError(f"{self.source}: the bottoms of '{theirs.name}' differ in scale or "
                             f"colour order")
        sign = -1.0 if is_disparity_valued(entry.name) else 1.0
        weight_key, bias_key = f"{entry.name}.weight", f"{entry.name}.bias"
        blobs = self.blobs[theirs.name].blobs
        self._check_outputs(theirs, blobs, entry.type)
        weight = self._blob(theirs, blobs, 0, self.state[weight_key].shape)
        axis = 1 if entry.type == "Convolution" else 0
        shape = [1] * weight.dim()
        shape[axis] = -1
        self.state[weight_key] = sign * weight.index_select(axis, index) * factors.view(shape)
        if bias_key in self.state:
            self.state[bias_key] = sign * self._blob(theirs, blobs, 1, self.state[bias_key].shape)

    def _check_outputs(self, theirs, blobs, kind):
        """The caffemodel's weight must have the outputs the prototxt gives the layer (a
        caffemodel of another net, or of another width, is refused here)."""
        block = theirs.message.get("convolution_param")
        expected = block.get("num_output") if block is not None else None
        shape = tuple(blobs[0].shape) if blobs else ()
        axis = 0 if kind == "Convolution" else 1
        if expected is not None and (len(shape) < 2 or shape[axis] != expected):
            raise ValueError(f"{self.source}: layer '{theirs.name}' has a weight of shape {shape}, "
                             f"but {self.graph.filename} gives it num_output {expected}")

    def _our_index(self, name):
        return next(layer.index for layer in self.stage.graph.layers if layer.name == name)

    def _input_map(self, entry, theirs, ours_bottom, their_bottom):
        """(factor per our input channel, release channel per our input channel) for one
        bottom of our layer and the release's."""
        where = f"layer '{entry.name}' (the release's '{theirs.name}')"
        ours_parts, concat = concat_parts(self.stage.tracer, ours_bottom,
                                          self._our_index(entry.name))
        their_parts, _ = concat_parts(self.tracer, their_bottom, theirs.index)
        bottoms = concat.bottoms if concat is not None else [ours_bottom]
        widths = [self.stage.net.blob_shapes[b][1] for b in bottoms]
        if [p.key for p in ours_parts] != [p.key for p in their_parts]:
            raise ValueError(f"{self.source}: {where} reads {describe(their_parts)} in the "
                             f"release but {describe(ours_parts)} in our "
                             f"{self.stage.name}.prototxt")
        factors, index, start = [], [], 0
        for ours, part, width in zip(ours_parts, their_parts, widths):
            if ours.absolute != part.absolute:
                raise ValueError(f"{self.source}: {where}: one net takes the absolute value of "
                                 f"{describe([part])}, the other does not")
            factor = part.coeff / ours.coeff
            channels = list(range(start, start + width))
            index += channels[::-1] if part.bgr != ours.bgr else channels
            factors += [factor] * width
            start += width
            if part.key[0] == "image":
                self._note_mean(part, factor, where)
        return torch.tensor(factors), torch.tensor(index)

    def _note_mean(self, part, factor, where):
        if part.means and abs(factor - 1.0) > TOLERANCE:
            raise ValueError(f"{self.source}: {where}: image {part.key[1]} is scaled by "
                             f"{factor / 255:g} before its mean is subtracted; expected 1/255")
        side = ("left", "right")[part.key[1]]
        layer = part.means[-1].name if part.means else None
        if self.means.setdefault(side, layer) != layer:
            raise ValueError(f"{self.source}: {where}: the {side} image is read with the means of "
                             f"both '{self.means[side]}' and '{layer}'")

    def set_means(self):
        for side, layer in self.means.items():
            key = f"{side}_aug.mean"
            if key not in self.state:
                continue
            mean = np.zeros(3, np.float32)
            if layer is not None:
                mean = per_channel_mean(self.blobs[layer].blobs, layer, self.source)
            self.state[key] = torch.from_numpy(mean[::-1].copy())   # BGR -> RGB
            seen = f"{side}_aug.batches_seen"
            # Fine-tuning keeps the release's mean instead of estimating a new one.
            self.state[seen] = torch.tensor(recompute_batches(self.stage.text, f"{side}_aug"))

    def _blob(self, theirs, blobs, index, shape):
        if index >= len(blobs):
            raise ValueError(f"{self.source}: layer '{theirs.name}' has {len(blobs)} blobs, "
                             f"expected a weight and a bias")
        blob = blobs[index]
        if blob.size != int(np.prod(shape)):
            raise ValueError(f"{self.source}: layer '{theirs.name}' blob {index} has shape "
                             f"{tuple(blob.shape)}, our spec expects {tuple(shape)}")
        return torch.from_numpy(np.ascontiguousarray(blob, np.float32)).reshape(shape)


def per_channel_mean(blobs, layer, source):
    """A DataAugmentation layer's stored mean (C values, or C x H x W when stored per pixel with
    mean_per_pixel false, then equal over the pixels) -> C values."""
    if not blobs:
        raise ValueError(f"{source}: DataAugmentation layer '{layer}' stores no mean")
    blob = np.asarray(blobs[0], np.float32)
    if blob.size == 3:
        return blob.reshape(3)
    if blob.ndim == 4 and blob.shape[1] == 3:
        return blob.mean(axis=(0, 2, 3))
    raise ValueError(f"{source}: DataAugmentation layer '{layer}' stores a mean of shape "
                     f"{blob.shape}, expected 3 values")


def recompute_batches(text, layer_name):
    """The TRAIN phase's recompute_mean of DataAugmentation `layer_name` in a spec (0 if none)."""
    from crl.proto import parse_net

    for layer in parse_net(text).layers_for("TRAIN"):
        if layer.name == layer_name:
            return int(layer.block("augmentation_param").recompute_mean)
    return 0


def describe(parts):
    return " + ".join(_key_text(part.key) for part in parts)


def _key_text(key):
    kind = key[0]
    if kind == "image":
        return ("the left image", "the right image")[key[1]]
    if kind == "learned":
        return f"'{key[1].split(':', 1)[1]}'"
    if kind == "corr":
        return "the correlation"
    if kind == "warp":
        shift, weight = key[2]
        return (f"{_key_text(key[1])} sampled at x {'+' if weight > 0 else '-'} {abs(weight):g} "
                f"x {_key_text(shift)}")
    if kind == "sum":
        return "(" + " + ".join(f"{w:g} x {_key_text(k)}" for k, w in key[1:]) + ")"
    return f"the {key[1]} layer '{key[2]}'"
