"""The HTML report builder (pingnav.report.html), run metadata (pingnav.runinfo), and the
report as a real browser shows it (headless Chromium, see tests/browser.py)."""

from __future__ import annotations

import base64
import dataclasses
import json
import re
import subprocess
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import browser
import numpy as np
import pytest
from browser import check_html_in_browser, chromium
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure as MplFigure

import pingnav
from pingnav.errors import PingnavError
from pingnav.report import (
    Figure,
    ReportError,
    Section,
    Table,
    Text,
    format_cell,
    render_html,
    write_html,
)
from pingnav.runinfo import (
    DEPENDENCIES,
    RUN_INFO_KEYS,
    _git_state,
    _memory_total_bytes,
    run_info,
    write_run_info,
)


def make_png(path: Path, title: str, *, seed: int = 0) -> Path:
    """A small real matplotlib figure (Agg canvas, no pyplot state) saved as PNG."""
    rng = np.random.default_rng(seed)
    fig = MplFigure(figsize=(4, 3), dpi=80, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot(np.cumsum(rng.normal(size=50)))
    ax.set_title(title)
    ax.set_xlabel("step")
    ax.set_ylabel("error [m]")
    fig.savefig(path)
    return path


def tiny_png(path: Path) -> Path:
    """A 1x1 PNG, for tests that only need a valid file."""
    fig = MplFigure(figsize=(0.1, 0.1), dpi=10)
    FigureCanvasAgg(fig)
    fig.savefig(path)
    return path


# ---------------------------------------------------------------------------- escaping


def test_all_user_text_is_escaped(tmp_path: Path) -> None:
    evil = '<script>alert("x")</script>'
    png = tiny_png(tmp_path / "a.png")
    doc = render_html(
        f"Title {evil}",
        [
            Section(
                f"Section {evil}",
                [
                    Figure(png, caption=f"caption {evil}", alt=f'alt " {evil}'),
                    Table([f"h {evil}"], [[f"cell {evil}"]], caption=f"tab {evil}"),
                    Text(f"para {evil} **bold {evil}** `code {evil}`"),
                ],
            )
        ],
        subtitle=f"sub {evil}",
        meta={f"key {evil}": f"value {evil}", "nested": {"k": evil}},
    )
    assert "<script" not in doc.lower()
    # title, subtitle, h1, section h2, toc link, caption, alt, header, cell, table
    # caption, paragraph, bold, code, meta key, meta value, nested meta value
    assert doc.count("&lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt;") == 16
    assert 'alt="alt &quot; &lt;script&gt;' in doc


def test_markdown_subset() -> None:
    md = (
        "First **bold** and `a <b> **not bold**` para\ncontinues here.\n\n"
        "- one\n- two with `code`\n  continued\n\nLast <i>para</i>."
    )
    doc = render_html("t", [Section("s", [Text(md)])])
    body = doc[doc.index("<main>") : doc.index("</main>")]
    assert (
        "<p>First <strong>bold</strong> and <code>a &lt;b&gt; **not bold**</code> para "
        "continues here.</p>"
    ) in body
    assert "<ul><li>one</li><li>two with <code>code</code> continued</li></ul>" in body
    assert "<p>Last &lt;i&gt;para&lt;/i&gt;.</p>" in body


# ---------------------------------------------------------------------------- figures


def test_figure_is_embedded_inline_with_its_size(tmp_path: Path) -> None:
    png = make_png(tmp_path / "f.png", "curve")
    doc = render_html("t", [Section("s", [Figure(png, caption="c", alt="a curve")])])
    m = re.search(r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)" alt="a curve"', doc)
    assert m is not None
    assert base64.b64decode(m.group(1)) == png.read_bytes()
    assert 'width="320" height="240"' in doc  # 4 x 3 in at 80 dpi
    assert '<figcaption><span class="label">Figure 1.</span> c</figcaption>' in doc


def test_missing_figure_raises_naming_file_and_section_and_writes_nothing(
    tmp_path: Path,
) -> None:
    good = tiny_png(tmp_path / "good.png")
    missing = tmp_path / "figs" / "missing.png"
    sections = [
        Section("Intro", [Figure(good, caption="ok", alt="ok")]),
        Section("Adaptation results", [Figure(missing, caption="gone", alt="gone")]),
    ]
    out = tmp_path / "out" / "report.html"
    with pytest.raises(ReportError) as info:
        write_html(out, "Report", sections)
    assert isinstance(info.value, PingnavError)
    msg = str(info.value)
    assert str(missing) in msg and "Adaptation results" in msg and "missing" in msg
    assert not out.exists()
    assert not (out.parent.exists() and any(out.parent.iterdir()))  # no temporary left

    # An older report stays as it was.
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("old", encoding="utf-8")
    with pytest.raises(ReportError):
        write_html(out, "Report", sections)
    assert out.read_text(encoding="utf-8") == "old"
    assert sorted(p.name for p in out.parent.iterdir()) == ["report.html"]


def test_a_figure_that_is_no_png_raises(tmp_path: Path) -> None:
    fake = tmp_path / "fake.png"
    fake.write_text("GIF89a, not a png", encoding="utf-8")
    with pytest.raises(ReportError, match=r"fake\.png: section 'S': .*not a PNG"):
        render_html("t", [Section("S", [Figure(fake, caption="c", alt="a")])])


# ---------------------------------------------------------------------------- tables


@pytest.mark.parametrize(
    ("value", "shown"),
    [
        (None, "–"),
        ("0.123456", "0.123456"),  # strings as given
        (0.123456, "0.123"),
        (1.23456, "1.23"),
        (12.3456, "12.3"),
        (123.456, "123"),
        (12345.6, "12346"),
        (1.5, "1.5"),
        (0.0, "0"),
        (-0.0123456, "-0.0123"),
        (1.23456e-5, "1.23e-05"),
        (2.5e7, "2.5e+07"),
        (float("nan"), "NaN"),
        (float("inf"), "∞"),
        (float("-inf"), "−∞"),
        (np.float32(0.5), "0.5"),
        (np.float64(2 / 3), "0.667"),
        (7, "7"),
        (123456789, "123456789"),  # integers in full
        (np.int64(42), "42"),
        (True, "true"),
        (np.bool_(False), "false"),
    ],
)
def test_format_cell_known_answers(value: Any, shown: str) -> None:
    assert format_cell(value) == shown


def test_table_cells_are_formatted_and_numbers_right_aligned() -> None:
    tab = Table(["user", "error_m", "n"], [["u1", 0.43219, 12], ["u2", None, "n/a"]], "Errors")
    doc = render_html("t", [Section("s", [tab])])
    assert '<caption><span class="label">Table 1.</span> Errors</caption>' in doc
    assert '<th scope="col">error_m</th>' in doc
    assert '<tr><td>u1</td><td class="num">0.432</td><td class="num">12</td></tr>' in doc
    assert "<tr><td>u2</td><td>–</td><td>n/a</td></tr>" in doc


def test_table_row_of_wrong_length_raises() -> None:
    tab = Table(["a", "b"], [[1, 2], [3]], caption="Speeds")
    with pytest.raises(ReportError, match=r"section 'S': table 'Speeds': row 2 has 1 cells"):
        render_html("t", [Section("S", [tab])])


# ---------------------------------------------------------------------------- document


def test_document_is_self_contained(tmp_path: Path) -> None:
    png = make_png(tmp_path / "f.png", "x")
    doc = render_html(
        "t",
        [
            Section("A", [Figure(png, caption="c", alt="a"), Text("see https://example.org")]),
            Section("B", [Table(["url"], [["http://example.org/x.png"]])]),
        ],
        meta={"homepage": "https://example.org"},
    )
    assert doc.startswith('<!DOCTYPE html>\n<html lang="en">')
    assert doc.rstrip().endswith("</html>")
    refs = re.findall(r"""\b(?:src|href)\s*=\s*["']?([^"'\s>]*)""", doc, flags=re.I)
    assert refs, "the document should have the toc links and the image at least"
    assert not [r for r in refs if re.match(r"\s*(https?:)?//", r, flags=re.I)]
    assert all(r.startswith(("#", "data:")) for r in refs), refs
    lowered = doc.lower()
    for banned in ("<script", "@import", "url(", 'rel="stylesheet"', "@font-face"):
        assert banned not in lowered
    assert "default-src 'none'" in doc  # the CSP forbids loading from outside


def test_table_of_contents_links_every_section() -> None:
    sections = [
        Section("Dynamics models", []),
        Section("Dynamics models", []),  # same title: a new anchor
        Section("Run information", []),  # the document's own anchor is taken
        Section("Given", [], id="given-id"),
    ]
    doc = render_html("t", sections, meta={"a": 1})
    ids = re.findall(r'<section id="([^"]+)">', doc)
    assert ids == ["dynamics-models", "dynamics-models-2", "run-information", "given-id"]
    links = re.findall(r"<nav .*?</nav>", doc, flags=re.S)[0]
    assert re.findall(r'href="#([^"]+)"', links) == [*ids, "run-info"]
    assert '<footer><h2 id="run-info">Run information</h2><dl><dt>a</dt><dd>1</dd></dl>' in doc

    with pytest.raises(ReportError, match="given-id"):
        render_html("t", [Section("x", [], id="given-id"), Section("y", [], id="given-id")])


def test_render_is_deterministic(tmp_path: Path) -> None:
    png = make_png(tmp_path / "f.png", "x")
    sections = [Section("A", [Figure(png, "c", "a"), Table(["x"], [[1.0]])])]
    assert render_html("t", sections, meta={"k": 1}) == render_html("t", sections, meta={"k": 1})


# ---------------------------------------------------------------------------- run info


@dataclasses.dataclass(frozen=True)
class _Cfg:
    lr: float = 1e-3
    budget_s: float = float("nan")
    users: tuple[str, ...] = ("u1", "u2")


def test_run_info_has_the_documented_keys_and_is_json() -> None:
    info = run_info(seeds={"root": 7, "walkers": np.int64(3)}, config=_Cfg())
    assert tuple(info) == RUN_INFO_KEYS
    for key in RUN_INFO_KEYS:  # each key is described in the module docstring
        assert f"``{key}``" in (pingnav.runinfo.__doc__ or "")
    text = json.dumps(info, allow_nan=False)
    back = json.loads(text)
    assert back["pingnav_version"] == pingnav.__version__
    assert back["seeds"] == {"root": 7, "walkers": 3}
    assert back["config"] == {"lr": 1e-3, "budget_s": None, "users": ["u1", "u2"]}
    assert list(back["dependencies"]) == list(DEPENDENCIES)
    assert back["dependencies"]["numpy"] == np.__version__
    assert set(back["machine"]) == {
        "platform",
        "machine",
        "processor",
        "cpu_count",
        "memory_total_bytes",
        "torch_num_threads",
    }
    started = datetime.fromisoformat(back["started_utc"])
    assert started.utcoffset() is not None and started.utcoffset().total_seconds() == 0
    assert abs((datetime.now(UTC) - started).total_seconds()) < 60
    assert back["git_commit"] is None or re.fullmatch(r"[0-9a-f]{40}", back["git_commit"])
    assert (back["git_commit"] is None) == (back["git_dirty"] is None)


def test_run_info_without_seeds_or_config() -> None:
    info = run_info()
    assert info["seeds"] is None and info["config"] is None


def test_git_state_against_git_itself(tmp_path: Path) -> None:
    assert _git_state(tmp_path) == (None, None)  # not a checkout
    pkg = Path(pingnav.__file__).resolve().parent
    try:
        res = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=pkg, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        pytest.skip("git is not available")
    if res.returncode != 0:
        pytest.skip(f"{pkg} is not in a git checkout")
    assert run_info()["git_commit"] == res.stdout.strip()


def test_memory_total_from_meminfo(tmp_path: Path) -> None:
    fake = tmp_path / "meminfo"
    fake.write_text("MemFree:  1 kB\nMemTotal:       2048 kB\n", encoding="ascii")
    assert _memory_total_bytes(fake) == 2048 * 1024
    assert _memory_total_bytes(tmp_path / "absent") is None


def test_write_run_info(tmp_path: Path) -> None:
    path = write_run_info(tmp_path / "run1", seeds={"root": 1})
    assert path == tmp_path / "run1" / "run.json"
    assert tuple(json.loads(path.read_text(encoding="utf-8"))) == RUN_INFO_KEYS
    assert sorted(p.name for p in path.parent.iterdir()) == ["run.json"]


# ---------------------------------------------------------------------------- browser


@pytest.fixture(scope="module")
def driver() -> Iterator[Any]:
    """One headless Chromium for this module's browser tests."""
    with chromium() as d:
        yield d


def test_report_shows_in_a_real_browser(tmp_path: Path, driver: Any) -> None:
    figs = [make_png(tmp_path / f"fig{i}.png", f"walker {i}", seed=i) for i in (1, 2)]
    sections = [
        Section(
            "Prediction",
            [
                Text("Position error of the **LSTM** model:\n\n- per user\n- `5` seeds"),
                Figure(figs[0], caption="Error by horizon <1 s>", alt="error curve 1"),
                Table(
                    ["user", "error_m", "note"],
                    [["u1", 0.43219, None], ["u2", 1.5, "<i>slow</i>"]],
                    caption="Errors [m]",
                ),
            ],
        ),
        Section("Adaptation", [Figure(figs[1], caption="Adaptation", alt="error curve 2")]),
    ]
    out = write_html(
        tmp_path / "report.html",
        "PING report",
        sections,
        subtitle="browser test",
        meta=run_info(seeds={"root": 0}),
    )
    check_html_in_browser(out, driver=driver)
    # Both figures are there, at their own size (320 x 240 px, the window is wider).
    boxes = driver.execute_script(
        "return Array.from(document.images).map(i => [i.naturalWidth, i.width, i.height]);"
    )
    assert boxes == [[320, 320, 240], [320, 320, 240]]
    assert driver.title == "PING report"
    cells = driver.execute_script(
        "return Array.from(document.querySelectorAll('td')).map(td => td.textContent);"
    )
    assert cells == ["u1", "0.432", "–", "u2", "1.5", "<i>slow</i>"]


def test_browser_check_catches_a_broken_image(tmp_path: Path, driver: Any) -> None:
    page = tmp_path / "broken.html"
    page.write_text(
        '<!DOCTYPE html><html><head><meta charset="utf-8"><title>b</title>'
        '<link rel="icon" href="data:,"></head><body>'
        '<img alt="broken" src="data:image/png;base64,iVBORw0KGgoAAAA="></body></html>',
        encoding="utf-8",
    )
    with pytest.raises(AssertionError, match=r"alt='broken'.*did not load"):
        check_html_in_browser(page, driver=driver)


def test_browser_check_catches_console_errors(tmp_path: Path, driver: Any) -> None:
    page = tmp_path / "error.html"
    page.write_text(
        '<!DOCTYPE html><html><head><meta charset="utf-8"><title>e</title>'
        '<link rel="icon" href="data:,"></head><body><p>hi</p>'
        "<script>console.error('boom from the page')</script></body></html>",
        encoding="utf-8",
    )
    with pytest.raises(AssertionError, match="boom from the page"):
        check_html_in_browser(page, driver=driver)


def test_browser_check_catches_blocked_external_resources(tmp_path: Path, driver: Any) -> None:
    """A report's CSP blocks anything from outside, and the browser check reports it."""
    doc = render_html("t", [Section("s", [Text("x")])]).replace(
        "</main>", '<img alt="outside" src="https://example.invalid/x.png"></main>'
    )
    page = tmp_path / "external.html"
    page.write_text(doc, encoding="utf-8")
    with pytest.raises(AssertionError, match="violates the following Content Security Policy"):
        check_html_in_browser(page, driver=driver)


def test_browser_check_skips_saying_how_to_install(tmp_path: Path, monkeypatch: Any) -> None:
    page = tmp_path / "page.html"
    page.write_text("<!DOCTYPE html><title>p</title>", encoding="utf-8")
    monkeypatch.setattr(browser, "CHROMIUM", tmp_path / "no-chromium")
    with pytest.raises(pytest.skip.Exception, match="make browser"):
        check_html_in_browser(page)
