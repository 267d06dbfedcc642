#!/usr/bin/env python
"""Training throughput per segment kind: `crl bench train` (the same flags; see its --help)."""

import sys

from crl.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "train", *sys.argv[1:]]))
