#!/usr/bin/env python
"""Train one schedule segment: `crl train` (the same flags; see its --help)."""

import sys

from crl.cli import main

if __name__ == "__main__":
    sys.exit(main(["train", *sys.argv[1:]]))
