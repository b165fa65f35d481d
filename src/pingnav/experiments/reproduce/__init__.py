"""The paper's reproduction in one call: every experiment, then one report against the paper.

:func:`run_reproduce` runs the stages (:data:`STAGES`; each a registered experiment with
its config, :mod:`.stages`) each into its own folder ``OUT/<stage>/``, then builds the
report from the stages' ``metrics.json`` files only (:func:`build_report`): one table per
figure of the paper (:data:`FIGURES`) comparing the paper's numbers (:data:`PAPER`) with
the measured ones. ``docs/reproduce.md`` describes the stages, their settings, the
resuming and every output.

Modules: :mod:`.stages` (the stages and their configs), :mod:`.paper` (the paper's
numbers and figures), :mod:`.figures` (how each stage's metrics become a figure's rows),
:mod:`.run` (running) and :mod:`.report` (the report).
"""

from __future__ import annotations

from pingnav.experiments.reproduce.paper import FIGURES, PAPER, TEX_LINES, FigureSpec
from pingnav.experiments.reproduce.report import build_report
from pingnav.experiments.reproduce.run import run_reproduce
from pingnav.experiments.reproduce.stages import (
    FULL_ADAPTATION_TEST_USERS,
    FULL_NAVIGATION_TRIALS,
    QUICK_ADAPTATION_TEST_USERS,
    QUICK_COHORT_USERS,
    QUICK_NAVIGATION,
    STAGE_REGISTRY,
    STAGES,
    ReproduceConfig,
    ReproduceError,
    Stage,
    StageSkipped,
    stage_configs,
)

__all__ = [
    "FIGURES",
    "FULL_ADAPTATION_TEST_USERS",
    "FULL_NAVIGATION_TRIALS",
    "PAPER",
    "QUICK_ADAPTATION_TEST_USERS",
    "QUICK_COHORT_USERS",
    "QUICK_NAVIGATION",
    "STAGES",
    "STAGE_REGISTRY",
    "TEX_LINES",
    "FigureSpec",
    "ReproduceConfig",
    "ReproduceError",
    "Stage",
    "StageSkipped",
    "build_report",
    "run_reproduce",
    "stage_configs",
]
