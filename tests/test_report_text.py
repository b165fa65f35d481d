"""The shared markdown helpers: known answers."""

import pytest

from pingnav.report.text import fmt, markdown_table


def test_fmt_rounds_and_marks_missing() -> None:
    assert fmt(1.23456) == "1.23"
    assert fmt(1.23456, 3) == "1.235"
    assert fmt(None) == "-"
    assert fmt(None, missing="–") == "–"


def test_markdown_table_lines() -> None:
    lines = markdown_table(
        ["a", "b"],
        [[1, 2.5], ["x", None]],
        cell=lambda v: fmt(v, 1) if isinstance(v, float) else str(v),
    )
    assert lines == ["| a | b |", "|---|---|", "| 1 | 2.5 |", "| x | None |"]


def test_markdown_table_rejects_ragged_rows() -> None:
    with pytest.raises(ValueError, match="row 0 has 1 cells for 2 columns"):
        markdown_table(["a", "b"], [[1]])
