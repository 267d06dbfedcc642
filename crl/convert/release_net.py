"""Running a released deploy prototxt + caffemodel as it is (`crl infer --prototxt`).

What the deploy files expect, and what is done for them:
- a $-template (deploy.tpl.prototxt): TARGET_WIDTH / _HEIGHT are the image size, ADAPTED_*
  the next multiples of 64, SCALE_WIDTH / _HEIGHT the ratios target / adapted, as the
  releases' demo scripts set them; the net is rebuilt for each new image size;
- a fixed input size (Input layers with shapes, e.g. the CRL release's 320 x 1792): the
  images are resized to it and the disparity back, scaled by the width ratio;
- ImageData layers become Input layers (their label tops and the Silence layers of those
  go), writer layers (PFMWriter ...) are dropped;
- images go in as the releases read them: BGR in 0-255; a third input of two channels is
  taken as a coordinate grid (x, y in pixels, for a Remap) and filled so;
- the disparity is the net's last one-channel output; its sign is traced back to the
  prediction layer (the releases predict d <= 0; a Power scale -1 on the way flips it).
"""

from pathlib import Path

import torch
import torch.nn.functional as F

from crl.caffe.caffemodel import read_caffemodel
from crl.convert.release_graph import DATA_TYPES, TEMPLATE_VARIABLE, ReleaseGraph, substitute_template
from crl.convert.release_layouts import detect_release
from crl.inference.fit import InputFit, as_batch, check_min_size, next_multiple
from crl.proto.message import Field, Message
from crl.proto.text_format import parse_text


def template_values(height, width):
    adapted_h, adapted_w = next_multiple(height), next_multiple(width)
    return {"TARGET_WIDTH": width, "TARGET_HEIGHT": height, "ADAPTED_WIDTH": adapted_w,
            "ADAPTED_HEIGHT": adapted_h, "SCALE_WIDTH": width / adapted_w,
            "SCALE_HEIGHT": height / adapted_h}


def deploy_message(text, height, width, filename="<string>"):
    """The deploy text as a Message our builder takes: template filled for H x W, data layers
    as Input layers (1 x 3 x H x W unless they give a shape), writers dropped."""
    if TEMPLATE_VARIABLE.search(text):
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
    return Message(fields, message.filename, message.line, message.col)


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


class ReleaseRunner:
    """A release net and its weights: RGB [0, 1] pairs in, positive disparity out.

    Args: prototxt, caffemodel (paths), device."""

    def __init__(self, prototxt, caffemodel, device="cpu"):
        self.prototxt, self.caffemodel = Path(prototxt), Path(caffemodel)
        if not self.prototxt.is_file():
            raise ValueError(f"{self.prototxt}: no such prototxt")
        self.text = self.prototxt.read_text()
        self.graph = ReleaseGraph(self.text, str(self.prototxt))
        self.release = detect_release([layer.name for layer in self.graph.layers], str(self.prototxt))
        read_caffemodel(self.caffemodel)   # a bad file fails here, naming itself
        self.device = torch.device(device)
        self.template = bool(TEMPLATE_VARIABLE.search(self.text))
        self.images = self.graph.data_tops()[:2]
        self._net, self._size, self._state = None, None, None

    def net_for(self, height, width):
        """The net for H x W images (built once per size for a template, once otherwise)."""
        from crl.caffe.load import load_caffemodel

        size = (height, width) if self.template else None
        if self._net is None or size != self._size:
            net = deploy_net(self.text, height, width, str(self.prototxt))
            if self._state is None:
                load_caffemodel(net, self.caffemodel)
                self._state = net.state_dict()
            else:
                net.load_state_dict(self._state)
            self._net, self._size = net.to(self.device).eval(), size
            self.output, self.sign = self._output(net)
        return self._net

    def _output(self, net):
        shapes = net.blob_shapes
        candidates = [name for name in net.output_names if shapes[name][1] == 1]
        if not candidates:
            raise ValueError(f"{self.prototxt}: the net has no one-channel output (outputs: "
                             f"{', '.join(net.output_names)})")
        blob = candidates[-1]
        trace = self.graph.trace(blob, len(self.graph.layers))
        # The releases' predictions are d <= 0: a positive factor on the way keeps them so.
        return blob, (-1.0 if trace.factor > 0 else 1.0)

    def feeds(self, net, left, right):
        """The net's inputs for net-sized BGR 0-255 images (and a coordinate grid if it has one)."""
        feeds = {self.images[0]: left, self.images[1]: right}
        for name in net.input_names:
            if name in feeds:
                continue
            shape = net.blob_shapes[name]
            if len(shape) != 4 or shape[1] != 2:
                raise ValueError(f"{self.prototxt}: input '{name}' {shape} is neither an image nor "
                                 f"a coordinate grid (N x 2 x H x W)")
            height, width = left.shape[-2:]
            ys, xs = torch.meshgrid(torch.arange(height, dtype=left.dtype),
                                    torch.arange(width, dtype=left.dtype), indexing="ij")
            feeds[name] = torch.stack((xs, ys)).expand(left.shape[0], 2, height, width)
        return {name: value.to(self.device) for name, value in feeds.items()}

    @torch.no_grad()
    def predict(self, left, right):
        """left, right: 3 x H x W (or N x 3 x H x W) RGB in [0, 1] -> 1 x H x W (or N x 1 x H x W)
        disparity in pixels of the images, >= 0."""
        batched = left.dim() == 4
        left, right = as_batch(left.float()), as_batch(right.float())
        height, width = left.shape[-2:]
        check_min_size(height, width, "image pair")
        net = self.net_for(height, width)
        net_h, net_w = net.blob_shapes[self.images[0]][-2:] if not self.template else (height, width)
        fit = InputFit(height, width, net_h, net_w, "resize")
        # BGR in 0-255, as Caffe's image readers give it to the releases.
        left_net, right_net = (fit.to_net(image).flip(1) * 255.0 for image in (left, right))
        outputs = net(**self.feeds(net, left_net, right_net))
        disparity = self.sign * outputs[self.output].float().cpu()
        if disparity.shape[-2:] != (net_h, net_w):
            disparity = F.interpolate(disparity, size=(net_h, net_w), mode="bilinear",
                                      align_corners=False)
        disparity = fit.from_net(disparity).clamp_min(0)
        return disparity if batched else disparity[0]

    def __call__(self, left, right):
        return self.predict(left, right)
