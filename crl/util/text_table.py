"""The fixed-width text tables that crl bench, crl evaluate and crl demo print: a header row,
then rows of cells the caller has already formatted (`f"{epe:.3f}"`, `f"{share:.1f}%"`), the
first column left-aligned and the others right-aligned, each in its own width."""


def table_row(cells, widths, indent: str = "") -> str:
    """One line: cells[0] left-aligned in widths[0], each later cell right-aligned in its
    width. A cell longer than its width pushes the rest of the line on, as an f-string's
    width does; a row may have fewer cells than there are widths (a totals line)."""
    first, *rest = cells
    return indent + first.ljust(widths[0]) + "".join(
        cell.rjust(width) for cell, width in zip(rest, widths[1:]))


def format_table(header, rows, widths, indent: str = "", rule: bool = False) -> str:
    """The header and the rows as lines (table_row), with a rule of dashes as long as the
    header under it where `rule`."""
    head = table_row(header, widths, indent)
    lines = [head, "-" * len(head)] if rule else [head]
    lines += [table_row(row, widths, indent) for row in rows]
    return "\n".join(lines)
