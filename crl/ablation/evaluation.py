"""Scoring one trained model: EPE / 3PE on the held-out split of its dataset and on real pairs.

The held-out split is the one the model's last segment validated on while training (its
options.json: dataset, folder, dataset options, crop). Each pair goes through
crl.inference's Predictor, the way `crl infer` and crl evaluate run a model: the
TEST-phase net, the DispNet fit (resize to multiples of 64, disparity rescaled by the width
ratio), disparities clamped to >= 0. EPE and 3PE are pooled over all valid pixels of a set by
crl.metrics' MetricAccumulator, as crl evaluate pools them (stored as "epe" and "three_pe",
the keys of the results already written).

Results are kept in `evaluation.json` beside the checkpoint and reused while the checkpoint
file is unchanged.
"""

import json
from pathlib import Path

from crl.train.schedule import parse_schedule
from crl.train.segment import VALIDATION_SPLITS

HELD_OUT = "val"
CACHE = "evaluation.json"


def held_out_dataset(options):
    """The held-out split a segment validated on, from its options.json -> (dataset, 'name split')."""
    from crl.data import make_dataset

    (segment,) = parse_schedule(options["segment"])
    dataset_options = dict(options["dataset_options"])
    if segment.dataset == "synthetic":
        # As crl.train.segment renders them: scenes the size of the training crop unless set.
        dataset_options.setdefault("height", options["crop"][0])
        dataset_options.setdefault("width", options["crop"][1])
    split = options["val_split"] or VALIDATION_SPLITS.get(segment.dataset, "val")
    dataset = make_dataset(segment.dataset, options["data_root"] or None, split, **dataset_options)
    # The folder is named: a FlyingThings3D-layout folder may hold our rendered scenes, and the
    # heading must not pass them off as the paper's FlyingThings3D test split.
    if options["data_root"]:
        return dataset, f"{segment.dataset} layout, {split} split of {options['data_root']}"
    return dataset, f"{segment.dataset} {split}"


def pooled_metrics(predictor, dataset, max_samples=0):
    """{"epe", "three_pe", "pixels", "samples"} of `predictor` over the first `max_samples`
    samples of `dataset` (0: all)."""
    from crl.metrics import MetricAccumulator
    from crl.metrics.errors import THREE_PE

    count = min(len(dataset), max_samples) if max_samples else len(dataset)
    accumulator = MetricAccumulator(thresholds=(THREE_PE,))
    for index in range(count):
        sample = dataset[index]
        accumulator.update(predictor(sample["left"], sample["right"]), sample["disparity"])
    figures = accumulator.summary()["all"]
    if figures["pixels"] == 0:
        raise ValueError(f"{count} samples with no valid ground-truth pixel")
    return {"epe": figures["epe"], "three_pe": figures["bad3"], "pixels": figures["pixels"],
            "samples": count}


def real_dataset(text):
    """--real NAME[:SPLIT] -> (name, split); the split defaults to 'test'."""
    name, _, split = text.partition(":")
    return name, split or "test"


def _stamp(path):
    stat = Path(path).stat()
    return [stat.st_size, stat.st_mtime_ns]


def evaluate_model(checkpoint, real=("motorcycle",), max_samples=0, device="cpu"):
    """({set: metrics + "description"}, whether any was computed rather than reused) for the
    held-out split (key "val", at most `max_samples` samples, 0: all) and each real dataset in
    `real` (whole; "NAME" or "NAME:SPLIT", the key as given)."""
    from crl.data import make_dataset
    from crl.inference import load_predictor

    checkpoint = Path(checkpoint)
    cache_path = checkpoint.parent / CACHE
    cache = json.loads(cache_path.read_text()) if cache_path.is_file() else {}
    if cache.get("checkpoint") != [checkpoint.name, *_stamp(checkpoint)]:
        cache = {"checkpoint": [checkpoint.name, *_stamp(checkpoint)], "sets": {}}
    wanted = {HELD_OUT: max_samples, **{name: 0 for name in real}}
    results, predictor = {}, None
    for name, cap in wanted.items():
        cached = cache["sets"].get(name)
        if cached is not None and cached["max_samples"] == cap:
            results[name] = cached
            continue
        if predictor is None:
            predictor = load_predictor(checkpoint, device=device)
        if name == HELD_OUT:
            options = json.loads((checkpoint.parent / "options.json").read_text())
            dataset, description = held_out_dataset(options)
        else:
            dataset_name, split = real_dataset(name)
            dataset, description = make_dataset(dataset_name, None, split), name
        results[name] = {**pooled_metrics(predictor, dataset, cap), "description": description,
                         "max_samples": cap}
        cache["sets"][name] = results[name]
        cache_path.write_text(json.dumps(cache, indent=2) + "\n")
    return results, predictor is not None
