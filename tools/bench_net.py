#!/usr/bin/env python
"""Times a whole CRL forward pass (TEST phase) and says where the time goes.

    python tools/bench_net.py [--stage1] [--size HxW] [--threads N] [--repeats R]
                              [--json FILE] [--divide D] [--channels-last] [--bf16]

The benchmark is crl.bench.network.timing (its --help says what it measures).
"""

import sys

from crl.bench.network.timing import main

if __name__ == "__main__":
    sys.exit(main())
