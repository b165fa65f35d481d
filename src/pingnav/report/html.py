"""Self-contained HTML reports: one file, no external resources.

A report is a title, a list of :class:`Section` s and optional run metadata. Each section
holds items: :class:`Figure` (a PNG file, embedded inline as a base64 ``data:`` URI),
:class:`Table` and :class:`Text` (a minimal, safe subset of Markdown). The document has
an inline style sheet, a table of contents, and a Content-Security-Policy that forbids
loading anything from outside the file (no CDN, fonts or scripts), so a report opens the
same from a laptop, an e-mail attachment or an archive years later.

Every piece of user text (titles, captions, alt text, cells, metadata) is escaped with
:func:`html.escape`; no input can inject markup.

Example::

    sections = [
        Section("Prediction", [
            Text("Errors of the **LSTM** model, per user:\\n\\n- mean over 5 seeds"),
            Figure(out / "errors.png", caption="Position error [m] by horizon", alt="..."),
            Table(["user", "error_m"], [["u1", 0.4321], ["u2", None]], caption="Errors"),
        ]),
    ]
    write_html(out / "report.html", "PING results", sections, meta=run_info(seeds=...))

Tables format numbers for reading: floats to 3 significant digits (``0.0123``, ``1.23``,
``123``; whole numbers from 1,000 up to 1,000,000 without an exponent, e.g. ``12346``;
smaller or larger magnitudes as ``1.23e-05``), ``nan`` as ``NaN``, infinities as ``∞`` and
``−∞``, ``None`` as ``–``; strings are shown as given.
"""

from __future__ import annotations

import base64
import html
import math
import numbers
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pingnav.errors import PingnavError
from pingnav.fsio import write_text_atomic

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

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# Ids the document itself uses; sections never take them.
_RESERVED_IDS = frozenset({"contents", "run-info"})


class ReportError(PingnavError):
    """A report cannot be built from its inputs (a figure file missing or not a PNG, a
    table row of the wrong length, two sections with the same id)."""


@dataclass(frozen=True)
class Figure:
    """A PNG image, read from ``path`` when the report is rendered and embedded inline.

    ``caption`` is shown under the image (after "Figure N."); ``alt`` is the text a
    screen reader reads instead of the image, so say what the figure shows.
    """

    path: Path
    caption: str
    alt: str


@dataclass(frozen=True)
class Table:
    """A table: one header row, then ``rows`` of cells (each row as long as the header).

    Cells may be strings (shown as given), numbers (formatted, see :func:`format_cell`),
    or None (shown as "–").
    """

    header: list[str]
    rows: list[list[Any]]
    caption: str = ""


@dataclass(frozen=True)
class Text:
    """Prose in a minimal Markdown subset.

    Blank lines separate paragraphs; lines starting with ``- `` are bullet items (an
    indented line continues the item above); inline ``**bold**`` and ```code```. Anything
    else, including any HTML, is shown literally (escaped).
    """

    markdown: str


Item = Figure | Table | Text


@dataclass(frozen=True)
class Section:
    """A titled part of the report, listed in the table of contents.

    ``id`` is the anchor (``report.html#<id>``); when None it is made from the title
    (``"Dynamics models"`` -> ``dynamics-models``), made unique with a numeric suffix.
    """

    title: str
    items: list[Item] = field(default_factory=list)
    id: str | None = None


# ---------------------------------------------------------------------------- cells


def format_cell(value: Any) -> str:
    """The text shown for one table cell or metadata value (not yet escaped).

    None -> "–"; strings unchanged; bools as "true"/"false"; integers in full; floats
    to 3 significant digits (see the module docstring); other values by ``str``.
    """
    if value is None:
        return "–"
    if isinstance(value, str):
        return value
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        x = float(value)
        if math.isnan(x):
            return "NaN"
        if math.isinf(x):
            return "∞" if x > 0 else "−∞"
        s = f"{x:.3g}"
        if "e" in s and 1e-3 <= abs(x) < 1e6:
            s = f"{x:.0f}"
        return s
    return str(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


# ---------------------------------------------------------------------------- text


_CODE = re.compile(r"`([^`]+)`")
_BOLD = re.compile(r"\*\*(?=\S)(.+?)(?<=\S)\*\*")


def _inline(text: str) -> str:
    """Escaped HTML of one run of text, with ``code`` spans and **bold**."""
    parts = _CODE.split(text)
    out = []
    for i, part in enumerate(parts):
        if i % 2:  # inside backticks: literal
            out.append(f"<code>{html.escape(part)}</code>")
        else:
            out.append(_BOLD.sub(r"<strong>\1</strong>", html.escape(part)))
    return "".join(out)


def _markdown(md: str) -> str:
    """HTML of the Markdown subset described in :class:`Text`."""
    blocks: list[str] = []
    para: list[str] = []
    bullets: list[list[str]] = []

    def flush() -> None:
        if para:
            blocks.append("<p>" + _inline(" ".join(para)) + "</p>")
            para.clear()
        if bullets:
            items = "".join("<li>" + _inline(" ".join(b)) + "</li>" for b in bullets)
            blocks.append(f"<ul>{items}</ul>")
            bullets.clear()

    for raw in md.splitlines():
        line = raw.strip()
        if not line:
            flush()
        elif line.startswith("- ") or line == "-":
            if para:
                flush()
            bullets.append([line[2:].strip()])
        elif bullets and raw[:1].isspace():
            bullets[-1].append(line)  # continuation of the bullet above
        else:
            if bullets:
                flush()
            para.append(line)
    flush()
    return "\n".join(blocks)


# ---------------------------------------------------------------------------- items


def _png_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) in pixels from a PNG's IHDR chunk, or None if it is no PNG."""
    if len(data) < 24 or not data.startswith(_PNG_SIGNATURE) or data[12:16] != b"IHDR":
        return None
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def _figure(fig: Figure, number: int, section: str) -> str:
    path = Path(fig.path)
    where = f"section {section!r}"
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ReportError("figure file is missing", file=path, item=where) from None
    except OSError as err:
        raise ReportError(
            f"figure file cannot be read ({err.strerror or err})", file=path, item=where
        ) from None
    size = _png_size(data)
    if size is None:
        raise ReportError("figure file is not a PNG image", file=path, item=where)
    w, h = size
    uri = "data:image/png;base64," + base64.b64encode(data).decode("ascii")
    alt = html.escape(fig.alt or fig.caption)
    return (
        f'<figure><img src="{uri}" alt="{alt}" width="{w}" height="{h}">'
        f'<figcaption><span class="label">Figure {number}.</span> '
        f"{html.escape(fig.caption)}</figcaption></figure>"
    )


def _table(tab: Table, number: int, section: str) -> str:
    n = len(tab.header)
    for i, row in enumerate(tab.rows, start=1):
        if len(row) != n:
            name = f"table {tab.caption!r}" if tab.caption else f"table {number}"
            raise ReportError(
                f"row {i} has {len(row)} cells, the header has {n}",
                item=f"section {section!r}: {name}",
            )
    head = "".join(f'<th scope="col">{html.escape(str(h))}</th>' for h in tab.header)
    body = []
    for row in tab.rows:
        cells = "".join(
            f'<td class="num">{html.escape(format_cell(v))}</td>'
            if _is_number(v)
            else f"<td>{html.escape(format_cell(v))}</td>"
            for v in row
        )
        body.append(f"<tr>{cells}</tr>")
    caption = f'<span class="label">Table {number}.</span> {html.escape(tab.caption)}'
    return (
        f"<table><caption>{caption}</caption>"
        f"<thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"
    )


def _meta(meta: Mapping[str, Any]) -> str:
    """A definition list of ``meta``; nested mappings become nested lists."""
    rows = []
    for key, value in meta.items():
        if isinstance(value, Mapping):
            shown = _meta(value) if value else "–"
        elif isinstance(value, (list, tuple)):
            shown = html.escape(", ".join(format_cell(v) for v in value)) or "–"
        else:
            shown = html.escape(format_cell(value))
        rows.append(f"<dt>{html.escape(str(key))}</dt><dd>{shown}</dd>")
    return f"<dl>{''.join(rows)}</dl>"


# ---------------------------------------------------------------------------- document


def _slug(title: str) -> str:
    s = re.sub(r"[^a-z0-9]+", "-", title.lower()).strip("-")
    return s or "section"


def _section_ids(sections: Sequence[Section]) -> list[str]:
    """One unique anchor per section: given ids as they are, the others from titles."""
    used = set(_RESERVED_IDS)
    for s in sections:
        if s.id is None:
            continue
        if not s.id or any(c.isspace() for c in s.id):
            raise ReportError("a section id must be non-empty without spaces", item=repr(s.id))
        if s.id in used:
            raise ReportError("two sections (or the document) use this id", item=repr(s.id))
        used.add(s.id)
    ids = []
    for s in sections:
        if s.id is not None:
            ids.append(s.id)
            continue
        base = _slug(s.title)
        sid, k = base, 2
        while sid in used:
            sid, k = f"{base}-{k}", k + 1
        used.add(sid)
        ids.append(sid)
    return ids


_CSS = """
:root { color-scheme: light; --fg: #1d1d1f; --muted: #5f6368; --rule: #d0d4d9; --band: #f4f6f8; }
* { box-sizing: border-box; }
body { margin: 0 auto; max-width: 60rem; padding: 1.5rem 1.25rem 3rem; color: var(--fg);
  font: 16px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, "Helvetica Neue", Arial,
  sans-serif; }
h1 { font-size: 1.9rem; margin: 0 0 .25rem; }
.subtitle { color: var(--muted); margin: 0 0 1rem; font-size: 1.1rem; }
h2 { font-size: 1.4rem; margin: 2.25rem 0 .75rem; padding-bottom: .25rem;
  border-bottom: 1px solid var(--rule); }
nav { background: var(--band); padding: .5rem 1rem; border-radius: 6px; }
nav h2 { font-size: 1rem; margin: .25rem 0; border: 0; }
nav ol { margin: .25rem 0 .5rem; }
a { color: #0b57d0; }
figure { margin: 1.25rem 0; text-align: center; }
figure img { max-width: 100%; height: auto; }
figcaption, caption { color: var(--muted); font-size: .95rem; margin-top: .4rem; }
caption { caption-side: top; text-align: left; margin: 0 0 .4rem; }
.label { font-weight: 600; color: var(--fg); }
table { border-collapse: collapse; margin: 1.25rem 0; font-size: .95rem; }
th, td { padding: .3rem .75rem; border-bottom: 1px solid var(--rule); text-align: left; }
thead th { border-bottom: 2px solid var(--fg); }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tbody tr:nth-child(even) { background: var(--band); }
code { font: .9em ui-monospace, SFMono-Regular, Menlo, Consolas, monospace;
  background: var(--band); padding: .05rem .25rem; border-radius: 3px; }
footer { margin-top: 3rem; font-size: .85rem; color: var(--muted); }
footer h2 { font-size: 1.1rem; }
dl { display: grid; grid-template-columns: max-content 1fr; gap: .1rem 1rem; margin: .25rem 0; }
dt { font-weight: 600; }
dd { margin: 0; overflow-wrap: anywhere; }
dd dl { margin: 0; }
"""

# Nothing but this file's own styles and data: URIs may load.
_CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"


def render_html(
    title: str,
    sections: Sequence[Section],
    *,
    subtitle: str = "",
    meta: Mapping[str, Any] | None = None,
) -> str:
    """A complete, self-contained HTML5 document of the report.

    Figures and tables are numbered through the document. ``meta`` (for example
    :func:`pingnav.runinfo.run_info`) is shown at the end as a definition list.
    Raises :class:`ReportError` naming the file and section when a figure is missing or
    is not a PNG, or a table row has the wrong number of cells.
    """
    ids = _section_ids(sections)
    n_fig = n_tab = 0
    parts: list[str] = []
    for sec, sid in zip(sections, ids, strict=True):
        body = [f'<section id="{html.escape(sid)}">', f"<h2>{html.escape(sec.title)}</h2>"]
        for item in sec.items:
            if isinstance(item, Figure):
                n_fig += 1
                body.append(_figure(item, n_fig, sec.title))
            elif isinstance(item, Table):
                n_tab += 1
                body.append(_table(item, n_tab, sec.title))
            elif isinstance(item, Text):
                body.append(_markdown(item.markdown))
            else:
                raise TypeError(f"a section item must be a Figure, Table or Text, not {item!r}")
        body.append("</section>")
        parts.append("\n".join(body))

    toc = [
        f'<li><a href="#{html.escape(sid)}">{html.escape(sec.title)}</a></li>'
        for sec, sid in zip(sections, ids, strict=True)
    ]
    if meta is not None:
        toc.append('<li><a href="#run-info">Run information</a></li>')
    nav = (
        f'<nav aria-labelledby="contents"><h2 id="contents">Contents</h2>'
        f"<ol>{''.join(toc)}</ol></nav>"
        if toc
        else ""
    )
    footer = (
        f'<footer><h2 id="run-info">Run information</h2>{_meta(meta)}</footer>'
        if meta is not None
        else ""
    )
    sub = f'<p class="subtitle">{html.escape(subtitle)}</p>' if subtitle else ""
    return "\n".join(
        [
            "<!DOCTYPE html>",
            '<html lang="en">',
            "<head>",
            '<meta charset="utf-8">',
            f'<meta http-equiv="Content-Security-Policy" content="{_CSP}">',
            '<meta name="viewport" content="width=device-width, initial-scale=1">',
            f"<title>{html.escape(title)}</title>",
            '<link rel="icon" href="data:,">',
            f"<style>{_CSS}</style>",
            "</head>",
            "<body>",
            f"<header><h1>{html.escape(title)}</h1>{sub}</header>",
            nav,
            "<main>",
            *parts,
            "</main>",
            footer,
            "</body>",
            "</html>",
            "",
        ]
    )


def write_html(
    path: str | Path,
    title: str,
    sections: Sequence[Section],
    *,
    subtitle: str = "",
    meta: Mapping[str, Any] | None = None,
) -> Path:
    """Render the report (see :func:`render_html`) and write it to ``path`` atomically.

    The whole document is built before anything is written, so an error (a missing
    figure) leaves ``path`` as it was. Returns ``path``.
    """
    text = render_html(title, sections, subtitle=subtitle, meta=meta)
    write_text_atomic(path, text)
    return Path(path)
