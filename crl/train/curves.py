"""Learning curves of training runs: the validation rows of each run's val_log.csv files,
chained over its segments, as a CSV and as EPE against iteration and against training time
(`crl curves`)."""

import csv
import re
from pathlib import Path

SEGMENT_DIR = re.compile(r"^(\d+)_[0-9][A-Z]$")


def segment_dirs(folder: Path) -> list:
    """The segment folders of a run, in schedule order (the folder itself for a segment)."""
    if (folder / "val_log.csv").is_file():
        return [folder]
    found = sorted((int(m.group(1)), p) for p in folder.iterdir()
                   if p.is_dir() and (m := SEGMENT_DIR.match(p.name)))
    if not found:
        raise ValueError(f"--run: {folder} has no val_log.csv and no segment folders")
    return [path for _, path in found]


def read_curve(folder: Path) -> list:
    """Validation rows of a run, chained over its segments: dicts with 'segment',
    'iteration' and 'elapsed_s' counted from the run's start, and every EPE column."""
    rows, iteration_offset, seconds_offset = [], 0, 0.0
    for segment in segment_dirs(folder):
        path = segment / "val_log.csv"
        if not path.is_file():
            continue
        with open(path, newline="") as handle:
            segment_rows = list(csv.DictReader(handle))
        for row in segment_rows:
            values = {k: float(v) for k, v in row.items() if v not in ("", None)}
            values["iteration"] += iteration_offset
            values["elapsed_s"] = values.get("elapsed_s", 0.0) + seconds_offset
            rows.append({"segment": segment.name, **values})
        if segment_rows:
            iteration_offset = rows[-1]["iteration"]
            seconds_offset = rows[-1]["elapsed_s"]
    return rows


def epe_columns(curves: dict) -> list:
    """'epe', 'motorcycle_epe', ...: the EPE columns that any curve has."""
    names = []
    for rows in curves.values():
        for row in rows:
            names += [k for k in row if k.endswith("epe") and k not in names]
    return names


def write_csv(curves: dict, path: Path) -> None:
    columns = ["run", "segment", "iteration", "elapsed_s"] + sorted(
        {k for rows in curves.values() for row in rows for k in row} -
        {"segment", "iteration", "elapsed_s"})
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        for label, rows in curves.items():
            for row in rows:
                writer.writerow({"run": label, **row})


def plot(curves: dict, path: Path, title: str, main_name: str = "held-out split") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = epe_columns(curves)
    figure, axes = plt.subplots(len(metrics), 2, figsize=(11, 3.4 * len(metrics)), squeeze=False)
    for row_axes, metric in zip(axes, metrics):
        name = metric[:-len("epe")].rstrip("_") or main_name
        for label, rows in curves.items():
            points = [r for r in rows if metric in r]
            for axis, x_key, scale in ((row_axes[0], "iteration", 1.0), (row_axes[1], "elapsed_s", 60.0)):
                axis.plot([r[x_key] / scale for r in points], [r[metric] for r in points],
                          marker="o", markersize=3, label=label)
        row_axes[0].set_xlabel("iteration")
        row_axes[1].set_xlabel("training minutes")
        for axis in row_axes:
            axis.set_ylabel(f"EPE (px), {name}")
            axis.grid(alpha=0.3)
        row_axes[0].legend(fontsize=8)
    figure.suptitle(title)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=90)
    plt.close(figure)
