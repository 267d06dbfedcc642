"""Every inference mode of one net timed in one run, beside the float32 NCHW eager pass.

For a net and a net input shape (KITTI's 375 x 1242 fitted to 1 x 3 x 384 x 1280 by
default), each mode of crl.bench.network.modes is built, called once (the first call, which
holds torch.compile's compilation or the ONNX export and session set-up, is reported
apart), then timed in alternating rounds (one pass of each mode per round, the order
reversed every other round, medians), so the machine's drift lands on all of them. Columns:

    median s     seconds per pass at the net size (no resizing of the pair)
    speedup      eager-fp32-nchw's median / this mode's median, both from this run
    mean d       mean final disparity on the timed random pair, px (what |d| compares to)
    mean |d|     mean |final disparity - eager-fp32-nchw's| on that pair, px
    first call   seconds of the first call (compilation, export + session set-up)
    faults       minor page faults of one more pass (ru_minflt): every first touch of memory
                 the allocator got fresh from the kernel, a cost the seconds include

With a real pair (`motorcycle_accuracy`, the shipped model), each mode also runs on
Middlebury's Motorcycle (scikit-image's quarter-scale copy, resized to 512 x 768 by the
DispNet protocol as crl infer does) and is scored against the ground truth: EPE, and mean
|d| against eager-fp32-nchw in image pixels over every pixel.
"""

import resource
import statistics
import time
from dataclasses import asdict, dataclass, field
from typing import Optional

import torch

from crl.bench.common import time_alternating
from crl.bench.network.modes import MODES, REFERENCE, NetCopies, build_runner
from crl.util import text_table


@dataclass
class ModeRow:
    """One mode of one net: the measurements of the table."""

    net: str
    mode: str
    median_s: float
    samples_s: list
    speedup: float  # the reference's median / this median
    mean_disparity_px: float  # on the timed random pair, final disparity, net pixels
    mean_abs_diff_px: float  # against the reference's, same pair and blob
    first_call_s: float
    faults_per_pass: int
    motorcycle: dict = field(default_factory=dict)  # epe, mean_abs_diff_px (image pixels)
    # The layers' multiply-accumulates per pass over the median, against the peak of the
    # mode's precision (crl.bench.machine.Peaks); None where bf16 has no native peak.
    # Winograd modes do fewer multiplies than they are credited with, so theirs can pass 100.
    percent_of_peak: Optional[float] = None


def final(outputs: dict, blob: str) -> torch.Tensor:
    return outputs[blob].float()


def mean_abs(first: torch.Tensor, second: torch.Tensor) -> float:
    return (first.double() - second.double()).abs().mean().item()


def minor_faults(loop) -> int:
    """Minor page faults of the process during one call of `loop`."""
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    loop()
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


def compare_modes(net_name: str, copies: NetCopies, blob: str, modes: list, left: torch.Tensor,
                  right: torch.Tensor, repeats: int, warmup: int, threads: int,
                  folder: str) -> tuple:
    """-> (rows, runners): the modes of one net timed side by side on (left, right), and
    the runners built for them (for further calls at other sizes)."""
    names = [REFERENCE] + [mode.name for mode in modes if mode.name != REFERENCE]
    runners, first_calls, outputs = {}, {}, {}
    for name in names:
        start = time.perf_counter()
        runners[name] = build_runner(MODES[name], copies, tuple(left.shape), threads, folder)
        outputs[name] = final(runners[name](left, right), blob)
        first_calls[name] = time.perf_counter() - start
        print(f"  {net_name} {name}: first call {first_calls[name]:.1f} s", flush=True)
    loops = {name: (lambda run=run: run(left, right)) for name, run in runners.items()}
    time_alternating(loops, warmup)
    samples = time_alternating(loops, repeats)
    faults = {name: minor_faults(loop) for name, loop in loops.items()}
    reference = statistics.median(samples[REFERENCE])
    rows = []
    for name in names:
        median = statistics.median(samples[name])
        rows.append(ModeRow(net=net_name, mode=name, median_s=median, samples_s=samples[name],
                            speedup=reference / median,
                            mean_disparity_px=outputs[name].double().mean().item(),
                            mean_abs_diff_px=mean_abs(outputs[name], outputs[REFERENCE]),
                            first_call_s=first_calls[name], faults_per_pass=faults[name]))
    return rows, runners


def motorcycle_accuracy(rows: list, runners: dict, copies: NetCopies, blob: str, threads: int,
                        folder: str) -> None:
    """Runs every mode of `rows` on the Motorcycle pair and fills each row's `motorcycle`
    with its EPE and its mean |d| against the reference, in image pixels."""
    from crl.data.motorcycle import load_motorcycle
    from crl.util.input_fit import fit_pair
    from crl.metrics.errors import end_point_error

    sample = load_motorcycle()
    left, right, fit = fit_pair(sample["left"], sample["right"], "resize")
    truth = sample["disparity"]
    maps = {}
    for row in rows:
        run = runners[row.mode]
        if MODES[row.mode].engine == "onnxruntime":  # an ONNX file has one input shape
            run = build_runner(MODES[row.mode], copies, tuple(left.shape), threads, folder)
        disparity = fit.from_net(final(run(left, right), blob)).clamp_min(0)[0]
        maps[row.mode] = disparity
        row.motorcycle = {"epe": float(end_point_error(disparity, truth))}
    for row in rows:
        row.motorcycle["mean_abs_diff_px"] = mean_abs(maps[row.mode], maps[REFERENCE])


def set_shares_of_peak(rows: list, gmacs_per_pass: float, peaks) -> None:
    """Fills each row's percent_of_peak (peaks: crl.bench.machine.Peaks)."""
    for row in rows:
        row.percent_of_peak = peaks.percent(gmacs_per_pass / row.median_s,
                                            MODES[row.mode].autocast_dtype == torch.bfloat16)


def format_table(rows: list) -> str:
    header = ["mode", "median s", "speedup", "% peak", "mean d px", "mean |d| px",
              "first call s", "faults"]
    widths = [18, 10, 9, 8, 11, 13, 14, 9]
    if any(row.motorcycle for row in rows):
        header += ["Moto EPE", "Moto |d| px"]
        widths += [10, 13]
    cells = []
    for row in rows:
        share = f"{row.percent_of_peak:.0f}%" if row.percent_of_peak is not None else "-"
        cells.append([row.mode, f"{row.median_s:.3f}", f"{row.speedup:.2f}x", share,
                      f"{row.mean_disparity_px:.2f}", f"{row.mean_abs_diff_px:.4f}",
                      f"{row.first_call_s:.1f}", str(row.faults_per_pass)])
        if row.motorcycle:
            cells[-1] += [f"{row.motorcycle['epe']:.3f}", f"{row.motorcycle['mean_abs_diff_px']:.4f}"]
    return text_table.format_table(header, cells, widths, indent="  ")


def rows_to_json(rows: list) -> list:
    return [asdict(row) for row in rows]
