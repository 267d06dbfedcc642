"""Slim model files: a training checkpoint without the optimizer and RNG state.

What ships in the repository (and what users pass around) is the model alone: weights,
the stage specs they were trained with, the input mean and where they came from. Storing
the weights in float16 halves the file; they are cast back to float32 on load, which
changes predictions by far less than a pixel (measured by the tests).
"""

from pathlib import Path


from crl.inference.predictor import read_model_file
from crl.train.checkpoint import atomic_torch_save

KEEP = ("model", "stage_prefixes", "spec_text", "input_mean", "schedule", "iteration", "layout",
        "disparity_range")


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
    """Copy the inference part of checkpoint `source` to `destination` (atomically).

    source: a checkpoint, or a list of snapshots of one net, whose weights are averaged
    (the rest comes from the last). half: store weight tensors (ndim > 1) as float16. note:
    free text kept as provenance (e.g. the command that trained the model). disparity_range:
    the largest disparity (net-input pixels) the model was trained on, kept so that inference
    can warn when a map saturates near it. Returns the destination path.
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
