"""Every experiment by name: its module, config class, ``run`` and a one-line summary.

An entry names its module by import path and is loaded only when asked for
(:meth:`Experiment.load`), so importing the registry imports no experiment (nor torch).
Every experiment follows :mod:`pingnav.experiments.contract`. ``pingnav experiment NAME``
and the stages of ``reproduce`` (:mod:`pingnav.experiments.reproduce.stages`) find
experiments here. A new experiment is a module under :mod:`pingnav.experiments` and one
line of :data:`EXPERIMENTS` (``docs/contributing.md``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from pingnav.errors import PingnavError

__all__ = ["EXPERIMENTS", "Experiment", "UnknownExperiment", "get", "registered"]


class UnknownExperiment(PingnavError):
    """No experiment of that name is registered."""


@dataclass(frozen=True)
class Experiment:
    """One registered experiment (:mod:`pingnav.experiments.contract`)."""

    name: str
    """Its name: ``pingnav experiment NAME``, a stage's ``experiment``."""
    module: str
    """The module's import path."""
    config: str
    """The name of its frozen config dataclass in ``module``."""
    summary: str
    """One line: what it measures."""
    run: str = "run"
    """The name of its ``run(config, out_dir, *, runner, progress)`` in ``module``."""

    def load(self) -> tuple[type, Callable[..., dict[str, Any]]]:
        """Import the module: ``(config class, run function)``."""
        mod = importlib.import_module(self.module)
        return getattr(mod, self.config), getattr(mod, self.run)


_E = Experiment
EXPERIMENTS: dict[str, Experiment] = {
    e.name: e
    for e in (
        _E("cohort", "pingnav.experiments.cohort", "CohortExperiment",
           "The simulated cohort, like the paper's study: generated once (cached), summarized."),
        _E("formative", "pingnav.experiments.formative", "FormativeConfig",
           "The formative analysis: how users differ in speed, turns and sub-event timing."),
        _E("calibration", "pingnav.experiments.calibration", "CalibrationConfig",
           "The simulated walkers' calibration against WeAllWalk's blind walkers."),
        _E("prediction", "pingnav.experiments.prediction", "PredictionExperiment",
           "Long-term prediction of every dynamics model (ADE, EPE, heading error)."),
        _E("adaptation", "pingnav.experiments.adaptation", "AdaptationExperiment",
           "Online adaptation to a new user, leave one user out, per scheme."),
        _E("navigation", "pingnav.experiments.navigation", "NavigationConfig",
           "Navigation: NavCog's rules against MPC and PING on the same walkers."),
        _E("counterfactual", "pingnav.experiments.counterfactual", "CounterfactualConfig",
           "Counterfactual prediction: whether a model knows what another instruction does."),
        _E("demo", "pingnav.experiments.demo", "DemoConfig",
           "PING against NavCog's rules on one new simulated user, with a report."),
        _E("simulate", "pingnav.experiments.simulate", "SimulateConfig",
           "One guided walk of a simulated walker under NavCog's rules."),
        _E("sweep", "pingnav.experiments.sweep", "SweepConfig",
           "A grid search: one run of an experiment per point of a grid of settings."),
    )
}  # fmt: skip
"""Every experiment, by name."""


def get(name: str) -> Experiment:
    """The experiment called ``name``; :class:`UnknownExperiment` names the known ones."""
    try:
        return EXPERIMENTS[name]
    except KeyError:
        known = ", ".join(EXPERIMENTS)
        raise UnknownExperiment(f"unknown experiment {name!r}; known: {known}") from None


@contextmanager
def registered(experiment: Experiment) -> Iterator[Experiment]:
    """Register ``experiment`` for the ``with`` block (tests, plug-ins tried out); a name
    already taken is an error."""
    if experiment.name in EXPERIMENTS:
        raise PingnavError(f"an experiment called {experiment.name!r} is registered already")
    EXPERIMENTS[experiment.name] = experiment
    try:
        yield experiment
    finally:
        del EXPERIMENTS[experiment.name]
