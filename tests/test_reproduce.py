"""The paper's reproduction in quick mode, end to end: stages, resuming, report.

The quick run (about 5 minutes) happens once per test session: with pytest-xdist the
workers share one output folder under a file lock, and the second worker's call finds every
stage done. Tests that change an output folder work on their own copy of it.
"""

from __future__ import annotations

import fcntl
import json
import re
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from browser import check_html_in_browser
from conftest import ROOT, shared_data_dir

from pingnav.experiments.reproduce import (
    FIGURES,
    PAPER,
    STAGES,
    ReproduceConfig,
    ReproduceError,
    run_reproduce,
)

DATA_STAGES = {
    "formative_weallwalk": "weallwalk",
    "prediction_weallwalk": "weallwalk",
    "adaptation_weallwalk": "weallwalk",
    "prediction_ethucy": "ethucy",
}
TEX = ROOT.parent / "shared" / "paper" / "ping-corl2018.tex"


@dataclass
class QuickRun:
    cfg: ReproduceConfig
    out: Path
    metrics: dict[str, Any]
    seconds: float
    progress: list[tuple[str, int, int]]


def _data_present(stage: str) -> bool:
    name = DATA_STAGES[stage]
    root = shared_data_dir() / name
    return (root / "xml").is_dir() if name == "weallwalk" else root.is_dir()


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> Iterator[QuickRun]:
    """One quick reproduction, PINGNAV_CACHE pointed at a temporary folder."""
    base = tmp_path_factory.getbasetemp()
    if worker_id != "master":  # shared by the xdist workers of this session
        base = base.parent
    root = base / "reproduce-quick"
    root.mkdir(parents=True, exist_ok=True)
    cfg = ReproduceConfig(quick=True, shared_data=shared_data_dir())
    calls: list[tuple[str, int, int]] = []
    with pytest.MonkeyPatch.context() as mp, (root / "lock").open("w") as lock:
        mp.setenv("PINGNAV_CACHE", str(root / "cache"))
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            t0 = time.perf_counter()
            m = run_reproduce(cfg, root / "out", progress=lambda s, d, n: calls.append((s, d, n)))
            seconds = time.perf_counter() - t0
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
        yield QuickRun(cfg, root / "out", m, seconds, calls)


@pytest.fixture
def copy(quick: QuickRun, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A private copy of the quick run's output folder (same cache)."""
    monkeypatch.setenv("PINGNAV_CACHE", str(quick.out.parent / "cache"))
    dst = tmp_path / "out"
    # another xdist worker may be re-running the quick reproduction into the same folder
    # (its atomic writes come and go as temporary files): copy while it cannot
    with (quick.out.parent / "lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_SH)
        try:
            shutil.copytree(quick.out, dst)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return dst


def _load(path: Path) -> Any:
    return json.loads(path.read_text(encoding="utf-8"))


def test_every_stage_and_the_report_exist(quick: QuickRun) -> None:
    m = _load(quick.out / "metrics.json")
    assert set(m) == {"stages", "figures", "quick", "seconds"} and m["quick"] is True
    assert list(m["stages"]) == list(STAGES)
    for name, s in m["stages"].items():
        assert set(s) == {"status", "seconds", "reused", "metrics_path", "skipped"}, name
        if name in DATA_STAGES and not _data_present(name):
            assert s["status"] == "skipped" and DATA_STAGES[name] in s["skipped"], (name, s)
            continue
        assert s["status"] in ("ran", "reused"), (name, s)
        assert s["metrics_path"] == f"{name}/metrics.json"
        assert (quick.out / s["metrics_path"]).is_file()
        st = _load(quick.out / name / "stage.json")
        assert st["stage"] == name and len(st["key"]) == 16 and st["seconds"] >= 0
        assert "skipped" not in st
    for f in ("report.html", "report.md", "metrics.json", "config.json", "run.json"):
        assert (quick.out / f).stat().st_size > 0, f
    cfg = _load(quick.out / "config.json")
    assert cfg["reproduce"]["quick"] is True and set(cfg["stages"]) == set(STAGES)
    adaptation = cfg["stages"]["adaptation_cohort"]
    assert adaptation["experiment"] == "adaptation"
    assert adaptation["config"]["adaptation"]["horizons_s"] == [5.0, 10.0, 20.0]
    # the stages' progress reached the caller, stage by stage
    if quick.metrics["stages"]["prediction_cohort"]["status"] == "ran":
        seen = {s for s, _, _ in quick.progress}
        assert {"cohort", "formative", "prediction_cohort", "navigation/trials"} <= seen
        assert any(s.startswith("adaptation_cohort/") for s in seen)


def test_real_data_stages_ran(quick: QuickRun) -> None:
    missing = [s for s in DATA_STAGES if not _data_present(s)]
    if missing:
        pytest.skip(f"shared data absent in {shared_data_dir()}: {', '.join(missing)} skipped")
    stages = quick.metrics["stages"]
    assert all(stages[s]["status"] in ("ran", "reused") for s in DATA_STAGES)
    ww = _load(quick.out / "formative_weallwalk" / "metrics.json")
    assert ww["n_users"] == 9 and ww["pose_used"] == "est"
    eth = _load(quick.out / "prediction_ethucy" / "metrics.json")
    assert eth["protocol"] == "standard"
    rows = {r["quantity"]: r for r in quick.metrics["figures"]["dynamicseval"]}
    cv = rows["ETH/UCY eth: constant velocity FDE"]
    assert cv["paper"] == 2.28 and abs(cv["gap"]) <= 0.02  # the published figure, reproduced


def test_report_html_in_a_real_browser(quick: QuickRun) -> None:
    check_html_in_browser(quick.out / "report.html")


def test_every_figure_section_has_a_paper_measured_gap_table(quick: QuickRun) -> None:
    html = (quick.out / "report.html").read_text(encoding="utf-8")
    md = (quick.out / "report.md").read_text(encoding="utf-8")
    figures = quick.metrics["figures"]
    assert set(figures) == set(FIGURES)
    for fid, title in FIGURES.items():
        sec = re.search(rf'<section id="{fid}">(.*?)</section>', html, re.S)
        assert sec is not None, fid
        head = re.search(r"<thead><tr>(.*?)</tr></thead>", sec.group(1), re.S)
        assert head is not None, fid
        cols = re.findall(r"<th[^>]*>(.*?)</th>", head.group(1))
        assert cols[:4] == ["quantity", "paper", "measured", "gap"], (fid, cols)
        assert f"## {title}" in md
        rows = figures[fid]
        assert rows, fid
        for r in rows:
            assert {"quantity", "unit", "paper", "measured", "gap", "stage", "note"} <= set(r)
            if r["paper"] is not None and r["measured"] is not None:
                assert r["gap"] == pytest.approx(r["measured"] - r["paper"])
            else:
                assert r["gap"] is None
        # each figure compares at least one measured number (or says why it has none)
        measured = [r for r in rows if r["measured"] is not None]
        assert measured, fid
        if fid != "distturns":
            assert "<img" in sec.group(1), f"{fid}: no figure embedded"
    # the headline comparisons are there, with the paper's numbers
    dyn = {r["quantity"]: r for r in figures["dynamicseval"]}
    row = dyn["simulated cohort: EPE change, LSTM-s_hat vs LSTM-s_dot at 20 s"]
    assert row["paper"] == pytest.approx(-0.1333, abs=1e-3) and row["measured"] is not None
    nav = {r["quantity"]: r for r in figures["mpcres"]}
    assert nav["large deviations (> 1.5 m), PING vs NavCog"]["paper"] == -0.49
    allx = {r["quantity"]: r for r in figures["allaexy"]}
    row = allx["simulated cohort: 20 s EPE change over the adaptation set, experts"]
    assert row["paper"] == -0.168 and row["measured"] is not None


def test_the_paper_numbers_are_the_tex_s() -> None:
    if not TEX.is_file():
        pytest.skip(f"{TEX} is absent")
    tex = TEX.read_text(encoding="utf-8")
    for text in (
        "from 10.5 to 9.1 meters",
        r"2.23m ($19.7\%$)",
        r"1.92m ($17.1\%$)",
        r"1.81m ($16.8\%$)",
        r"$49\%$ reduction in instances of large deviation",
        "F(8,130) = 5.7, p<.001",
        "F(8,106) = 2.63, p=.011",
        "($p=.576$)",
        "($p=.003$)",
        "F(8,236)=2.15, p=.032",
        "average 1.37s, SD=1.08",
        "average 3.54s, SD=1.17",
        "0.91s on average, SD=0.71",
        "under 2 minutes",
        "averages 1.8m",
    ):
        assert text in tex, text
    assert PAPER["epe20_reparam_change"] == pytest.approx((9.1 - 10.5) / 10.5)
    assert PAPER["adapt20_reduction_experts"] == -0.168


def test_rerun_skips_finished_stages(quick: QuickRun, copy: Path) -> None:
    from pingnav.cli import _StageBars

    before = {n: (copy / n / "metrics.json").read_bytes() for n in STAGES if (copy / n).is_dir()}
    calls: list[tuple[str, int, int]] = []
    logs: list[str] = []
    t0 = time.perf_counter()
    with _StageBars() as tick:

        def both(s: str, d: int, n: int) -> None:
            calls.append((s, d, n))
            tick(s, d, n)

        m = run_reproduce(quick.cfg, copy, progress=both, log=logs.append)
    assert time.perf_counter() - t0 < 60.0
    done = [n for n, s in m["stages"].items() if s["metrics_path"]]
    assert done and all(m["stages"][n]["status"] == "reused" for n in done)
    assert {(f"{n} (reused)", 1, 1) for n in done} <= set(calls)
    assert all(any(line.startswith(f"{n}: done before") for line in logs) for n in done)
    for n, data in before.items():
        if (copy / n / "metrics.json").is_file():
            assert (copy / n / "metrics.json").read_bytes() == data, n
    assert m["figures"] == _load(quick.out / "metrics.json")["figures"]
    assert {n: s["seconds"] for n, s in m["stages"].items()} == {
        n: s["seconds"] for n, s in _load(quick.out / "metrics.json")["stages"].items()
    }


def test_deleting_a_stage_json_reruns_only_that_stage(quick: QuickRun, copy: Path) -> None:
    old = _load(copy / "cohort" / "metrics.json")
    (copy / "cohort" / "stage.json").unlink()
    m = run_reproduce(quick.cfg, copy)
    ran = [n for n, s in m["stages"].items() if s["status"] == "ran"]
    assert ran == ["cohort"]
    assert (copy / "cohort" / "stage.json").is_file()
    assert _load(copy / "cohort" / "metrics.json") == old  # the cached cohort, unchanged


def test_an_interrupted_stage_leaves_no_stage_json_and_reruns(
    quick: QuickRun, copy: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import pingnav.experiments.formative as formative

    real = formative.run_formative
    stage = copy / "formative"
    (stage / "stage.json").unlink()  # make the stage unfinished

    def interrupted(ds: Any, out_dir: Path, **kw: Any) -> Any:
        Path(out_dir, "partial.txt").write_text("half done")
        raise KeyboardInterrupt

    monkeypatch.setattr(formative, "run_formative", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_reproduce(quick.cfg, copy, stages=["formative", "navigation"])
    assert (stage / "partial.txt").is_file() and not (stage / "stage.json").exists()
    monkeypatch.setattr(formative, "run_formative", real)
    m = run_reproduce(quick.cfg, copy, stages=["formative"])
    assert m["stages"]["formative"]["status"] == "ran"
    assert (stage / "stage.json").is_file() and not (stage / "partial.txt").exists()
    # the other stages were neither run nor lost
    others = {n: s["status"] for n, s in m["stages"].items() if n != "formative"}
    assert set(others.values()) <= {"reused", "skipped"}, others
    assert _load(stage / "metrics.json") == _load(quick.out / "formative" / "metrics.json")


def test_run_json_has_versions_and_seeds(quick: QuickRun) -> None:
    run = _load(quick.out / "run.json")
    assert run["pingnav_version"] and run["python_version"]
    assert run["dependencies"]["torch"] and run["dependencies"]["numpy"]
    assert run["seeds"] == {"root": 0, "cohort": 0}
    assert run["config"]["reproduce"]["quick"] is True
    assert run["machine"]["cpu_count"] >= 1


def test_missing_shared_data_is_skipped_with_the_reason(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PINGNAV_CACHE", str(tmp_path / "cache"))
    empty = tmp_path / "no-data"
    empty.mkdir()
    cfg = ReproduceConfig(quick=True, shared_data=empty)
    logs: list[str] = []
    stages = ["formative_weallwalk", "prediction_ethucy"]
    m = run_reproduce(cfg, tmp_path / "out", stages=stages, log=logs.append)
    for name, data in (("formative_weallwalk", "weallwalk"), ("prediction_ethucy", "ethucy")):
        s = m["stages"][name]
        assert s["status"] == "skipped" and s["metrics_path"] is None
        assert data in s["skipped"] and str(empty) in s["skipped"]
        assert _load(tmp_path / "out" / name / "stage.json")["skipped"] == s["skipped"]
    assert m["stages"]["navigation"]["status"] == "not_run"
    md = (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    html = (tmp_path / "out" / "report.html").read_text(encoding="utf-8")
    assert "`formative_weallwalk` was skipped: the weallwalk data is absent" in md
    assert "was skipped: the ethucy data is absent" in html
    assert any("skipped" in line for line in logs)
    # a skipped stage is tried again, not taken as done
    again = run_reproduce(cfg, tmp_path / "out", stages=stages)
    assert again["stages"]["prediction_ethucy"]["status"] == "skipped"


def test_unknown_stage_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ReproduceError, match="unknown stage"):
        run_reproduce(ReproduceConfig(quick=True), tmp_path, stages=["nope"])
    with pytest.raises(ReproduceError, match="workers"):
        ReproduceConfig(quick=True, workers=0)
