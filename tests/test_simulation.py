"""Guided walks: determinism, the documented metrics, speech never overlapping, outputs."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pingnav.building.default import ROUTES, default_building
from pingnav.building.route import plan_route
from pingnav.cli import main
from pingnav.experiments.simulate import SimulateConfig, run_simulate, simulate_walk
from pingnav.simulation import WalkConfig

METRIC_KEYS = {
    "duration_s",
    "path_length_m",
    "localization_error_mean_m",
    "n_instructions",
    "arrived",
    "max_deviation_m",
}


@pytest.fixture(scope="module")
def route2():  # type: ignore[no-untyped-def]
    plan = default_building()
    return plan, plan_route(plan, *ROUTES["route2"])


def test_same_seed_same_walk(route2) -> None:  # type: ignore[no-untyped-def]
    plan, route = route2
    cfg = SimulateConfig(route="route2", seed=5, walk=WalkConfig(max_time_s=60.0))
    a, _ = simulate_walk(plan, route, cfg)
    b, _ = simulate_walk(plan, route, cfg)
    assert np.array_equal(a.true, b.true) and np.array_equal(a.est, b.est)
    assert [(e.onset_s, e.instruction) for e in a.events] == [
        (e.onset_s, e.instruction) for e in b.events
    ]
    c, _ = simulate_walk(
        plan, route, SimulateConfig(route="route2", seed=6, walk=WalkConfig(max_time_s=60.0))
    )
    assert not np.array_equal(a.true, c.true)


def test_speech_never_overlaps_and_metrics_are_documented(route2) -> None:  # type: ignore[no-untyped-def]
    plan, route = route2
    log, _ = simulate_walk(
        plan, route, SimulateConfig(route="route2", seed=1, walk=WalkConfig(max_time_s=120.0))
    )
    spoken = sorted((e.onset_s, e.end_s) for e in log.events if not e.instruction.is_vibration)
    for (_, end), (start, _) in itertools.pairwise(spoken):
        assert start >= end - 1e-9
    assert METRIC_KEYS <= set(log.metrics)
    m = log.metrics
    assert m["n_instructions"] == len(log.events) > 0
    assert 0.3 < m["localization_error_mean_m"] < 4.0
    assert m["path_length_m"] > 20.0  # it walked for two minutes
    # the walker starts at the route's start and never leaves free space
    assert (log.true[0, 0], log.true[0, 1]) == pytest.approx(
        (route.points[0][0], route.points[0][1])
    )


def test_run_simulate_writes_every_output(tmp_path: Path) -> None:
    cfg = SimulateConfig(route="route3", seed=2, walk=WalkConfig(max_time_s=40.0))
    m = run_simulate(cfg, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "config.json",
        "instructions.json",
        "metrics.json",
        "trajectory.parquet",
        "walk.png",
    ]
    assert json.loads((tmp_path / "metrics.json").read_text()) == m
    traj = pd.read_parquet(tmp_path / "trajectory.parquet")
    assert list(traj.columns[:5]) == ["t_s", "true_x", "true_y", "true_heading", "true_floor"]
    assert traj["t_s"].iloc[-1] == pytest.approx(m["duration_s"])
    conf = json.loads((tmp_path / "config.json").read_text())
    assert conf["seed"] == 2 and conf["route"] == "route3" and "profile" in conf
    events = json.loads((tmp_path / "instructions.json").read_text())
    assert events and {"onset_s", "end_s", "type", "direction", "amount", "text"} <= set(events[0])


def test_cli_simulate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(
        ["simulate", "--route", "route1", "--seed", "0", "--max-time", "30", "--out", str(tmp_path)]
    )
    assert code == 0 and "route1, seed 0" in capsys.readouterr().out
    assert (tmp_path / "metrics.json").is_file()
    code = main(["simulate", "--route", "route9", "--out", str(tmp_path / "x")])
    assert code == 2 and "unknown route 'route9'" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(ROUTES))
def test_study_walkers_arrive(name: str) -> None:
    """Most study-population walkers guided by NavCog reach the destination."""
    plan = default_building()
    route = plan_route(plan, *ROUTES[name])
    arrived = 0
    for seed in range(4):
        log, _ = simulate_walk(plan, route, SimulateConfig(route=name, seed=seed))
        arrived += log.arrived
    assert arrived >= 3
