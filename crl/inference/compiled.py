"""The net's forward pass as one function of (left, right), eager or through torch.compile.

Eager is the reference. `compile=True` hands the same function to TorchInductor (its C++ /
OpenMP backend on CPUs) with freezing, which is where an inference pass on a CPU gains:

- Freezing makes the weights constants of the graph, so what eager redoes on every call is
  done once at compile time: under bfloat16 autocast the fp32 -> bf16 weight casts (eager
  casts all 78.8 M weights of the full-width cascade on each pass) and the reorder of each
  weight into oneDNN's blocked layout.
- Inductor's oneDNN passes (they run on frozen graphs only) fuse each leaky ReLU into its
  convolution as a post-op, so the activation does not make a second trip through memory;
  concats and the remaining pointwise ops become generated loops, and buffers are planned.

Shapes are static (`dynamic=False`): a net input size (after the fit to multiples of 64)
compiles on its first call, which takes tens of seconds to minutes on two cores (most of
it g++ on the generated kernels; docs/inference.md), and later calls at that size reuse it.
Each size holds its own frozen copy of the weights. torch keeps at most
`torch._dynamo.config.recompile_limit` sizes per function (8 by default); beyond that it
warns and runs the further sizes eagerly. Since a compile is long and otherwise silent, a
line on stderr says when a size starts compiling and another how long it took.

The custom ops run as themselves inside the compiled graph (their `register_fake` rules give
inductor the shapes; under autocast they keep their float32 rule, crl/ops/_autocast.py).
"""

import sys
import time
from collections.abc import Callable, Sequence
from typing import Optional

import torch
import torch.nn as nn

Forward = Callable[[torch.Tensor, torch.Tensor], dict]


def forward_blobs(network: nn.Module, blobs: Sequence[str], device_type: str,
                  autocast_dtype: Optional[torch.dtype] = None) -> Forward:
    """(left, right) N x 3 x H x W -> {blob: tensor} for `blobs`, the net run under
    autocast to `autocast_dtype` when one is given. Returning only `blobs` lets a compiled
    graph drop the other outputs (the coarse TEST-phase predictions) as it goes."""
    names = tuple(blobs)

    def forward(left: torch.Tensor, right: torch.Tensor) -> dict:
        with torch.autocast(device_type, dtype=autocast_dtype,
                            enabled=autocast_dtype is not None):
            outputs = network(left=left, right=right)
        return {name: outputs[name] for name in names}

    return forward


def report_to_stderr(line: str) -> None:
    """Print `line` on stderr; through tqdm, so that a progress bar on screen stays whole."""
    from tqdm import tqdm

    tqdm.write(line, file=sys.stderr)


def compile_forward(forward: Forward, fullgraph: bool = False,
                    report: Callable[[str], None] = report_to_stderr) -> Forward:
    """torch.compile(forward) for inference: inductor, static shapes, frozen weights.

    Freezing applies to calls made with gradients off (Predictor.predict runs under
    no_grad); the weights are read when a size is compiled, so changing them afterwards does
    not reach the compiled graph. `fullgraph=True` turns a graph break into an error (the
    tests use it to show that the shipped specs compile whole). `report` gets a line when a
    new input (shape, dtype, device) starts compiling and one with the seconds its first call
    took, compile included.
    """
    from torch._dynamo import config as dynamo_config
    from torch._inductor import config as inductor_config  # loads inductor: only when asked

    compiled = torch.compile(forward, backend="inductor", dynamic=False, fullgraph=fullgraph)
    seen = set()

    def run(left: torch.Tensor, right: torch.Tensor) -> dict:
        key = (tuple(left.shape), tuple(right.shape), left.dtype, left.device)
        # Past the recompile limit torch runs new sizes eagerly: nothing to announce.
        announce = key not in seen and len(seen) < dynamo_config.recompile_limit
        if announce:
            size = f"{left.shape[-2]} x {left.shape[-1]}"
            report(f"compiling the net for its {size} input (once per size; a minute or more "
                   f"on a CPU)")
            start = time.perf_counter()
        # Dynamo reads the freezing flag while it traces (parameters become constants of the
        # graph rather than inputs), not only inductor while it compiles, so the flag is set
        # around the call, which is where tracing happens; torch.compile(options=...) would
        # reach inductor alone and leave nothing to freeze.
        with inductor_config.patch(freezing=True):
            outputs = compiled(left, right)
        if announce:
            seen.add(key)
            report(f"compiled the net for its {size} input in {time.perf_counter() - start:.1f} s")
        return outputs

    return run
