"""Experiments: one module per experiment of the paper, each on one contract
(:mod:`.contract`: a frozen config + ``run(config, out_dir, *, runner, progress)``) and
named in the registry (:mod:`.registry`); the runner of their folds (:mod:`.runner`) and
the reproduction of the whole paper (:mod:`.reproduce`).

The names below are loaded on first use, so ``import pingnav.experiments`` imports no
experiment (nor torch).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pingnav.experiments.adaptation import (
        AdaptationConfig,
        AdaptationExperiment,
        run_adaptation,
    )
    from pingnav.experiments.cohort import CohortExperiment
    from pingnav.experiments.contract import ExperimentRun, Progress
    from pingnav.experiments.datasets import DatasetNotFound, DataSource, open_dataset
    from pingnav.experiments.demo import DemoConfig, run_demo
    from pingnav.experiments.navigation import NavigationConfig, run_navigation
    from pingnav.experiments.prediction import (
        PredictionConfig,
        PredictionExperiment,
        run_prediction,
    )
    from pingnav.experiments.registry import EXPERIMENTS, Experiment
    from pingnav.experiments.reproduce import ReproduceConfig, run_reproduce
    from pingnav.experiments.runner import FoldRunner, LocalRunner, make_runner
    from pingnav.experiments.simulate import SimulateConfig, run_simulate
    from pingnav.experiments.sweep import SweepConfig, run_sweep

_WHERE = {
    "AdaptationConfig": "adaptation",
    "AdaptationExperiment": "adaptation",
    "run_adaptation": "adaptation",
    "CohortExperiment": "cohort",
    "ExperimentRun": "contract",
    "Progress": "contract",
    "DataSource": "datasets",
    "DatasetNotFound": "datasets",
    "open_dataset": "datasets",
    "DemoConfig": "demo",
    "run_demo": "demo",
    "NavigationConfig": "navigation",
    "run_navigation": "navigation",
    "PredictionConfig": "prediction",
    "PredictionExperiment": "prediction",
    "run_prediction": "prediction",
    "EXPERIMENTS": "registry",
    "Experiment": "registry",
    "ReproduceConfig": "reproduce",
    "run_reproduce": "reproduce",
    "FoldRunner": "runner",
    "LocalRunner": "runner",
    "make_runner": "runner",
    "SimulateConfig": "simulate",
    "run_simulate": "simulate",
    "SweepConfig": "sweep",
    "run_sweep": "sweep",
}

__all__ = [
    "EXPERIMENTS",
    "AdaptationConfig",
    "AdaptationExperiment",
    "CohortExperiment",
    "DataSource",
    "DatasetNotFound",
    "DemoConfig",
    "Experiment",
    "ExperimentRun",
    "FoldRunner",
    "LocalRunner",
    "NavigationConfig",
    "PredictionConfig",
    "PredictionExperiment",
    "Progress",
    "ReproduceConfig",
    "SimulateConfig",
    "SweepConfig",
    "make_runner",
    "open_dataset",
    "run_adaptation",
    "run_demo",
    "run_navigation",
    "run_prediction",
    "run_reproduce",
    "run_simulate",
    "run_sweep",
]


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'pingnav.experiments' has no attribute {name!r}")
    return getattr(importlib.import_module(f"pingnav.experiments.{module}"), name)


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
