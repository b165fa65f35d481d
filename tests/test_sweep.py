"""Sweeps: every grid point runs once and writes its result; a rerun runs none again; a
worker killed mid-point makes the point run again and the sweep still has every point
exactly once; bad --grid items are one-line errors; the CLI runs a tiny sweep."""

from __future__ import annotations

import functools
import json
import os
import signal
from pathlib import Path
from typing import Any

import pytest

from pingnav.building.default import default_building
from pingnav.cli import main
from pingnav.dynamics.transitions import build_transitions
from pingnav.engine.cohort import CohortConfig, generate_cohort
from pingnav.experiments.navigation import NavigationConfig
from pingnav.experiments.prediction import PredictionConfig, spec_for
from pingnav.experiments.runner import LocalRunner
from pingnav.experiments.sweep import (
    SweepError,
    grid_points,
    parse_grid,
    replace_path,
    resolve_grid,
    run_sweep,
)

BASE = PredictionConfig(
    models=("lstm_reparam",),
    horizons_s=(5.0,),
    stride_s=4.0,
    lstm_updates=8,
    max_folds=1,
    workers=1,
)
GRID = ["hidden=4,8", "lr=0.1,0.01"]


@pytest.fixture(scope="module")
def mini() -> tuple[Any, Any, dict[str, Any]]:
    ds, _ = generate_cohort(CohortConfig(seed=3, n_users=3, guide_dog_users=0, routes=("route1",)))
    plan = default_building()
    return build_transitions(ds, spec_for(BASE, True), plan), plan, {"source": "mini cohort"}


def _grid() -> dict[str, list[Any]]:
    return resolve_grid("prediction", BASE, parse_grid(GRID))


def _point_files(out: Path) -> dict[str, float]:
    return {p.parent.name: p.stat().st_mtime_ns for p in (out / "points").glob("*/metrics.json")}


def test_grid_points_and_nested_settings() -> None:
    grid = resolve_grid(
        "navigation", NavigationConfig(), parse_grid(["horizon_steps=10,20", "n_candidates=64"])
    )
    assert grid == {"horizon_steps": [10, 20], "n_candidates": [64]}
    assert grid_points(grid) == [
        {"horizon_steps": 10, "n_candidates": 64},
        {"horizon_steps": 20, "n_candidates": 64},
    ]
    cfg = replace_path(NavigationConfig(), "mpc.horizon_steps", 10)
    assert (
        cfg.mpc.horizon_steps == 10 and cfg.mpc.n_candidates == NavigationConfig().mpc.n_candidates
    )


@pytest.mark.parametrize(
    ("items", "message"),
    [
        (["hidden=a"], "--grid hidden=a: 'a' is not an integer"),
        (["lr=-1"], "--grid lr=-1: the LSTM learning rate must be positive"),
        (["layers=0"], "--grid layers=0: LSTM layers, hidden units and updates must be at least 1"),
        (["depth=3"], "--grid depth=3: unknown setting 'depth'"),
        (["models=x"], "--grid models=x: this setting cannot be swept"),
        (["hidden"], "--grid hidden: expected NAME=V1,V2,..."),
        (["lr=1,1.0"], "--grid lr=1,1.0: two values are the same"),
    ],
)
def test_bad_grid_items_are_one_line_errors(items: list[str], message: str) -> None:
    with pytest.raises(SweepError) as e:
        resolve_grid("prediction", BASE, parse_grid(items))
    assert str(e.value).startswith(message)


def test_sweep_writes_every_point_and_resumes(mini: Any, tmp_path: Path) -> None:
    out = tmp_path / "sw"
    m = run_sweep("prediction", BASE, _grid(), out, data=mini)
    keys = ["hidden=4,lr=0.1", "hidden=4,lr=0.01", "hidden=8,lr=0.1", "hidden=8,lr=0.01"]
    assert [p["key"] for p in m["points"]] == keys
    assert (m["ran"], m["reused"]) == (4, 0)
    assert m["figure"] == "lstm_reparam.5s.epe_m" and m["best"] in keys
    assert all(p["figures"]["lstm_reparam.5s.epe_m"] > 0 for p in m["points"])
    assert m["points"][1]["settings"] == {"hidden": 4, "lr": 0.01}
    point = json.loads((out / "points" / keys[1] / "metrics.json").read_text())
    assert point["config"]["lstm_hidden"] == 4 and point["config"]["lstm_lr"] == 0.01
    assert json.loads((out / "metrics.json").read_text()) == m
    assert (out / "sweep.png").stat().st_size > 0
    assert "| hidden | lr |" in (out / "report.md").read_text()
    before = _point_files(out)

    again = run_sweep("prediction", BASE, _grid(), out, data=mini)
    assert (again["ran"], again["reused"]) == (0, 4)
    assert _point_files(out) == before  # no point ran again
    assert [p["figures"] for p in again["points"]] == [p["figures"] for p in m["points"]]

    # a wider grid runs only its new points
    wider = resolve_grid("prediction", BASE, parse_grid(["hidden=4,8,12", "lr=0.1,0.01"]))
    m3 = run_sweep("prediction", BASE, wider, out, data=mini)
    assert (m3["ran"], m3["reused"]) == (2, 4)

    # the same folder with another base config is refused, naming the point's file
    with pytest.raises(SweepError, match="sweep with other settings"):
        run_sweep("prediction", replace_path(BASE, "lstm_updates", 9), _grid(), out, data=mini)


def test_ray_sweep_equals_local_sweep(ray_runner: Any, mini: Any, tmp_path: Path) -> None:
    # worker processes of one thread each, as Ray's (this process's threads may round
    # the last digits differently)
    local = run_sweep(
        "prediction", BASE, _grid(), tmp_path / "local", data=mini, runner=LocalRunner(2)
    )
    remote = run_sweep("prediction", BASE, _grid(), tmp_path / "ray", data=mini, runner=ray_runner)
    assert remote["points"] == local["points"]


def _die_first(fn: Any, marker: str, task: Any) -> Any:
    """Kill this worker the first time any point starts (once per ``marker``)."""
    m = Path(marker)
    if not m.exists():
        m.write_text(f"{task.key} {os.getpid()}")
        os.kill(os.getpid(), signal.SIGKILL)
    return fn(task)


class _KillingRunner:
    """The Ray runner, with a job that kills its worker the first time."""

    def __init__(self, inner: Any, marker: Path) -> None:
        self.inner, self.marker = inner, str(marker)

    def map(self, fn: Any, tasks: Any, *, progress: Any = None) -> Any:
        return self.inner.map(
            functools.partial(_die_first, fn, self.marker), tasks, progress=progress
        )


def test_a_killed_worker_reruns_its_point_once(ray_runner: Any, mini: Any, tmp_path: Path) -> None:
    marker = tmp_path / "killed"
    out = tmp_path / "sw"
    m = run_sweep(
        "prediction", BASE, _grid(), out, data=mini, runner=_KillingRunner(ray_runner, marker)
    )
    killed_key = marker.read_text().split()[0]
    keys = [p["key"] for p in m["points"]]
    assert sorted(keys) == sorted(point_key for point_key in _point_files(out))
    assert len(keys) == len(set(keys)) == 4 and killed_key in keys
    assert m["ran"] == 4
    assert all(p["figures"]["lstm_reparam.5s.epe_m"] is not None for p in m["points"])


def test_cli_sweep_help_and_a_tiny_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", "prediction", "--help"]) == 0
    assert "--grid" in capsys.readouterr().out
    assert main(["sweep", "navigation", "--help"]) == 0
    assert "--ray-address" in capsys.readouterr().out
    out = tmp_path / "nav"
    args = ["sweep", "navigation", "--grid", "horizon_steps=5,10", "--grid", "n_candidates=8",
            "--out", str(out), "--trials", "1", "--policies", "navcog",
            "--workers", "1"]  # fmt: skip
    assert main(args) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert [p["key"] for p in m["points"]] == [
        "horizon_steps=5,n_candidates=8",
        "horizon_steps=10,n_candidates=8",
    ]
    assert m["figure"] == "navcog.reward_mean"
    assert main(args) == 0
    assert "0 points ran, 2 reused" in capsys.readouterr().out
    bad = ["sweep", "navigation", "--grid", "horizon_steps=0", "--out", str(tmp_path / "b")]
    assert main(bad) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "pingnav: error: --grid horizon_steps=0: horizon_steps must be >= 1 and n_candidates >= 3"
    ]
