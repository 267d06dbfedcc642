"""The commands' fixed-width tables: the first column left-aligned, the rest right-aligned,
each in its width, laid out as the f-strings `{:<w}` / `{:>w}` would."""

from crl.util.text_table import format_table, table_row


def test_a_row_is_the_f_string_layout():
    assert table_row(["all", "1.500", "20.00%"], (8, 9, 9)) == f"{'all':<8}{1.5:>9.3f}{20.0:>8.2f}%"


def test_a_long_cell_pushes_the_line_on_and_a_short_row_stops_early():
    assert table_row(["x", "123456"], (4, 3)) == "x   123456"
    assert table_row(["total", "17.6"], (8, 6, 6), indent="  ") == "  total     17.6"


def test_the_rule_is_as_long_as_the_header():
    assert format_table(["method", "EPE"], [["sgbm", "1.234"]], (8, 9), rule=True).splitlines() == [
        "method        EPE", "-" * 17, "sgbm        1.234"]
