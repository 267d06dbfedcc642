#!/usr/bin/env python
"""A reduced-width copy of a net spec: `crl spec narrow` (the same flags; see its --help)."""

import sys

from crl.cli import main

if __name__ == "__main__":
    sys.exit(main(["spec", "narrow", *sys.argv[1:]]))
