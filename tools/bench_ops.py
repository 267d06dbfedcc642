#!/usr/bin/env python
"""Benchmarks crl's custom ops against pure-PyTorch baselines.

    python tools/bench_ops.py [--threads N] [--json FILE] [--only NAME]

The benchmarks are crl.bench.ops (one module per op).
"""

import sys

from crl.bench.ops import main

if __name__ == "__main__":
    sys.exit(main())
