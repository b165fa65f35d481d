"""Reports built from result files: self-contained HTML (:mod:`pingnav.report.html`)."""

from __future__ import annotations

from pingnav.report.html import (
    Figure,
    Item,
    ReportError,
    Section,
    Table,
    Text,
    format_cell,
    render_html,
    write_html,
)

__all__ = [
    "Figure",
    "Item",
    "ReportError",
    "Section",
    "Table",
    "Text",
    "format_cell",
    "render_html",
    "write_html",
]
