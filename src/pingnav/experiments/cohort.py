"""The simulated cohort as an experiment: generated once (cached) and summarized.

``metrics.json``: ``cohort`` (the generator's summary: ``n_users``, ``n_samples``,
``duration_s``, ``localization_error_mean_m``, ..., and ``hours``), ``config`` (the
:class:`~pingnav.engine.cohort.CohortConfig`), ``source`` and ``cache_folder`` (where the
dataset is, under ``$PINGNAV_CACHE``). ``config.json``: the cohort's config.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pingnav.engine.cohort import CohortConfig
from pingnav.experiments.contract import Progress
from pingnav.experiments.datasets import DataSource
from pingnav.experiments.runner import FoldRunner
from pingnav.fsio import plain, write_json_atomic

__all__ = ["CohortExperiment", "run"]


@dataclass(frozen=True)
class CohortExperiment:
    """Which simulated cohort to generate (or read from the cache) and summarize."""

    cohort: CohortConfig = field(default_factory=CohortConfig)
    """The cohort's generator settings (users, routes, seed)."""


def run(
    config: CohortExperiment,
    out_dir: Path,
    *,
    runner: FoldRunner | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Generate the cohort (or find it in the cache) and write its summary into
    ``out_dir``; returns the metrics. ``progress("", done, total)``: the walks generated
    (nothing when the cohort is cached); ``runner`` is not used."""
    tick = None if progress is None else (lambda d, n: progress("", d, n))
    _ds, _plan, info = DataSource("cohort", cohort=config.cohort).load(progress=tick)
    folder = Path(info["cache_folder"])
    summary = json.loads((folder / "metrics.json").read_text(encoding="utf-8"))
    summary["hours"] = round(float(summary.get("duration_s", 0.0)) / 3600.0, 3)
    m = {"cohort": summary, "config": plain(config.cohort), **info}
    out = Path(out_dir)
    write_json_atomic(out / "config.json", plain(config.cohort))
    write_json_atomic(out / "metrics.json", m)
    return m
