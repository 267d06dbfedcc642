"""Training checkpoints: one torch.save'd dict per snapshot, written atomically.

A checkpoint holds everything an exact continuation needs (`--resume`) and everything an
initialisation needs (`--weights`):

    model         plain state_dict of the trained module (the input-mean buffers included)
    stage_prefixes  key prefix of each network stage inside `model` ("" for a single net)
    optimizer     optimizer.state_dict()
    schedule      {"segment": "1F", "schedule": "1F-2F", "solver": {...SolverConfig fields}}
    iteration     updates applied so far (Caffe's iter_)
    rng           torch / numpy / python RNG states
    spec_text     {stage name: prototxt text} of the nets that were trained
    input_mean    {buffer name: tensor}, the per-channel means stored with the model
    extra         loop state (e.g. the loss history for Caffe's average_loss)
    layout        the concat layout of the specs the weights were trained with (LAYOUT)

Files are written to a temporary name in the same folder, flushed to disk, then renamed,
so a run killed mid-write never leaves a truncated checkpoint behind.
"""

import os
import random
import re
from pathlib import Path

import numpy as np
import torch

from crl.io.safe_load import ModelFileError, safe_load

CHECKPOINT_PATTERN = re.compile(r"^checkpoint_iter_(\d+)\.pt$")
LAST_POINTER = "last_checkpoint"
FINAL_NAME = "model_final.pt"

# The channel order of the specs' concats, which the weights of every layer reading one depend
# on. 2: the releases' order (docs/prototxt.md); 1 (files without the key): conv_redir before
# corr, decoder deconvolution + skip + prediction, DispFulNet's level 0 deconv0 + prediction +
# left, the stage-2 stack left + right + left_s + err + pr_s1. `crl convert --relayout` turns a
# layout-1 file into a layout-2 one.
LAYOUT = 2


class LayoutError(ValueError):
    """A model file in another concat layout than the specs; the message names the file and
    the command that converts it."""


def layout_of(payload):
    return payload.get("layout", 1) if isinstance(payload, dict) else None


def check_layout(payload, path):
    """Raise LayoutError unless `payload` (a checkpoint or model file) is in LAYOUT."""
    found = layout_of(payload)
    if found != LAYOUT:
        raise LayoutError(f"{path}: weights in concat layout {found}, the specs use layout {LAYOUT} "
                          f"(the releases' concat order); convert the file with "
                          f"`crl convert --relayout {path} NEW.pt` and use NEW.pt")


def checkpoint_name(iteration):
    return f"checkpoint_iter_{iteration:08d}.pt"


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


def rng_state():
    return {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),
        "python": random.getstate(),
    }


def restore_rng_state(state):
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def input_mean_buffers(state_dict):
    """The per-channel input-mean buffers (docs/conventions.md §1) out of a model state_dict."""
    return {name: tensor.clone() for name, tensor in state_dict.items() if "mean" in name.split(".")[-1]}


def save_checkpoint(path, *, model_state, stage_prefixes, optimizer_state, schedule, iteration,
                    spec_text, extra=None):
    """Write one checkpoint atomically; returns its path."""
    payload = {
        "model": model_state,
        "stage_prefixes": list(stage_prefixes),
        "optimizer": optimizer_state,
        "schedule": schedule,
        "iteration": int(iteration),
        "rng": rng_state(),
        "spec_text": dict(spec_text),
        "input_mean": input_mean_buffers(model_state),
        "extra": dict(extra or {}),
        "layout": LAYOUT,
    }
    atomic_torch_save(payload, path)
    return Path(path)


def load_checkpoint(path):
    """The checkpoint at `path`; a LayoutError if its weights are in another concat layout
    than LAYOUT (`crl convert --relayout` reads any)."""
    payload = safe_load(path)
    if not isinstance(payload, dict) or "model" not in payload:
        raise ModelFileError(f"{path}: not a crl checkpoint (it holds no 'model')")
    check_layout(payload, path)
    return payload


def write_last_pointer(folder, path):
    atomic_write_text(Path(path).name + "\n", Path(folder) / LAST_POINTER)


def latest_checkpoint(folder):
    """The newest resumable checkpoint in `folder`, or None.

    Prefers the `last_checkpoint` pointer (detectron2's convention); falls back to the
    highest checkpoint_iter_*.pt when the pointer is missing.
    """
    folder = Path(folder)
    pointer = folder / LAST_POINTER
    if pointer.is_file():
        candidate = folder / pointer.read_text().strip()
        if candidate.is_file():
            return candidate
    found = sorted((int(m.group(1)), p) for p in folder.glob("checkpoint_iter_*.pt")
                   if (m := CHECKPOINT_PATTERN.match(p.name)))
    return found[-1][1] if found else None


def split_stages(model_state, stage_prefixes):
    """A checkpoint's model state -> one plain state_dict per stage, prefixes stripped."""
    stages = []
    for prefix in stage_prefixes:
        stages.append({k[len(prefix):]: v for k, v in model_state.items() if k.startswith(prefix)})
    return stages


def prune_checkpoints(folder, keep):
    """Delete all but the `keep` newest checkpoint_iter_*.pt of `folder` (keep <= 0: none
    deleted); model_final.pt and the checkpoint the pointer names always stay."""
    if keep <= 0:
        return []
    folder = Path(folder)
    pointer = folder / LAST_POINTER
    pinned = pointer.read_text().strip() if pointer.is_file() else None
    found = sorted((int(m.group(1)), p) for p in folder.glob("checkpoint_iter_*.pt")
                   if (m := CHECKPOINT_PATTERN.match(p.name)))
    removed = []
    for _, path in found[:-keep]:
        if path.name != pinned:
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed
