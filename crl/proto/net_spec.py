"""Typed net descriptions: `parse_net` turns a net prototxt into NetSpec / LayerSpec dataclasses.

Caffe semantics kept here (caffe/src/caffe/net.cpp, caffe/util/upgrade_proto.cpp):
- both `layer { }` and the legacy `layers { }` (V1: enum types, `blobs_lr`, `weight_decay`);
- include/exclude rules (NetStateRule) decide which layers a phase builds (`Net::FilterNet`);
- net-level `input:` with `input_shape` or four `input_dim` each (old deploy files).
Known parameter blocks are validated against `caffe_schema`; errors name file:line:col.
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Union

from crl.proto import caffe_schema
from crl.proto.errors import ProtoTextError
from crl.proto.message import Message
from crl.proto.schema import ParamBlock, validate
from crl.proto.text_format import parse_file, parse_text, prototxt_path


@dataclass(frozen=True)
class ParamSpec:
    """Per-parameter-blob settings (`param { name lr_mult decay_mult }`); a non-empty `name`
    shares the blob with every layer that uses the same name."""

    name: str = ""
    lr_mult: float = 1.0
    decay_mult: float = 1.0


@dataclass(frozen=True)
class StateRule:
    """A NetStateRule: which phase / level / stages a layer belongs to."""

    phase: Optional[str] = None
    min_level: Optional[int] = None
    max_level: Optional[int] = None
    stages: tuple = ()
    not_stages: tuple = ()

    def met_by(self, phase: str, level: int = 0, stages: tuple = ()) -> bool:
        """Caffe's `Net::StateMeetsRule`."""
        if self.phase is not None and self.phase != phase:
            return False
        if self.min_level is not None and level < self.min_level:
            return False
        if self.max_level is not None and level > self.max_level:
            return False
        if any(stage not in stages for stage in self.stages):
            return False
        return not any(stage in stages for stage in self.not_stages)


@dataclass
class LayerSpec:
    """One layer as written: type string, blob names, parameter blocks and rules.

    `loss_weights` is as written (one per top, possibly empty: the net applies Caffe's default of
    1 for a loss layer's first top). `params` holds the parameter blocks present, by field name.
    """

    name: str
    type: str
    bottoms: list
    tops: list
    params: dict
    param_specs: list
    loss_weights: list
    propagate_down: list
    include: list
    exclude: list
    message: Message
    filename: str
    line: int
    col: int

    def block(self, name: str) -> ParamBlock:
        """The parameter block `name` (e.g. "convolution_param") with caffe.proto defaults."""
        schema = caffe_schema.PARAM_BLOCKS[name]
        return ParamBlock(self.params.get(name), schema, self.filename, self.line, self.col)

    def error(self, text: str, field_name: str = None) -> ProtoTextError:
        """A ProtoTextError at this layer's field `field_name` (or at the layer itself)."""
        entry = self.message.field(field_name, None) if field_name else None
        line, col = (entry.line, entry.col) if entry else (self.line, self.col)
        return ProtoTextError(self.filename, line, col, f"layer '{self.name}' ({self.type}): {text}")

    def in_state(self, phase: str, level: int = 0, stages: tuple = ()) -> bool:
        """Whether Caffe's FilterNet keeps this layer for the given net state."""
        if self.include:
            return any(rule.met_by(phase, level, stages) for rule in self.include)
        return not any(rule.met_by(phase, level, stages) for rule in self.exclude)


@dataclass
class NetSpec:
    """A whole net: its layers in file order plus net-level inputs (`input:` fields)."""

    name: str
    layers: list
    inputs: dict = field(default_factory=dict)
    filename: str = "<string>"

    def layers_for(self, phase: str, level: int = 0, stages: tuple = ()) -> list:
        """The layers a net built in `phase` contains, in file order."""
        if phase not in caffe_schema.PHASES:
            raise ValueError(f"phase: expected one of {caffe_schema.PHASES}, found {phase!r}")
        return [layer for layer in self.layers if layer.in_state(phase, level, tuple(stages))]


def _rule(msg: Message) -> StateRule:
    return StateRule(msg.get("phase"), msg.get("min_level"), msg.get("max_level"),
                     tuple(msg.get_all("stage")), tuple(msg.get_all("not_stage")))


def _param_blocks(msg: Message) -> dict:
    return {name: msg.get(name) for name in caffe_schema.PARAM_BLOCKS if msg.has(name)}


def _layer(msg: Message, legacy: bool) -> LayerSpec:
    if legacy:
        layer_type = caffe_schema.V1_TYPES[msg.get("type")] if msg.has("type") else ""
        names, lrs, decays = msg.get_all("param"), msg.get_all("blobs_lr"), msg.get_all("weight_decay")
        count = max(len(names), len(lrs), len(decays))
        param_specs = [ParamSpec(names[i] if i < len(names) else "",
                                 lrs[i] if i < len(lrs) else 1.0,
                                 decays[i] if i < len(decays) else 1.0) for i in range(count)]
        propagate_down = []
    else:
        layer_type = msg.get("type", "")
        param_specs = [ParamSpec(p.get("name", ""), p.get("lr_mult", 1.0), p.get("decay_mult", 1.0))
                       for p in msg.get_all("param")]
        propagate_down = msg.get_all("propagate_down")
    include = [_rule(rule) for rule in msg.get_all("include")]
    if msg.has("phase") and not include:
        include = [StateRule(phase=msg.get("phase"))]
    layer = LayerSpec(
        name=msg.get("name", ""), type=layer_type, bottoms=msg.get_all("bottom"),
        tops=msg.get_all("top"), params=_param_blocks(msg), param_specs=param_specs,
        loss_weights=msg.get_all("loss_weight"), propagate_down=propagate_down, include=include,
        exclude=[_rule(rule) for rule in msg.get_all("exclude")], message=msg,
        filename=msg.filename, line=msg.line, col=msg.col)
    if not layer.type:
        raise layer.error("expected a 'type' field, found none")
    if layer.include and layer.exclude:
        raise layer.error("expected include or exclude rules, found both (Caffe forbids it)",
                          "exclude")
    if layer.propagate_down and len(layer.propagate_down) != len(layer.bottoms):
        raise layer.error(f"expected one propagate_down per bottom ({len(layer.bottoms)}), "
                          f"found {len(layer.propagate_down)}", "propagate_down")
    return layer


def _net_inputs(msg: Message) -> dict:
    """Net-level `input:` blobs with their shapes from `input_shape` or groups of 4 `input_dim`."""
    names, shapes, dims = msg.get_all("input"), msg.get_all("input_shape"), msg.get_all("input_dim")
    if shapes and len(shapes) != len(names):
        raise msg.error(f"expected one input_shape per input ({len(names)}), found {len(shapes)}",
                        msg.field("input_shape"))
    if dims and len(dims) != 4 * len(names):
        raise msg.error(f"expected 4 input_dim per input ({4 * len(names)}), found {len(dims)}",
                        msg.field("input_dim"))
    for entry in [*msg.fields, *(field for shape in shapes for field in shape)]:
        if entry.name in ("input_dim", "dim") and entry.value < 1:
            raise msg.error(f"expected input dimensions of at least 1, found {entry.value}", entry)
    if shapes:
        return {name: tuple(shape.get_all("dim")) for name, shape in zip(names, shapes)}
    return {name: tuple(dims[4 * i:4 * i + 4]) if dims else None for i, name in enumerate(names)}


def _load(source) -> Message:
    if isinstance(source, Message):
        return source
    path = prototxt_path(source)
    return parse_text(source) if path is None else parse_file(path)


# Fields of Caffe's SolverParameter that no NetParameter has: a file holding them is a solver.
SOLVER_FIELDS = ("base_lr", "lr_policy", "max_iter", "net", "train_net", "solver_type",
                 "momentum", "stepvalue", "snapshot", "snapshot_prefix")


def _refuse_solver(msg: Message) -> None:
    """A solver prototxt given where a net is expected gets its own message."""
    found = [name for name in msg.names() if name in SOLVER_FIELDS]
    if found and not (msg.has("layer") or msg.has("layers")):
        raise msg.error(f"expected a net prototxt (layer {{ ... }} entries), found a solver "
                        f"prototxt (it sets {', '.join(found)}); pass the net spec instead",
                        msg.field(found[0]))


def parse_net(source: Union[str, Path, Message]) -> NetSpec:
    """A NetSpec from a prototxt path, prototxt text, or an already parsed Message.

    A string is told from a path by `prototxt_path`'s rule; a path with no file raises
    FileNotFoundError.
    Raises ProtoTextError (file:line:col) for malformed text and for unknown or mistyped fields
    in known blocks.
    """
    msg = _load(source)
    _refuse_solver(msg)
    msg = validate(msg, caffe_schema.NET)
    if msg.has("layer") and msg.has("layers"):
        raise msg.error("expected either 'layer' or legacy 'layers' entries, found both",
                        msg.field("layers"))
    layers = [_layer(m, legacy=False) for m in msg.get_all("layer")]
    layers += [_layer(m, legacy=True) for m in msg.get_all("layers")]
    return NetSpec(name=msg.get("name", ""), layers=layers, inputs=_net_inputs(msg),
                   filename=msg.filename)
