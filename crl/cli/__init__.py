"""The `crl` command: `crl infer`, `crl demo`, `crl slim`, `crl export`, `crl convert`."""

import argparse
import sys

from crl.cli import convert, demo, export, infer, slim

COMMANDS = {"infer": infer, "demo": demo, "slim": slim, "export": export, "convert": convert}
EPILOG = """examples:
  crl demo
  crl infer --left im0.png --right im1.png
  crl infer --help
"""


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="crl", description="Cascade Residual Learning stereo matching",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG)
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in COMMANDS.items():
        # Raw text: the examples in docstrings and epilogs keep one command per line.
        module.add_arguments(commands.add_parser(
            name, help=module.HELP, description=module.__doc__, epilog=module.EPILOG,
            formatter_class=argparse.RawDescriptionHelpFormatter))
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command].run(args) or 0
    except (OSError, ValueError) as error:
        # Users get the message (which names the file or the argument), not a traceback.
        print(f"crl {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"crl {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
