"""What the NavCog rule policy announces along a route: the destination's name and, per
leg, the landmarks and obstacles (:class:`RouteItem`) of :mod:`pingnav.planning.navcog`."""

from __future__ import annotations

import math
from dataclasses import dataclass

from shapely.geometry import LineString

from pingnav.building.model import FloorPlan, LandmarkType
from pingnav.building.route import Route
from pingnav.mdp.actions import InstructionType
from pingnav.planning.base import RouteTracker
from pingnav.planning.navcog_config import NavCogConfig

NEAR_END_OK = frozenset(
    {LandmarkType.DOOR, LandmarkType.RAMP, LandmarkType.TACTILE_PAVING, LandmarkType.PILLAR}
)
"""Landmark types announced even near a leg's end (NavCog: doors, ramps, braille blocks,
obstacles); others there are left to the turn or arrival message."""


@dataclass(frozen=True)
class RouteItem:
    """A landmark or obstacle to announce on a leg."""

    at_m: float
    x: float
    y: float
    key: str
    type: InstructionType
    subject: str
    near_end_ok: bool


def destination_name(plan: FloorPlan, route: Route) -> str:
    """The goal's landmark name ("" when none): the landmark the goal names, else the
    nearest named landmark within 2.5 m of it on its floor."""
    g = route.goal
    lm = plan.landmark(g.spec) if g.spec else None
    if lm is not None:
        return lm.name
    best, name = 2.5, ""
    for lm in plan.landmarks_on(g.floor):
        dist = math.hypot(lm.x - g.x, lm.y - g.y)
        if lm.name and dist <= best:
            best, name = dist, lm.name
    return name


def route_items(
    plan: FloorPlan, route: Route, tracker: RouteTracker, config: NavCogConfig
) -> list[list[RouteItem]]:
    """Per leg, the landmarks and obstacles to announce on it, by distance along."""
    legs = tracker.legs
    items: list[list[RouteItem]] = [[] for _ in legs]
    obstacle_xy: list[tuple[int, float, float]] = []
    pts = route.points
    for ob in plan.obstacles:
        cen = ob.polygon.centroid
        obstacle_xy.append((ob.floor, float(cen.x), float(cen.y)))
        for lg in legs:
            if lg.floor != ob.floor:
                continue
            line = LineString(pts[lg.seg_lo : lg.seg_hi + 1])
            if ob.polygon.distance(line) <= config.obstacle_reach_m:
                s, _ = tracker.locate_on_leg(float(cen.x), float(cen.y), lg.index)
                items[lg.index].append(
                    RouteItem(
                        s,
                        float(cen.x),
                        float(cen.y),
                        f"obstacle:{ob.id}",
                        InstructionType.OBSTACLE,
                        ob.kind,
                        True,
                    )
                )
                break
    eps = 1e-6
    for nl in route.landmarks:
        lm = nl.landmark
        if lm.type is LandmarkType.PILLAR and any(
            f == lm.floor and math.hypot(x - lm.x, y - lm.y) < 1.0 for f, x, y in obstacle_xy
        ):
            continue  # the obstacle itself is announced
        for lg in legs:
            if lg.floor == lm.floor and lg.start_m - eps <= nl.at_m <= lg.end_m + eps:
                kind = (
                    InstructionType.OBSTACLE
                    if lm.type is LandmarkType.PILLAR
                    else InstructionType.LANDMARK
                )
                subject = lm.name or lm.type.value.replace("_", " ")
                items[lg.index].append(
                    RouteItem(
                        nl.at_m,
                        lm.x,
                        lm.y,
                        f"landmark:{lm.id}",
                        kind,
                        subject,
                        lm.type in NEAR_END_OK,
                    )
                )
                break
    for lst in items:
        lst.sort(key=lambda it: (it.at_m, it.key))
    return items
