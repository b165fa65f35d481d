"""Datasets the experiments run on, by name or folder."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pingnav.building.model import FloorPlan
from pingnav.data.schema import Dataset
from pingnav.errors import PingnavError


class DatasetNotFound(PingnavError):
    """A named dataset is not where it should be."""


DATASET_NAMES = ("ethucy", "weallwalk", "cohort")
"""Names that ``DATASET`` may be instead of a dataset folder (see :func:`open_dataset`)."""


def open_dataset(
    arg: str | Path,
    shared_data: Path,
    *,
    seed: int = 0,
    weallwalk_groups: Sequence[str] = ("WC", "NA"),
) -> tuple[Dataset, FloorPlan | None, dict[str, Any]]:
    """The dataset named by ``arg``, its map (or None) and a description.

    ``ethucy`` / ``weallwalk``: imported from ``shared_data`` (``ethucy/``,
    ``weallwalk/``; ``weallwalk_groups``: WC long-cane users, NA sighted); ``cohort``: the
    default simulated cohort, generated with ``seed``; anything else: a pingnav dataset
    folder (its map loaded when it names one).
    """
    from pingnav.building.io import load_map
    from pingnav.data.schema import dataset_map_path, load_dataset

    name = str(arg)
    if name in ("ethucy", "weallwalk"):
        root = Path(shared_data) / name
        if not root.is_dir():
            raise DatasetNotFound(
                f"the {name} data is not there (set PINGNAV_SHARED_DATA to the shared data folder)",
                file=root,
            )
        from pingnav.data.importers import import_ethucy, import_weallwalk

        if name == "ethucy":
            return import_ethucy(root), None, {"source": str(root)}
        ds = import_weallwalk(root, groups=tuple(weallwalk_groups))
        return ds, None, {"source": str(root), "groups": list(weallwalk_groups)}
    if name == "cohort":
        from pingnav.building.default import default_building
        from pingnav.engine.cohort import CohortConfig, generate_cohort

        ds, _ = generate_cohort(CohortConfig(seed=seed))
        return ds, default_building(), {"source": f"generated cohort, seed {seed}"}
    folder = Path(name)
    ds = load_dataset(folder)
    spec = dataset_map_path(ds, folder)
    plan = load_map(spec) if spec is not None else None
    return ds, plan, {"source": str(folder)}
