"""Datasets the experiments run on, by name or folder."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pingnav.building.model import FloorPlan
from pingnav.data.schema import Dataset
from pingnav.errors import PingnavError

if TYPE_CHECKING:
    from pingnav.engine.cohort import CohortConfig

__all__ = ["DATASET_NAMES", "DataSource", "DatasetNotFound", "open_dataset"]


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


@dataclass(frozen=True)
class DataSource:
    """The data an experiment runs on, as its config names it (so that ``config.json``
    says what was read)."""

    name: str = "cohort"
    """``cohort``, ``ethucy``, ``weallwalk`` or a pingnav dataset folder."""
    shared_data: Path = Path("..", "shared", "data")
    """The shared data folder (``ethucy/``, ``weallwalk/``)."""
    seed: int = 0
    """Seed of the default cohort (``name="cohort"`` without ``cohort``)."""
    groups: tuple[str, ...] = ("WC", "NA")
    """WeAllWalk's groups: WC long-cane users, NA sighted."""
    cohort: CohortConfig | None = None
    """``name="cohort"``: this cohort, read through the cache
    (:func:`pingnav.cache.cached_cohort`); None: the default cohort of ``seed``, generated
    in this process (as :func:`open_dataset` does)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "shared_data", Path(self.shared_data))
        object.__setattr__(self, "groups", tuple(self.groups))

    def missing(self) -> str | None:
        """Why the shared data this names is absent (None: present, or not shared data)."""
        if self.name not in ("ethucy", "weallwalk"):
            return None
        root = self.shared_data / self.name
        marker = root / "xml" if self.name == "weallwalk" else root
        if not marker.is_dir():
            return f"the {self.name} data is absent ({marker} is not a folder)"
        return None

    def load(
        self, progress: Callable[[int, int], None] | None = None
    ) -> tuple[Dataset, FloorPlan | None, dict[str, Any]]:
        """The dataset, its map (or None) and a description (:func:`open_dataset`);
        ``progress(done, total)``: the cohort's generation, when it is not cached yet."""
        if self.name == "cohort" and self.cohort is not None:
            from pingnav.building.default import default_building
            from pingnav.cache import cached_cohort

            c = self.cohort
            ds, folder, _reused = cached_cohort(c, progress=progress)
            info = {
                "source": f"generated cohort, seed {c.seed}, {c.n_users} users",
                "cache_folder": str(folder),
            }
            return ds, default_building(), info
        kw = {"weallwalk_groups": self.groups} if self.name == "weallwalk" else {}
        return open_dataset(self.name, self.shared_data, seed=self.seed, **kw)
