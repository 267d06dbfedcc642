"""Every prediction a model makes on the way to its answer, each brought to the input
images' size: how much each refinement level adds.

The crl specs name a stage's predictions pr_s<stage> (full resolution) and
pr_s<stage>_<k> (1/k of it). Stage 2 of a cascade also holds stage 1's (`pr_s1`, and
`pr_s1_16` ... resampled from it to add its residuals to), so a stage's levels are only
those with its own number. Every level carries full-resolution pixels (docs/conventions.md §1), so a
coarse one is only upsampled, bilinearly, as `InputFit.from_net` brings the answer back.
"""

import re

import torch

from crl.inference.fit import fit_pair
from crl.net.cascade import STAGE1_DISPARITY

PREDICTION_BLOB = re.compile(r"^pr_s(?P<stage>\d+)(?:_(?P<downscale>\d+))?$")


def level_blobs(network) -> list:
    """The blob requests of every prediction level of `network` (a CaffeNet, or a Cascade
    whose requests name the stage: "0:pr_s1_64"), coarse to fine, stage by stage."""
    stages = getattr(network, "stages", None)
    nets = list(stages) if stages is not None else [network]
    requests = []
    for index, net in enumerate(nets):
        levels = []
        for name in net.blob_shapes:
            match = PREDICTION_BLOB.match(name)
            if match and (stages is None or int(match["stage"]) == index + 1):
                levels.append((-int(match["downscale"] or 1), name))
        prefix = f"{index}:" if stages is not None else ""
        requests += [prefix + name for _, name in sorted(levels)]
    if not requests:
        raise ValueError("the net has no prediction blobs named pr_s<stage>[_<k>]; "
                         f"its blobs are {sorted(nets[0].blob_shapes)}")
    return requests


@torch.no_grad()
def predict_levels(predictor, left, right, stage1_truth=None) -> dict:
    """left, right: 3 x H x W in [0, 1] -> {level: (1 x H x W disparity, (h, w) the level's
    size in the net)}, coarse to fine, stage by stage; the keys are the blob names without
    the stage prefix ("pr_s1_64", ..., "pr_s2"). One pass of the whole pair (no bands).

    stage1_truth (1 x H x W, NaN or inf = unknown; a cascade only): stage 2 is handed the
    truth as stage 1's answer, stage 1's own where the truth is unknown, so that its levels
    show what stage 2 does to a right input. Stage 1's levels are its own either way."""
    network = predictor.network
    requests = level_blobs(network)
    if stage1_truth is not None and getattr(network, "stages", None) is None:
        raise ValueError("stage1_truth: the model is one net, not a cascade; there is no stage 2 "
                         "to hand the truth to")
    net_left, net_right, fit = fit_pair(left.float(), right.float(), predictor.fit_mode)
    net_left, net_right = (view.to(predictor.device, memory_format=predictor.memory_format)
                           for view in (net_left, net_right))
    dtype = predictor.autocast_dtype
    with torch.autocast(predictor.device.type, dtype=dtype, enabled=dtype is not None):
        outputs = network(left=net_left, right=net_right, blobs=requests)
        if stage1_truth is not None:
            truth, known = fit.disparity_to_net(stage1_truth.float()[None].to(predictor.device))
            given = torch.where(known, truth, outputs[STAGE1_DISPARITY].float())
            stage2 = [request for request in requests if request.startswith("1:")]
            outputs.update(network.refine(given, blobs=stage2, left=net_left, right=net_right))
    levels = {}
    for request in requests:
        level = outputs[request].float()
        disparity = fit.from_net(level).clamp_min(0).cpu()[0]
        levels[request.split(":")[-1]] = (disparity, tuple(level.shape[-2:]))
    return levels
