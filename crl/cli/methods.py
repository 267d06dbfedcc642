"""Turning a --method argument into a sample method: `method(sample) -> 1 x H x W`.

    "sgbm"                  -> OpenCV StereoSGBM (crl.baselines.sgbm)
    an existing file (.pt)  -> crl.inference.load_predictor(path, device) (the trained CRL)
    "default"               -> the shipped model (crl/models/default.pt)
    "stage1:MODEL"          -> stage 1's map (pr_s1) of the cascade MODEL (a file or "default")
    an existing directory   -> precomputed predictions (crl.baselines.predictions)

A model named twice (MODEL and stage1:MODEL, to compare a cascade with its stage 1) is loaded
once and run once per sample.

Pair methods -- callables (left, right) -> disparity, as SGBM and the inference API
are -- are adapted to take the whole sample.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import torch

from crl.baselines.predictions import PredictionsDirectory
from crl.baselines.sgbm import SGBM
from crl.models import DEFAULT_NAME, resolve_model
from crl.net.cascade import STAGE1_DISPARITY  # stage 1's final map in a cascade


def from_pair_method(pair_method: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]):
    """(left, right) -> disparity  ==>  sample -> disparity."""

    def method(sample: dict) -> torch.Tensor:
        with torch.no_grad():
            return pair_method(sample["left"], sample["right"])

    return method


def load_checkpoint_method(path: str, device: str = "cpu"):
    """The trained model's (left, right) -> disparity callable (crl.inference.load_predictor)."""
    from crl.inference import load_predictor  # torch-heavy: only when a model is evaluated

    return load_predictor(path, device=device)


STAGE1 = "stage1:"


class ModelPasses:
    """One model's passes, shared by the methods that read its stages: the last sample's
    stage maps are kept, so a cascade and its stage 1 cost one pass a sample."""

    def __init__(self, predictor, path: str):
        self.predictor, self.path = predictor, path
        self._last = (None, None)

    def stages(self, sample: dict) -> dict:
        if self._last[0] is not sample:
            with torch.no_grad():
                self._last = (sample, self.predictor.predict(sample["left"], sample["right"]).stages)
        return self._last[1]

    def method(self, blob: str | None = None):
        """sample -> the map of `blob` (None: the model's final one)."""
        blobs = self.predictor.stage_blobs
        if blob is not None and (len(blobs) < 2 or blob not in blobs):
            raise ValueError(f"--method {STAGE1}{self.path}: one net, not a cascade; it has no "
                             f"stage 1 apart from its output")
        blob = blob or blobs[-1]
        return lambda sample: self.stages(sample)[blob]


def _model_path(spec: str) -> str:
    """"default" -> the shipped model's path; anything else as it is (a file, a folder or
    neither: resolve_method tells them apart)."""
    return str(resolve_model(spec, "--method")) if spec == DEFAULT_NAME else spec


def resolve_method(spec: str, *, num_disparities: int | None = None, device: str = "cpu",
                   models: dict | None = None):
    """The sample method named by `spec` ("sgbm", a checkpoint file or "default", "stage1:"
    and one of those, or a predictions directory). `models` ({path: ModelPasses}, kept by
    the caller across calls) shares one model's passes between its methods."""
    if spec == "sgbm":
        return from_pair_method(SGBM(num_disparities=num_disparities))
    stage1 = spec.startswith(STAGE1)
    path = _model_path(spec[len(STAGE1):] if stage1 else spec)
    if os.path.isfile(path):
        models = {} if models is None else models
        if path not in models:
            models[path] = ModelPasses(load_checkpoint_method(path, device), path)
        return models[path].method(STAGE1_DISPARITY if stage1 else None)
    if stage1:
        raise ValueError(f"--method {spec!r}: {STAGE1} takes a model file or 'default'")
    if os.path.isdir(spec):
        return PredictionsDirectory(spec)
    raise ValueError(
        f"--method {spec!r} is neither 'sgbm', 'default', {STAGE1}MODEL, an existing checkpoint "
        f"file, nor a predictions directory"
    )
