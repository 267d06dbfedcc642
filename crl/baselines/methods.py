"""Turning a --method argument into a sample method: `method(sample) -> 1 x H x W`.

    "sgbm"                  -> OpenCV StereoSGBM (crl.baselines.sgbm)
    an existing file (.pt)  -> crl.inference.load_predictor(path, device) (the trained CRL)
    an existing directory   -> precomputed predictions (crl.baselines.predictions)

Pair methods -- callables (left, right) -> disparity, as SGBM and the inference API
are -- are adapted to take the whole sample.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable

import torch

from crl.baselines.predictions import PredictionsDirectory
from crl.baselines.sgbm import SGBM


def from_pair_method(pair_method: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]):
    """(left, right) -> disparity  ==>  sample -> disparity."""

    def method(sample: dict) -> torch.Tensor:
        with torch.no_grad():
            return pair_method(sample["left"], sample["right"])

    return method


def load_checkpoint_method(path: str, device: str = "cpu"):
    """The trained model's (left, right) -> disparity callable, via crl.inference.load_predictor."""
    try:
        inference = importlib.import_module("crl.inference")
        load_predictor = inference.load_predictor
    except (ImportError, AttributeError) as error:
        raise RuntimeError(
            f"checkpoint evaluation needs crl.inference.load_predictor(path, device), which is not available "
            f"({type(error).__name__}: {error}); evaluate {path} once the inference API has landed"
        ) from error
    return load_predictor(path, device=device)


def resolve_method(spec: str, *, num_disparities: int | None = None, device: str = "cpu"):
    """The sample method named by `spec` ("sgbm", a checkpoint file, or a predictions directory)."""
    if spec == "sgbm":
        return from_pair_method(SGBM(num_disparities=num_disparities))
    if os.path.isfile(spec):
        return from_pair_method(load_checkpoint_method(spec, device))
    if os.path.isdir(spec):
        return PredictionsDirectory(spec)
    raise ValueError(
        f"--method {spec!r} is neither 'sgbm', an existing checkpoint file, nor a predictions directory"
    )
