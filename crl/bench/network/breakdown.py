"""Where a forward pass spends its time and its multiply-accumulates, grouped by kind of op.

Time comes from torch.profiler: the top-level operator events of one pass (what the Python
code calls: aten::conv2d, crl::warp, ...), each with its whole duration, children
included. Whatever the pass's wall time does not spend inside a top-level operator is
Python: the graph walk of CaffeNet (dict lookups, module calls) or of the hand-coded net.
MACs come from the nets' setup log (`SetupEntry.macs`, the layer table's column).
"""

from dataclasses import asdict, dataclass

from torch.profiler import ProfilerActivity, profile

from crl.bench.common import seconds_of
from crl.util.text_table import format_table

# Top-level operator -> category; the rest are "other ops" (mean subtraction, |err|, sums).
CATEGORIES = {
    "aten::conv2d": "convolution",
    "aten::conv_transpose2d": "deconvolution",
    "crl::correlation1d": "correlation1d",
    "crl::warp": "warp",
    "crl::downsample": "downsample",
    "aten::leaky_relu": "leaky_relu",
    "aten::cat": "concat",
}
ORDER = ("convolution", "deconvolution", "correlation1d", "warp", "downsample", "leaky_relu",
         "concat", "other ops", "outside ops (Python)")
# Setup-log layer type -> the category its MACs belong to.
MAC_CATEGORIES = {"Convolution": "convolution", "Deconvolution": "deconvolution",
                  "Correlation1D": "correlation1d"}


@dataclass
class Share:
    """One category of one profiled pass: time, share of the pass, operator calls, MACs."""

    category: str
    ms: float
    percent: float
    calls: int
    gmacs: float

    @property
    def gmac_per_s(self):
        return self.gmacs / (self.ms * 1e-3) if self.gmacs and self.ms else 0.0


def macs_by_category(setup_log) -> dict:
    """{category: MACs} over the layers of a setup log (a CaffeNet's or a Cascade's)."""
    totals = {}
    for entry in setup_log:
        if entry.macs:
            category = MAC_CATEGORIES.get(entry.type, "other ops")
            totals[category] = totals.get(category, 0) + entry.macs
    return totals


def profile_pass(run, macs: dict) -> tuple:
    """Profile one call of `run()` -> (wall ms, [Share per category in ORDER])."""
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        wall_ms = seconds_of(run) * 1e3
    spent, calls = {}, {}
    for event in prof.events():
        if event.cpu_parent is not None:
            continue
        category = CATEGORIES.get(event.name, "other ops")
        spent[category] = spent.get(category, 0.0) + event.cpu_time_total / 1e3
        calls[category] = calls.get(category, 0) + 1
    spent["outside ops (Python)"] = max(wall_ms - sum(spent.values()), 0.0)
    shares = [Share(name, spent.get(name, 0.0), 100 * spent.get(name, 0.0) / wall_ms,
                    calls.get(name, 0), macs.get(name, 0) / 1e9) for name in ORDER]
    return wall_ms, shares


def format_shares(wall_ms: float, shares) -> str:
    header = ["category", "ms", "%", "calls", "GMAC", "GMAC/s"]
    rows = [[s.category, f"{s.ms:.1f}", f"{s.percent:.1f}%", str(s.calls),
             f"{s.gmacs:.2f}" if s.gmacs else "-", f"{s.gmac_per_s:.1f}" if s.gmacs else "-"]
            for s in shares]
    rows.append(["total (wall)", f"{wall_ms:.1f}"])
    return format_table(header, rows, (24, 10, 7, 7, 9, 9), indent="  ")


def shares_to_json(wall_ms: float, shares) -> dict:
    return {"wall_ms": wall_ms,
            "categories": [{**asdict(s), "gmac_per_s": s.gmac_per_s} for s in shares]}
