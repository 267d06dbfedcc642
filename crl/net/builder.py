"""build_net: NetSpec -> CaffeNet, with Caffe's Net::Init semantics.

- layers of the phase (include/exclude rules), in file order;
- shapes inferred at build time from Input layers / net-level inputs, or `input_shapes`;
- `param { name lr_mult decay_mult }` applied to each layer's learnable blobs in order; a
  name seen before shares that tensor (shapes and multipliers must agree);
- `loss_weight` per top, defaulting to 1 for the first top of a loss layer (Caffe LossLayer);
- net outputs are the tops no later layer consumes (Caffe's available-blob bookkeeping).
"""

from crl.layers import LAYERS, build_layer, checks
from crl.layers.convolution import Convolution
from crl.layers.structure import Concat
from crl.net.caffe_net import CaffeNet, ParamEntry, SetupEntry
from crl.proto import NetSpec, ParamSpec, parse_net


def _mark_concats_feeding_convolutions(steps, outputs: set) -> None:
    """Sets Concat.feeds_convolutions_only where every step that reads the concat's top,
    until a later step binds that name again, is a convolution, and the top is no output."""
    for index, step in enumerate(steps):
        if not isinstance(step.module, Concat) or step.tops[0] in outputs:
            continue
        top, readers = step.tops[0], []
        for later in steps[index + 1:]:
            if top in later.bottoms:
                readers.append(later.module)
            if top in later.tops:
                break
        step.module.feeds_convolutions_only = bool(readers) and all(
            isinstance(reader, Convolution) for reader in readers)


def _module_name(net: CaffeNet, layer, index: int) -> str:
    name = (layer.name or f"{layer.type.lower()}{index}").replace(".", "_")
    if hasattr(net, name) and name not in net._modules:
        raise layer.error(f"expected a layer name that is not a CaffeNet attribute, found {name!r}",
                          "name")
    if name in net._modules:
        raise layer.error(f"expected a unique layer name, found {name!r} again", "name")
    return name


def _input_shape(where, name: str, default, input_shapes: dict) -> tuple:
    shape = input_shapes.get(name, default)
    if shape is None:
        raise where.error(f"expected a shape for input '{name}' (in the prototxt or "
                          f"input_shapes), found none")
    shape = tuple(int(d) for d in shape)
    if any(d < 1 for d in shape):
        raise where.error(f"expected input '{name}' dimensions of at least 1, found {shape}")
    return shape


class _Builder:
    def __init__(self, spec, phase: str, input_shapes: dict):
        self.spec, self.phase = spec, phase
        self.input_shapes = dict(input_shapes or {})
        self.net = CaffeNet(spec.name, phase)
        self.shapes = {}        # blob -> current shape
        self.available = {}     # blob -> None, ordered: produced and not yet consumed
        self.shared = {}        # param name -> ParamEntry of its owner
        self.parameter_count = 0

    def add_input(self, name: str, shape, where) -> None:
        if name in self.shapes:
            raise where.error(f"expected each input blob once, found '{name}' again")
        self.net.input_names.append(name)
        self.shapes[name] = _input_shape(where, name, shape, self.input_shapes)
        self.available[name] = None

    def build(self) -> CaffeNet:
        for name, shape in self.spec.inputs.items():
            self.add_input(name, shape, _SpecErrors(self.spec))
        for index, layer in enumerate(self.spec.layers_for(self.phase)):
            if layer.type == "Input":
                built = build_layer(layer, [])
                for top, shape in zip(layer.tops, built.top_shapes):
                    self.add_input(top, shape, layer)
                continue
            self.add_layer(index, layer)
        # An input of the other phase (disp_gt in TEST) is fine; a name no phase has is a typo.
        any_phase = set(self.spec.inputs) | {top for layer in self.spec.layers
                                             if layer.type == "Input" for top in layer.tops}
        unknown = sorted(set(self.input_shapes) - any_phase)
        if unknown:
            raise ValueError(f"input_shapes: no input blobs named {unknown} in "
                             f"{self.spec.filename}; inputs are {sorted(any_phase)}")
        net = self.net
        net.output_names = [name for name in self.available] + [
            name for name in net.loss_weights if name not in self.available]
        net.blob_shapes = dict(self.shapes)
        net.disparity_blob = _disparity_blob(self.spec, self.shapes)
        _mark_concats_feeding_convolutions(net._steps, set(net.output_names))
        return net

    def add_layer(self, index: int, layer) -> None:
        for bottom in layer.bottoms:
            if bottom not in self.shapes:
                raise layer.error(f"expected bottom '{bottom}' to be produced by an earlier layer "
                                  f"or be an input, found no such blob", "bottom")
        bottom_shapes = [self.shapes[b] for b in layer.bottoms]
        built = build_layer(layer, bottom_shapes)
        name = _module_name(self.net, layer, index)
        self.net.add_module(name, built.module)
        params = self.attach_params(layer, name, built)
        self.expect_parameters_fit(layer, params)
        self.set_loss_weights(layer)
        for bottom in layer.bottoms:
            self.available.pop(bottom, None)
        for top, shape in zip(layer.tops, built.top_shapes):
            self.shapes[top] = tuple(shape)
            self.available.pop(top, None)
            self.available[top] = None
        detach = tuple(not flag for flag in layer.propagate_down)
        detach = detach if any(detach) else None
        self.net.add_step(built.module, layer.bottoms, layer.tops, detach)
        self.net.setup_log.append(SetupEntry(
            layer.name, layer.type, list(layer.bottoms), list(layer.tops), bottom_shapes,
            [tuple(s) for s in built.top_shapes], params, built.macs, layer))

    def attach_params(self, layer, module_name: str, built) -> int:
        """Apply `param { }` specs to the module's learnable blobs; returns the count of
        parameters this layer owns (shared ones count at their first user)."""
        if len(layer.param_specs) > len(built.learnable):
            raise layer.error(f"expected at most {len(built.learnable)} param entries (one per "
                              f"learnable blob: {', '.join(built.learnable) or 'none'}), found "
                              f"{len(layer.param_specs)}", "param")
        owned = 0
        for position, attr in enumerate(built.learnable):
            spec = layer.param_specs[position] if position < len(layer.param_specs) else ParamSpec()
            tensor = getattr(built.module, attr)
            if spec.name and spec.name in self.shared:
                owner = self.shared[spec.name]
                if owner.param.shape != tensor.shape:
                    raise layer.error(f"expected shared param '{spec.name}' to have shape "
                                      f"{tuple(owner.param.shape)} (as in {owner.name}), found "
                                      f"{tuple(tensor.shape)}", "param")
                if (owner.lr_mult, owner.decay_mult) != (spec.lr_mult, spec.decay_mult):
                    raise layer.error(f"expected shared param '{spec.name}' to keep lr_mult "
                                      f"{owner.lr_mult} / decay_mult {owner.decay_mult} (as in "
                                      f"{owner.name}), found {spec.lr_mult} / {spec.decay_mult}",
                                      "param")
                setattr(built.module, attr, owner.param)
                continue
            entry = ParamEntry(f"{module_name}.{attr}", tensor, spec.lr_mult, spec.decay_mult)
            self.net.param_entries.append(entry)
            owned += tensor.numel()
            if spec.name:
                self.shared[spec.name] = entry
        return owned

    def expect_parameters_fit(self, layer, count: int) -> None:
        """Stop building once the net's parameters exceed memory (each layer's own blobs are
        checked by its adapter before they are allocated)."""
        self.parameter_count += count
        total = self.parameter_count * checks.BYTES_PER_PARAMETER
        budget = checks.memory_bytes()
        if total > budget:
            raise layer.error(f"expected the net's parameters to fit in memory ({checks.human_bytes(budget)} "
                              f"here), found {self.parameter_count:,} ({checks.human_bytes(total)}) up to "
                              f"this layer")

    def set_loss_weights(self, layer) -> None:
        weights = layer.loss_weights
        if weights and len(weights) != len(layer.tops):
            raise layer.error(f"expected one loss_weight per top ({len(layer.tops)}), found "
                              f"{len(weights)}", "loss_weight")
        if not weights and LAYERS.get(layer).is_loss and layer.tops:
            weights = [1.0] + [0.0] * (len(layer.tops) - 1)
        for top, weight in zip(layer.tops, weights):
            if weight != 0:
                self.net.loss_weights[top] = weight


class _SpecErrors:
    """Error locator for net-level `input:` fields (they have no layer)."""

    def __init__(self, spec):
        self.spec = spec

    def error(self, text: str):
        return ValueError(f"{self.spec.filename}: {text}")


def _disparity_blob(spec, shapes: dict):
    """The finest (largest H x W) one-channel blob among the TEST-phase outputs, the last such
    in file order; this is the net's final disparity in every spec of ours."""
    available = {name: None for name in spec.inputs}
    for layer in spec.layers_for("TEST"):
        for bottom in layer.bottoms:
            available.pop(bottom, None)
        for top in layer.tops:
            available.pop(top, None)
            available[top] = None
    best, best_area = None, -1
    for name in available:
        shape = shapes.get(name)
        if shape is not None and len(shape) == 4 and shape[1] == 1 and shape[2] * shape[3] >= best_area:
            best, best_area = name, shape[2] * shape[3]
    return best


def build_net(source, phase: str = "TRAIN", input_shapes: dict = None) -> CaffeNet:
    """Build a CaffeNet from a prototxt path, prototxt text, or a parsed NetSpec.

    phase: "TRAIN" (losses included) or "TEST". input_shapes: {input blob: N x C x H x W},
    overriding the shapes the prototxt gives (each named input individually); they fix the
    channel counts at build time, while H, W and N may differ at run time.
    """
    spec = source if isinstance(source, NetSpec) else parse_net(source)
    if phase not in ("TRAIN", "TEST"):
        raise ValueError(f"phase: expected 'TRAIN' or 'TEST', found {phase!r}")
    return _Builder(spec, phase, input_shapes).build()
