"""Time and peak memory of one inference pass against the image size (0.1 to 12 megapixels).

Each point (net, mode, size) runs in a fresh interpreter, because a process's peak RSS
(`ru_maxrss`) only grows: the child builds the net and a Predictor in the mode
(crl.bench.network.modes), makes a random 4:3 pair of the size (12 MP is 4000 x 3000),
calls it once (the first call: warm-up, and the compilation for compiled modes), then
`repeats` times, and reports the median seconds per pass (the whole Predictor call, with
the DispNet resize) and its RSS after set-up and at its peak.

Memory: before each point the parent predicts its peak from the points of the same net and
mode measured so far (a line through the last two, peak = a + b * pixels). Where that
exceeds the budget (default 90% of MemAvailable when the sweep starts), the point runs in
full-width bands (crl/inference/bands.py) of the most pixels that fit, and its row says how
many. A child that dies (the kernel's OOM killer, a timeout) gets a row with the reason.
"""

import csv
import json
import math
import os
import resource
import statistics
import subprocess
import sys
from pathlib import Path

import torch

from crl.bench.common import seconds_of

FIELDS = ("net", "mode", "megapixels", "image_height", "image_width", "net_height", "net_width",
          "max_megapixels", "bands", "first_call_s", "median_s", "samples_s", "setup_rss_mib",
          "peak_rss_mib", "status")


def size_for(megapixels: float) -> tuple:
    """A 4:3 landscape (height, width) of about `megapixels` million pixels."""
    height = round(math.sqrt(megapixels * 1e6 * 3 / 4))
    return height, round(height * 4 / 3)


def mem_available_mib() -> float:
    with open("/proc/meminfo") as meminfo:
        for line in meminfo:
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) / 1024
    raise OSError("/proc/meminfo has no MemAvailable line")


def rss_mib() -> float:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux


def build_network(net: str, divide: int, checkpoint: str | None, shape: tuple):
    """'full' (the full-width specs, or 1/divide, random weights) or 'shipped' (a model
    file, default the shipped one) -> a TEST-phase net in NCHW."""
    from crl.bench.network.timing import build_graph
    from crl.inference.predictor import Predictor
    from crl.models import resolve_model

    if net == "full":
        torch.manual_seed(0)
        return build_graph(False, divide, shape).eval()
    path = resolve_model(checkpoint)
    return Predictor.from_checkpoint(path, memory_format=torch.contiguous_format).network


def measure_point(spec: dict) -> dict:
    """In the child: one (net, mode, size) point -> its row (see FIELDS)."""
    from crl.bench.network.modes import MODES
    from crl.inference.bands import plan_bands, window_rows
    from crl.util.input_fit import InputFit
    from crl.inference.predictor import Predictor

    torch.set_num_threads(spec["threads"])
    mode = MODES[spec["mode"]]
    height, width = spec["image_height"], spec["image_width"]
    fit = InputFit.for_size(height, width)
    network = build_network(spec["net"], spec["divide"], spec["checkpoint"],
                            (1, 3, fit.net_height, fit.net_width))
    predictor = Predictor(network, memory_format=mode.memory_format,
                          autocast_dtype=mode.autocast_dtype, compile=mode.engine == "compiled",
                          max_megapixels=spec["max_megapixels"])
    bands = 1
    if spec["max_megapixels"] and fit.net_height * fit.net_width > spec["max_megapixels"] * 1e6:
        window = window_rows(spec["max_megapixels"] * 1e6, fit.net_width)
        bands = len(plan_bands(fit.net_height, window))
    generator = torch.Generator().manual_seed(0)
    left, right = (torch.rand(3, height, width, generator=generator) for _ in range(2))
    setup = rss_mib()
    first = seconds_of(lambda: predictor(left, right))
    samples = [seconds_of(lambda: predictor(left, right)) for _ in range(spec["repeats"])]
    return {**spec, "net_height": fit.net_height, "net_width": fit.net_width, "bands": bands,
            "first_call_s": first, "median_s": statistics.median(samples) if samples else first,
            "samples_s": samples, "setup_rss_mib": setup, "peak_rss_mib": peak_rss_mib(),
            "status": "ok"}


def run_point(spec: dict, timeout: float) -> dict:
    """measure_point in a fresh interpreter; a row with the reason when it fails."""
    command = [sys.executable, "-m", "crl.bench.network.scaling", json.dumps(spec)]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {**spec, "status": f"timed out after {timeout:.0f} s"}
    if done.returncode != 0:
        reason = ("killed by signal 9 (out of memory?)" if done.returncode == -9
                  else f"exit {done.returncode}: {done.stderr.strip().splitlines()[-1:]}")
        return {**spec, "status": reason}
    return json.loads(done.stdout.strip().splitlines()[-1])


def predicted_peak(rows: list, pixels: float) -> tuple | None:
    """(a, b) of peak_mib = a + b * net pixels through the last two whole-image points of
    `rows` (one point: a = its set-up RSS); None without any."""
    whole = [row for row in rows if row["status"] == "ok" and row["bands"] == 1]
    if not whole:
        return None
    if len(whole) == 1:
        row = whole[0]
        a = row["setup_rss_mib"]
        b = (row["peak_rss_mib"] - a) / (row["net_height"] * row["net_width"])
    else:
        first, second = whole[-2:]
        p1 = first["net_height"] * first["net_width"]
        p2 = second["net_height"] * second["net_width"]
        b = (second["peak_rss_mib"] - first["peak_rss_mib"]) / max(p2 - p1, 1)
        a = second["peak_rss_mib"] - b * p2
    return a, b


def band_budget(rows: list, net_pixels: float, budget_mib: float) -> float | None:
    """None (whole image) when the predicted peak fits `budget_mib`, else the megapixels per
    pass that do, with a 10% margin."""
    line = predicted_peak(rows, net_pixels)
    if line is None or line[0] + line[1] * net_pixels <= budget_mib:
        return None
    a, b = line
    return max((budget_mib - a) * 0.9 / max(b, 1e-9), 0.0) / 1e6


def write_csv(rows: list, path: Path) -> None:
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=FIELDS, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({**row, "samples_s": " ".join(f"{t:.3f}" for t in
                                                          row.get("samples_s", []))})


def plot(rows: list, path: Path, budget_mib: float) -> None:
    """Seconds per pass and peak RSS against megapixels, a line per net and mode; points
    run in bands drawn hollow."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    figure, (time_axis, memory_axis) = plt.subplots(1, 2, figsize=(12, 4.5))
    keys = list(dict.fromkeys((row["net"], row["mode"]) for row in rows))
    for net, mode in keys:
        points = [row for row in rows if (row["net"], row["mode"]) == (net, mode)
                  and row["status"] == "ok"]
        if not points:
            continue
        mp = [row["megapixels"] for row in points]
        line, = time_axis.plot(mp, [row["median_s"] for row in points], marker="o",
                               label=f"{net} {mode}")
        memory_axis.plot(mp, [row["peak_rss_mib"] / 1024 for row in points], marker="o",
                         color=line.get_color())
        banded = [row for row in points if row["bands"] > 1]
        for axis, key, scale in ((time_axis, "median_s", 1), (memory_axis, "peak_rss_mib", 1024)):
            axis.scatter([row["megapixels"] for row in banded],
                         [row[key] / scale for row in banded],
                         s=90, facecolors="white", edgecolors=line.get_color(), zorder=3)
    memory_axis.axhline(budget_mib / 1024, color="grey", linestyle="--", label="memory budget")
    sizes = sorted({row["megapixels"] for row in rows})
    for axis, label in ((time_axis, "seconds per pass"), (memory_axis, "peak RSS (GiB)")):
        axis.set_xscale("log")
        axis.set_yscale("log")
        axis.set_xticks(sizes, [f"{mp:g}" for mp in sizes])
        axis.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        axis.yaxis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1, 2, 5)))
        axis.yaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        axis.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        axis.set_xlabel("image megapixels (4:3)")
        axis.set_ylabel(label)
        axis.grid(True, which="both", alpha=0.3)
    time_axis.legend(fontsize=8)
    memory_axis.legend(fontsize=8)
    figure.suptitle(f"CRL inference, {torch.get_num_threads()} threads; hollow: run in bands")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def sweep(nets: list, modes: list, megapixels: list, repeats: int, threads: int, divide: int,
          checkpoint: str | None, out_dir: Path, budget_mib: float, timeout: float) -> list:
    """Every (net, mode, size) point in turn; writes scaling.csv after each point and
    scaling.png at the end into `out_dir`. Returns the rows."""
    from crl.util.input_fit import InputFit

    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for net in nets:
        for mode in modes:
            done = []
            for mp in megapixels:
                height, width = size_for(mp)
                fit = InputFit.for_size(height, width)
                max_mp = band_budget(done, fit.net_height * fit.net_width, budget_mib)
                spec = {"net": net, "mode": mode.name, "megapixels": mp, "image_height": height,
                        "image_width": width, "max_megapixels": max_mp, "repeats": repeats,
                        "threads": threads, "divide": divide, "checkpoint": checkpoint}
                row = run_point(spec, timeout)
                done.append(row)
                rows.append(row)
                write_csv(rows, out_dir / "scaling.csv")
                print(format_row(row), flush=True)
    plot(rows, out_dir / "scaling.png", budget_mib)
    return rows


def format_row(row: dict) -> str:
    where = f"{row['net']:<8}{row['mode']:<16}{row['megapixels']:>6g} MP"
    if row["status"] != "ok":
        return f"  {where}  {row['status']}"
    bands = f", {row['bands']} bands of {row['max_megapixels']:.2f} MP" if row["bands"] > 1 else ""
    return (f"  {where}  {row['net_height']} x {row['net_width']}: {row['median_s']:.2f} s/pass "
            f"(first call {row['first_call_s']:.1f} s), peak RSS {row['peak_rss_mib'] / 1024:.2f} "
            f"GiB (set-up {row['setup_rss_mib'] / 1024:.2f}){bands}")


if __name__ == "__main__":  # the child of run_point
    print(json.dumps(measure_point(json.loads(sys.argv[1]))))
