#!/usr/bin/env python
"""Training throughput per segment kind: iterations per second at a stated crop and batch,
and the time per iteration split into data, forward, backward and optimizer.

    python tools/bench_train.py --crop 128x256 --iters 5
    python tools/bench_train.py --stages 1 --net1 prototxt/dispnetc.prototxt --batch 4
    python tools/bench_train.py --crop 256x512 --bf16          (tools/train.py's --bf16)
    python tools/bench_train.py --crop 256x512 --winograd      (tools/train.py's --winograd)

Data come from the on-the-fly synthetic generator (its generation time is the "data"
column). The first `--warmup` iterations are run but not timed.
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import torch

from crl.cli.size_text import size_type
from crl.data import RandomCrop, make_dataset
from crl.inference.fit import NET_MULTIPLE
from crl.ops.winograd import use_winograd
from crl.train.batches import training_batches
from crl.train.run_log import NullRunLog
from crl.train.schedule import parse_schedule
from crl.train.segment import build_segment_model, set_seeds
from crl.train.solver_config import load_solver
from crl.train.trainer import PHASES, LoopSettings, Trainer

ROOT = Path(__file__).resolve().parents[1]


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
                                start_iteration=start)

    trainer = Trainer(model, solver, batches, run_log=NullRunLog(), run_info={"segment": segment.code},
                      settings=LoopSettings(out_dir=out_dir, stop_after=args.warmup),
                      memory_format=memory_format,
                      autocast_dtype=torch.bfloat16 if args.bf16 else None)
    trainer.train()  # warm-up: allocations, thread pools, the generator's first scene
    trainer.times = type(trainer.times)()
    trainer.settings.stop_after = 0
    started = time.perf_counter()
    trainer.train()
    elapsed = time.perf_counter() - started
    return batch, trainer.times.per_iteration(), args.iters / elapsed


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--net1", default=str(ROOT / "prototxt/dispfulnet.prototxt"))
    p.add_argument("--net2", default=str(ROOT / "prototxt/dispresnet.prototxt"))
    p.add_argument("--solver", default=str(ROOT / "prototxt/solver_dispnet.prototxt"))
    p.add_argument("--stages", default="1,2,0", help="segment kinds to time: 1, 2 and/or 0")
    p.add_argument("--crop", type=size_type(NET_MULTIPLE, example="128x256"), default=(128, 256),
                   help="HxW")
    p.add_argument("--batch", type=int, default=0, help="default 4 (stage 1, 2) / 2 (cascade)")
    p.add_argument("--iters", type=int, default=5)
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--no-channels-last", action="store_true", help="NCHW, as tools/train.py's flag")
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast, as tools/train.py's flag")
    p.add_argument("--winograd", action="store_true", help="Winograd 3 x 3 layers, as tools/train.py's flag")
    args = p.parse_args(argv)
    layout = "NCHW" if args.no_channels_last else "channels_last"
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, crop "
          f"{args.crop[0]}x{args.crop[1]}, {args.iters} timed iterations, {layout}"
          f"{', bfloat16 autocast' if args.bf16 else ''}{', Winograd' if args.winograd else ''}")
    header = f"{'segment':<28}{'batch':>6}{'it/s':>8}" + "".join(f"{p + ' s':>12}" for p in PHASES)
    print(header)
    with tempfile.TemporaryDirectory() as out_dir:
        for stage in args.stages.split(","):
            batch, per_iteration, rate = bench_stage(int(stage), args, Path(out_dir))
            label = {"1": "1: stage 1", "2": "2: stage 2 (1 frozen)", "0": "0: whole cascade"}[stage]
            print(f"{label:<28}{batch:>6}{rate:>8.3f}" +
                  "".join(f"{per_iteration[p]:>12.4f}" for p in PHASES))
    return 0


if __name__ == "__main__":
    sys.exit(main())
