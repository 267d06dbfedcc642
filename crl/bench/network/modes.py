"""The ways one TEST-phase net can run a pass on a CPU, each as a function of (left, right).

A mode is built from a net and a net input shape and gives `run(left, right) -> {blob:
disparity}` at net size (N x 1 x H x W, in net-input pixels):

    eager-fp32-nchw   the nets' own layout, float32: the reference
    eager-fp32-cl     weights and activations channels_last (crl infer's default)
    eager-bf16-cl     channels_last, bfloat16 autocast (crl infer --bf16)
    winograd-fp32-cl  channels_last, the wide 3 x 3 layers by Winograd (crl infer --winograd)
    fused-fp32-cl     channels_last, each leaky ReLU inside its convolution's oneDNN kernel,
                      weights packed (crl infer --fuse)
    fused-winograd-fp32-cl  both (crl infer --fuse --winograd)
    compiled-fp32     torch.compile (inductor, frozen weights; crl.inference.compiled)
    compiled-bf16     the same under bfloat16 autocast (crl infer --compile --bf16)
    onnxruntime-fp32  the file `crl export x.onnx` writes, in ONNX Runtime's CPU provider

The torch modes go through crl.inference.compiled, the Predictor's own path. ONNX files
carry the final disparity only, so `blobs` holds that one for onnxruntime.
"""

import copy
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn as nn

from crl.inference.compiled import compile_forward, forward_blobs
from crl.net.fuse import fuse_activations
from crl.ops.winograd import use_winograd


@dataclass(frozen=True)
class Mode:
    """How a mode runs: the layout, the autocast type, the engine, Winograd or not, fused or not."""

    name: str
    memory_format: torch.memory_format
    autocast_dtype: torch.dtype | None
    engine: str  # "eager", "compiled" or "onnxruntime"
    winograd: bool = False
    fuse: bool = False


MODES = {mode.name: mode for mode in (
    Mode("eager-fp32-nchw", torch.contiguous_format, None, "eager"),
    Mode("eager-fp32-cl", torch.channels_last, None, "eager"),
    Mode("eager-bf16-cl", torch.channels_last, torch.bfloat16, "eager"),
    Mode("winograd-fp32-cl", torch.channels_last, None, "eager", winograd=True),
    Mode("fused-fp32-cl", torch.channels_last, None, "eager", fuse=True),
    Mode("fused-winograd-fp32-cl", torch.channels_last, None, "eager", winograd=True, fuse=True),
    Mode("compiled-fp32", torch.channels_last, None, "compiled"),
    Mode("compiled-bf16", torch.channels_last, torch.bfloat16, "compiled"),
    Mode("onnxruntime-fp32", torch.contiguous_format, None, "onnxruntime"),
)}
REFERENCE = "eager-fp32-nchw"


def parse_modes(text: str) -> list:
    """'a,b' -> [Mode a, Mode b]; ValueError naming the unknown ones and the known ones."""
    names = [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in names if name not in MODES]
    if unknown or not names:
        raise ValueError(f"--modes: unknown {unknown or 'empty list'}; known: {', '.join(MODES)}")
    return [MODES[name] for name in names]


def stage_blobs(network: nn.Module) -> list:
    """The disparity blobs a Predictor returns: pr_s1 and the last stage's, or the one."""
    from crl.net.cascade import STAGE1_DISPARITY

    if getattr(network, "stages", None) is None:
        return [network.disparity_blob]
    return [STAGE1_DISPARITY, network.disparity_blob]


class NetCopies:
    """One copy of a net per memory layout, Winograd and fusion setting (.to(memory_format)
    converts the weights in place, and the settings are the layers', so two cannot share one
    module); every copy in eval mode."""

    def __init__(self, network: nn.Module):
        self._source = network.eval()
        self._copies: dict = {}

    def get(self, memory_format: torch.memory_format, winograd: bool = False,
            fuse: bool = False) -> nn.Module:
        key = (memory_format, winograd, fuse)
        if key not in self._copies:
            network = copy.deepcopy(self._source).to(memory_format=memory_format).eval()
            use_winograd(network, winograd)
            fuse_activations(network, fuse)
            self._copies[key] = network
        return self._copies[key]


def onnx_session(network: nn.Module, shape: tuple, threads: int, folder: str):
    """Export `network` at `shape` as `crl export` does (crl.export.export_network) into
    `folder`, and open it in ONNX Runtime's CPU provider with `threads` intra-op threads."""
    import onnxruntime

    from crl.export import export_network

    name = f"{network.disparity_blob}_{'x'.join(map(str, shape))}_{id(network)}.onnx"
    path = export_network(network, Path(folder) / name, shape[-2:], "onnx", batch=shape[0])
    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    return onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def build_runner(mode: Mode, copies: NetCopies, shape: tuple, threads: int,
                 folder: str | None = None) -> Callable[[torch.Tensor, torch.Tensor], dict]:
    """`mode` of the net in `copies` at input `shape` (N, 3, H, W) -> run(left, right).

    Inputs are taken in any layout and brought to the mode's. onnxruntime needs `folder`
    for the exported file. Compiled modes compile on their first call (under no_grad)."""
    network = copies.get(mode.memory_format, mode.winograd, mode.fuse)
    if mode.engine == "onnxruntime":
        session = onnx_session(network, shape, threads, folder or tempfile.mkdtemp())
        blob = network.disparity_blob

        def run_onnx(left: torch.Tensor, right: torch.Tensor) -> dict:
            feeds = {"left": left.contiguous().numpy(), "right": right.contiguous().numpy()}
            return {blob: torch.from_numpy(session.run(["disparity"], feeds)[0])}

        return run_onnx
    forward = forward_blobs(network, stage_blobs(network), "cpu", mode.autocast_dtype)
    if mode.engine == "compiled":
        forward = compile_forward(forward)

    def run_torch(left: torch.Tensor, right: torch.Tensor) -> dict:
        with torch.no_grad():
            return forward(left.contiguous(memory_format=mode.memory_format),
                           right.contiguous(memory_format=mode.memory_format))

    return run_torch
