#!/usr/bin/env python
"""Times a whole CRL forward pass: `crl bench net` (the same flags; see its --help)."""

import sys

from crl.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "net", *sys.argv[1:]]))
