"""Inference speed of CRL on a CPU: every mode side by side, or time and memory against size.

Default: the full-width cascade (random weights) and the shipped model, each at KITTI's
375 x 1242 (fitted to 1 x 3 x 384 x 1280), every mode of crl.bench.network.modes timed in
one run with its speedup over eager float32 NCHW from the same run and its mean |d| from it
(crl.bench.network.side_by_side); the shipped model also runs every mode on the Motorcycle
pair, scored against its ground truth (EPE).

--scaling: seconds and peak RSS per pass for 0.1 ... 12 megapixels, each point in a fresh
process, large ones in bands when they would not fit in memory (crl.bench.network.scaling);
writes scaling.csv and scaling.png into --out-dir.
"""

import argparse
import json
import tempfile
from pathlib import Path

import torch

from crl.bench.network.modes import MODES, NetCopies, parse_modes
from crl.bench.network.scaling import build_network, mem_available_mib, sweep
from crl.bench.network.side_by_side import (compare_modes, format_table, motorcycle_accuracy,
                                            rows_to_json)
from crl.bench.network.timing import input_pair, parse_size

NETS = ("full", "shipped")
SCALING_MODES = "eager-fp32-cl,eager-bf16-cl,compiled-bf16"
EPILOG = """examples:
  tools/bench_inference.py                                  # the side-by-side table
  tools/bench_inference.py --scaling --out-dir bench_out    # time and memory vs size
  tools/bench_inference.py --divide 16 --size 64x128 --repeats 1 --nets full   # quick check
"""


def parse_list(text: str, known: tuple, flag: str) -> list:
    items = [item.strip() for item in text.split(",") if item.strip()]
    unknown = [item for item in items if item not in known]
    if unknown or not items:
        raise argparse.ArgumentTypeError(f"{flag}: unknown {unknown or 'empty list'}; known: "
                                         f"{', '.join(known)}")
    return items


def parse_arguments(argv):
    parser = argparse.ArgumentParser(description=__doc__, epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--nets", default=",".join(NETS),
                        type=lambda text: parse_list(text, NETS, "--nets"),
                        help="full (full-width specs, random weights) and/or shipped "
                             "(default: both)")
    parser.add_argument("--modes", help=f"comma list of {', '.join(MODES)} (default: all; "
                                        f"with --scaling {SCALING_MODES})")
    parser.add_argument("--size", type=parse_size, default=(375, 1242),
                        help="image HxW before fitting to the net (default 375x1242, KITTI)")
    parser.add_argument("--threads", type=int, default=2, help="torch and ONNX Runtime "
                                                               "intra-op threads (default 2)")
    parser.add_argument("--repeats", type=int, default=5,
                        help="timed passes of each mode (default 5; with --scaling 2)")
    parser.add_argument("--warmup", type=int, default=1,
                        help="untimed rounds after the first call (default 1)")
    parser.add_argument("--divide", type=int, default=1, help="'full' at 1/D width instead")
    parser.add_argument("--checkpoint", help="model file for 'shipped' (default: the shipped one)")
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
    args = parser.parse_args(argv)
    if args.repeats < 0 or (args.repeats < 1 and not args.scaling):
        parser.error(f"--repeats: expected at least 1, found {args.repeats}")
    try:
        args.modes = parse_modes(args.modes or (SCALING_MODES if args.scaling else ",".join(MODES)))
    except ValueError as error:
        parser.error(str(error))
    if args.scaling and any(mode.engine == "onnxruntime" for mode in args.modes):
        # An ONNX file has one input shape, and the sweep times the Predictor's own path.
        parser.error("--scaling: the torch modes only (eager-*, compiled-*)")
    return args


def side_by_side(args) -> dict:
    left, right, fit = input_pair(args.size)
    shape = tuple(left.shape)
    print(f"torch {torch.__version__}, {args.threads} threads; input {' x '.join(map(str, shape))} "
          f"(image {fit.height} x {fit.width}, DispNet resize); {args.repeats} timed rounds")
    results = {}
    with tempfile.TemporaryDirectory() as folder:
        for net in args.nets:
            network = build_network(net, args.divide, args.checkpoint, shape)
            copies = NetCopies(network)
            label = "full width" if args.divide == 1 else f"1/{args.divide} width"
            name = f"{net} ({label}, random weights)" if net == "full" else f"{net} model"
            print(f"\n{name}: {sum(p.numel() for p in network.parameters()) / 1e6:.2f} M weights",
                  flush=True)
            rows, runners = compare_modes(net, copies, network.disparity_blob, args.modes, left,
                                          right, args.repeats, args.warmup, args.threads, folder)
            if net == "shipped":
                motorcycle_accuracy(rows, runners, copies, network.disparity_blob, args.threads,
                                    folder)
            print(format_table(rows))
            results[net] = rows_to_json(rows)
            del runners, copies, network
    return results


def main(argv=None) -> int:
    args = parse_arguments(argv)
    torch.set_num_threads(args.threads)
    if args.scaling:
        budget = (args.memory_gib * 1024 if args.memory_gib else 0.9 * mem_available_mib())
        print(f"scaling: nets {args.nets}, modes {[mode.name for mode in args.modes]}, "
              f"{args.megapixels} MP, memory budget {budget / 1024:.1f} GiB")
        rows = sweep(args.nets, args.modes, args.megapixels, args.repeats, args.threads,
                     args.divide, args.checkpoint, Path(args.out_dir), budget, args.point_timeout)
        print(f"wrote {Path(args.out_dir) / 'scaling.csv'} and scaling.png")
        results = {"scaling": rows, "memory_budget_mib": budget}
    else:
        results = side_by_side(args)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
        print(f"wrote {args.json}")
    return 0
