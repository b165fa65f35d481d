"""A guided walk run to its end: :func:`run_guided_walk`.

The loop itself is :class:`pingnav.engine.walk.GuidedWalk`'s (its module docstring says
what happens every tick); this module keeps the names earlier code imports from here.
"""

from __future__ import annotations

from pingnav.building.model import FloorPlan
from pingnav.building.route import Route
from pingnav.engine.walk import (
    GuidedWalk,
    InstructionEvent,
    LocalizerLike,
    SensorsLike,
    WalkConfig,
    WalkerLike,
    WalkLog,
    route_deviation,
    walk_metrics,
)
from pingnav.mdp.guidance import Policy

__all__ = [
    "InstructionEvent",
    "WalkConfig",
    "WalkLog",
    "route_deviation",
    "run_guided_walk",
    "walk_metrics",
]


def run_guided_walk(
    plan: FloorPlan,
    route: Route,
    walker: WalkerLike,
    policy: Policy,
    sensors: SensorsLike,
    localizer: LocalizerLike,
    config: WalkConfig | None = None,
) -> WalkLog:
    """Run one guided walk to the end (arrival, the policy done, or the time limit)."""
    return GuidedWalk(plan, route, walker, sensors, localizer, policy, config).run()
