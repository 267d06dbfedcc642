"""The paper-style results table."""

from __future__ import annotations

import math

from crl.util import text_table

# (key in the figures dict, column title); 3PE is CRL's name for bad-3 (Pang et al. 2017, Sec. 4).
COLUMNS = (
    ("epe", "EPE"),
    ("bad1", "bad1"),
    ("bad2", "bad2"),
    ("bad3", "3PE"),
    ("d1_bg", "D1-bg"),
    ("d1_fg", "D1-fg"),
    ("d1", "D1-all"),
)


def _cell(key: str, value) -> str:
    if value is None or math.isnan(value):
        return "-"
    return f"{value:.3f}" if key == "epe" else f"{value:.2f}%"


def format_table(summary: dict, title: str, order=None, label: str = "region") -> str:
    """Rows are regions ("all", "noc"; or those of `order`, in its order); rates in %, EPE in
    px; '-' where a figure is absent."""
    columns = [(key, name) for key, name in COLUMNS if any(key in row for row in summary.values())]
    rows = order or ("all", "noc", *sorted(set(summary) - {"all", "noc"}))
    widths = (max(8, *(len(row) + 2 for row in rows)), *(9 for _ in columns), 12)
    header = [label, *(name for _, name in columns), "pixels"]
    cells = [[region, *(_cell(key, summary[region].get(key)) for key, _ in columns),
              str(summary[region].get("pixels", 0))] for region in rows if region in summary]
    return f"{title}\n{text_table.format_table(header, cells, widths, rule=True)}"


def format_regions(summary: dict, title: str) -> str:
    """RegionErrors.summary() as lines: one row a region, each group's shares adding to 100%."""
    widths = (16, 8, 9, 9, 9, 12)
    header = text_table.table_row(["region", "share", "EPE", "3PE", "bias", "pixels"], widths)
    lines = [title, header]
    for regions in summary.values():
        lines.append("-" * len(header))
        for name, row in regions.items():
            bias = "-" if math.isnan(row["bias"]) else f"{row['bias']:+.3f}"
            cells = [name, f"{100 * row['share']:.1f}%", _cell("epe", row["epe"]),
                     _cell("bad3", row["bad3"]), bias, str(row["pixels"])]
            lines.append(text_table.table_row(cells, widths))
    return "\n".join(lines)


def format_difference(difference, a: str, b: str, tile: int, confidence: float = 0.95) -> str:
    """A PairedDifference (b minus a) as two lines of text."""
    low, high = difference.epe_interval
    low3, high3 = difference.bad3_interval
    level = f"{100 * confidence:g}%"
    return (f"{b} minus {a}: EPE {difference.epe:+.3f} px ({level}: {low:+.3f} to {high:+.3f}), "
            f"3PE {difference.bad3:+.2f} points ({level}: {low3:+.2f} to {high3:+.2f})\n"
            f"paired bootstrap over {difference.tiles} tiles of {tile} x {tile} px: {b}'s EPE is "
            f"lower in {100 * difference.share_b_better:.1f}% of the resamples")
