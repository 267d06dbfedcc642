"""Timing, roofline and table helpers shared by the benchmarks of crl/bench/ (the timers: every
benchmark times its calls with seconds_of, and several implementations with time_alternating).

Each crl/bench/ops/<op>.py defines `run(report: Report) -> None` and calls `report.compare(...)`
once per measured case; `crl bench ops` builds the Report (measuring the machine's roofline
first) and calls every module's `run`. A case is timed as the median of repeated calls after
a warm-up (the fastest call is shown too), ours and its baselines called in turn round by
round (time_alternating), and printed with its GFLOP/s, GB/s and the share of the roofline bound it reaches:

    bound_ms = max(flops / peak_flops, nbytes / peak_bandwidth)      % of bound = bound / time
"""

import statistics
import time
from dataclasses import asdict, dataclass
from typing import Callable

import torch

from crl.util.text_table import format_table


@dataclass
class Roofline:
    """The machine's fp32 compute peak (a large sgemm) and memory bandwidth (a large copy)."""

    gflops: float
    gbps: float

    def bound_ms(self, flops: float, nbytes: float) -> float:
        return max(flops / (self.gflops * 1e9), nbytes / (self.gbps * 1e9)) * 1e3


def seconds_of(fn: Callable[[], object]) -> float:
    """Wall seconds of one `fn()` call."""
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def time_alternating(fns: dict[str, Callable[[], object]], rounds: int,
                     counts: dict[str, int] | None = None) -> dict[str, list[float]]:
    """{name: [seconds per call]}: one call of each of `fns` per round, the order reversed
    every other round so that none always runs first; `counts` ({name: calls}, default
    `rounds` each) lets a slow one drop out of the later rounds.

    On a shared machine the speed drifts by tens of percent within seconds; timing one
    implementation after the other would let the drift land on one of them and move the
    ratio. Called in turn, each round sees about the same conditions for all of them.
    """
    counts = counts or dict.fromkeys(fns, rounds)
    names, samples = list(fns), {name: [] for name in fns}
    for round_index in range(rounds):
        for name in names if round_index % 2 == 0 else reversed(names):
            if round_index < counts[name]:
                samples[name].append(seconds_of(fns[name]))
    return samples


def _calls_for(fn: Callable[[], object], warmup: int, repeats: int, budget_s: float) -> int:
    """Runs `warmup` untimed calls; returns how many timed calls fit in `budget_s` (3 ... repeats)."""
    per_call = seconds_of(lambda: [fn() for _ in range(warmup)]) / max(warmup, 1)
    return max(3, min(repeats, int(budget_s / max(per_call, 1e-9))))


def timings_ms(fn: Callable[[], object], *, warmup: int = 2, repeats: int = 9,
               budget_s: float = 6.0) -> list[float]:
    """Wall times of repeated `fn()` calls in milliseconds, after `warmup` untimed calls.

    Slow baselines (seconds per call) get fewer repeats so that one case stays within about
    `budget_s`; at least 3 timed calls are always made.
    """
    n = _calls_for(fn, warmup, repeats, budget_s)
    return [seconds_of(fn) * 1e3 for _ in range(n)]


def interleaved_timings_ms(fns: dict[str, Callable[[], object]], *, warmup: int = 2,
                           repeats: int = 15, budget_s: float = 6.0) -> dict[str, list[float]]:
    """timings_ms for several implementations of one case, called in turn (time_alternating)."""
    counts = {name: _calls_for(fn, warmup, repeats, budget_s) for name, fn in fns.items()}
    samples = time_alternating(fns, max(counts.values()), counts)
    return {name: [seconds * 1e3 for seconds in times] for name, times in samples.items()}


def median_ms(fn: Callable[[], object], **kwargs) -> float:
    """Median of `timings_ms(fn, **kwargs)`."""
    return statistics.median(timings_ms(fn, **kwargs))


def measure_roofline(gemm_size: int = 2048, copy_mib: int = 256) -> Roofline:
    """fp32 peak from an n x n sgemm (2 n^3 flops) and bandwidth from a copy (read + write)."""
    a = torch.randn(gemm_size, gemm_size)
    b = torch.randn(gemm_size, gemm_size)
    c = torch.empty(gemm_size, gemm_size)
    gemm_ms = median_ms(lambda: torch.mm(a, b, out=c), repeats=7)
    src = torch.ones(copy_mib * 2**20 // 4)
    dst = torch.empty_like(src)
    copy_ms = median_ms(lambda: dst.copy_(src), repeats=7)
    return Roofline(
        gflops=2 * gemm_size**3 / (gemm_ms * 1e-3) / 1e9,
        gbps=2 * src.numel() * 4 / (copy_ms * 1e-3) / 1e9,
    )


def max_abs_diff(a: object, b: object) -> float:
    """Largest |a - b| over a tensor or a tuple / list of tensors (None entries skipped)."""
    if isinstance(a, torch.Tensor):
        return (a.double() - b.double()).abs().max().item() if a.numel() else 0.0
    return max((max_abs_diff(x, y) for x, y in zip(a, b) if x is not None), default=0.0)


@dataclass
class Row:
    """One measured implementation of one case (a row of the printed table / the JSON)."""

    case: str
    impl: str
    ms: float  # median
    min_ms: float  # fastest call: on a shared machine, the least disturbed one
    gflops: float
    gbps: float
    percent_of_bound: float
    ours_speedup: float  # baseline time / our time (1.0 on our own row)
    max_abs_diff: float  # against our output, to show the baselines compute the same thing


class Report:
    """Collects and prints the comparison tables of one benchmark run."""

    def __init__(self, roofline: Roofline):
        self.roofline = roofline
        self.rows: list[Row] = []

    def compare(self, title: str, ours: Callable[[], object],
                baselines: dict[str, Callable[[], object]], *, flops: float, nbytes: float,
                ours_name: str = "crl") -> list[Row]:
        """Times `ours` and each baseline (interleaved), prints a table and returns its rows.

        Each callable runs the whole case (forward, or forward + backward) and returns its
        result tensors, which are compared with ours (column max|diff|). `flops` and `nbytes`
        are the case's essential work and compulsory memory traffic, the same for every
        implementation, so GFLOP/s and GB/s are comparable across rows.
        """
        reference = ours()
        bound = self.roofline.bound_ms(flops, nbytes)
        diffs = {name: max_abs_diff(reference, fn()) for name, fn in baselines.items()}
        times = interleaved_timings_ms({ours_name: ours, **baselines})
        ours_ms = statistics.median(times[ours_name])
        rows = [self._row(title, ours_name, times[ours_name], ours_ms, flops, nbytes, bound,
                          0.0)]
        for name in baselines:
            rows.append(self._row(title, name, times[name], ours_ms, flops, nbytes, bound,
                                  diffs[name]))
        self._print(title, bound, rows)
        self.rows.extend(rows)
        return rows

    @staticmethod
    def _row(case, impl, times, ours_ms, flops, nbytes, bound, diff) -> Row:
        ms = statistics.median(times)
        return Row(case=case, impl=impl, ms=ms, min_ms=min(times),
                   gflops=flops / (ms * 1e-3) / 1e9,
                   gbps=nbytes / (ms * 1e-3) / 1e9, percent_of_bound=100 * bound / ms,
                   ours_speedup=ms / ours_ms, max_abs_diff=diff)

    @staticmethod
    def _print(title: str, bound: float, rows: list[Row]) -> None:
        print(f"\n{title}   (bound {bound:.3f} ms)")
        header = ["impl", "ms", "min ms", "crl speedup", "GFLOP/s", "GB/s", "% bound", "max|diff|"]
        cells = [[r.impl, f"{r.ms:.3f}", f"{r.min_ms:.3f}", f"{r.ours_speedup:.2f}x",
                  f"{r.gflops:.1f}", f"{r.gbps:.1f}", f"{r.percent_of_bound:.1f}%",
                  f"{r.max_abs_diff:.2e}"] for r in rows]
        print(format_table(header, cells, (28, 10, 10, 13, 10, 8, 9, 11), indent="  "))

    def to_json(self) -> dict:
        return {"roofline": asdict(self.roofline), "rows": [asdict(r) for r in self.rows]}


def stage_macs(network, batch: int, height: int, width: int) -> list:
    """Forward multiply-accumulates of each stage of `network` (a CaffeNet: one stage; a
    Cascade: two) on batch x 3 x height x width views. A stage's setup log holds its MACs at
    the shape it was built at; every layer's MACs grow with the batch and the pixels (the
    sides being multiples of 64), so they are scaled to the shape asked for."""
    totals = []
    for stage in getattr(network, "stages", [network]):
        n, _, h, w = stage.blob_shapes[stage.input_names[0]]
        scale = batch * height * width / (n * h * w)
        totals.append(scale * sum(entry.macs for entry in stage.setup_log))
    return totals
