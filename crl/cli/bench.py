"""Benchmarks on this machine's CPU: crl's custom ops against pure-PyTorch baselines (ops), a
whole CRL forward pass and where its time goes (net), inference modes side by side or against
image size (inference), training throughput per segment kind (train).
"""
# The flags are defined here, so that building the parser does not load torch; each benchmark
# is the run(args) of a module of crl.bench (BENCHMARKS), loaded when it runs.

import argparse
import importlib
from pathlib import Path

from crl.bench.names import MODES, NETS, OPS, SCALING_MODES
from crl.cli.model_argument import add_checkpoint_argument
from crl.cli.precision import add_bf16_argument

HELP = "time the custom ops, the net's forward pass, inference modes or training"
EPILOG = """examples:
  crl bench ops --only warp --json ops.json
  crl bench net --repeats 3
  crl bench inference --scaling --out-dir bench_out
  crl bench train --crop 128x256 --iters 5
  crl bench net --help
"""
ROOT = Path(__file__).resolve().parents[2]
# The default specs and solver of `crl bench train`, in the repository.
TRAIN_FILES = {"net1": "prototxt/dispfulnet.prototxt", "net2": "prototxt/dispresnet.prototxt",
               "solver": "prototxt/solver_dispnet.prototxt"}

OPS_DOC = """Benchmarks of crl's custom ops against pure-PyTorch baselines.

Prints the machine's fp32 roofline (a large sgemm and a copy), then for every op module of
crl.bench.ops (correlation1d, warp, downsample, ...) a table per case: median ms, our speedup
over each baseline, GFLOP/s, GB/s and % of the roofline bound.
"""
OPS_EPILOG = """examples:
  crl bench ops
  crl bench ops --threads 2 --only correlation1d --only warp --json ops.json
"""
NET_DOC = """Times a whole CRL forward pass (TEST phase) and says where the time goes.

The image size (default KITTI's 375 x 1242) is brought to the net's input size by the
DispNet protocol (resized to the next multiples of 64: 384 x 1280), and the net runs on
that 1 x 3 x 384 x 1280 pair. Two implementations of the same architecture share one set
of weights:
  graph  the prototxt specs built by crl.net (CaffeNet's blob graph), as users run them;
  hand   crl/bench/network/handcoded_crl.py, the same layers written as a plain nn.Module.
Their outputs are compared (max |diff|), they are timed alternately (medians, so that the
machine's drift hits both alike), and the graph/hand ratio shows what the prototxt graph
costs on top. One profiled pass of each splits the time by kind of op (convolutions,
deconvolutions, the three custom ops, the rest, and Python outside any op), with the
multiply-accumulates of the layers (the setup log) and the rate they reach.
--stage1 times DispFulNet alone; --divide D the 1/D-width specs (crl.proto.narrow).
--compile runs both through torch.compile as `crl infer --compile` does (inductor, frozen
weights; crl.inference.compiled), each compiled before it is timed.
"""
NET_EPILOG = """examples:
  crl bench net --repeats 3
  crl bench net --channels-last --bf16
  crl bench net --channels-last --compile --probe-repeats 0
  crl bench net --divide 8 --size 500x741        # the shipped model's width, demo pair size
"""
INFERENCE_DOC = """Inference speed of CRL on a CPU: every mode side by side, or time and memory against size.

Default: the full-width cascade (random weights) and the shipped model, each at KITTI's
375 x 1242 (fitted to 1 x 3 x 384 x 1280), every mode of crl.bench.network.modes timed in
one run with its speedup over eager float32 NCHW from the same run and its mean |d| from it
(crl.bench.network.side_by_side); the shipped model also runs every mode on the Motorcycle
pair, scored against its ground truth (EPE).

--scaling: seconds and peak RSS per pass for 0.1 ... 12 megapixels, each point in a fresh
process, large ones in bands when they would not fit in memory (crl.bench.network.scaling);
writes scaling.csv and scaling.png into --out-dir.
"""
INFERENCE_EPILOG = """examples:
  crl bench inference                                  # the side-by-side table
  crl bench inference --scaling --out-dir bench_out    # time and memory vs size
  crl bench inference --divide 16 --size 64x128 --repeats 1 --nets full   # quick check
"""
TRAIN_DOC = """Training throughput per segment kind: iterations per second at a stated crop and batch,
and the time per iteration split into data, forward, backward and optimizer.

Data come from the on-the-fly synthetic generator (its generation time is the "data"
column). The first `--warmup` iterations are run but not timed.
"""
TRAIN_EPILOG = """examples:
  crl bench train --crop 128x256 --iters 5
  crl bench train --stages 1 --net1 prototxt/dispnetc.prototxt --batch 4
  crl bench train --crop 256x512 --bf16          (crl train's --bf16)
  crl bench train --crop 256x512 --winograd      (crl train's --winograd)
"""


def size(example, net_multiple=False):
    """crl.util.size_text's `HxW` type for argparse, loaded when a size is parsed (it loads
    torch): sides of any size, or multiples of the net's 64 with `net_multiple`."""
    def parse(text):
        from crl.util.input_fit import NET_MULTIPLE
        from crl.util.size_text import size_type

        return size_type(NET_MULTIPLE if net_multiple else 1, example)(text)
    parse.__name__ = "size"  # how argparse names the type in its own messages
    return parse


def name_list(known, flag):
    """argparse type: 'a,b' -> ['a', 'b'], each one of `known`."""
    def parse(text):
        items = [item.strip() for item in text.split(",") if item.strip()]
        unknown = [item for item in items if item not in known]
        if unknown or not items:
            raise argparse.ArgumentTypeError(f"{flag}: unknown {unknown or 'empty list'}; known: "
                                             f"{', '.join(known)}")
        return items
    return parse


def add_ops_arguments(parser):
    parser.add_argument("--threads", type=int, default=None,
                        help="torch / OpenMP threads (default: torch's default)")
    parser.add_argument("--json", metavar="FILE", help="also write all rows to FILE as JSON")
    parser.add_argument("--only", metavar="NAME", action="append", choices=OPS,
                        help=f"run only this op (repeatable); one of {', '.join(OPS)}")


def add_net_arguments(parser):
    parser.add_argument("--stage1", action="store_true", help="DispFulNet alone (CRL's stage 1)")
    parser.add_argument("--size", type=size("375x1242"), default=(375, 1242),
                        help="image size HxW before fitting to the net (default 375x1242, KITTI)")
    parser.add_argument("--threads", type=int, help="torch / OpenMP threads (default: torch's)")
    parser.add_argument("--repeats", type=int, default=3,
                        help="timed passes of each implementation (default 3)")
    parser.add_argument("--warmup", type=int, default=1, help="untimed passes of each (default 1)")
    parser.add_argument("--divide", type=int, default=1,
                        help="time the 1/D-width specs instead of the full-width ones")
    parser.add_argument("--probe-repeats", type=int, default=40,
                        help="passes of each in the graph-overhead probe (default 40; 0 skips)")
    parser.add_argument("--json", metavar="FILE", help="also write the results to FILE as JSON")
    parser.add_argument("--channels-last", action="store_true",
                        help="weights and inputs channels_last, as crl infer runs them")
    add_bf16_argument(parser)
    parser.add_argument("--compile", action="store_true",
                        help="both through torch.compile, as crl infer --compile (the first "
                             "pass of each compiles, minutes at full width)")


def add_inference_arguments(parser):
    parser.add_argument("--nets", default=list(NETS), type=name_list(NETS, "--nets"),
                        help="full (full-width specs, random weights) and/or shipped "
                             "(default: both)")
    parser.add_argument("--modes", help=f"comma list of {', '.join(MODES)} (default: all; "
                                        f"with --scaling {SCALING_MODES})")
    parser.add_argument("--size", type=size("375x1242"), default=(375, 1242),
                        help="image HxW before fitting to the net (default 375x1242, KITTI)")
    parser.add_argument("--threads", type=int, default=2, help="torch and ONNX Runtime "
                                                               "intra-op threads (default 2)")
    parser.add_argument("--repeats", type=int, default=5,
                        help="timed passes of each mode (default 5; with --scaling 2)")
    parser.add_argument("--warmup", type=int, default=1,
                        help="untimed rounds after the first call (default 1)")
    parser.add_argument("--divide", type=int, default=1, help="'full' at 1/D width instead")
    add_checkpoint_argument(parser, "model file for 'shipped'")
    parser.add_argument("--json", metavar="FILE", help="also write the results to FILE")
    scaling = parser.add_argument_group("--scaling")
    scaling.add_argument("--scaling", action="store_true", help="time and memory vs image size")
    scaling.add_argument("--megapixels", default="0.1,0.5,1,2,4,8,12",
                         type=lambda text: [float(mp) for mp in text.split(",")],
                         help="image sizes, 4:3 (default 0.1,0.5,1,2,4,8,12)")
    scaling.add_argument("--out-dir", default="bench_scaling", help="for scaling.csv and .png")
    scaling.add_argument("--memory-gib", type=float,
                         help="memory budget of one pass (default 90%% of MemAvailable)")
    scaling.add_argument("--point-timeout", type=float, default=3600,
                         help="seconds one point may take (default 3600)")


def add_train_arguments(parser):
    for flag, path in TRAIN_FILES.items():
        parser.add_argument(f"--{flag}", default=str(ROOT / path), help=f"default: {path}")
    parser.add_argument("--stages", default="1,2,0", help="segment kinds to time: 1, 2 and/or 0")
    parser.add_argument("--crop", type=size("128x256", net_multiple=True), default=(128, 256),
                        help="HxW")
    parser.add_argument("--batch", type=int, default=0, help="default 4 (stage 1, 2) / 2 (cascade)")
    parser.add_argument("--iters", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--workers", type=int, default=0, help="data loader processes, as crl train's flag")
    parser.add_argument("--prefetch", type=int, default=2, help="batches made ahead in a thread, as crl train's flag")
    parser.add_argument("--no-channels-last", action="store_true", help="NCHW, as crl train's flag")
    add_bf16_argument(parser)
    parser.add_argument("--winograd", action="store_true", help="Winograd 3 x 3 layers, as crl train's flag")


# name: (the module whose run(args) it is, --help line, description, epilog, its flags)
ADAPT_DOC = """The cost of test-time adaptation (crl infer --adapt) on the bundled Motorcycle pair.

Runs --steps adaptation steps after a first that warms up (each: the forward pass with
gradients, the loss, the backward pass and Adam's update) for each --weights choice, between
three forward passes of the model timed just before and three just after, and prints the
median step as a multiple of the median forward pass, with the CPU and its instruction sets.
"""
ADAPT_EPILOG = """examples:
  crl bench adapt
  crl bench adapt --bf16 --weights all,stage2 --steps 5
"""


def add_adapt_arguments(parser):
    add_checkpoint_argument(parser)
    parser.add_argument("--steps", type=int, default=5, help="timed steps (default 5)")
    parser.add_argument("--weights", type=name_list(("all", "stage2", "decoders"), "--weights"),
                        default=["all", "stage2"], help="all, stage2 and/or decoders, comma-separated")
    add_bf16_argument(parser)
    parser.add_argument("--threads", type=int, help="torch threads (default: torch's)")


BENCHMARKS = {
    "ops": ("crl.bench.ops", "crl's custom ops against pure-PyTorch baselines", OPS_DOC,
            OPS_EPILOG, add_ops_arguments),
    "net": ("crl.bench.network.timing", "a whole CRL forward pass and where its time goes",
            NET_DOC, NET_EPILOG, add_net_arguments),
    "inference": ("crl.bench.network.inference", "inference modes side by side, or time and "
                  "memory against image size", INFERENCE_DOC, INFERENCE_EPILOG,
                  add_inference_arguments),
    "adapt": ("crl.bench.adapt", "one adaptation step against one forward pass", ADAPT_DOC,
              ADAPT_EPILOG, add_adapt_arguments),
    "train": ("crl.bench.train", "training iterations per second per segment kind", TRAIN_DOC,
              TRAIN_EPILOG, add_train_arguments),
}


def add_arguments(parser):
    from crl.cli.subcommands import add_subcommand

    benchmarks = parser.add_subparsers(dest="subcommand", required=True, metavar="BENCHMARK")
    for name, (_, help_line, description, epilog, add_flags) in BENCHMARKS.items():
        add_flags(add_subcommand(benchmarks, name, help_line, description, epilog))


def run(args):
    return importlib.import_module(BENCHMARKS[args.subcommand][0]).run(args)
