#!/usr/bin/env python
"""CRL inference speed on a CPU: `crl bench inference` (the same flags; see its --help)."""

import sys

from crl.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "inference", *sys.argv[1:]]))
