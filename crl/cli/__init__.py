"""The `crl` command: `crl infer`, `crl demo`, `crl evaluate`, `crl slim`, `crl export`,
`crl convert`, `crl bench`, `crl spec`."""

import argparse
import sys

from crl.cli import bench, convert, demo, evaluate, export, infer, slim, spec
from crl.cli.subcommands import add_subcommand

COMMANDS = {"infer": infer, "demo": demo, "evaluate": evaluate, "slim": slim, "export": export,
            "convert": convert, "bench": bench, "spec": spec}
EPILOG = """examples:
  crl demo
  crl infer --left im0.png --right im1.png
  crl evaluate --dataset motorcycle --method sgbm
  crl infer --help
"""


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="crl", description="Cascade Residual Learning stereo matching",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG)
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in COMMANDS.items():
        module.add_arguments(add_subcommand(commands, name, module.HELP, module.__doc__,
                                            module.EPILOG))
    args = parser.parse_args(argv)
    # `crl bench net`, `crl spec show`: the action is part of the name messages give.
    command = " ".join(filter(None, (args.command, getattr(args, "subcommand", None))))
    try:
        return COMMANDS[args.command].run(args) or 0
    except (OSError, ValueError) as error:
        # Users get the message (which names the file or the argument), not a traceback.
        print(f"crl {command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"crl {command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
