"""Slim model files: a training checkpoint without the optimizer and RNG state.

What ships in the repository (and what users pass around) is the model alone: weights,
the stage specs they were trained with, the input mean and where they came from. Storing
the weights in float16 halves the file; they are cast back to float32 on load, which
changes predictions by far less than a pixel (measured by the tests).
"""

from pathlib import Path


from crl.inference.predictor import read_model_file
from crl.train.checkpoint import atomic_torch_save

KEEP = ("model", "stage_prefixes", "spec_text", "input_mean", "schedule", "iteration", "layout")


def slim_model_file(source, destination, half=False, note=""):
    """Copy the inference part of checkpoint `source` to `destination` (atomically).

    half: store weight tensors (ndim > 1) as float16. note: free text kept as provenance
    (e.g. the command that trained the model). Returns the destination path.
    """
    payload = read_model_file(source)
    slim = {key: payload[key] for key in KEEP if key in payload}
    if half:
        # Only the weight tensors: biases and the input means are tiny and stay float32.
        slim["model"] = {name: tensor.half() if tensor.is_floating_point() and tensor.dim() > 1
                         else tensor for name, tensor in slim["model"].items()}
    slim["provenance"] = {"source": Path(source).name, "note": note,
                          "weights_dtype": "float16" if half else "float32"}
    atomic_torch_save(slim, destination)
    return Path(destination)
