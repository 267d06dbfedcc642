"""The paper-style results table."""

from __future__ import annotations

import math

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
        return f"{'-':>9}"
    return f"{value:>9.3f}" if key == "epe" else f"{value:>8.2f}%"


def format_table(summary: dict, title: str) -> str:
    """Rows are regions ("all", "noc"); rates in %, EPE in px; '-' where a figure is absent."""
    columns = [(key, name) for key, name in COLUMNS if any(key in row for row in summary.values())]
    header = f"{'region':<8}" + "".join(f"{name:>9}" for _, name in columns) + f"{'pixels':>12}"
    lines = [title, header, "-" * len(header)]
    for region in ("all", "noc", *sorted(set(summary) - {"all", "noc"})):
        if region not in summary:
            continue
        row = summary[region]
        cells = [_cell(key, row.get(key)) for key, _ in columns]
        lines.append(f"{region:<8}" + "".join(cells) + f"{row.get('pixels', 0):>12d}")
    return "\n".join(lines)
