"""Subcommands the one way the crl command adds them: `crl NAME` and `crl NAME ACTION`."""

import argparse


def add_subcommand(actions, name, help, description, epilog):
    """A parser for `name` under `actions` (what add_subparsers returned)."""
    # Raw text: the examples in docstrings and epilogs keep one command per line.
    return actions.add_parser(name, help=help, description=description, epilog=epilog,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
