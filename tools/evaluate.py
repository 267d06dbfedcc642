#!/usr/bin/env python
"""Score a stereo method on a dataset: `crl evaluate` (the same flags; see its --help)."""

import sys

from crl.cli import main

if __name__ == "__main__":
    sys.exit(main(["evaluate", *sys.argv[1:]]))
