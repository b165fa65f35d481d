"""The stages of the reproduction: each one experiment of the registry, its config (quick
or full) and the paper's figures it feeds.

A stage (:class:`Stage`) is one entry of :data:`STAGE_REGISTRY`: its name (its folder
``OUT/<name>/``), the experiment it runs (a name of
:data:`pingnav.experiments.registry.EXPERIMENTS`), the label of its data in the report,
its config as a function of :class:`ReproduceConfig` (``cfg.quick`` picks the quick or the
full settings) and the :class:`~.paper.FigureSpec` objects of the figures it feeds. The
settings of the full and quick runs are in ``docs/reproduce.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from pingnav.errors import PingnavError
from pingnav.experiments.datasets import DataSource
from pingnav.experiments.reproduce import figures
from pingnav.experiments.reproduce.paper import FigureSpec
from pingnav.fsio import plain

__all__ = [
    "FULL_ADAPTATION_TEST_USERS",
    "FULL_NAVIGATION_TRIALS",
    "QUICK_ADAPTATION_TEST_USERS",
    "QUICK_COHORT_USERS",
    "QUICK_NAVIGATION",
    "STAGES",
    "STAGE_REGISTRY",
    "FormativeStage",
    "ReproduceConfig",
    "ReproduceError",
    "Stage",
    "StageSkipped",
    "stage_configs",
]

QUICK_COHORT_USERS = 4
"""Users of the quick run's cohort (the last one a guide-dog user, as in the study)."""
QUICK_ADAPTATION_TEST_USERS = 2
"""Test users of each adaptation stage in the quick run."""
FULL_ADAPTATION_TEST_USERS: int | None = None
"""Test users (leave-one-out folds) of each adaptation stage in the full run: None, every
user (the experiment's default; it was cut to 4 of 9 while every user took about 31 of
the 45 minutes)."""
FULL_NAVIGATION_TRIALS = 100
"""Walkers of the navigation stage in the full run: the evaluation's default, all 100
(4 to 5 minutes on this machine since the engine's planner shortcuts; it was cut to 24
when the 100 took 48 minutes)."""
QUICK_NAVIGATION = {
    "trials": 2,
    "model_updates": 50,
    "n_candidates": 32,
    "horizon_steps": 20,
    "max_time_s": 240.0,
}
"""The quick run's navigation settings (the other fields are NavigationConfig's)."""


class ReproduceError(PingnavError):
    """The reproduction cannot run as asked."""


class StageSkipped(Exception):
    """A stage's data is absent; the message says what is missing and where."""


@dataclass(frozen=True)
class ReproduceConfig:
    """What to reproduce and how (every stage's settings follow from these)."""

    quick: bool
    """Small settings that finish in about 5 minutes (CI); else the full reproduction."""
    seed: int = 0
    """Root seed of the cohort and of every experiment."""
    workers: int = 2
    """Worker processes of every experiment (part of each stage's hash: results can
    differ in the last digits between one process and several)."""
    shared_data: Path = Path("..", "shared", "data")
    """The shared data folder (``ethucy/``, ``weallwalk/``)."""
    threads: int = 1
    """PyTorch threads of the calling process while the stages run (restored after); the
    experiments' worker processes use one each. With more than one, training in this
    process (the navigation models) slows many-fold whenever another process competes for
    the cores (measured: a PING trial 250 s with 2 threads against 3.4 s with 1)."""

    def __post_init__(self) -> None:
        if self.workers < 1 or self.threads < 1:
            raise ReproduceError("workers and threads must be at least 1")
        object.__setattr__(self, "shared_data", Path(self.shared_data))


# ---------------------------------------------------------------------------- stages
@dataclass(frozen=True)
class Stage:
    """One stage of the reproduction: an experiment of the registry with its config."""

    name: str
    """The stage's name and folder (``OUT/<name>/``)."""
    experiment: str
    """The experiment it runs (a name of :data:`pingnav.experiments.registry.EXPERIMENTS`)."""
    label: str
    """Its data as the report names it (``simulated cohort``, ``WeAllWalk``)."""
    config: Callable[[ReproduceConfig], Any]
    """``config(cfg)``: the experiment's config in this run (quick or full by
    ``cfg.quick``)."""
    feeds: tuple[FigureSpec, ...] = ()
    """The paper's figures it feeds: how its rows are read, which PNGs to show."""
    run: Callable[..., dict[str, Any]] | None = None
    """Instead of the registered experiment's ``run`` (same signature); None: the
    registry's."""

    def record(self, cfg: ReproduceConfig) -> dict[str, Any]:
        """What identifies the stage's result (hashed, and saved in ``stage.json``): the
        experiment, its config and the torch threads of this process."""
        return {"experiment": self.experiment, "config": self.config(cfg), "threads": cfg.threads}

    def runner(self) -> Callable[..., dict[str, Any]]:
        """The stage's ``run(config, out_dir, *, runner, progress)``."""
        if self.run is not None:
            return self.run
        from pingnav.experiments.registry import get

        return get(self.experiment).load()[1]


def _cohort_config(cfg: ReproduceConfig) -> Any:
    from pingnav.engine.cohort import CohortConfig

    if cfg.quick:
        return CohortConfig(seed=cfg.seed, n_users=QUICK_COHORT_USERS, guide_dog_users=1)
    return CohortConfig(seed=cfg.seed)


def _cohort(cfg: ReproduceConfig) -> DataSource:
    return DataSource("cohort", seed=cfg.seed, cohort=_cohort_config(cfg))


def _shared(name: str, *groups: str) -> Callable[[ReproduceConfig], DataSource]:
    def data(cfg: ReproduceConfig) -> DataSource:
        return DataSource(name, shared_data=cfg.shared_data, seed=cfg.seed, groups=groups)

    return data


def _cohort_stage(cfg: ReproduceConfig) -> Any:
    from pingnav.experiments.cohort import CohortExperiment

    return CohortExperiment(cohort=_cohort_config(cfg))


@dataclass(frozen=True)
class FormativeStage:
    """The formative stages' config until the formative analysis is on the experiment
    contract: the data and :func:`~pingnav.experiments.formative.run_formative`'s
    settings."""

    data: DataSource
    """The dataset analysed."""
    pose: str = "auto"
    """Poses analysed (``auto``: true where known)."""
    window_s: float = 6.0
    """Window after instruction onset [s]."""
    alpha: float = 0.05
    """Significance level."""


def _formative(data: Callable[[ReproduceConfig], DataSource]) -> Callable[..., Any]:
    def config(cfg: ReproduceConfig) -> FormativeStage:
        return FormativeStage(data(cfg))

    return config


def _run_formative(
    config: FormativeStage, out_dir: Path, *, runner: Any = None, progress: Any = None
) -> dict[str, Any]:
    from pingnav.experiments import formative

    ds, _plan, _info = config.data.load()
    if progress:
        progress("", 0, 1)
    m: dict[str, Any] = formative.run_formative(
        ds, out_dir, pose=config.pose, window_s=config.window_s, alpha=config.alpha
    )
    if progress:
        progress("", 1, 1)
    return m


def _prediction(
    data: Callable[[ReproduceConfig], DataSource], standard: bool = False
) -> Callable[[ReproduceConfig], Any]:
    def config(cfg: ReproduceConfig) -> Any:
        from pingnav.experiments.prediction import PredictionConfig, PredictionExperiment

        base = PredictionConfig.standard() if standard else PredictionConfig()
        p = replace(base, seed=cfg.seed, workers=cfg.workers)
        return PredictionExperiment(data(cfg), p.quick() if cfg.quick else p)

    return config


def _adaptation(data: Callable[[ReproduceConfig], DataSource]) -> Callable[[ReproduceConfig], Any]:
    def config(cfg: ReproduceConfig) -> Any:
        from pingnav.experiments.adaptation import AdaptationConfig, AdaptationExperiment

        adapt = AdaptationConfig(seed=cfg.seed, workers=cfg.workers)
        if cfg.quick:
            # quick() drops the 20 s horizon (the paper's figure is at 20 s); two test
            # users make one round of two workers
            adapt = replace(
                adapt.quick(), horizons_s=(5.0, 10.0, 20.0), max_users=QUICK_ADAPTATION_TEST_USERS
            )
        else:
            adapt = replace(adapt, max_users=FULL_ADAPTATION_TEST_USERS)
        return AdaptationExperiment(data(cfg), adapt)

    return config


def _navigation(cfg: ReproduceConfig) -> Any:
    from pingnav.experiments.navigation import NavigationConfig
    from pingnav.planning.mpc import MPCConfig

    nav = NavigationConfig(
        seed=cfg.seed,
        workers=cfg.workers,
        cohort_seed=cfg.seed,
        cohort_users=_cohort_config(cfg).n_users,
    )
    if not cfg.quick:
        return replace(nav, trials=FULL_NAVIGATION_TRIALS)
    q = QUICK_NAVIGATION
    return replace(
        nav,
        trials=int(q["trials"]),
        model_updates=int(q["model_updates"]),
        mpc=MPCConfig(n_candidates=int(q["n_candidates"]), horizon_steps=int(q["horizon_steps"])),
        max_time_s=float(q["max_time_s"]),
    )


_COHORT = "simulated cohort"
_F = figures
STAGE_REGISTRY: dict[str, Stage] = {
    s.name: s
    for s in (
        Stage("cohort", "cohort", _COHORT, _cohort_stage, _F.COHORT),
        Stage("formative", "formative", _COHORT, _formative(_cohort), _F.FORMATIVE, _run_formative),
        Stage("formative_weallwalk", "formative", "WeAllWalk (WC)",
              _formative(_shared("weallwalk", "WC")), _F.FORMATIVE, _run_formative),
        Stage("prediction_cohort", "prediction", _COHORT, _prediction(_cohort), _F.PREDICTION),
        Stage("prediction_weallwalk", "prediction", "WeAllWalk",
              _prediction(_shared("weallwalk", "WC", "NA")), _F.PREDICTION),
        Stage("prediction_ethucy", "prediction", "ETH/UCY",
              _prediction(_shared("ethucy"), standard=True), _F.PREDICTION_STANDARD),
        Stage("adaptation_cohort", "adaptation", _COHORT, _adaptation(_cohort), _F.ADAPTATION),
        Stage("adaptation_weallwalk", "adaptation", "WeAllWalk",
              _adaptation(_shared("weallwalk", "WC")), _F.ADAPTATION),
        Stage("navigation", "navigation", _COHORT, _navigation, _F.NAVIGATION),
    )
}  # fmt: skip
"""Every stage, in the order they run. A new stage is one line here (and its experiment
in the registry; ``docs/contributing.md``)."""

STAGES: tuple[str, ...] = tuple(STAGE_REGISTRY)
"""The stages of the reproduction, in the order they run."""


def stage_configs(cfg: ReproduceConfig) -> dict[str, dict[str, Any]]:
    """Every stage's resolved record (JSON-ready), as hashed and saved in stage.json."""
    return {n: plain(s.record(cfg), nan_as_none=True) for n, s in STAGE_REGISTRY.items()}
