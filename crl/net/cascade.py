"""The CRL cascade, composed from two stage specs by blob names (docs/conventions.md §3).

Stage 1 (DispNetC or DispFulNet) sees the cascade inputs it declares (`left`, `right`, and
`disp_gt` in TRAIN); stage 2 (DispResNet or DispNetS) sees the same plus `pr_s1`, stage 1's
disparity at full resolution. When stage 1 predicts at a coarser scale (DispNetC: 1/2), the
composition upsamples its disparity blob to the size of `left` with a Resample layer
(LINEAR: bilinear, half-pixel centres); the values are not rescaled, since every scale
carries full-resolution pixels (docs/conventions.md §1). Each stage keeps its own blob namespace and
modules (`cascade.stages[0]`, `cascade.stages[1]`); their output and loss names must differ,
which our specs guarantee (`loss_s1_*` / `loss_s2_*`).
"""

from dataclasses import replace

import torch
import torch.nn as nn

from crl.layers.sampling import Resample
from crl.net.builder import build_net
from crl.net.caffe_net import CaffeNet, group_params, weighted_loss
from crl.proto import NetSpec, parse_net

STAGE1_DISPARITY = "pr_s1"


class Cascade(nn.Module):
    """Two CaffeNets run in sequence, with the same API as one CaffeNet.

    `stages`: the two nets. `freeze_stage(0)` fixes stage 1: no gradients, kept in eval mode
    (its stored mean stays as is) even when the cascade is put in training mode, and run
    under no_grad. Blob requests name a stage: `blobs=["0:conv3", "1:res_1"]`.
    """

    def __init__(self, stage1: CaffeNet, stage2: CaffeNet, upsample: bool):
        super().__init__()
        self.stages = nn.ModuleList([stage1, stage2])
        self.upsample = Resample("LINEAR", antialias=False) if upsample else None
        self.frozen = set()
        # Training only: (stage-1 disparity, disp_gt) -> the map stage 2 is given
        # (crl.train.truth_mix); None gives it stage 1's own.
        self.stage1_transform = None
        self.input_names = list(dict.fromkeys(
            stage1.input_names + [n for n in stage2.input_names if n != STAGE1_DISPARITY]))
        self.loss_weights = {**stage1.loss_weights, **stage2.loss_weights}
        self.output_names = list(dict.fromkeys(
            stage1.output_names + [STAGE1_DISPARITY] + stage2.output_names))
        self.disparity_blob = stage2.disparity_blob
        self.setup_log = [replace(entry, name=f"{index}:{entry.name}")
                          for index, stage in enumerate((stage1, stage2)) for entry in stage.setup_log]
        # Named as in the cascade's state_dict ("stages.1.conv1.weight").
        self.param_entries = [replace(entry, name=f"stages.{index}.{entry.name}")
                              for index, stage in enumerate((stage1, stage2))
                              for entry in stage.param_entries]

    def freeze_stage(self, index: int, frozen: bool = True) -> "Cascade":
        """Freeze (or unfreeze) stage `index`: requires_grad off and eval mode."""
        stage = self.stages[index]
        stage.requires_grad_(not frozen)
        if frozen:
            self.frozen.add(index)
            stage.eval()
        else:
            self.frozen.discard(index)
            stage.train(self.training)
        return self

    def train(self, mode: bool = True) -> "Cascade":
        super().train(mode)
        for index in self.frozen:
            self.stages[index].eval()
        return self

    def _run(self, index: int, inputs: dict, blobs: list) -> dict:
        stage = self.stages[index]
        feed = {name: inputs[name] for name in stage.input_names if name in inputs}
        if index in self.frozen:
            with torch.no_grad():
                return stage(blobs=blobs, **feed)
        return stage(blobs=blobs, **feed)

    @staticmethod
    def _split_requests(blobs) -> list:
        """["0:conv3", "1:res_1"] -> [[stage 1's names], [stage 2's names]]."""
        requests = [[], []]
        for request in blobs or ():
            stage, _, name = request.partition(":")
            if stage not in ("0", "1") or not name:
                raise KeyError(f"blobs: expected 'stage:blob' with stage 0 or 1, found {request!r}")
            requests[int(stage)].append(name)
        return requests

    def _second_stage(self, stage1_disparity, names, inputs) -> dict:
        """Stage 2 on the given stage-1 disparity: its outputs and the requested "1:blob"s."""
        second = self._run(1, {**inputs, STAGE1_DISPARITY: stage1_disparity}, names)
        outputs = {name: second[name] for name in self.stages[1].output_names}
        outputs.update((f"1:{name}", second[name]) for name in names)
        return outputs

    def forward(self, blobs=None, **inputs) -> dict:
        """inputs by name (left, right[, disp_gt]) -> outputs of both stages, plus `pr_s1`
        (stage 1's full-resolution disparity) and any requested `"k:blob"`."""
        missing = [name for name in self.input_names if name not in inputs]
        unknown = [name for name in inputs if name not in self.input_names]
        if missing or unknown:
            raise TypeError(f"cascade: expected inputs {self.input_names}, missing {missing}, "
                            f"unexpected {unknown}")
        requests = self._split_requests(blobs)
        stage1 = self.stages[0]
        first = self._run(0, inputs, requests[0] + [stage1.disparity_blob])
        disparity = first[stage1.disparity_blob]
        if self.upsample is not None:
            disparity = self.upsample(disparity, inputs["left"])
        given = disparity
        if self.training and self.stage1_transform is not None and "disp_gt" in inputs:
            given = self.stage1_transform(disparity, inputs["disp_gt"])
        outputs = {name: first[name] for name in stage1.output_names}
        outputs[STAGE1_DISPARITY] = disparity
        outputs.update(self._second_stage(given, requests[1], inputs))
        outputs.update((f"0:{name}", first[name]) for name in requests[0])
        return outputs

    def refine(self, stage1_disparity: torch.Tensor, blobs=None, **inputs) -> dict:
        """Stage 2 alone, on a stage-1 disparity the caller gives (N x 1 x H x W at the size
        of `left`, in its pixels): what stage 2 makes of any input, the truth included.
        Returns stage 2's outputs and any requested `"1:blob"`."""
        requests = self._split_requests(blobs)
        if requests[0]:
            raise KeyError(f"blobs: refine runs stage 2 only, expected '1:blob', found "
                           f"{['0:' + name for name in requests[0]]}")
        return self._second_stage(stage1_disparity, requests[1], inputs)

    def total_loss(self, outputs: dict, stages=(0, 1)) -> torch.Tensor:
        """sum of loss_weight x loss top over the loss tops of the given stages (both by
        default; `stages=(1,)` when stage 1 is frozen)."""
        weights = {}
        for index in stages:
            weights.update(self.stages[index].loss_weights)
        return weighted_loss(weights, outputs)

    def param_groups(self, base_lr: float, weight_decay: float) -> list:
        """Optimizer groups over both stages (a frozen stage contributes nothing)."""
        return group_params(self.param_entries, base_lr, weight_decay)


def _declared_inputs(spec, phase: str) -> set:
    """Names of the input blobs a spec declares for `phase` (net-level or Input layers)."""
    names = set(spec.inputs)
    for layer in spec.layers_for(phase):
        if layer.type == "Input":
            names.update(layer.tops)
    return names


def _shapes_for(spec, phase: str, input_shapes: dict) -> dict:
    """The entries of input_shapes that name inputs of this stage."""
    names = _declared_inputs(spec, phase)
    return {name: shape for name, shape in input_shapes.items() if name in names}


def build_cascade(specs, phase: str = "TRAIN", input_shapes: dict = None) -> Cascade:
    """Cascade of two stage specs (paths, prototxt text or NetSpecs), e.g.
    `build_cascade(["prototxt/dispfulnet.prototxt", "prototxt/dispresnet.prototxt"])` is CRL.

    input_shapes: as for build_net, for the cascade inputs; stage 2's `pr_s1` gets the shape
    of `left` with one channel.
    """
    if len(specs) != 2:
        raise ValueError(f"specs: expected two stage specs, found {len(specs)}")
    spec1, spec2 = (s if isinstance(s, NetSpec) else parse_net(s) for s in specs)
    input_shapes = dict(input_shapes or {})
    stage1 = build_net(spec1, phase, _shapes_for(spec1, phase, input_shapes))
    left = stage1.blob_shapes.get("left") if "left" in stage1.input_names else None
    if left is None or stage1.disparity_blob is None:
        raise ValueError(f"specs[0]: expected a stage-1 net with input 'left' and a one-channel "
                         f"disparity output, found inputs {stage1.input_names}, disparity "
                         f"{stage1.disparity_blob}")
    stage2_shapes = {**input_shapes, STAGE1_DISPARITY: (left[0], 1, *left[2:])}
    stage2 = build_net(spec2, phase, _shapes_for(spec2, phase, stage2_shapes))
    if STAGE1_DISPARITY not in stage2.input_names:
        raise ValueError(f"specs[1]: expected a stage-2 net with input '{STAGE1_DISPARITY}', "
                         f"found inputs {stage2.input_names}")
    clashes = set(stage1.output_names + [STAGE1_DISPARITY]) & set(stage2.output_names)
    if clashes:
        raise ValueError(f"specs: expected distinct output names per stage, found "
                         f"{sorted(clashes)} in both")
    upsample = tuple(stage1.blob_shapes[stage1.disparity_blob][2:]) != tuple(left[2:])
    return Cascade(stage1, stage2, upsample)
