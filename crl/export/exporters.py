"""A TEST-phase net (CaffeNet or Cascade) -> a TorchScript file, an ExportedProgram or ONNX.

Every format wraps the net in `FinalDisparity`: left, right N x 3 x H x W (RGB in [0, 1],
H and W multiples of 64; the stored input mean is subtracted inside) -> the final disparity
N x 1 x H x W, in pixels of that input. Bringing a pair of another size to the net (the
DispNet resize, crl.util.input_fit) stays with the caller.

Loading a TorchScript file or an ExportedProgram that calls torch.ops.crl.* needs those
ops registered first: `import crl.ops` (or torch.ops.load_library on crl/_C*.so). `load`
does that. The ONNX file uses standard operators only (crl/export/portable_ops.py).
"""

import copy
import importlib.util
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import torch
import torch.nn as nn

from crl.util.input_fit import NET_MULTIPLE
# The sides a dynamic-shape ExportedProgram accepts, in multiples of 64: 128 to 4096 pixels.
# (A side of 64 makes the coarsest level 1 pixel, a size torch.export specialises; export
# with dynamic=False for it.)
MIN_SIDE_MULTIPLES, MAX_SIDE_MULTIPLES = 2, 64
FORMATS = {"torchscript": ".pt", "export": ".pt2", "onnx": ".onnx"}


class FinalDisparity(nn.Module):
    """forward(left, right) -> network's final disparity blob (N x 1 x H x W); the tensor
    (not the dict of blobs) is what tracing and ONNX need."""

    def __init__(self, network: nn.Module):
        super().__init__()
        if network.disparity_blob is None:
            raise ValueError("network: expected a net with a one-channel disparity output, "
                             "found none (was it built in phase TEST?)")
        self.network = network
        self.blob = network.disparity_blob

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        return self.network(left=left, right=right)[self.blob]


class SizeGuard(nn.Module):
    """A scripted front of a traced net: refuses inputs of another size than the trace's
    (the Downsample sizes are constants in the trace), with a message that says so."""

    def __init__(self, traced: nn.Module, height: int, width: int):
        super().__init__()
        self.traced = traced
        self.height = height
        self.width = width

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        if (left.dim() != 4 or left.size(1) != 3 or left.size(2) != self.height
                or left.size(3) != self.width or left.shape != right.shape):
            raise RuntimeError(f"left, right: expected N x 3 x {self.height} x {self.width} "
                               f"(the size this TorchScript model was traced at), got "
                               f"{left.shape} and {right.shape}")
        return self.traced(left, right)


def check_size(size: Sequence[int], argument: str = "size") -> tuple[int, int]:
    """(H, W) -> (H, W), refusing sides that are not positive multiples of 64; the message
    names `argument`."""
    height, width = (int(side) for side in size)
    if height <= 0 or width <= 0 or height % NET_MULTIPLE or width % NET_MULTIPLE:
        raise ValueError(f"{argument}: expected H x W with positive multiples of {NET_MULTIPLE} "
                         f"(the net's six stride-2 levels), found {height} x {width}")
    return height, width


def example_inputs(size: Sequence[int], batch: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    """Random left, right of batch x 3 x H x W in [0, 1] for tracing."""
    height, width = check_size(size)
    if batch < 1:
        raise ValueError(f"batch: expected at least 1, found {batch}")
    generator = torch.Generator().manual_seed(0)
    return tuple(torch.rand(batch, 3, height, width, generator=generator) for _ in range(2))


def _frozen(network: nn.Module) -> FinalDisparity:
    """A copy of the net, wrapped, in eval mode with gradients off (the export is for
    inference; the caller's net keeps its mode and its requires_grad flags)."""
    return FinalDisparity(copy.deepcopy(network).eval().requires_grad_(False)).eval()


def to_torchscript(network: nn.Module, size: Sequence[int],
                   batch: int = 1) -> torch.jit.ScriptModule:
    """torch.jit.trace at `size` (any batch runs afterwards), fronted by SizeGuard."""
    module = _frozen(network)
    inputs = example_inputs(size, batch)
    with warnings.catch_warnings():
        # torch 2.13 marks jit.trace deprecated; it is still the way to a TorchScript file.
        warnings.filterwarnings("ignore", message=r".*torch\.jit\.trace.*deprecated")
        with torch.no_grad():
            # check_trace would rerun the net twice more (a minute at full width on 2 cores);
            # tests/test_export.py compares traced and eager outputs instead.
            traced = torch.jit.trace(module, inputs, check_trace=False)
    return torch.jit.script(SizeGuard(traced, *check_size(size)))


def dynamic_shapes() -> dict:
    """Any batch and any H, W multiple of 64 from 128 to 4096, for both inputs."""
    dim = torch.export.Dim
    batch = dim("batch", min=1, max=1024)
    height = NET_MULTIPLE * dim("height_64", min=MIN_SIDE_MULTIPLES, max=MAX_SIDE_MULTIPLES)
    width = NET_MULTIPLE * dim("width_64", min=MIN_SIDE_MULTIPLES, max=MAX_SIDE_MULTIPLES)
    shape = {0: batch, 2: height, 3: width}
    return {"left": shape, "right": shape}


def to_exported_program(network: nn.Module, size: Sequence[int], batch: int = 1,
                        dynamic: bool = True) -> torch.export.ExportedProgram:
    """torch.export.export of the wrapped net; with `dynamic` the program takes any batch
    and any sides that are multiples of 64 from 128 to 4096 (the custom ops' register_fake
    give the shapes), else exactly batch x 3 x H x W."""
    if dynamic:
        # torch.export specialises sizes of 0 and 1, so the trace needs a batch of two and
        # sides of two multiples of 64 at least (the coarsest level is H / 64 x W / 64).
        sides = tuple(max(side, MIN_SIDE_MULTIPLES * NET_MULTIPLE) for side in check_size(size))
        return torch.export.export(_frozen(network), example_inputs(sides, max(batch, 2)),
                                   dynamic_shapes=dynamic_shapes())
    return torch.export.export(_frozen(network), example_inputs(size, batch))


def to_onnx(network: nn.Module, size: Sequence[int], batch: int = 1) -> "torch.onnx.ONNXProgram":
    """-> torch.onnx.ONNXProgram at a fixed size, with the crl ops replaced by their
    standard-operator formulas (portable_ops). Needs the onnx and onnxscript packages."""
    from crl.export.portable_ops import decompositions

    missing = [name for name in ("onnx", "onnxscript") if importlib.util.find_spec(name) is None]
    if missing:
        raise ImportError(f"ONNX export needs {' and '.join(missing)}, not installed here: "
                          f"pip install onnx onnxscript")
    program = to_exported_program(network, size, batch, dynamic=False)
    portable = program.run_decompositions(decompositions())
    return torch.onnx.export(portable, example_inputs(size, batch), dynamo=True,
                             input_names=["left", "right"], output_names=["disparity"],
                             external_data=False, verbose=False)


def format_for(path: str | Path, file_format: str | None = None) -> str:
    """The format named, or the one the suffix of `path` implies (.pt, .pt2, .onnx)."""
    if file_format is None:
        by_suffix = {suffix: name for name, suffix in FORMATS.items()}
        file_format = by_suffix.get(Path(path).suffix)
        if file_format is None:
            raise ValueError(f"{path}: cannot tell the format from the suffix; expected one of "
                             f"{', '.join(FORMATS.values())} or a format "
                             f"({', '.join(FORMATS)})")
    if file_format not in FORMATS:
        raise ValueError(f"format: expected one of {', '.join(FORMATS)}, found {file_format!r}")
    return file_format


def export_network(network: nn.Module, path: str | Path, size: Sequence[int],
                   file_format: str | None = None, batch: int = 1,
                   dynamic: bool = True) -> Path:
    """Write `network` to `path` in `file_format` (default: from the suffix). Returns the path."""
    file_format = format_for(path, file_format)
    check_size(size)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if file_format == "torchscript":
        to_torchscript(network, size, batch).save(str(path))
    elif file_format == "export":
        torch.export.save(to_exported_program(network, size, batch, dynamic), str(path))
    else:
        to_onnx(network, size, batch).save(str(path))
    return path


def export_model_file(model_path: str | Path, path: str | Path, size: Sequence[int],
                      file_format: str | None = None, batch: int = 1,
                      dynamic: bool = True) -> Path:
    """A crl checkpoint / model file -> `path` (the net rebuilt from its stored specs)."""
    from crl.inference.predictor import Predictor

    network = Predictor.from_checkpoint(model_path,
                                        memory_format=torch.contiguous_format).network
    return export_network(network, path, size, file_format, batch, dynamic)


def load(path: str | Path) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """A file written by export_network -> a callable (left, right) -> disparity:
    torch.jit.load for .pt, torch.export.load(...).module() for .pt2. Registers the crl ops
    first, which both need. (ONNX files are for onnxruntime and the like.)"""
    import crl.ops  # noqa: F401  (registers torch.ops.crl.*, which the files call)

    file_format = format_for(path)
    if not Path(path).is_file():
        raise FileNotFoundError(f"{path}: no such file")
    if file_format == "torchscript":
        return torch.jit.load(str(path))
    if file_format == "export":
        return torch.export.load(str(path)).module()
    raise ValueError(f"{path}: ONNX files are run with onnxruntime, not loaded into torch")
