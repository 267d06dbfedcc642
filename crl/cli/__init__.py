"""The `crl` command: `crl infer`, `crl demo`, `crl slim`, `crl export`."""

import argparse
import sys

from crl.cli import demo, export, infer, slim

COMMANDS = {"infer": infer, "demo": demo, "slim": slim, "export": export}


def main(argv=None):
    parser = argparse.ArgumentParser(prog="crl", description="Cascade Residual Learning stereo matching")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in COMMANDS.items():
        module.add_arguments(commands.add_parser(name, help=module.HELP, description=module.__doc__))
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command].run(args) or 0
    except (FileNotFoundError, ValueError) as error:
        # Users get the message (which names the file or the argument), not a traceback.
        print(f"crl {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
