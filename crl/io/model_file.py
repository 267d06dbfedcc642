"""crl model files: the one format that training writes, inference reads and convert rewrites.

A model file is one torch.save'd dict. Every one holds:

    model           plain state_dict of the net (the input-mean buffers included)
    stage_prefixes  key prefix of each network stage inside `model` ("" for a single net)
    spec_text       {stage name: prototxt text} of the nets the weights belong to
    input_mean      {buffer name: tensor}, the per-channel means stored with the model
    layout          the concat layout of those specs (LAYOUT)

A training checkpoint adds what resuming needs (crl.train.checkpoint: optimizer, RNG,
iteration, schedule, loop state); a slim file (`slim_model_file`) keeps the inference part
and adds `provenance` and, optionally, `disparity_range`.

Files are written to a temporary name in the same folder, flushed to disk, then renamed,
so a process killed mid-write never leaves a truncated file behind.

A `.pt` file is a pickle, and unpickling may call any function the file names: a model file
handed around could run a shell command the moment it is loaded. `read_model_file`, the one
reader, loads with `torch.load(weights_only=True)`, which rebuilds only tensors, numbers,
strings, lists, tuples and dicts, plus the numpy names that a checkpoint's numpy RNG state
needs (an array of integers rebuilt by numpy, and its dtype; an array's own contents go
through the same allowlist). A file naming anything else is refused in one line that names
the file and the object.
"""

from __future__ import annotations

import os
import pickle
import re
from pathlib import Path

import numpy as np
import torch

# The channel order of the specs' concats, which the weights of every layer reading one depend
# on. 2: the releases' order (docs/prototxt.md); 1 (files without the key): conv_redir before
# corr, decoder deconvolution + skip + prediction, DispFulNet's level 0 deconv0 + prediction +
# left, the stage-2 stack left + right + left_s + err + pr_s1. `crl convert --relayout` turns a
# layout-1 file into a layout-2 one.
LAYOUT = 2

# What a slim model file keeps of a checkpoint.
KEEP = ("model", "stage_prefixes", "spec_text", "input_mean", "schedule", "iteration", "layout",
        "disparity_range")


class ModelFileError(ValueError):
    """A model file or checkpoint that is missing, unreadable, in another concat layout than
    the specs, or holding what it should not; the message is one line naming the file."""


# np.random.get_state() pickles as an ndarray of uint32 rebuilt by numpy's _reconstruct.
_NUMPY_CORE = getattr(np, "_core", None) or np.core  # numpy 2 renamed np.core to np._core
_NUMPY_RNG_STATE = [_NUMPY_CORE.multiarray._reconstruct, np.ndarray, np.dtype,
                    type(np.dtype(np.uint32))]

_UNSUPPORTED = re.compile(r"Unsupported global: GLOBAL (\S+)")


def _safe_load(path) -> object:
    """The payload of the torch file at `path`, on the CPU, loaded weights-only.

    Raises ModelFileError (one line naming the file) when the file is missing, not a torch
    file, truncated, or names a Python object outside the allowlist.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: no such checkpoint")
    try:
        with torch.serialization.safe_globals(_NUMPY_RNG_STATE):
            return torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, OSError, ValueError) as error:
        found = _UNSUPPORTED.search(str(error))
        if found:
            raise ModelFileError(f"{path}: refused: the file holds a Python object ({found.group(1)}) "
                                 f"that a model file does not need; nothing of it was run (only "
                                 f"tensors, numbers, strings and RNG states are loaded)") from None
        raise ModelFileError(f"{path}: not a readable checkpoint (truncated, or not a torch file: "
                             f"{_first_line(error)})") from None


def _first_line(error: BaseException) -> str:
    """The gist of a library's message: torch's unpickling errors run to a paragraph."""
    text = str(error).split("WeightsUnpickler error:", 1)[-1]
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[0].split(". ")[0][:200] if lines else type(error).__name__


def layout_of(payload):
    return payload.get("layout", 1) if isinstance(payload, dict) else None


def check_layout(payload, path):
    """Raise ModelFileError unless `payload` (a checkpoint or model file) is in LAYOUT."""
    found = layout_of(payload)
    if found != LAYOUT:
        raise ModelFileError(f"{path}: weights in concat layout {found}, the specs use layout "
                             f"{LAYOUT} (the releases' concat order); convert the file with "
                             f"`crl convert --relayout {path} NEW.pt` and use NEW.pt")


def read_model_file(path, any_layout=False):
    """The model file or checkpoint at `path`, loaded weights-only (`_safe_load`), checked to
    carry a model and its specs, in LAYOUT unless `any_layout` (what `crl convert
    --relayout` reads). Raises ModelFileError otherwise."""
    path = Path(path)
    payload = _safe_load(path)
    missing = [key for key in ("model", "spec_text") if key not in payload] \
        if isinstance(payload, dict) else ["model", "spec_text"]
    if missing:
        raise ModelFileError(f"{path}: not a crl checkpoint (missing {missing})")
    if not any_layout:
        check_layout(payload, path)
    return payload


def atomic_torch_save(obj, path):
    """torch.save to `path` via a temp file + fsync + rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.{os.getpid()}")
    with open(tmp, "wb") as handle:
        torch.save(obj, handle)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def atomic_write_text(text, path):
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp.{os.getpid()}")
    with open(tmp, "w") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def input_mean_buffers(state_dict):
    """The per-channel input-mean buffers (docs/conventions.md §1) out of a model state_dict."""
    return {name: tensor.clone() for name, tensor in state_dict.items() if "mean" in name.split(".")[-1]}


def model_payload(model_state, stage_prefixes, spec_text):
    """The keys every model file holds (listed above) for the weights `model_state`."""
    return {"model": model_state, "stage_prefixes": list(stage_prefixes),
            "spec_text": dict(spec_text), "input_mean": input_mean_buffers(model_state),
            "layout": LAYOUT}


def average_weights(payloads, names):
    """The model weights of several checkpoints of one net, averaged (float64 sums cast
    back); counters and other integer tensors are the last checkpoint's."""
    first = payloads[0]
    for payload, name in zip(payloads[1:], names[1:]):
        if payload.get("spec_text") != first.get("spec_text") or payload["model"].keys() != first["model"].keys():
            raise ValueError(f"{name}: another net than {names[0]}'s; only snapshots of one net average")
        for key, tensor in payload["model"].items():
            if tensor.shape != first["model"][key].shape:
                raise ValueError(f"{name}: {key} is {tuple(tensor.shape)}, {tuple(first['model'][key].shape)} "
                                 f"in {names[0]}")
    last = payloads[-1]["model"]
    return {key: (sum(p["model"][key].double() for p in payloads) / len(payloads)).to(tensor.dtype)
            if tensor.is_floating_point() else tensor for key, tensor in last.items()}


def slim_model_file(source, destination, half=False, note="", disparity_range=None):
    """Copy the inference part of checkpoint `source` to `destination` (atomically): the
    weights, the stage specs, the input mean and where they came from, without the optimizer
    and RNG state.

    source: a checkpoint, or a list of snapshots of one net, whose weights are averaged
    (the rest comes from the last). half: store weight tensors (ndim > 1) as float16, which
    halves the file; they are cast back to float32 on load, which changes predictions by far
    less than a pixel (measured by the tests). note: free text kept as provenance (e.g. the
    command that trained the model). disparity_range: the largest disparity (net-input
    pixels) the model was trained on, kept so that inference can warn when a map saturates
    near it. Returns the destination path.
    """
    sources = [source] if isinstance(source, (str, Path)) else list(source)
    if not sources:
        raise ValueError("slim_model_file: no checkpoint given")
    payloads = [read_model_file(path) for path in sources]
    payload = payloads[-1]
    slim = {key: payload[key] for key in KEEP if key in payload}
    if len(payloads) > 1:
        slim["model"] = average_weights(payloads, [str(path) for path in sources])
    if half:
        # Only the weight tensors: biases and the input means are tiny and stay float32.
        slim["model"] = {name: tensor.half() if tensor.is_floating_point() and tensor.dim() > 1
                         else tensor for name, tensor in slim["model"].items()}
    if disparity_range is not None:
        if not disparity_range > 0:
            raise ValueError(f"disparity_range: expected a positive number of pixels, got {disparity_range}")
        slim["disparity_range"] = float(disparity_range)
    slim["provenance"] = {"source": " + ".join(Path(path).name for path in sources), "note": note,
                          "weights_dtype": "float16" if half else "float32"}
    atomic_torch_save(slim, destination)
    return Path(destination)


def write_model_file(model_file, state, destination, note=""):
    """A model file of new weights for the net `model_file` describes (what
    Predictor.from_checkpoint read, less its weights: specs, layout, input mean, range).
    Written atomically; returns the destination path."""
    payload = {key: model_file[key] for key in KEEP if key in model_file and key != "model"}
    payload["model"] = state
    payload["provenance"] = {"source": Path(model_file.get("path", "")).name, "note": note,
                             "weights_dtype": "float32"}
    atomic_torch_save(payload, destination)
    return Path(destination)
