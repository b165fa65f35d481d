"""The prediction benchmark: the ETH/UCY protocol on the real files, the CLI end to end,
its errors, and the fold runner."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pingnav.cli import main
from pingnav.data.schema import (
    Dataset,
    UserInfo,
    Walk,
    instructions_frame,
    samples_frame,
    save_dataset,
)
from pingnav.dynamics.base import MODEL_NAMES
from pingnav.dynamics.transitions import build_transitions
from pingnav.engine.cohort import CohortConfig, generate_cohort
from pingnav.experiments.datasets import open_dataset
from pingnav.experiments.prediction import (
    PredictionConfig,
    run_prediction,
    spec_for,
)
from pingnav.experiments.runner import LocalRunner


@pytest.fixture(scope="module")
def mini_cohort(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three simulated users walking route1 once (about 3 minutes each)."""
    ds, _ = generate_cohort(CohortConfig(seed=3, n_users=3, guide_dog_users=0, routes=("route1",)))
    folder = tmp_path_factory.mktemp("mini") / "cohort"
    save_dataset(ds, folder)
    return folder


def test_ethucy_constant_velocity_reproduces_the_published_figures(
    shared_data: Path, tmp_path: Path
) -> None:
    ds, _plan, info = open_dataset("ethucy", shared_data)
    cfg = PredictionConfig.standard()
    cfg = PredictionConfig(**{**cfg.__dict__, "models": ("constant_velocity",), "workers": 1})
    ts = build_transitions(ds, spec_for(cfg, False), None)
    m = run_prediction(ts, None, cfg, tmp_path, dataset_info=info)
    rows = m["published"]["measured_constant_velocity"]
    assert set(rows) == {"eth", "hotel", "univ", "zara1", "zara2", "mean"}
    for scene, r in rows.items():
        assert abs(r["gap"][0]) <= 0.02 and abs(r["gap"][1]) <= 0.02, (scene, r)
    assert rows["mean"]["reproduced_within_0.02"] is True
    assert m["results"]["constant_velocity"]["4.8"]["all"]["n_windows"] > 10_000


def test_quick_benchmark_end_to_end(mini_cohort: Path, tmp_path: Path) -> None:
    out = tmp_path / "pred"
    rc = main(
        [
            "benchmark",
            "prediction",
            str(mini_cohort),
            "--out",
            str(out),
            "--quick",
            "--workers",
            "1",
        ]
    )
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["results"]) == set(MODEL_NAMES)
    for model in MODEL_NAMES:
        for h in ("5", "10", "20"):
            for subset in ("all", "turns"):
                r = m["results"][model][h][subset]
                assert set(r) == {"ade_m", "epe_m", "heading_err_deg", "n_windows"}
            r = m["results"][model][h]["all"]
            assert r["n_windows"] > 0 and math.isfinite(r["epe_m"]) and r["ade_m"] <= r["epe_m"] * 2
    # longer horizons drift further
    cv = m["results"]["constant_velocity"]
    assert cv["5"]["all"]["epe_m"] < cv["20"]["all"]["epe_m"]
    assert m["folds"] == ["P1", "P2"]  # --quick: two folds
    assert "reparam_vs_velocity" in m["findings"]
    for f in ("config.json", "table.md", "report.md", "prediction_error.png"):
        assert (out / f).stat().st_size > 0
    assert json.loads((out / "config.json").read_text())["lstm_updates"] == 100


def test_same_seed_same_results(mini_cohort: Path, tmp_path: Path) -> None:
    ds, plan, _ = open_dataset(str(mini_cohort), Path("unused"))
    cfg = PredictionConfig(
        models=("lstm_reparam", "linear"),
        lstm_updates=20,
        max_folds=1,
        workers=1,
        horizons_s=(5.0,),
    )
    ts = build_transitions(ds, spec_for(cfg, plan is not None), plan)
    a = run_prediction(ts, plan, cfg, tmp_path / "a")
    b = run_prediction(ts, plan, cfg, tmp_path / "b")
    assert a["results"] == b["results"]
    c = run_prediction(ts, plan, PredictionConfig(**{**cfg.__dict__, "seed": 1}), tmp_path / "c")
    assert c["results"]["lstm_reparam"] != a["results"]["lstm_reparam"]
    assert c["results"]["linear"] == a["results"]["linear"]  # no randomness in ridge


def _short_walks(folder: Path) -> Path:
    walks, users = [], {}
    for u in ("A", "B"):
        t = np.arange(0, 6.0, 0.5)
        true = np.stack([t, np.zeros_like(t), np.zeros_like(t), np.full_like(t, np.nan)], axis=1)
        wid = f"{u}/1"
        walks.append(
            Walk(wid, u, "r", samples_frame(t, true, None, wid), instructions_frame([], wid))
        )
        users[u] = UserInfo(u)
    save_dataset(Dataset("short", walks, users, sample_period_s=0.5), folder)
    return folder


def test_no_window_long_enough_is_one_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _short_walks(tmp_path / "short")
    out = tmp_path / "out"
    rc = main(["benchmark", "prediction", str(folder), "--out", str(out), "--workers", "1"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "no window of 20 observed + 10 predicted steps fits" in err
    assert "the longest segment of short has 11 steps" in err
    assert "Traceback" not in err
    assert not (out / "metrics.json").exists()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--models", "lstm_reparam,nope"], "unknown model(s) nope"),
        (["--protocol", "standard"], "the standard protocol is for 'ethucy'"),
        (["--updates", "0"], "--updates': 0 is not in the range 1<=x"),
    ],
)
def test_bad_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], needle: str
) -> None:
    folder = _short_walks(tmp_path / "short")
    rc = main(["benchmark", "prediction", str(folder), "--out", str(tmp_path / "o"), *args])
    assert rc == 2
    assert needle in capsys.readouterr().err


def test_out_that_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = _short_walks(tmp_path / "short")
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["benchmark", "prediction", str(folder), "--out", str(f)]) == 2
    err = capsys.readouterr().err
    assert "'--out'" in err and "is a file" in err


def test_missing_dataset_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["benchmark", "prediction", str(tmp_path / "nope"), "--out", str(tmp_path / "o")])
    assert rc == 2
    assert "nope" in capsys.readouterr().err


def test_local_runner_keeps_task_order_in_parallel() -> None:
    tasks = [9.0, 4.0, 16.0, 1.0]
    seen: list[int] = []
    out = LocalRunner(workers=2).map(math.sqrt, tasks, progress=lambda d, n: seen.append(d))
    assert out == [3.0, 2.0, 4.0, 1.0]
    assert seen == [1, 2, 3, 4]
    assert LocalRunner(workers=1).map(math.sqrt, tasks) == out
