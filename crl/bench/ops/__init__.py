"""Benchmarks of crl's custom ops against pure-PyTorch baselines: `run(args)` is
`crl bench ops` (its --help says what it prints and its flags).

Each op module of this package (correlation1d, warp, downsample, ...) defines
`run(report: crl.bench.common.Report)`.
"""

import importlib
import json
import pkgutil

import torch

from crl.bench.common import Report, measure_roofline
from crl.bench.machine import describe_cpu


def bench_modules() -> list[str]:
    """Names of the op benchmarks: every module of this package."""
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.ispkg)


def run(args) -> int:
    """`crl bench ops`: args.threads, args.json, args.only (op names, None for all)."""
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    print(f"torch {torch.__version__}, {describe_cpu()}")
    roofline = measure_roofline()
    print(f"roofline: fp32 sgemm {roofline.gflops:.1f} GFLOP/s, copy {roofline.gbps:.1f} GB/s")
    report = Report(roofline)
    with torch.inference_mode(False):
        for name in args.only or bench_modules():
            importlib.import_module(f"{__name__}.{name}").run(report)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"threads": torch.get_num_threads(), **report.to_json()}, f, indent=1)
        print(f"\nwrote {args.json}")
    return 0
