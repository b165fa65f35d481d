"""The one contract every experiment follows.

An experiment is a module under :mod:`pingnav.experiments` with

- a frozen config dataclass (a docstring per field; everything the run needs, data
  folders included, so that ``config.json`` alone says what was run), and
- ``run(config, out_dir, *, runner=None, progress=None) -> metrics``: runs it, writes
  ``metrics.json`` (documented keys), ``config.json`` (the resolved config), its figures
  and ``report.md`` into ``out_dir``, and returns the metrics it wrote.

``runner`` runs the experiment's folds or trials (:class:`FoldRunner`; ``None``: the
experiment's own default, in this process or a local pool); ``progress(stage, done,
total)`` is told how far it has got. An experiment that has no folds accepts ``runner``
and ignores it.

The registry (:mod:`pingnav.experiments.registry`) names each experiment with its
module; ``reproduce`` and the CLI find experiments there.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from pingnav.experiments.runner import FoldRunner

__all__ = ["ExperimentRun", "Progress"]

Progress = Callable[[str, int, int], None]
"""``progress(stage, done, total)``: how far a run has got."""


class ExperimentRun(Protocol):
    """The shape of every experiment's ``run``."""

    def __call__(
        self,
        config: Any,
        out_dir: Path,
        *,
        runner: FoldRunner | None = None,
        progress: Progress | None = None,
    ) -> dict[str, Any]: ...
