"""Check an HTML file in a real browser: Debian's headless Chromium, driven by Selenium.

Use from any test (tests/ is on ``sys.path``, as for ``mapkit``)::

    from browser import check_html_in_browser

    def test_my_report(tmp_path):
        path = build_my_report(tmp_path)
        check_html_in_browser(path)  # skips when Chromium is absent; AssertionError if bad

To check several files with one browser (launching Chromium takes about a second)::

    with chromium() as driver:
        for p in paths:
            check_html_in_browser(p, driver=driver)

The browser is ``/usr/bin/chromium`` with ``/usr/bin/chromedriver`` (Debian packages
``chromium`` and ``chromium-driver``; ``make browser`` installs them). Without them, or
without the ``selenium`` package, the calling test is skipped, saying why.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
CHROMIUM_ARGS = (
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-dev-shm-usage",
    "--window-size=1280,1024",
)
PAGE_LOAD_TIMEOUT_S = 30

SKIP_NO_BROWSER = (
    "Debian's chromium/chromedriver not installed: run `make browser` "
    "(apt-get install chromium chromium-driver) to get /usr/bin/chromium and "
    "/usr/bin/chromedriver"
)

# Per <img>: whether it loaded, its decoded size [px] and its laid-out box [CSS px].
_IMAGES_JS = """
return Array.from(document.images).map((img, i) => {
  const r = img.getBoundingClientRect();
  return {index: i, alt: img.alt, src: img.src.slice(0, 40), complete: img.complete,
          naturalWidth: img.naturalWidth, naturalHeight: img.naturalHeight,
          width: r.width, height: r.height};
});
"""

# Every resource the page fetched (images, styles, ...) by URL.
_RESOURCES_JS = """
return performance.getEntriesByType("resource").map(e => e.name);
"""


def require_browser() -> None:
    """Skip the calling test when Chromium, its driver or selenium is missing."""
    if not all(p.is_file() and os.access(p, os.X_OK) for p in (CHROMIUM, CHROMEDRIVER)):
        pytest.skip(SKIP_NO_BROWSER)
    pytest.importorskip("selenium", reason="selenium not installed: pip install -e '.[dev]'")


@contextmanager
def chromium() -> Iterator[Any]:
    """A headless Chromium WebDriver that records the browser console; quit on exit.

    Skips the calling test (see :func:`require_browser`) when the browser is absent.
    """
    require_browser()
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for arg in CHROMIUM_ARGS:
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(options=options, service=Service(executable_path=str(CHROMEDRIVER)))
    try:
        driver.set_page_load_timeout(PAGE_LOAD_TIMEOUT_S)
        yield driver
    finally:
        driver.quit()


def check_html_in_browser(path: str | Path, *, driver: Any = None) -> None:
    """Open ``path`` (a local HTML file) in headless Chromium and check that it shows well.

    Asserts that the console has no SEVERE message (script errors, blocked or failed
    loads, Content-Security-Policy violations), that the page fetched nothing but
    ``file:`` and ``data:`` URLs, and that every ``<img>`` loaded (``complete``,
    ``naturalWidth > 0``) and is laid out with a positive width and height.

    ``driver``: a WebDriver from :func:`chromium` to reuse; by default one is started
    and quit. Raises AssertionError naming the file and what is wrong; skips the calling
    test when the browser is not installed.
    """
    path = Path(path).resolve()
    assert path.is_file(), f"{path}: no such file"
    if driver is None:
        with chromium() as own:
            _check(own, path)
    else:
        _check(driver, path)


def _check(driver: Any, path: Path) -> None:
    driver.get_log("browser")  # drop messages of pages opened before
    driver.get(path.as_uri())
    assert driver.execute_script("return document.readyState") == "complete", (
        f"{path}: the page did not finish loading"
    )
    images = driver.execute_script(_IMAGES_JS)
    resources = driver.execute_script(_RESOURCES_JS)
    severe = [e for e in driver.get_log("browser") if e.get("level") == "SEVERE"]

    problems = [f"console {e.get('source', '')}: {e.get('message', '')}" for e in severe]
    problems += [
        f"fetched {url[:80]!r} (only file: and data: URLs are allowed)"
        for url in resources
        if not url.startswith(("file:", "data:"))
    ]
    for img in images:
        name = f"<img> #{img['index']} (alt={img['alt'][:60]!r}, src={img['src']!r}...)"
        if not img["complete"] or img["naturalWidth"] <= 0 or img["naturalHeight"] <= 0:
            problems.append(
                f"{name} did not load: complete={img['complete']}, "
                f"natural size {img['naturalWidth']}x{img['naturalHeight']}"
            )
        if img["width"] <= 0 or img["height"] <= 0:
            problems.append(f"{name} is laid out {img['width']}x{img['height']} px")
    assert not problems, f"{path}: " + "; ".join(problems)
