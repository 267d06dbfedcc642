#!/usr/bin/env python
"""CRL inference on a CPU: eager, compiled and ONNX Runtime side by side, or vs image size.

    python tools/bench_inference.py [--nets full,shipped] [--modes M,...] [--size HxW]
                                    [--repeats R] [--threads N] [--json FILE]
    python tools/bench_inference.py --scaling [--megapixels 0.1,...,12] [--out-dir DIR]

The benchmark is crl.bench.network.inference (its --help says what it measures).
"""

import sys

from crl.bench.network.inference import main

if __name__ == "__main__":
    sys.exit(main())
