"""Benchmarks crl's custom ops against pure-PyTorch baselines.

Prints the machine's fp32 roofline (a large sgemm and a copy), then for every bench/<op>.py
(correlation1d, warp, downsample, ...) a table per case: median ms, our speedup over each
baseline, GFLOP/s, GB/s and % of the roofline bound. Each bench module defines
`run(report: bench.common.Report)`.
"""

import argparse
import importlib
import json
import os
import pkgutil
import sys

import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import bench  # noqa: E402  (needs the repository root on sys.path)
from bench.common import Report, measure_roofline  # noqa: E402


EPILOG = """examples:
  tools/bench_ops.py
  tools/bench_ops.py --threads 1 --only correlation1d --json ops.json
"""


def bench_modules() -> list[str]:
    """Names of the op benchmarks in bench/, i.e. every module except the shared helpers."""
    return sorted(m.name for m in pkgutil.iter_modules(bench.__path__) if m.name != "common")


def main(argv=None) -> int:
    names = bench_modules()
    parser = argparse.ArgumentParser(description=__doc__, epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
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
            importlib.import_module(f"bench.{name}").run(report)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"threads": torch.get_num_threads(), **report.to_json()}, f, indent=1)
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
