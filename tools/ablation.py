#!/usr/bin/env python
"""The paper's Table 3 ablation: train the ten stage-1 / stage-2 models on one dataset with one
recipe (tools/train.sh), evaluate them, write the table and a bar plot. See docs/ablation.md
and `--help`; the logic is crl.ablation."""

import sys

from crl.ablation.cli import main

if __name__ == "__main__":
    sys.exit(main())
