"""CaffeNet: a built net that runs Caffe's blob graph (made by `crl.net.build_net`).

Forward walks the layers in file order over a dict of blobs: each step looks its bottoms up
by name, calls its module, and binds its tops (rebinding a name is Caffe's in-place layer).
That is the whole per-layer overhead: a dict lookup per blob.
"""

from dataclasses import dataclass, field
from typing import NamedTuple, Optional

import torch
import torch.nn as nn


@dataclass
class SetupEntry:
    """One line of the setup log: what Caffe prints while it sets a layer up."""

    name: str
    type: str
    bottoms: list
    tops: list
    bottom_shapes: list
    top_shapes: list
    params: int
    macs: int
    spec: object = field(repr=False, default=None)

    def __str__(self) -> str:
        shapes = ", ".join(f"{top} {'x'.join(map(str, shape)) or 'scalar'}"
                           for top, shape in zip(self.tops, self.top_shapes))
        return f"{self.name} ({self.type}) -> {shapes or '(no tops)'}; {self.params} params"


@dataclass(frozen=True)
class ParamEntry:
    """A learnable tensor with its Caffe multipliers; `name` is its state_dict key."""

    name: str
    param: nn.Parameter
    lr_mult: float
    decay_mult: float


class Step(NamedTuple):
    """One layer of the forward pass (a tuple, so the loop unpacks it cheaply)."""

    module: nn.Module
    bottoms: tuple
    tops: tuple
    detach: Optional[tuple]  # per bottom, True where propagate_down is false; None if none is


def group_params(entries, base_lr: float, weight_decay: float) -> list:
    """Optimizer groups, one per (lr_mult, decay_mult): lr = base_lr * lr_mult, weight_decay =
    weight_decay * decay_mult. Tensors with lr_mult 0 (Caffe: not learned) or
    requires_grad False (a frozen stage) are left out. Each group also carries `lr_mult`,
    `decay_mult` and `param_names` so a scheduler can rescale it and a log can name it."""
    groups = {}
    for entry in entries:
        if entry.lr_mult == 0 or not entry.param.requires_grad:
            continue
        key = (entry.lr_mult, entry.decay_mult)
        group = groups.setdefault(key, {
            "params": [], "param_names": [], "lr": base_lr * entry.lr_mult,
            "weight_decay": weight_decay * entry.decay_mult,
            "lr_mult": entry.lr_mult, "decay_mult": entry.decay_mult})
        group["params"].append(entry.param)
        group["param_names"].append(entry.name)
    return list(groups.values())


def weighted_loss(loss_weights: dict, outputs: dict) -> torch.Tensor:
    """sum over loss tops of loss_weight x top (summed over its elements, as Caffe does)."""
    missing = [name for name in loss_weights if name not in outputs]
    if missing:
        raise KeyError(f"outputs: expected the loss tops {sorted(loss_weights)}, missing {missing}")
    total = None
    for name, weight in loss_weights.items():
        term = weight * outputs[name].sum()
        total = term if total is None else total + term
    if total is None:
        raise ValueError("total_loss: this net has no loss tops (was it built in phase TEST?)")
    return total


class CaffeNet(nn.Module):
    """A net built from a prototxt.

    Attributes: `phase`; `input_names` (blobs the caller feeds); `output_names` (tops no later
    layer consumes, plus every loss top); `loss_weights` {top: weight}; `blob_shapes` (shapes
    inferred at build time); `setup_log` (SetupEntry per layer); `disparity_blob` (the finest
    one-channel output of the TEST phase; None if the net has none).
    Submodules are named after the layers, so state_dict keys read `conv1.weight`.
    """

    def __init__(self, name: str, phase: str):
        super().__init__()
        self.name, self.phase = name, phase
        self.input_names: list = []
        self.output_names: list = []
        self.loss_weights: dict = {}
        self.blob_shapes: dict = {}
        self.setup_log: list = []
        self.disparity_blob: Optional[str] = None
        self.param_entries: list = []
        self._steps: list = []
        self._plan: tuple = self._graph_plan()  # rebuilt by add_step

    @property
    def steps(self) -> tuple:
        """The layers in the spec's order, each a Step (module, bottoms, tops, detach)."""
        return tuple(self._steps)

    def forward(self, blobs=None, **inputs) -> dict:
        """Run the net on input blobs given by name (N x C x H x W tensors).

        Returns {name: tensor} for `output_names`, plus any blob named in `blobs` (its value
        after the last layer that writes it, as in Caffe).
        """
        unknown = [name for name in inputs if name not in self.input_names]
        missing = [name for name in self.input_names if name not in inputs]
        if unknown or missing:
            raise TypeError(f"{self.name or 'net'} ({self.phase}): expected inputs "
                            f"{self.input_names}, missing {missing}, unexpected {unknown}")
        last_reads, top_names = self._plan
        keep = set(self.output_names)
        for name in blobs or ():
            if name not in top_names and name not in self.input_names:
                raise KeyError(f"blobs: no blob named {name!r} in {self.name or 'net'} "
                               f"({self.phase}); blobs are {sorted(self.blob_shapes)}")
            keep.add(name)
        values = dict(inputs)
        for (module, bottoms, tops, detach), done in zip(self._steps, last_reads):
            if detach is None:
                result = module(*[values[b] for b in bottoms])
            else:
                result = module(*[values[b].detach() if d else values[b]
                                  for b, d in zip(bottoms, detach)])
            if len(tops) == 1:
                values[tops[0]] = result
            else:
                values.update(zip(tops, result))
            # Drop the blobs no later layer reads, so that each can be freed as soon as
            # nothing else holds it (autograd keeps what backward needs): at full resolution
            # the peak is then the widest cut of the graph, not the sum of every blob.
            for name in done:
                if name not in keep:
                    values.pop(name, None)
        return {name: values[name] for name in [*self.output_names, *(blobs or ())]}

    def add_step(self, module: nn.Module, bottoms, tops, detach: Optional[tuple] = None) -> None:
        """Append a layer to the forward pass (the builder's job, in file order): `module`
        reads the blobs `bottoms` and binds `tops`; `detach` as in Step."""
        self._steps.append(Step(module, tuple(bottoms), tuple(tops), detach))
        self._plan = self._graph_plan()

    def _graph_plan(self) -> tuple:
        """(per step, the blobs it is the last step to read; every blob a step binds).
        Built when the net is built, not on the first forward: forward runs every iteration
        while the graph does not change, and a plan filled lazily inside a torch.compile
        trace would become a guard that fails on the next call and compiles the net again."""
        last = {}
        for index, step in enumerate(self._steps):
            for name in step.bottoms:
                last[name] = index
        last_reads = [[] for _ in self._steps]
        for name, index in last.items():
            last_reads[index].append(name)
        return last_reads, {top for step in self._steps for top in step.tops}

    def total_loss(self, outputs: dict) -> torch.Tensor:
        """sum of loss_weight x loss top over this net's loss tops."""
        return weighted_loss(self.loss_weights, outputs)

    def param_groups(self, base_lr: float, weight_decay: float) -> list:
        """torch optimizer groups honouring each parameter's lr_mult and decay_mult."""
        return group_params(self.param_entries, base_lr, weight_decay)

    def format_setup_log(self) -> str:
        """The setup log, one layer per line."""
        return "\n".join(str(entry) for entry in self.setup_log)
