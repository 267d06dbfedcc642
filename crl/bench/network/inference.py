"""The inference benchmark, `crl bench inference` (its --help says what it measures):
every mode side by side (crl.bench.network.side_by_side), or time and memory against image
size (crl.bench.network.scaling).
"""

import json
import tempfile
from pathlib import Path

import torch

from crl.bench.common import stage_macs
from crl.bench.machine import describe_cpu, measure_peaks
from crl.bench.names import SCALING_MODES
from crl.bench.network.modes import MODES, NetCopies, parse_modes
from crl.bench.network.scaling import build_network, mem_available_mib, sweep
from crl.bench.network.side_by_side import (compare_modes, format_table, motorcycle_accuracy,
                                            rows_to_json, set_shares_of_peak)
from crl.bench.network.timing import input_pair


def check_arguments(args) -> None:
    """ValueError for flags that do not go together; args.modes text -> crl.bench.network.modes
    Modes (the default list when none was given)."""
    if args.repeats < 0 or (args.repeats < 1 and not args.scaling):
        raise ValueError(f"--repeats: expected at least 1, found {args.repeats}")
    args.modes = parse_modes(args.modes or (SCALING_MODES if args.scaling else ",".join(MODES)))
    if args.scaling and any(mode.engine == "onnxruntime" for mode in args.modes):
        # An ONNX file has one input shape, and the sweep times the Predictor's own path.
        raise ValueError("--scaling: the torch modes only (eager-*, compiled-*)")


def side_by_side(args) -> dict:
    left, right, fit = input_pair(args.size)
    shape = tuple(left.shape)
    print(f"torch {torch.__version__}, {args.threads} threads; input {' x '.join(map(str, shape))} "
          f"(image {fit.height} x {fit.width}, DispNet resize); {args.repeats} timed rounds")
    peaks = measure_peaks()
    print(peaks.describe())
    results = {}
    with tempfile.TemporaryDirectory() as folder:
        for net in args.nets:
            network = build_network(net, args.divide, args.checkpoint, shape)
            copies = NetCopies(network)
            label = "full width" if args.divide == 1 else f"1/{args.divide} width"
            name = f"{net} ({label}, random weights)" if net == "full" else f"{net} model"
            gmacs = sum(stage_macs(network, *shape[:1], *shape[2:])) / 1e9
            print(f"\n{name}: {sum(p.numel() for p in network.parameters()) / 1e6:.2f} M weights, "
                  f"{gmacs:.1f} GMAC per pass", flush=True)
            rows, runners = compare_modes(net, copies, network.disparity_blob, args.modes, left,
                                          right, args.repeats, args.warmup, args.threads, folder)
            set_shares_of_peak(rows, gmacs, peaks)
            if net == "shipped":
                motorcycle_accuracy(rows, runners, copies, network.disparity_blob, args.threads,
                                    folder)
            print(format_table(rows))
            results[net] = rows_to_json(rows)
            del runners, copies, network
    return results


def run(args) -> int:
    """`crl bench inference`: the flags of crl.cli.bench.add_inference_arguments."""
    check_arguments(args)
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {describe_cpu()}")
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
