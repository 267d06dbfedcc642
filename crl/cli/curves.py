"""Plot the learning curves of training runs: validation EPE against iteration and against
training time, one panel row per validation set in the logs (the run's held-out split and
each --val-real dataset). Each --run is LABEL=DIR: a segment folder (with val_log.csv) or a
schedule folder (tools/train.sh --out), whose segments 1_1F, 2_2F, ... are chained, their
iterations and seconds continuing from one segment to the next. Needs matplotlib."""

HELP = "plot the validation curves of training runs (PNG, CSV)"
EPILOG = """examples:
  crl curves --run real=runs/default_model/24_real --out docs/model/real_run.png --csv docs/model/real_run.csv
  crl curves --run fp32=runs/a --run bf16=runs/b --out curves.png --split-name "synthetic val"
"""


def add_arguments(parser):
    parser.add_argument("--run", action="append", required=True, metavar="LABEL=DIR",
                        help="a run to plot (repeatable)")
    parser.add_argument("--out", required=True, help="PNG to write")
    parser.add_argument("--csv", help="also write the plotted points to this CSV")
    parser.add_argument("--title", default="validation EPE")
    parser.add_argument("--split-name", default="held-out split",
                        help="what the runs' own validation split is, for its panel's label "
                             "(e.g. 'Middlebury validation families')")


def parse_run(text: str):
    """'LABEL=DIR' -> (label, Path), the folder checked."""
    from pathlib import Path

    label, sep, folder = text.partition("=")
    if not sep or not label or not folder:
        raise ValueError(f"--run: expected LABEL=DIR, found {text!r}")
    path = Path(folder)
    if not path.is_dir():
        raise ValueError(f"--run {text}: {folder} is not a folder")
    return label, path


def run(args):
    from pathlib import Path

    from crl.cli.outputs import check_output_file
    from crl.train.curves import plot, read_curve, write_csv

    runs = [parse_run(text) for text in args.run]
    check_output_file(args.out, "--out")
    if args.csv:
        check_output_file(args.csv, "--csv")
    curves = {label: read_curve(folder) for label, folder in runs}
    empty = [label for label, rows in curves.items() if not rows]
    if empty:
        raise ValueError(f"--run: no validation rows in {', '.join(empty)}")
    plot(curves, Path(args.out), args.title, args.split_name)
    if args.csv:
        write_csv(curves, Path(args.csv))
    print(f"wrote {args.out}" + (f" and {args.csv}" if args.csv else ""))
    return 0
