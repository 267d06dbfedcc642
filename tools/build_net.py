#!/usr/bin/env python
"""A net spec's layer table: `crl spec show` (the same flags; see its --help)."""

import sys

from crl.cli import main

if __name__ == "__main__":
    sys.exit(main(["spec", "show", *sys.argv[1:]]))
