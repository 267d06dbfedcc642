"""Fuse each (de)convolution with the in-place ReLU that follows it, for CPU inference.

Every convolution of the CRL nets but the prediction heads is followed by an in-place leaky
ReLU (slope 0.1). Run apart, the ReLU reads and writes the whole blob once more; oneDNN can
apply it to the convolution's output while it is still in registers (a post-op,
`torch.ops.mkldnn._convolution_pointwise`, the kernels inductor's CPU fusion calls). The
fused layer also keeps its weights in oneDNN's blocked layout, packed once, so a pass does
not reorder them again.

The fusion changes where the activation runs, not what the net computes: the layers that
take it apply the same ReLU themselves wherever the fused kernel does not apply (autograd,
autocast, another device or type, Winograd), and the ReLU layers they took it from pass
their input through. Only an in-place ReLU right after the convolution is taken, so no
layer ever sees the convolution's output before its ReLU.
"""

import torch.nn as nn

from crl.layers.convolution import Convolution
from crl.layers.elementwise import ReLU


def _fusable_steps(network: nn.Module):
    """(convolution, [its ReLUs]) for each Convolution step of each CaffeNet in `network`
    whose every top is rectified in place by the steps right after it, with one slope."""
    for net in network.modules():
        steps = getattr(net, "_steps", None)
        if not steps:
            continue
        for index, step in enumerate(steps):
            if not isinstance(step.module, Convolution):
                continue
            following = steps[index + 1 : index + 1 + len(step.tops)]
            relus = [s for s in following
                     if isinstance(s.module, ReLU) and len(s.bottoms) == 1 and s.tops == s.bottoms]
            if len(relus) != len(step.tops) or sorted(s.bottoms[0] for s in relus) != sorted(step.tops):
                continue
            if len({s.module.negative_slope for s in relus}) != 1:
                continue
            yield step.module, [s.module for s in relus]


def fuse_activations(network: nn.Module, enabled: bool = True) -> int:
    """Moves each convolution's following in-place ReLU into it (or back, `enabled=False`);
    returns how many convolutions take one. The outputs are the same either way, to float
    rounding."""
    count = 0
    for convolution, relus in _fusable_steps(network):
        convolution.activation_slope = relus[0].negative_slope if enabled else None
        for relu in relus:
            relu.absorbed = enabled
        count += 1
    return count
