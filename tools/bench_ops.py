#!/usr/bin/env python
"""Benchmarks crl's custom ops: `crl bench ops` (the same flags; see its --help)."""

import sys

from crl.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "ops", *sys.argv[1:]]))
