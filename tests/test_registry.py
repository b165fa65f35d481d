"""The experiment registry and the contract: every entry loads, nothing heavy is imported
by the registry, and a new experiment added through the registry runs as a stage of
``reproduce`` with its metrics in reproduce's outputs."""

from __future__ import annotations

import dataclasses
import importlib
import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from pingnav.experiments.registry import (
    EXPERIMENTS,
    Experiment,
    UnknownExperiment,
    get,
    registered,
)


def _load(path: Path) -> Any:
    return json.loads(path.read_text(encoding="utf-8"))


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_every_entry_loads_a_frozen_config_and_a_run(name: str) -> None:
    e = get(name)
    assert e.name == name and e.summary and e.summary.endswith(".")
    module = importlib.import_module(e.module)
    assert hasattr(module, e.config) and hasattr(module, e.run), e.module
    config, run = e.load()
    assert dataclasses.is_dataclass(config) and config.__dataclass_params__.frozen  # type: ignore[attr-defined]
    params = run.__code__.co_varnames[: run.__code__.co_argcount + run.__code__.co_kwonlyargcount]
    assert params[:2] == ("config", "out_dir") and {"runner", "progress"} <= set(params)


def test_unknown_experiment_names_the_known_ones() -> None:
    with pytest.raises(UnknownExperiment, match="unknown experiment 'nope'; known: cohort"):
        get("nope")
    with pytest.raises(Exception, match="registered already"), registered(EXPERIMENTS["demo"]):
        pass


def test_importing_the_registry_and_the_package_imports_no_experiment() -> None:
    code = (
        "import sys, pingnav.experiments as e, pingnav.experiments.registry, "
        "pingnav.experiments.reproduce\n"
        "heavy = [m for m in ('torch', 'pingnav.experiments.prediction', "
        "'pingnav.experiments.navigation') if m in sys.modules]\n"
        "print(heavy)\n"
        "assert e.PredictionConfig.__name__ == 'PredictionConfig'\n"
        "assert 'EXPERIMENTS' in e.__all__ and 'run_navigation' in e.__all__\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


# ---------------------------------------------------------------------------- a toy experiment
@dataclass(frozen=True)
class ToyConfig:
    """A toy experiment: it measures ``value``."""

    value: float = 1.0
    """What it measures."""
    seed: int = 0
    """Its seed (unused)."""


def run(
    config: ToyConfig, out_dir: Path, *, runner: Any = None, progress: Any = None
) -> dict[str, Any]:
    """Write metrics.json, config.json, report.md and one PNG, as every experiment does."""
    from pingnav.fsio import plain, write_json_atomic, write_text_atomic, write_with

    out = Path(out_dir)
    m = {"value": config.value, "seed": config.seed}
    if progress is not None:
        progress("", 1, 1)
    write_json_atomic(out / "config.json", plain(config))
    write_text_atomic(out / "report.md", f"# Toy\n\nvalue {config.value}\n")
    write_with(out / "toy.png", _png)
    write_json_atomic(out / "metrics.json", m)
    return m


def _png(path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(1, 1))
    ax.plot([0, 1], [0, 1])
    fig.savefig(path)
    plt.close(fig)


def test_a_toy_experiment_runs_as_a_stage_of_reproduce(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from pingnav.experiments.reproduce import (
        STAGE_REGISTRY,
        FigureSpec,
        ReproduceConfig,
        Stage,
        run_reproduce,
    )
    from pingnav.experiments.reproduce.paper import PAPER, row

    monkeypatch.setenv("PINGNAV_CACHE", str(tmp_path / "cache"))

    def rows(stage: str, label: str, m: dict[str, Any]) -> list[dict[str, Any]]:
        return [row(f"{label}: trials", "count", PAPER["nav_trials"], m["value"], stage)]

    spec = FigureSpec("mpcres", rows, (("toy.png", "{label}: the toy figure"),), ("nav_trials",))
    stage = Stage(
        "toy",
        "toy",
        "toy data",
        lambda cfg: ToyConfig(value=2.0 if cfg.quick else 3.0, seed=cfg.seed),
        (spec,),
    )
    toy = Experiment("toy", __name__, "ToyConfig", "A toy that measures a value.")
    monkeypatch.setitem(STAGE_REGISTRY, "toy", stage)
    cfg = ReproduceConfig(quick=True, seed=7, shared_data=tmp_path / "no-data")
    out = tmp_path / "out"
    calls: list[tuple[str, int, int]] = []
    with registered(toy):
        assert get("toy").load() == (ToyConfig, run)
        m = run_reproduce(cfg, out, stages=["toy"], progress=lambda *a: calls.append(a))
        again = run_reproduce(cfg, out, stages=["toy"])
    assert "toy" not in EXPERIMENTS
    s = m["stages"]["toy"]
    assert s["status"] == "ran" and s["metrics_path"] == "toy/metrics.json"
    assert again["stages"]["toy"]["status"] == "reused"
    assert ("toy", 1, 1) in calls
    assert _load(out / "toy" / "metrics.json") == {"value": 2.0, "seed": 7}
    assert m["stages"]["navigation"]["status"] == "not_run"
    # its row in the figure it feeds, in metrics.json and both reports
    (r,) = [r for r in m["figures"]["mpcres"] if r["stage"] == "toy"]
    assert r["quantity"] == "toy data: trials" and r["measured"] == 2.0 and r["gap"] == -98.0
    assert _load(out / "metrics.json")["figures"]["mpcres"] == [r]
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "| toy data: trials | 100 | 2 | -98 | count | toy |  |" in md
    assert "![toy data: the toy figure (toy)](toy/toy.png)" in md
    assert "toy data: the toy figure" in (out / "report.html").read_text(encoding="utf-8")
    st = _load(out / "toy" / "stage.json")
    assert st["config"] == {"experiment": "toy", "config": {"value": 2.0, "seed": 7}, "threads": 1}
    assert spec.paper_numbers() == {"nav_trials": (100, 378)}
