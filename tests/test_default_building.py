"""The embedded default building matches what the study site is described as."""

from __future__ import annotations

import itertools
import math

import pytest

from pingnav.building.default import ROUTES, default_building
from pingnav.building.model import LandmarkType, LinkKind
from pingnav.building.route import TurnKind, plan_route


def test_three_floors_joined_at_the_origin_by_an_elevator() -> None:
    plan = default_building()
    assert plan.levels == (-1, 1, 3)
    elevators = [lk for lk in plan.connectors() if lk.kind is LinkKind.ELEVATOR]
    floors = {plan.nodes[e].floor for lk in elevators for e in (lk.start, lk.end)}
    assert floors == {-1, 1, 3}
    for lk in elevators:
        for end in (lk.start, lk.end):
            n = plan.nodes[end]
            assert (n.x, n.y) == (0.0, 0.0)


def test_corridor_widths_beacons_landmarks_obstacles() -> None:
    plan = default_building()
    widths = {lk.width_m for lk in plan.links.values() if not lk.is_connector}
    assert min(widths) >= 2.0 and max(widths) <= 4.0
    assert 180 <= len(plan.beacons) <= 220
    types = {lm.type for lm in plan.landmarks}
    assert {
        LandmarkType.DOOR,
        LandmarkType.ELEVATOR,
        LandmarkType.STAIRS,
        LandmarkType.PILLAR,
        LandmarkType.INFORMATION,
        LandmarkType.TACTILE_PAVING,
    } <= types
    assert any(o.kind == "pillar" for o in plan.obstacles)
    for b in plan.beacons:
        assert (
            plan.floors[b.floor]
            .free_space.buffer(0.01)
            .contains(__import__("shapely").geometry.Point(b.x, b.y))
        )


def test_beacon_spacing_along_corridors() -> None:
    plan = default_building()
    for level in plan.levels:
        pts = [(b.x, b.y) for b in plan.beacons_on(level)]
        nearest = [min(math.dist(p, q) for q in pts if q != p) for p in pts]
        assert max(nearest) <= 8.0


def test_the_three_study_routes() -> None:
    plan = default_building()
    r1, r2, r3 = (plan_route(plan, *ROUTES[k]) for k in ("route1", "route2", "route3"))
    assert (r1.floors, r2.floors, r3.floors) == ((-1, 3), (3, 1), (1, -1))
    total = r1.length_m + r2.length_m + r3.length_m
    assert 370 <= total <= 430
    for r in (r1, r2, r3):
        assert [fc.via for fc in r.floor_changes] == [LinkKind.ELEVATOR]
    # route2 crosses the atrium: slight (diagonal) turns on the first floor
    atrium = [t for t in r2.turns if t.floor == 1]
    assert atrium and all(t.kind is TurnKind.SLIGHT for t in atrium)
    assert r1.turns[0].kind is TurnKind.TURN


def test_routes_stay_in_free_space() -> None:
    from shapely.geometry import LineString

    plan = default_building()
    for a, b in ROUTES.values():
        r = plan_route(plan, a, b)
        for i in range(len(r.points) - 1):
            if r.point_floors[i] != r.point_floors[i + 1]:
                continue
            seg = LineString([r.points[i], r.points[i + 1]])
            if seg.length == 0:
                continue
            assert plan.walkable(int(r.point_floors[i])).buffer(1e-6).contains(seg)


def test_default_building_is_built_once() -> None:
    assert default_building() is default_building()


@pytest.mark.parametrize("name", sorted(ROUTES))
def test_waypoints_lie_on_the_route(name: str) -> None:
    plan = default_building()
    r = plan_route(plan, *ROUTES[name])
    assert r.waypoints[-1].reason == "destination"
    s = [w.at_m for w in r.waypoints]
    assert s == sorted(s)
    assert all(b - a >= 1.5 - 1e-9 for a, b in itertools.pairwise(s))
