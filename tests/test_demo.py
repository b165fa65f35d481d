"""The main job, `pingnav demo`: its report in a real browser, its cache, its errors."""

from __future__ import annotations

import contextlib
import io
import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from browser import check_html_in_browser

from pingnav.cli import main


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, Path, str]]:
    """`pingnav demo --quick` once, with its own cache folder."""
    root = tmp_path_factory.mktemp("demo")
    mp = pytest.MonkeyPatch()
    mp.setenv("PINGNAV_CACHE", str(root / "cache"))
    out = root / "out"
    try:
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            code = main(["demo", "--quick", "--out", str(out)])
        assert code == 0
        yield out, root / "cache", buf.getvalue()
    finally:
        mp.undo()


def test_demo_writes_its_report_and_metrics(demo_run: tuple[Path, Path, str]) -> None:
    out, _, printed = demo_run
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["policies"]) == {"navcog", "ping"}
    for p in ("navcog", "ping"):
        r = m["policies"][p]
        assert 0.0 <= r["on_path_fraction"] <= 1.0 and r["n_instructions"] > 0
        assert r["reward"] < 0
    ad = m["adaptation"]
    assert m["ping_agent"]["n_updates"] == len(ad["minutes"]) - 1 >= 1
    assert ad["minutes"][0] == 0 and ad["minutes"] == sorted(ad["minutes"])
    assert all(len(v) == len(ad["minutes"]) for v in ad["epe_m"].values())
    assert m["cache"] == {"cohort": "built", "experts": "built", "planner": "built"}
    run = json.loads((out / "run.json").read_text())
    assert run["seeds"] == {"user": 2018, "cohort": 0} and run["dependencies"]["torch"]
    assert json.loads((out / "config.json").read_text())["route"] == "route1"
    assert f"report: {out / 'report.html'}" in printed and "PING" in printed
    html = (out / "report.html").read_text()
    assert html.count("<img") == 2 and "Side by side" in html


def test_demo_report_loads_in_a_real_browser(demo_run: tuple[Path, Path, str]) -> None:
    check_html_in_browser(demo_run[0] / "report.html")


def test_demo_rerun_reuses_the_cache_and_gives_the_same_walks(
    demo_run: tuple[Path, Path, str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out, cache, _ = demo_run
    monkeypatch.setenv("PINGNAV_CACHE", str(cache))
    again = tmp_path / "again"
    assert main(["demo", "--quick", "--out", str(again)]) == 0
    a = json.loads((out / "metrics.json").read_text())
    b = json.loads((again / "metrics.json").read_text())
    assert b["cache"] == {"cohort": "reused", "experts": "reused", "planner": "reused"}
    assert a["policies"] == b["policies"] and a["adaptation"] == b["adaptation"]


def test_demo_refuses_a_file_as_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "f.txt"
    f.write_text("x")
    code = main(["demo", "--quick", "--out", str(f)])
    err = capsys.readouterr().err
    assert code == 2 and "is a file" in err and "Traceback" not in err
    assert f.read_text() == "x"


def test_demo_config_refuses_an_unknown_route() -> None:
    from pingnav.errors import PingnavError
    from pingnav.experiments.demo import DemoConfig

    with pytest.raises(PingnavError, match="unknown route 'route9'"):
        DemoConfig(route="route9")


@pytest.mark.serial
def test_ctrl_c_leaves_nothing_half_written(tmp_path: Path) -> None:
    """SIGINT (Ctrl-C) part-way: one line, exit code 130, no report, no cache entry."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out, cache = tmp_path / "out", tmp_path / "cache"
    env = {**os.environ, "PINGNAV_CACHE": str(cache)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "pingnav", "demo", "--quick", "--out", str(out)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # Ctrl-C as in a terminal, even where this run was started with SIGINT ignored
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while not (cache / "cohort").is_dir() and time.monotonic() < deadline:
        time.sleep(0.2)  # the cohort is being generated
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    # (-2: ended by the signal as the interpreter exited, which a shell reports as 130)
    assert proc.returncode in (130, -signal.SIGINT) and err.strip().endswith("interrupted")
    assert "Traceback" not in err
    assert not (out / "report.html").exists() and not (out / "metrics.json").exists()
    assert not list((cache / "cohort").glob("*/key.json"))  # nothing looks complete
    assert not list((cache / "cohort").iterdir())  # and the partial build is gone
