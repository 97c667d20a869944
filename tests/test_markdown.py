"""The one Markdown table helper: layout, alignment, escaping, and the number formats of its cells."""

from __future__ import annotations

import math

import pytest

from cml.markdown import MISSING, format_interval, format_number, markdown_table


def test_table_layout_default_alignment_and_title() -> None:
    text = markdown_table(["Method", "A", "B"], [["x", "1", "2"]], title="T")
    assert text == "### T\n\n| Method | A | B |\n|:---|---:|---:|\n| x | 1 | 2 |\n"
    assert markdown_table(["k"], []) == "| k |\n|:---|\n"


def test_explicit_alignment_and_escaping() -> None:
    text = markdown_table(["a", "b", "n"], [["p|q", "two\nlines", "3"]], align=["none", "left", "right"])
    lines = text.splitlines()
    assert lines[1] == "|---|:---|---:|"
    assert lines[2] == "| p\\|q | two lines | 3 |"  # a pipe cannot end a cell, a newline cannot end the row


def test_table_rejects_ragged_rows_and_bad_alignment() -> None:
    with pytest.raises(ValueError, match="row 1 has 1 cells for 2 columns"):
        markdown_table(["a", "b"], [["1", "2"], ["3"]])
    with pytest.raises(ValueError, match="align has 1 entries"):
        markdown_table(["a", "b"], [], align=["left"])
    with pytest.raises(ValueError, match="centre"):
        markdown_table(["a"], [], align=["centre"])


def test_number_formats_and_missing_values() -> None:
    assert format_number(0.12345, ".4f") == "0.1235"
    assert format_number(None, ".4f") == MISSING == "–"
    assert format_number(math.nan, ".2f") == MISSING and format_number(math.inf, ".2f", missing="n/a") == "n/a"
    assert format_interval(0.25, (0.1, 0.5), 100) == "25 [10, 50]"
    assert format_interval(1.234, (1.0, 1.5), 1.0, 1) == "1.2 [1.0, 1.5]"
    assert format_interval(math.nan, (math.nan, math.nan), missing="—") == "—"
