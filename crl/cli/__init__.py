"""The `crl` command: `crl infer`, `crl demo`, `crl evaluate`, `crl train`, `crl curves`,
`crl slim`, `crl export`, `crl convert`, `crl bench`, `crl spec`."""

import argparse
import sys

from crl.cli import bench, convert, curves, demo, evaluate, export, infer, slim, spec, train
from crl.cli.subcommands import CommandError, CommandStopped, add_subcommand

COMMANDS = {"infer": infer, "demo": demo, "evaluate": evaluate, "train": train, "curves": curves,
            "slim": slim, "export": export, "convert": convert, "bench": bench, "spec": spec}
EPILOG = """examples:
  crl demo
  crl infer --left im0.png --right im1.png
  crl evaluate --dataset motorcycle --method sgbm
  tools/train.sh 1S-2S-0S --iters 5 --crop 64x128 --out runs/smoke    # crl train, per segment
  crl infer --help
"""


def build_parser():
    """The parser of the whole command: `build_parser().parse_args(["train", ...])`."""
    parser = argparse.ArgumentParser(
        prog="crl", description="Cascade Residual Learning stereo matching",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG)
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in COMMANDS.items():
        module.add_arguments(add_subcommand(commands, name, module.HELP, module.__doc__,
                                            module.EPILOG))
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    # `crl bench net`, `crl spec show`: the action is part of the name messages give.
    command = " ".join(filter(None, (args.command, getattr(args, "subcommand", None))))
    try:
        return COMMANDS[args.command].run(args) or 0
    except (OSError, ValueError, CommandError) as error:
        # Users get the message (which names the file or the argument), not a traceback.
        print(f"crl {command}: error: {error}", file=sys.stderr)
        return 2
    except CommandStopped as stopped:
        print(f"crl {command}: {stopped}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print(f"crl {command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
