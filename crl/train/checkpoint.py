"""Training checkpoints: a model file (crl.io.model_file) plus what resuming needs, and the
folder a run writes them to (checkpoint names, the last-checkpoint pointer, pruning).

A checkpoint holds everything an exact continuation needs (`--resume`) and everything an
initialisation needs (`--weights`): the model-file keys (model, stage_prefixes, spec_text,
input_mean, layout) and

    optimizer     optimizer.state_dict()
    schedule      {"segment": "1F", "schedule": "1F-2F", "solver": {...SolverConfig fields}}
    iteration     updates applied so far (Caffe's iter_)
    rng           torch / numpy / python RNG states
    extra         loop state (e.g. the loss history for Caffe's average_loss)

Checkpoints are read back with crl.io.model_file.read_model_file.
"""

import random
import re
from pathlib import Path

import numpy as np
import torch

from crl.io.model_file import atomic_torch_save, atomic_write_text, model_payload

CHECKPOINT_PATTERN = re.compile(r"^checkpoint_iter_(\d+)\.pt$")
LAST_POINTER = "last_checkpoint"
FINAL_NAME = "model_final.pt"


def checkpoint_name(iteration):
    return f"checkpoint_iter_{iteration:08d}.pt"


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


def save_checkpoint(path, *, model_state, stage_prefixes, optimizer_state, schedule, iteration,
                    spec_text, extra=None):
    """Write one checkpoint atomically; returns its path."""
    payload = {
        **model_payload(model_state, stage_prefixes, spec_text),
        "optimizer": optimizer_state,
        "schedule": schedule,
        "iteration": int(iteration),
        "rng": rng_state(),
        "extra": dict(extra or {}),
    }
    atomic_torch_save(payload, path)
    return Path(path)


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
