"""The training benchmark, `crl bench train` (its --help says what it measures): each
segment kind trained for a few iterations on synthetic data by crl.train's Trainer, its time
per iteration split by phase."""

import tempfile
from pathlib import Path

import torch

from crl.bench.common import seconds_of, stage_macs
from crl.bench.machine import describe_cpu, measure_peaks
from crl.data import RandomCrop, make_dataset
from crl.ops.winograd import use_winograd
from crl.train.batches import training_batches
from crl.train.run_log import NullRunLog
from crl.train.schedule import parse_schedule
from crl.train.segment import build_segment_model, set_seeds
from crl.train.solver_config import load_solver
from crl.train.trainer import PHASES, LoopSettings, Trainer
from crl.util.text_table import table_row

STAGE_LABELS = {"1": "1: stage 1", "2": "2: stage 2 (1 frozen)", "0": "0: whole cascade"}


def step_macs(model, batch: int, height: int, width: int) -> float:
    """Multiply-accumulates of one training step, counted as the targets count them: 3 x the
    forward's for a stage that learns (the forward, and the backward's products for the
    inputs' and the weights' gradients), 1 x for a frozen stage (forward only)."""
    per_stage = stage_macs(model.network, batch, height, width)
    return sum((1 if index in model.frozen else 3) * macs for index, macs in enumerate(per_stage))


def bench_stage(stage, args, out_dir):
    (segment,) = parse_schedule(f"{stage}S")
    set_seeds(1)
    memory_format = torch.contiguous_format if args.no_channels_last else torch.channels_last
    model = build_segment_model(segment, args.net1, args.net2).to(memory_format=memory_format)
    use_winograd(model, args.winograd)
    height, width = args.crop
    batch = args.batch or segment.default_batch_size
    data = make_dataset("synthetic", None, "train", length=max(8, 2 * batch), height=height + 32,
                        width=width + 64, max_disparity=min(width / 4, 128.0))
    solver = load_solver(args.solver).with_overrides(max_iter=args.warmup + args.iters, snapshot=0,
                                                      display=0)
    solver = solver.with_overrides(snapshot_after_train=False)

    def batches(start):
        return training_batches(data, batch, transform=RandomCrop((height, width)), seed=1,
                                start_iteration=start, workers=args.workers,
                                prefetch=args.prefetch)

    trainer = Trainer(model, solver, batches, run_log=NullRunLog(), run_info={"segment": segment.code},
                      settings=LoopSettings(out_dir=out_dir, stop_after=args.warmup),
                      memory_format=memory_format,
                      autocast_dtype=torch.bfloat16 if args.bf16 else None)
    trainer.train()  # warm-up: allocations, thread pools, the generator's first scene
    trainer.times = type(trainer.times)()
    trainer.settings.stop_after = 0
    elapsed = seconds_of(trainer.train)
    return batch, trainer.times.per_iteration(), args.iters / elapsed, step_macs(model, batch, height, width)


def run(args) -> int:
    """`crl bench train`: the flags of crl.cli.bench.add_train_arguments."""
    stages = args.stages.split(",")
    unknown = [stage for stage in stages if stage not in STAGE_LABELS]
    if unknown:
        raise ValueError(f"--stages: expected a comma list of 1, 2 and 0, found {args.stages!r}")
    layout = "NCHW" if args.no_channels_last else "channels_last"
    print(f"torch {torch.__version__}, {describe_cpu()}, crop "
          f"{args.crop[0]}x{args.crop[1]}, {args.iters} timed iterations, {layout}"
          f"{', bfloat16 autocast' if args.bf16 else ''}{', Winograd' if args.winograd else ''}"
          f"{', data in a thread' if args.prefetch and not args.workers else ''}")
    peaks = measure_peaks()
    print(f"{peaks.describe()}; a step counts 3 x the forward's MACs of a stage that learns, "
          f"1 x of a frozen one")
    widths = (28, 6, 8, 8, 8, 8, *(12 for _ in PHASES))
    print(table_row(["segment", "batch", "it/s", "GMAC", "GMAC/s", "% peak",
                     *(f"{phase} s" for phase in PHASES)], widths))
    with tempfile.TemporaryDirectory() as out_dir:
        for stage in stages:
            batch, per_iteration, rate, macs = bench_stage(int(stage), args, Path(out_dir))
            gmac_per_s = macs / 1e9 * rate
            percent = peaks.percent(gmac_per_s, args.bf16)
            share = "-" if percent is None else f"{percent:.0f}%"
            print(table_row([STAGE_LABELS[stage], str(batch), f"{rate:.3f}", f"{macs / 1e9:.2f}",
                             f"{gmac_per_s:.1f}", share,
                             *(f"{per_iteration[phase]:.4f}" for phase in PHASES)], widths))
    return 0
