"""What a dynamics model sees at each step: the input layout and the feature spec.

A model predicts step ``k`` of a walk (pose ``k`` to pose ``k + 1``, ``dt_s`` apart) from
one input vector per step, ``[prev_step (3), a_k (27), o_k (F)]``:

- ``prev_step``: step ``k - 1`` in the model's output space (:data:`SPACES`):
  ``reparam`` = ``[rho, beta_dot, alpha_dot]`` (:mod:`pingnav.mdp.reparam`), or
  ``velocity`` = ``[x_dot, y_dot, alpha_dot]`` (world frame, the paper's ``s_dot^H``);
- ``a_k``: the instruction given at pose ``k`` (onset in ``[t_k, t_k + dt_s)``), encoded as
  in :mod:`pingnav.mdp.actions`; silence (type ``none``) on steps without one;
- ``o_k``: the ego-centric surroundings at pose ``k`` (:mod:`pingnav.mdp.features`), as
  :class:`FeatureSpec` says: ``none`` (F = 0), ``obstacles`` (the 24 obstacle bins) or
  ``full`` (obstacle bins and landmark types per bin, 312).

A model records the :class:`FeatureSpec` it was trained with; a pipeline that offers
other inputs is refused (:meth:`FeatureSpec.require`).
"""

from __future__ import annotations

import weakref
from dataclasses import asdict, dataclass
from functools import cached_property
from typing import Any

import numpy as np

from pingnav.building.model import LANDMARK_TYPES, FloorPlan
from pingnav.errors import PingnavError
from pingnav.mdp.actions import ENCODING_SIZE
from pingnav.mdp.features import EgoBins, EgoFeatures

SPACES = ("reparam", "velocity")
"""Output spaces of a model's steps (see the module docstring)."""
STEP_SIZE = 3
SURROUNDINGS = ("none", "obstacles", "full")


class ModelError(PingnavError):
    """A dynamics model cannot be built, loaded or used as asked."""


@dataclass(frozen=True)
class FeatureSpec:
    """The per-step inputs of a dynamics model besides its previous step."""

    dt_s: float = 0.5
    """Step length [s]; the paper's 0.5 s."""
    surroundings: str = "obstacles"
    """``none``, ``obstacles`` (24 obstacle bins) or ``full`` (obstacles and landmarks)."""
    n_sectors: int = 8
    """Ego-centric orientation sectors (see :class:`~pingnav.mdp.features.EgoBins`)."""
    ring_edges_m: tuple[float, ...] = (0.0, 1.0, 2.0, 4.0)
    """Ego-centric ring edges [m]."""

    def __post_init__(self) -> None:
        if self.surroundings not in SURROUNDINGS:
            raise ModelError(
                f"surroundings must be one of {', '.join(SURROUNDINGS)}, not {self.surroundings!r}"
            )
        if not self.dt_s > 0:
            raise ModelError(f"dt_s must be positive, not {self.dt_s}")
        object.__setattr__(self, "ring_edges_m", tuple(float(e) for e in self.ring_edges_m))

    @cached_property
    def bins(self) -> EgoBins:
        return EgoBins(n_sectors=self.n_sectors, ring_edges_m=self.ring_edges_m)

    @cached_property
    def n_features(self) -> int:
        """F, the length of ``o_k``."""
        nb = self.bins.n_bins
        return {"none": 0, "obstacles": nb, "full": nb * (1 + len(LANDMARK_TYPES))}[
            self.surroundings
        ]

    @cached_property
    def input_size(self) -> int:
        """D = 3 + 27 + F, the length of one step's input vector."""
        return STEP_SIZE + ENCODING_SIZE + self.n_features

    def without_map(self) -> FeatureSpec:
        """The same spec with no surroundings (for datasets without a map)."""
        return FeatureSpec(self.dt_s, "none", self.n_sectors, self.ring_edges_m)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["ring_edges_m"] = list(self.ring_edges_m)
        return d

    @staticmethod
    def from_dict(d: dict[str, Any]) -> FeatureSpec:
        try:
            return FeatureSpec(
                float(d["dt_s"]),
                str(d["surroundings"]),
                int(d["n_sectors"]),
                tuple(float(e) for e in d["ring_edges_m"]),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise ModelError(f"not a feature spec: {e}") from None

    def require(self, other: FeatureSpec, *, what: str = "the model") -> None:
        """Refuse, naming the difference, unless ``other`` (the pipeline's) equals this."""
        if other == self:
            return
        mine, theirs = self.to_dict(), other.to_dict()
        diffs = [f"{k}={mine[k]!r} (pipeline: {theirs[k]!r})" for k in mine if mine[k] != theirs[k]]
        raise ModelError(
            f"{what} was trained with other inputs: {', '.join(diffs)}", item="feature spec"
        )


class SurroundingsEncoder:
    """``o_k`` for poses on a floor plan, as a :class:`FeatureSpec` asks."""

    def __init__(self, plan: FloorPlan | None, spec: FeatureSpec) -> None:
        if plan is None and spec.surroundings != "none":
            raise ModelError(f"surroundings={spec.surroundings!r} needs a map; this data has none")
        self.spec = spec
        self.ego = EgoFeatures(plan, spec.bins) if plan is not None else None

    @classmethod
    def shared(cls, plan: FloorPlan, spec: FeatureSpec) -> SurroundingsEncoder:
        """One encoder per (plan, spec), shared by its users (its floor tables are built
        once, and requests on it can be served together); dropped with the plan."""
        key = (id(plan), spec)
        hit = _SHARED.get(key)
        if hit is not None and hit[0]() is plan:
            return hit[1]
        enc = cls(plan, spec)

        table = _SHARED  # the callback may run at shutdown, when module globals are gone

        def drop(ref: weakref.ref[FloorPlan]) -> None:
            if table.get(key, (None,))[0] is ref:
                del table[key]

        _SHARED[key] = (weakref.ref(plan, drop), enc)
        return enc

    def __call__(
        self, x: np.ndarray, y: np.ndarray, heading_rad: np.ndarray, floor: np.ndarray | int
    ) -> np.ndarray:
        """``N x F`` float32 for N poses."""
        n = len(np.atleast_1d(x))
        if self.ego is None or self.spec.surroundings == "none":
            return np.zeros((n, 0), dtype=np.float32)
        if self.spec.surroundings == "obstacles":
            return self.ego.obstacle_bins(x, y, heading_rad, floor).astype(np.float32)
        return self.ego.encode(x, y, heading_rad, floor)


_SHARED: dict[tuple[int, FeatureSpec], tuple[weakref.ref[FloorPlan], SurroundingsEncoder]] = {}
