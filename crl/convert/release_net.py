"""Running a released deploy prototxt + caffemodel as it is (`crl infer --prototxt`).

What the deploy files expect, and what is done for them:
- a $-template (deploy.tpl.prototxt): TARGET_WIDTH / _HEIGHT are the image size, ADAPTED_*
  the next multiples of 64, SCALE_WIDTH / _HEIGHT the ratios target / adapted, as the
  releases' demo scripts set them; the net is rebuilt for each new image size;
- a fixed input size (Input layers with shapes, the CRL release's 320 x 1792): the nets are
  fully convolutional, so the size is a default, not a requirement. The images are resized
  to the next multiples of 64 (as `crl infer --checkpoint` does) and every size in the file
  that equals its input size (Input shapes, Resample targets, DataAugmentation crops) is set
  to that; the disparity is resized back and scaled by the width ratio;
- ImageData layers become Input layers (their label tops and the Silence layers of those
  go), writer layers (PFMWriter ...) are dropped;
- images go in as the releases read them: BGR in 0-255. The other inputs must be what a
  Remap's coordinates are made of (the CRL release: coord_map = (d, zero) + coord_canon): a
  two-channel input is the pixel grid (x, y), a one-channel input the vertical displacement,
  zero for a rectified pair. An input that is none of these is refused by name;
- the disparity is the net's last one-channel output; its sign is traced back to the
  prediction layer (the releases predict d <= 0; a Power scale -1 on the way flips it). A
  cascade's stage-1 disparity is its prediction layer's output after the clamps that follow it.
"""

from pathlib import Path

import torch
import torch.nn.functional as F

from crl.caffe.caffemodel import read_caffemodel
from crl.convert.release_graph import DATA_TYPES, TEMPLATE_VARIABLE, ReleaseGraph, substitute_template
from crl.convert.release_layouts import detect_release
from crl.util.input_fit import InputFit, as_batch, check_min_size, next_multiple
from crl.proto.message import Field, Message
from crl.proto.text_format import parse_text

# Sizes a deploy file fixes besides its Input shapes: (block, height field, width field).
SIZE_FIELDS = (("resample_param", "height", "width"),
               ("augmentation_param", "crop_height", "crop_width"),
               ("downsample_param", "top_height", "top_width"))
CLAMP_TYPES = ("ReLU", "NegReLU")


def template_values(height, width):
    adapted_h, adapted_w = next_multiple(height), next_multiple(width)
    return {"TARGET_WIDTH": width, "TARGET_HEIGHT": height, "ADAPTED_WIDTH": adapted_w,
            "ADAPTED_HEIGHT": adapted_h, "SCALE_WIDTH": width / adapted_w,
            "SCALE_HEIGHT": height / adapted_h}


def deploy_message(text, height, width, filename="<string>"):
    """The deploy text as a Message our builder takes: template filled for H x W (or the
    file's fixed input size set to H x W), data layers as Input layers (1 x 3 x H x W unless
    they give a shape), writers dropped."""
    template = bool(TEMPLATE_VARIABLE.search(text))
    if template:
        text = substitute_template(text, template_values(height, width))
    message = parse_text(text, filename)
    fields, dropped = [], set()
    for entry in message:
        layer = entry.value if entry.name in ("layer", "layers") else None
        if layer is None or not isinstance(layer, Message):
            fields.append(entry)
        elif str(layer.get("type", "")).endswith("Writer"):
            continue
        elif any(str(b) in dropped for b in layer.get_all("bottom")):
            continue
        elif layer.get("type") in DATA_TYPES and layer.get("type") != "Input":
            tops = [str(t) for t in layer.get_all("top")]
            dropped.update(tops[1:])
            fields.append(Field(entry.name, _input_layer(layer, tops[0], height, width),
                                entry.line, entry.col))
        else:
            fields.append(entry)
    message = Message(fields, message.filename, message.line, message.col)
    if not template:
        _set_fixed_size(message, height, width)
    return message


def _layers(message):
    return [entry.value for entry in message
            if entry.name in ("layer", "layers") and isinstance(entry.value, Message)]


def _input_shapes(message):
    """The shape Messages of the Input layers, in file order."""
    return [shape for layer in _layers(message) if layer.get("type") == "Input"
            for param in layer.get_all("input_param") for shape in param.get_all("shape")]


def fixed_size(message):
    """(H, W) of the first four-dimensional Input shape, or None."""
    for shape in _input_shapes(message):
        dims = shape.get_all("dim")
        if len(dims) == 4:
            return tuple(dims[2:])
    return None


def _set_fixed_size(message, height, width):
    """Every size of `message` equal to its fixed input size becomes H x W (in place)."""
    size = fixed_size(message)
    if size is None or size == (height, width):
        return
    for shape in _input_shapes(message):
        dims = [entry for entry in shape if entry.name == "dim"]
        if len(dims) == 4 and (dims[2].value, dims[3].value) == size:
            dims[2].value, dims[3].value = height, width
    for layer in _layers(message):
        for block_name, height_field, width_field in SIZE_FIELDS:
            for block in layer.get_all(block_name):
                sides = block.field(height_field, None), block.field(width_field, None)
                if None not in sides and (sides[0].value, sides[1].value) == size:
                    sides[0].value, sides[1].value = height, width


def _input_layer(layer, top, height, width):
    def field(name, value):
        return Field(name, value, layer.line, layer.col)

    shape = Message([field("dim", d) for d in (1, 3, height, width)], layer.filename,
                    layer.line, layer.col)
    param = Message([field("shape", shape)], layer.filename, layer.line, layer.col)
    return Message([field("name", layer.get("name", top)), field("type", "Input"),
                    field("top", top), field("input_param", param)],
                   layer.filename, layer.line, layer.col)


def deploy_net(text, height, width, filename="<string>"):
    """The release's TEST net for H x W images (our CaffeNet builder, the releases' layers)."""
    from crl.net import build_net

    return build_net(deploy_message(text, height, width, filename), phase="TEST")


def remap_inputs(graph):
    """The input blobs that the coordinates of the graph's Remap layers are made from."""
    found, pending, seen = [], [], set()
    for layer in graph.layers:
        if layer.type == "Remap" and len(layer.bottoms) > 1:
            pending.append((layer.bottoms[1], layer.index))
    while pending:
        blob, before = pending.pop()
        writer = graph.writer(blob, before)
        if writer.index in seen:
            continue
        seen.add(writer.index)
        if writer.type in DATA_TYPES:
            found.append(blob)
        pending += [(bottom, writer.index) for bottom in writer.bottoms]
    return found


def clamped_blob(graph, layer_name):
    """The blob holding `layer_name`'s output after the clamps (ReLU, NegReLU) that read it."""
    layer = graph.by_name[layer_name]
    blob = layer.tops[0]
    for later in graph.layers[layer.index + 1:]:
        if later.type in CLAMP_TYPES and later.bottoms == [blob]:
            blob = later.tops[0]
    return blob


class ReleaseRunner:
    """A release net and its weights: RGB [0, 1] pairs in, positive disparity out.

    Args: prototxt, caffemodel (paths), device."""

    def __init__(self, prototxt, caffemodel, device="cpu"):
        self.prototxt, self.caffemodel = Path(prototxt), Path(caffemodel)
        if not self.prototxt.is_file():
            raise ValueError(f"{self.prototxt}: no such prototxt")
        self.text = self.prototxt.read_text()
        self.graph = ReleaseGraph(self.text, str(self.prototxt))
        self.recognition = detect_release(self.graph.layers, str(self.prototxt))
        self.release = self.recognition.release
        read_caffemodel(self.caffemodel)   # a bad file fails here, naming itself
        self.device = torch.device(device)
        self.template = bool(TEMPLATE_VARIABLE.search(self.text))
        self.images = self.graph.data_tops()[:2]
        self.coordinates = remap_inputs(self.graph)
        self._net, self._size, self._state = None, None, None

    def net_for(self, height, width):
        """The net for H x W net inputs (built once per size)."""
        from crl.caffe.load import load_caffemodel

        if self._net is None or (height, width) != self._size:
            net = deploy_net(self.text, height, width, str(self.prototxt))
            if self._state is None:
                load_caffemodel(net, self.caffemodel)
                self._state = net.state_dict()
            else:
                net.load_state_dict(self._state)
            self._net, self._size = net.to(self.device).eval(), (height, width)
            self.output = self._output(net)
            self.stage_blobs = self._stage_blobs()
            self.signs = {blob: self._sign(blob) for blob in self.stage_blobs.values()}
        return self._net

    def _output(self, net):
        shapes = net.blob_shapes
        candidates = [name for name in net.output_names if shapes[name][1] == 1]
        if not candidates:
            raise ValueError(f"{self.prototxt}: the net has no one-channel output (outputs: "
                             f"{', '.join(net.output_names)})")
        return candidates[-1]

    def _sign(self, blob):
        """-1 for a blob holding d <= 0: the releases' predictions, and what a positive factor
        on the way from one leaves them."""
        return -1.0 if self.graph.trace(blob, len(self.graph.layers)).factor > 0 else 1.0

    def _stage_blobs(self):
        """{our stage disparity blob: the release's blob}: each stage's output, in order."""
        *earlier, last = self.release.stages
        blobs = {stage.disparity: clamped_blob(self.graph, stage.layers[stage.disparity])
                 for stage in earlier}
        return {**blobs, last.disparity: self.output}

    def feeds(self, net, left, right):
        """The net's inputs for net-sized BGR 0-255 images, and the Remap coordinates' inputs:
        the pixel grid (x, y) and the zero vertical displacement."""
        feeds = {self.images[0]: left, self.images[1]: right}
        height, width = left.shape[-2:]
        for name in net.input_names:
            if name in feeds:
                continue
            shape = net.blob_shapes[name]
            if name not in self.coordinates or len(shape) != 4 or shape[1] not in (1, 2):
                raise ValueError(f"{self.prototxt}: input '{name}' {shape} is neither an image "
                                 f"nor part of a Remap's coordinates (an N x 2 x H x W pixel grid "
                                 f"or an N x 1 x H x W vertical displacement)")
            if shape[1] == 1:
                feeds[name] = left.new_zeros(left.shape[0], 1, height, width)
                continue
            ys, xs = torch.meshgrid(torch.arange(height, dtype=left.dtype),
                                    torch.arange(width, dtype=left.dtype), indexing="ij")
            feeds[name] = torch.stack((xs, ys)).expand(left.shape[0], 2, height, width)
        return {name: value.to(self.device) for name, value in feeds.items()}

    @torch.no_grad()
    def predict_stages(self, left, right):
        """left, right: 3 x H x W (or N x 3 x H x W) RGB in [0, 1] -> {stage disparity blob
        (ours: "pr_s1", "pr_s2"; "pr_s1_2" for DispNetC): 1 x H x W (or N x 1 x H x W)
        disparity in pixels of the images, >= 0}, stage 1 first."""
        batched = left.dim() == 4
        left, right = as_batch(left.float()), as_batch(right.float())
        height, width = left.shape[-2:]
        check_min_size(height, width, "image pair")
        if self.template:   # the template resamples to its adapted size itself
            fit = InputFit(height, width, height, width, "resize")
        else:
            fit = InputFit.for_size(height, width, "resize")
        net = self.net_for(fit.net_height, fit.net_width)
        # BGR in 0-255, as Caffe's image readers give it to the releases.
        left_net, right_net = (fit.to_net(image).flip(1) * 255.0 for image in (left, right))
        outputs = net(blobs=list(self.stage_blobs.values()),
                      **self.feeds(net, left_net, right_net))
        stages = {}
        for ours, theirs in self.stage_blobs.items():
            disparity = self.signs[theirs] * outputs[theirs].float().cpu()
            if disparity.shape[-2:] != (fit.net_height, fit.net_width):
                disparity = F.interpolate(disparity, size=(fit.net_height, fit.net_width),
                                          mode="bilinear", align_corners=False)
            disparity = fit.from_net(disparity).clamp_min(0)
            stages[ours] = disparity if batched else disparity[0]
        return stages

    def predict(self, left, right):
        """left, right: 3 x H x W (or N x 3 x H x W) RGB in [0, 1] -> 1 x H x W (or N x 1 x H x W)
        final disparity in pixels of the images, >= 0."""
        return list(self.predict_stages(left, right).values())[-1]

    def __call__(self, left, right):
        return self.predict(left, right)
