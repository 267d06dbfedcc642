"""Benchmarks of crl's custom ops against pure-PyTorch baselines (`main` is tools/bench_ops.py).

    python tools/bench_ops.py [--threads N] [--json FILE] [--only NAME]

Prints the machine's fp32 roofline (a large sgemm and a copy), then for every op module of
this package (correlation1d, warp, downsample, ...) a table per case: median ms, our speedup
over each baseline, GFLOP/s, GB/s and % of the roofline bound. Each op module defines
`run(report: crl.bench.common.Report)`.
"""

import argparse
import importlib
import json
import pkgutil

import torch

from crl.bench.common import Report, measure_roofline


def bench_modules() -> list[str]:
    """Names of the op benchmarks: every module of this package."""
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.ispkg)


def main(argv: list[str] | None = None) -> int:
    names = bench_modules()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=None,
                        help="torch / OpenMP threads (default: torch's default)")
    parser.add_argument("--json", metavar="FILE", help="also write all rows to FILE as JSON")
    parser.add_argument("--only", metavar="NAME", action="append", choices=names,
                        help=f"run only this op (repeatable); one of {', '.join(names)}")
    args = parser.parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    roofline = measure_roofline()
    print(f"roofline: fp32 sgemm {roofline.gflops:.1f} GFLOP/s, copy {roofline.gbps:.1f} GB/s")
    report = Report(roofline)
    with torch.inference_mode(False):
        for name in args.only or names:
            importlib.import_module(f"{__name__}.{name}").run(report)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"threads": torch.get_num_threads(), **report.to_json()}, f, indent=1)
        print(f"\nwrote {args.json}")
    return 0
