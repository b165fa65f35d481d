"""Plain-text pieces of the markdown reports: one number formatter, one table builder.

Every experiment's ``report.md`` is built with these two, so a table or a figure looks
the same wherever it appears.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any

__all__ = ["fmt", "markdown_table"]


def fmt(value: float | None, nd: int = 2, missing: str = "-") -> str:
    """``value`` with ``nd`` decimals (``f"{value:.{nd}f}"``), or ``missing`` for None."""
    return missing if value is None else f"{value:.{nd}f}"


def markdown_table(
    header: Sequence[Any],
    rows: Iterable[Sequence[Any]],
    cell: Callable[[Any], str] = str,
) -> list[str]:
    """The lines of a GitHub markdown table.

    Takes the column titles and the rows (each a sequence as long as ``header``); every
    cell of a row is shown with ``cell`` (``str`` by default; titles are shown as they
    are). Returns ``["| a | b |", "|---|---|", "| 1 | 2 |", ...]``, without a trailing
    blank line.
    """
    head = [str(h) for h in header]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, row in enumerate(rows):
        if len(row) != len(head):
            raise ValueError(f"row {i} has {len(row)} cells for {len(head)} columns")
        lines.append("| " + " | ".join(cell(c) for c in row) + " |")
    return lines
