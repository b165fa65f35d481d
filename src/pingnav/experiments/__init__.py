"""Experiments: one module per experiment of the paper, each on one contract
(:mod:`.contract`: a frozen config + ``run(config, out_dir, *, runner, progress)``) and
named in the registry (:mod:`.registry`); the runner of their folds (:mod:`.runner`) and
the reproduction of the whole paper (:mod:`.reproduce`).

Lazy face: see docs/architecture.md ("Package faces"); ``import pingnav.experiments``
imports no experiment (nor torch).
"""

from typing import TYPE_CHECKING

import lazy_loader  # type: ignore[import-untyped]

if TYPE_CHECKING:
    from pingnav.experiments.adaptation import AdaptationConfig as AdaptationConfig
    from pingnav.experiments.adaptation import AdaptationExperiment as AdaptationExperiment
    from pingnav.experiments.adaptation import run_adaptation as run_adaptation
    from pingnav.experiments.cohort import CohortExperiment as CohortExperiment
    from pingnav.experiments.contract import ExperimentRun as ExperimentRun
    from pingnav.experiments.contract import Progress as Progress
    from pingnav.experiments.datasets import DatasetNotFound as DatasetNotFound
    from pingnav.experiments.datasets import DataSource as DataSource
    from pingnav.experiments.datasets import open_dataset as open_dataset
    from pingnav.experiments.demo import DemoConfig as DemoConfig
    from pingnav.experiments.demo import run_demo as run_demo
    from pingnav.experiments.navigation import NavigationConfig as NavigationConfig
    from pingnav.experiments.navigation import run_navigation as run_navigation
    from pingnav.experiments.prediction import PredictionConfig as PredictionConfig
    from pingnav.experiments.prediction import PredictionExperiment as PredictionExperiment
    from pingnav.experiments.prediction import run_prediction as run_prediction
    from pingnav.experiments.registry import EXPERIMENTS as EXPERIMENTS
    from pingnav.experiments.registry import Experiment as Experiment
    from pingnav.experiments.reproduce import ReproduceConfig as ReproduceConfig
    from pingnav.experiments.reproduce import run_reproduce as run_reproduce
    from pingnav.experiments.runner import FoldRunner as FoldRunner
    from pingnav.experiments.runner import LocalRunner as LocalRunner
    from pingnav.experiments.runner import make_runner as make_runner
    from pingnav.experiments.simulate import SimulateConfig as SimulateConfig
    from pingnav.experiments.simulate import run_simulate as run_simulate
    from pingnav.experiments.sweep import SweepConfig as SweepConfig
    from pingnav.experiments.sweep import run_sweep as run_sweep

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "adaptation": [
            "AdaptationConfig",
            "AdaptationExperiment",
            "run_adaptation",
        ],
        "cohort": [
            "CohortExperiment",
        ],
        "contract": [
            "ExperimentRun",
            "Progress",
        ],
        "datasets": [
            "DatasetNotFound",
            "DataSource",
            "open_dataset",
        ],
        "demo": [
            "DemoConfig",
            "run_demo",
        ],
        "navigation": [
            "NavigationConfig",
            "run_navigation",
        ],
        "prediction": [
            "PredictionConfig",
            "PredictionExperiment",
            "run_prediction",
        ],
        "registry": [
            "EXPERIMENTS",
            "Experiment",
        ],
        "reproduce": [
            "ReproduceConfig",
            "run_reproduce",
        ],
        "runner": [
            "FoldRunner",
            "LocalRunner",
            "make_runner",
        ],
        "simulate": [
            "SimulateConfig",
            "run_simulate",
        ],
        "sweep": [
            "SweepConfig",
            "run_sweep",
        ],
    },
)
