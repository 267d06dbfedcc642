#!/usr/bin/env python
"""Score models on the nine held-out synthetic test splits and on Motorcycle: one table.

The splits are the ones docs/model.md's tables are measured on: 16 test scenes each
(320 x 640, disparities up to 96 px, seed 0), one split per kind of scene the default
model's training modes render (tools/train_default_model.sh), from the plain scenes of the
first runs to the curved, shaded ones of --curved and --long. They are rendered into
--splits-dir on first use (about a minute each on 2 cores) and read back afterwards; each
split's folder records the flags it was written with and is refused if they change.

    python tools/score_splits.py crl/models/default.pt runs/long/model.pt
    python tools/score_splits.py sgbm --only first curved --no-motorcycle

Prints a markdown table (end-point error per split, then Motorcycle's EPE and 3PE) and,
with --json-dir, writes each model's figures to DIR/LABEL.json.
"""

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from crl.baselines import resolve_method  # noqa: E402
from crl.cli.size_text import size_type  # noqa: E402
from crl.data import make_dataset  # noqa: E402
from crl.data import write_synthetic  # noqa: E402
from crl.data.scene_sets import SCENE_SETS, scene_flags  # noqa: E402
from crl.metrics import evaluate  # noqa: E402

# The held-out splits: each training mode's scene set (crl.data.scene_sets) but the tilted
# one, which no shipped pass trained on. The flags are passed in full, and recorded so.
SPLITS = {name: scene_flags(name) for name in SCENE_SETS if name != "tilted"}
MARKER = ".complete_test"  # holds the write_synthetic arguments the split was written with


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", nargs="+", metavar="MODEL", help="checkpoint file or 'sgbm'")
    parser.add_argument("--splits-dir", default=str(ROOT / "runs" / "test_splits"),
                        help="where the splits are rendered and read back (default: the repository's "
                        "runs/test_splits, wherever the command runs from)")
    parser.add_argument("--only", nargs="+", choices=list(SPLITS), metavar="SPLIT",
                        help="score these splits only (default: all nine: " + ", ".join(SPLITS) + ")")
    parser.add_argument("--no-motorcycle", action="store_true", help="leave out Middlebury 2014 Motorcycle")
    parser.add_argument("--json-dir", help="write each model's figures to DIR/LABEL.json")
    parser.add_argument("--count", type=int, default=16, help="scenes a split (default 16)")
    parser.add_argument("--size", type=size_type(example="320x640"), default=(320, 640),
                        help="HEIGHTxWIDTH of the scenes (default 320x640)")
    parser.add_argument("--device", default="cpu", help="device for checkpoint models")
    args = parser.parse_args(argv)
    if args.count < 1:
        parser.error(f"--count: expected at least 1, found {args.count}")
    for model in args.models:
        if model != "sgbm" and not Path(model).is_file():
            parser.error(f"{model}: no such checkpoint file")
    return args


def render_split(root: Path, name: str, count: int, height: int, width: int) -> Path:
    """The split NAME under ROOT, written first if it is not there yet."""
    folder = root / name
    arguments = ["--root", str(folder), "--split", "test", "--count", str(count), "--seed", "0",
                 "--height", str(height), "--width", str(width), "--max-disparity", "96", *SPLITS[name]]
    recorded = " ".join(arguments[2:])  # not --root: the folder may be moved
    marker = folder / MARKER
    if marker.is_file():
        if marker.read_text().strip() != recorded:
            raise ValueError(f"{folder} was written with other flags ({marker.read_text().strip()}); "
                             f"remove it or pick another --splits-dir")
        return folder
    print(f"rendering the {name} split into {folder}", file=sys.stderr)
    write_synthetic.main(arguments)
    marker.write_text(recorded + "\n")
    return folder


def score(method, dataset, description: str) -> dict:
    summary = evaluate(dataset, method, progress=False, description=description).summary()
    return {"epe": summary["all"]["epe"], "bad3": summary["all"]["bad3"]}


def label_of(model: str, models: list[str]) -> str:
    """The model's name in the table: its path, or its file's stem where that is unique."""
    stems = [Path(other).stem for other in models]
    return model if stems.count(Path(model).stem) > 1 else Path(model).stem


def json_name(label: str) -> str:
    """LABEL's JSON file name: a path's parts joined by underscores, so two labels never share one."""
    return Path(label).with_suffix("").as_posix().strip("/").replace("/", "_") + ".json"


def table(rows: dict, columns: list[str], motorcycle: bool) -> str:
    header = ["model", *columns] + (["Motorcycle EPE", "Motorcycle 3PE"] if motorcycle else [])
    lines = ["| " + " | ".join(header) + " |", "|---" + "|---:" * (len(header) - 1) + "|"]
    for label, figures in rows.items():
        cells = [f"{figures[name]['epe']:.3f}" for name in columns]
        if motorcycle:
            cells += [f"{figures['motorcycle']['epe']:.3f}", f"{figures['motorcycle']['bad3']:.2f}%"]
        lines.append("| " + " | ".join([label, *cells]) + " |")
    return "\n".join(lines)


def main(argv=None) -> dict:
    args = parse_args(argv)
    names = args.only or list(SPLITS)
    folders = {name: render_split(Path(args.splits_dir), name, args.count, *args.size)
               for name in names}
    datasets = {name: make_dataset("flyingthings3d", str(folder), "test") for name, folder in folders.items()}
    if not args.no_motorcycle:
        datasets["motorcycle"] = make_dataset("motorcycle", None, "all")
    rows = {}
    for model in args.models:
        label = label_of(model, args.models)
        method = resolve_method(model, device=args.device)
        rows[label] = {name: score(method, dataset, f"{label} {name}") for name, dataset in datasets.items()}
        print(f"scored {label}", file=sys.stderr)
        if args.json_dir:
            Path(args.json_dir).mkdir(parents=True, exist_ok=True)
            with open(Path(args.json_dir) / json_name(label), "w", encoding="utf-8") as handle:
                json.dump({"model": model, "splits_dir": args.splits_dir, **rows[label]}, handle, indent=2)
    print(table(rows, names, not args.no_motorcycle))
    return rows


if __name__ == "__main__":
    try:
        main()
    except (RuntimeError, ValueError, OSError) as error:
        sys.exit(f"score_splits.py: error: {error}")
    except KeyboardInterrupt:
        sys.exit("score_splits.py: interrupted")
