"""Subcommands the one way the crl command adds them: `crl NAME` and `crl NAME ACTION`."""

import argparse


def add_subcommand(actions, name, help, description, epilog):
    """A parser for `name` under `actions` (what add_subparsers returned)."""
    # Raw text: the examples in docstrings and epilogs keep one command per line.
    return actions.add_parser(name, help=help, description=description, epilog=epilog,
                              formatter_class=argparse.RawDescriptionHelpFormatter)


class CommandError(Exception):
    """A failure the user can act on, in one line: `crl NAME: error: MESSAGE`, exit status 2
    (as OSError and ValueError are reported)."""


class CommandStopped(Exception):
    """Ctrl-C or SIGTERM stopped the command after it saved its work; the message says where
    and how to go on: `crl NAME: MESSAGE`, exit status 130."""
