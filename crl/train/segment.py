"""One schedule segment end to end: options -> data, model, solver, Trainer -> final weights.

This is what `crl train` runs; `tools/train.sh` calls it once per segment, passing the
previous segment's `model_final.pt` as `weights`.
"""

import json
import random
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from crl.io.model_file import read_model_file
from crl.layers.loss import L1Loss
from crl.ops.device import bf16_emulation_warning
from crl.ops.winograd import use_winograd
from crl.train import checkpoint as ckpt
from crl.train.batches import training_batches
from crl.train.distributed import init_distributed, shutdown_distributed
from crl.train.model import SegmentModel, read_spec
from crl.train.run_lock import RunLock
from crl.train.run_log import NullRunLog, RunLog
from crl.train.schedule import DATASETS, parse_schedule
from crl.train.solver_config import load_solver
from crl.train.trainer import LoopSettings, Trainer
from crl.train.truth_mix import mix_truth_into_stage2
from crl.train.validation import Validator, ValidatorSet

# The held-out split each dataset validates on (FlyingThings3D has no val split; the
# paper reports on its test split. KITTI 2015: the 15% of docs/conventions.md §4).
VALIDATION_SPLITS = {"flyingthings3d": "test", "kitti2015": "val", "middlebury0506": "val",
                     "synthetic": "val"}


@dataclass
class SegmentOptions:
    """Everything one segment needs; every field is a crl train flag."""

    segment: str                       # "1F", "2K", ...
    net1: str                          # stage-1 prototxt (DispNetC or DispFulNet)
    solver: str                        # solver prototxt
    out: str                           # output folder
    net2: str = ""                     # stage-2 prototxt (DispResNet or DispNetS) for 2 / 0
    schedule: str = ""                 # the whole schedule, for the record
    data_root: str = ""                # the dataset's folder ("" for synthetic)
    dataset_options: dict = field(default_factory=dict)  # passed to make_dataset
    mix: str = ""                      # "L=DIR" (or "L"): a dataset mixed into the training samples
    mix_share: float = 0.5             # the share of training samples drawn from `mix`
    iters: int = 0                     # 0: max_iter of the solver
    batch: int = 0                     # 0: 4 for one stage, 2 for the cascade (docs/conventions.md §4)
    crop: tuple = (320, 768)           # training crop H, W (multiples of 64)
    augment: str = "dispnet"           # "dispnet": DispNet augmentation; "crop": random crop only
    augment_ramp: int = 0              # DispNet augmentation reaches full strength after N its
    augment_noise: float = 0.04        # DispNet augmentation: the per-view noise sigma's upper bound
    augment_zoom: tuple = (0.82, 1.8)  # DispNet augmentation: the zoom's range (log-uniform)
    augment_vflip: float = 0.0         # share of samples turned upside down (crl.data.VerticalFlip)
    weights: tuple = ()                # initialise from these checkpoints (no resume)
    resume: str = ""                   # continue the run in this folder exactly
    seed: int = 1
    workers: int = 0
    prefetch: int = 2                  # batches made ahead in a thread when workers is 0 (0: off)
    val_every: int = 0                 # 0: validate only after the last iteration
    val_samples: int = 0               # 0: the whole held-out split
    val_split: str = ""                # "": VALIDATION_SPLITS of the dataset
    val_real: tuple = ()               # more datasets validated on too (e.g. "motorcycle")
    no_validation: bool = False
    tensorboard: bool = True
    progress: bool = True
    image_every: int = 0
    snapshot: int = -1                 # -1: the solver's
    keep_checkpoints: int = 3          # checkpoint_iter_*.pt kept besides model_final.pt (0: all)
    snapshot_minutes: float = 30.0     # a checkpoint at least this often besides the solver's (0: off)
    display: int = -1                  # -1: the solver's
    device: str = ""                   # "" : cuda when available
    stop_after: int = 0                # leave after N updates (tests / benchmarks)
    channels_last: bool = True         # NHWC weights and batches: oneDNN's faster convolutions
    bf16: bool = False                 # the forward's convolutions in bfloat16 (torch.autocast)
    winograd: bool = False             # the forward's wide 3 x 3 convolutions by Winograd (CPU fp32)
    edge_weight: float = 0.0           # errors near depth edges weigh 1 + this (crl.layers.loss)
    stage2_truth_mix: float = 0.0      # share of samples whose stage-1 map is mixed toward the truth


def set_seeds(seed):
    random.seed(seed)
    np.random.seed(seed % 2 ** 32)
    torch.manual_seed(seed)


def build_segment_model(segment, net1, net2="", phase="TRAIN"):
    """The SegmentModel of `segment` (a schedule Segment): one net, or the cascade with
    stage 1 frozen for stage-2 segments."""
    from crl.net import build_cascade, build_net

    name1, text1, source1 = read_spec(net1)
    if not segment.is_cascade:
        network = build_net(source1, phase=phase)
        return SegmentModel(network, [network], spec_text={name1: text1})
    if not net2:
        raise ValueError(f"segment {segment.code} trains a cascade and needs --net2 (the stage-2 "
                         f"prototxt, DispResNet or DispNetS)")
    name2, text2, source2 = read_spec(net2)
    network = build_cascade([source1, source2], phase=phase)
    frozen = (0,) if segment.freezes_stage1 else ()
    return SegmentModel(network, list(network.stages), frozen=frozen,
                        spec_text={f"stage1:{name1}": text1, f"stage2:{name2}": text2})


def weigh_depth_edges(model, weight):
    """Every L1Loss of the stages that learn weighs errors near the target's depth edges by
    1 + weight; returns how many losses it set."""
    if weight < 0:
        raise ValueError(f"--edge-weight must be >= 0, got {weight}")
    losses = [m for stage in model.learning_stages() for m in stage.modules() if isinstance(m, L1Loss)]
    for loss in losses:
        loss.edge_weight = float(weight)
    return len(losses)


def make_training_data(options, segment):
    from crl.data import make_dataset

    root = options.data_root or None
    dataset_options = dict(options.dataset_options)
    if segment.dataset == "synthetic":
        # Scenes the size of the training crop unless asked otherwise: the run's size sets
        # the cost of rendering and of validation (a smoke run stays a matter of seconds).
        dataset_options.setdefault("height", options.crop[0])
        dataset_options.setdefault("width", options.crop[1])
    train = make_dataset(segment.dataset, root, "train", **dataset_options)
    if options.mix:
        from crl.data import MixedDataset

        name, mix_root = parse_dataset_root(options.mix, flag="--mix")
        train = MixedDataset(train, make_dataset(name, mix_root, "train"), options.mix_share)
    validation = None
    if not options.no_validation:
        split = options.val_split or VALIDATION_SPLITS.get(segment.dataset, "val")
        validation = make_dataset(segment.dataset, root, split, **dataset_options)
    return train, validation


def parse_dataset_root(text, flag):
    """'F=DIR' -> ('flyingthings3d', 'DIR'); a dataset name works as well as a schedule letter,
    and the root may be left out ('S', 'motorcycle') for datasets that need none."""
    from crl.data import dataset_names

    key, _, root = text.partition("=")
    name = DATASETS.get(key.upper(), key) if len(key) == 1 else key
    if name not in dataset_names():
        letters = ", ".join(f"{k} ({v})" for k, v in DATASETS.items())
        raise ValueError(f"{flag} {text!r}: {key!r} is neither a schedule letter ({letters}) nor a "
                         f"dataset ({', '.join(dataset_names())})")
    return name, root or None


def make_transform(options):
    """The per-sample training transform that yields `options.crop`-sized samples, then
    turns `options.augment_vflip` of them upside down."""
    from crl.data import Compose, VerticalFlip

    crop = _make_crop_transform(options)
    if not options.augment_vflip:
        return crop
    return Compose([crop, VerticalFlip(options.augment_vflip)])


def _make_crop_transform(options):
    from crl.data import DispNetAugment, RandomCrop

    if options.augment == "crop":
        return RandomCrop(options.crop)
    if options.augment == "dispnet":
        if options.augment_noise < 0:
            raise ValueError(f"--augment-noise must be >= 0, got {options.augment_noise:g}")
        low, high = options.augment_zoom
        if not 0 < low <= high:
            raise ValueError(f"--augment-zoom needs 0 < LOW <= HIGH, got {low:g} {high:g}")
        return DispNetAugment(crop_size=options.crop, ramp_iterations=options.augment_ramp,
                              noise_std=options.augment_noise, zoom=(low, high))
    raise ValueError(f"--augment must be 'crop' or 'dispnet', got {options.augment!r}")


def make_validator(options, val_data, device):
    """The segment's validator: the held-out split, plus each --val-real dataset (whole, with
    its name as the prefix of its columns in val_log.csv); None without validation."""
    from crl.data import make_dataset

    if options.no_validation:
        return None
    validators = {}
    if val_data is not None:
        validators[""] = Validator(val_data, options.val_samples, device)
    for text in options.val_real:
        name, root = parse_dataset_root(text, flag="--val-real")
        split = VALIDATION_SPLITS.get(name, "test") if root else "test"
        validators[f"{name}_"] = Validator(make_dataset(name, root, split), 0, device)
    return ValidatorSet(validators) if validators else None


def load_initial_weights(model, paths):
    """--weights: copy the per-stage weights (and input means) of checkpoints; nothing else.
    Each stage comes from the first file that holds it, so a stage-1 checkpoint followed by a
    cascade's file starts a 2F segment from a new stage 1 and an existing stage 2. Returns the
    number of stages loaded."""
    stages = []
    for path in paths:
        payload = read_model_file(path)
        found = ckpt.split_stages(payload["model"], payload["stage_prefixes"])
        stages.extend(found[len(stages):])
    return model.load_stage_weights(stages)


def resolve_solver(options):
    solver = load_solver(options.solver)
    return solver.with_overrides(
        max_iter=options.iters or None,
        snapshot=None if options.snapshot < 0 else options.snapshot,
        display=None if options.display < 0 else options.display,
    )


def train_segment(options):
    """Run one segment; returns the path of its final checkpoint (None if stopped early)."""
    (segment,) = parse_schedule(options.segment)
    context = init_distributed(options.device or None)
    try:
        if not context.is_main:
            return _train(options, segment, context)
        with RunLock(options.resume or options.out):
            return _train(options, segment, context)
    finally:
        shutdown_distributed(context)


def _train(options, segment, context):
    out = Path(options.resume or options.out)
    solver = resolve_solver(options)
    seed = solver.random_seed if solver.random_seed >= 0 else options.seed
    set_seeds(seed)  # before building: the MSRA initialisation draws from torch's RNG
    # channels_last: a full-width DispFulNet step (batch 4, 256 x 512) took 2.1 s instead of
    # 2.55 s on 2 CPU cores; the results agree to rounding.
    memory_format = torch.channels_last if options.channels_last else torch.contiguous_format
    model = build_segment_model(segment, options.net1, options.net2).to(
        context.device, memory_format=memory_format)
    if options.weights:
        load_initial_weights(model, options.weights)
    if options.winograd:
        use_winograd(model)
    if options.edge_weight:
        weigh_depth_edges(model, options.edge_weight)
    if options.stage2_truth_mix:
        mix_truth_into_stage2(model, options.stage2_truth_mix)
    train_data, val_data = make_training_data(options, segment)
    batch_size = options.batch or segment.default_batch_size
    transform = make_transform(options)

    def make_batches(start):
        return training_batches(train_data, batch_size, transform=transform, seed=seed,
                                start_iteration=start, num_replicas=context.world_size,
                                rank=context.rank, workers=options.workers,
                                prefetch=options.prefetch)

    run_info = {"segment": segment.code, "schedule": options.schedule, "dataset": segment.dataset,
                "batch": batch_size, "crop": list(options.crop), "world_size": context.world_size}
    resume_path = ckpt.latest_checkpoint(out) if options.resume else None
    if options.resume and resume_path is None:
        raise FileNotFoundError(f"--resume {out}: no checkpoint_iter_*.pt or model_final.pt there")
    start = read_model_file(resume_path)["iteration"] if resume_path else 0
    run_log = NullRunLog()
    if context.is_main:
        out.mkdir(parents=True, exist_ok=True)
        (out / "options.json").write_text(json.dumps(asdict(options), indent=2, default=str))
        run_log = RunLog(out, total=solver.max_iter, start=start, tensorboard=options.tensorboard,
                         progress=options.progress, resume=resume_path is not None)
    validator = make_validator(options, val_data, context.device)
    warning = bf16_emulation_warning(context.device) if options.bf16 and context.is_main else ""
    if warning:
        print(warning, flush=True)
    trainer = Trainer(model, solver, make_batches, run_log=run_log, run_info=run_info,
                      context=context, validator=validator, memory_format=memory_format,
                      autocast_dtype=torch.bfloat16 if options.bf16 else None,
                      settings=LoopSettings(out_dir=out, image_every=options.image_every,
                                            val_every=options.val_every,
                                            stop_after=options.stop_after,
                                            keep_checkpoints=options.keep_checkpoints,
                                            snapshot_seconds=60.0 * options.snapshot_minutes))
    if resume_path is not None:
        trainer.resume(resume_path)
    try:
        return trainer.train()
    finally:
        run_log.close()
