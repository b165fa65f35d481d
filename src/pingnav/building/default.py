"""The embedded default building, in the spirit of the paper's study site.

Three floors, the first basement (-1), the first (1) and the third (3), joined by an
elevator whose door is the origin (0, 0) of every floor, and by stairs. Corridors are
2-4 m wide; the first floor has an open atrium (24 x 24 m, with pillars) crossed by
diagonal and slight turns. Landmarks (doors, stairs, elevator, tactile paving,
information, points of interest) line the corridors, and BLE beacons stand on both
walls every 6 m or so and in a grid 4 m apart across the atrium (about 200 in all).

Three routes as in the study, about 400 m of walking in all:

- ``route1``: basement locker room -> elevator -> third-floor office 301;
- ``route2``: office 301 -> elevator -> first-floor information desk, across the atrium;
- ``route3``: first-floor cafe -> elevator -> basement mail room.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from functools import cache

import shapely
from shapely.geometry import LineString, Point

from pingnav.building.model import (
    Beacon,
    Floor,
    FloorPlan,
    Landmark,
    LandmarkType,
    Link,
    LinkKind,
    Node,
    Obstacle,
    as_multipolygon,
)

NAME = "default"

# (id, x, y, floor)
_NODES: tuple[tuple[str, float, float, int], ...] = (
    # basement (-1)
    ("B1-elevator", 0.0, 0.0, -1),
    ("B1-stairs", -10.0, 0.0, -1),
    ("B1-w", -16.0, 0.0, -1),
    ("B1-e", 30.0, 0.0, -1),
    ("B1-se", 30.0, -15.0, -1),
    ("B1-lockers", 12.0, -15.0, -1),
    ("B1-nw", -16.0, 18.0, -1),
    ("B1-mail", 4.0, 18.0, -1),
    ("B1-n-end", 14.0, 18.0, -1),
    ("B1-s-end", -16.0, -12.0, -1),
    ("B1-e-end", 44.0, 0.0, -1),
    # first floor (1)
    ("F1-elevator", 0.0, 0.0, 1),
    ("F1-stairs", -10.0, 0.0, 1),
    ("F1-entrance", -30.0, 0.0, 1),
    ("F1-a", -15.0, 0.0, 1),
    ("F1-b", 12.0, 0.0, 1),
    ("F1-atrium-w", 24.0, 0.0, 1),
    ("F1-atrium-c", 32.0, 0.0, 1),
    ("F1-atrium-e", 48.0, 0.0, 1),
    ("F1-e-end", 62.0, 0.0, 1),
    ("F1-atrium-n", 40.0, 8.0, 1),
    ("F1-n1", 40.0, 20.0, 1),
    ("F1-info", 40.0, 28.0, 1),
    ("F1-ne", 40.0, 36.0, 1),
    ("F1-cafe", 20.0, 36.0, 1),
    ("F1-nw", -15.0, 36.0, 1),
    ("F1-s-end", -15.0, -20.0, 1),
    # third floor (3)
    ("F3-elevator", 0.0, 0.0, 3),
    ("F3-stairs", -10.0, 0.0, 3),
    ("F3-w", -25.0, 0.0, 3),
    ("F3-e", 25.0, 0.0, 3),
    ("F3-n1", 25.0, 15.0, 3),
    ("F3-diag", 32.0, 22.0, 3),
    ("F3-office", 32.0, 35.0, 3),
    ("F3-sw", -25.0, -15.0, 3),
    ("F3-nw", -25.0, 20.0, 3),
    ("F3-e-end", 40.0, 0.0, 3),
    ("F3-n-end", -5.0, 20.0, 3),
)

# (start, end, width_m) walkways
_WALKWAYS: tuple[tuple[str, str, float], ...] = (
    ("B1-w", "B1-stairs", 3.0),
    ("B1-stairs", "B1-elevator", 3.0),
    ("B1-elevator", "B1-e", 3.0),
    ("B1-e", "B1-se", 2.5),
    ("B1-se", "B1-lockers", 2.0),
    ("B1-w", "B1-nw", 3.0),
    ("B1-nw", "B1-mail", 2.5),
    ("B1-mail", "B1-n-end", 2.5),
    ("B1-w", "B1-s-end", 2.0),
    ("B1-e", "B1-e-end", 3.0),
    ("F1-entrance", "F1-a", 4.0),
    ("F1-a", "F1-stairs", 3.0),
    ("F1-stairs", "F1-elevator", 3.0),
    ("F1-elevator", "F1-b", 3.0),
    ("F1-b", "F1-atrium-w", 3.0),
    ("F1-atrium-w", "F1-atrium-c", 3.0),
    ("F1-atrium-c", "F1-atrium-e", 3.0),
    ("F1-atrium-e", "F1-e-end", 2.0),
    ("F1-atrium-c", "F1-atrium-n", 3.0),
    ("F1-atrium-n", "F1-n1", 2.5),
    ("F1-n1", "F1-info", 2.5),
    ("F1-info", "F1-ne", 2.5),
    ("F1-ne", "F1-cafe", 3.0),
    ("F1-cafe", "F1-nw", 3.0),
    ("F1-nw", "F1-a", 2.0),
    ("F1-a", "F1-s-end", 2.5),
    ("F3-w", "F3-stairs", 3.0),
    ("F3-stairs", "F3-elevator", 3.0),
    ("F3-elevator", "F3-e", 3.0),
    ("F3-e", "F3-e-end", 3.0),
    ("F3-e", "F3-n1", 2.5),
    ("F3-n1", "F3-diag", 2.0),
    ("F3-diag", "F3-office", 2.5),
    ("F3-w", "F3-sw", 2.0),
    ("F3-w", "F3-nw", 2.5),
    ("F3-nw", "F3-n-end", 2.5),
)

# (id, start, end, kind, length_m): floor connectors
_CONNECTORS: tuple[tuple[str, str, str, LinkKind, float], ...] = (
    ("elevator-B1-F1", "B1-elevator", "F1-elevator", LinkKind.ELEVATOR, 0.0),
    ("elevator-F1-F3", "F1-elevator", "F3-elevator", LinkKind.ELEVATOR, 0.0),
    ("stairs-B1-F1", "B1-stairs", "F1-stairs", LinkKind.STAIRS, 8.0),
    ("stairs-F1-F3", "F1-stairs", "F3-stairs", LinkKind.STAIRS, 16.0),
)

ATRIUM = (24.0, -12.0, 48.0, 12.0)
"""The first floor's open atrium (minx, miny, maxx, maxy) [m]."""

# (id, floor, type, x, y, name)
_LANDMARKS: tuple[tuple[str, int, LandmarkType, float, float, str], ...] = (
    ("B1-elevator-door", -1, LandmarkType.ELEVATOR, 0.0, 1.5, "elevator"),
    ("B1-stairs-door", -1, LandmarkType.STAIRS, -10.0, 1.5, "stairs"),
    ("B1-tactile", -1, LandmarkType.TACTILE_PAVING, 0.0, -1.0, "tactile paving"),
    ("B1-lockers-door", -1, LandmarkType.POINT_OF_INTEREST, 12.0, -16.0, "locker room"),
    ("B1-mail-door", -1, LandmarkType.POINT_OF_INTEREST, 4.0, 19.25, "mail room"),
    ("B1-door-1", -1, LandmarkType.DOOR, 10.0, -1.5, "room B10"),
    ("B1-door-2", -1, LandmarkType.DOOR, 20.0, 1.5, "room B12"),
    ("B1-door-3", -1, LandmarkType.DOOR, 31.25, -8.0, "room B14"),
    ("B1-door-4", -1, LandmarkType.DOOR, -17.5, 9.0, "room B05"),
    ("B1-corner", -1, LandmarkType.CORNER, 31.0, 1.0, "corner"),
    ("F1-elevator-door", 1, LandmarkType.ELEVATOR, 0.0, 1.5, "elevator"),
    ("F1-stairs-door", 1, LandmarkType.STAIRS, -10.0, 1.5, "stairs"),
    ("F1-tactile", 1, LandmarkType.TACTILE_PAVING, 0.0, -1.0, "tactile paving"),
    ("F1-entrance-door", 1, LandmarkType.ENTRANCE, -31.0, 0.0, "main entrance"),
    ("F1-restroom", 1, LandmarkType.RESTROOM, 6.0, -1.5, "restroom"),
    ("F1-door-1", 1, LandmarkType.DOOR, 18.0, 1.5, "room 110"),
    ("F1-door-2", 1, LandmarkType.DOOR, -22.0, -2.0, "room 102"),
    ("F1-info-desk", 1, LandmarkType.INFORMATION, 41.25, 28.0, "information desk"),
    ("F1-cafe-door", 1, LandmarkType.POINT_OF_INTEREST, 20.0, 37.5, "cafe"),
    ("F1-door-3", 1, LandmarkType.DOOR, 0.0, 37.5, "room 130"),
    ("F1-door-4", 1, LandmarkType.DOOR, -16.0, 18.0, "room 120"),
    ("F1-door-5", 1, LandmarkType.DOOR, 55.0, 1.0, "room 140"),
    ("F3-elevator-door", 3, LandmarkType.ELEVATOR, 0.0, 1.5, "elevator"),
    ("F3-stairs-door", 3, LandmarkType.STAIRS, -10.0, 1.5, "stairs"),
    ("F3-tactile", 3, LandmarkType.TACTILE_PAVING, 0.0, -1.0, "tactile paving"),
    ("F3-office-door", 3, LandmarkType.POINT_OF_INTEREST, 33.25, 35.0, "office 301"),
    ("F3-door-1", 3, LandmarkType.DOOR, 12.0, 1.5, "room 310"),
    ("F3-door-2", 3, LandmarkType.DOOR, 26.25, 8.0, "room 320"),
    ("F3-door-3", 3, LandmarkType.DOOR, -15.0, -1.5, "room 305"),
    ("F3-door-4", 3, LandmarkType.DOOR, -26.25, 10.0, "room 302"),
    ("F3-info", 3, LandmarkType.INFORMATION, 24.0, 15.0, "floor directory"),
)

# pillars in the atrium and in the north corridor's wide part: (id, floor, x, y, radius_m)
_PILLARS: tuple[tuple[str, int, float, float, float], ...] = (
    ("F1-pillar-1", 1, 28.0, 6.0, 0.4),
    ("F1-pillar-2", 1, 36.0, -6.0, 0.4),
    ("F1-pillar-3", 1, 44.0, -6.0, 0.4),
    ("F1-pillar-4", 1, 44.0, 6.0, 0.4),
    ("F1-pillar-5", 1, 28.0, -6.0, 0.4),
)

# other obstacles near the walls: (id, floor, kind, minx, miny, maxx, maxy)
_OBSTACLES: tuple[tuple[str, int, str, float, float, float, float], ...] = (
    ("F3-bench", 3, "bench", 8.0, -1.5, 9.5, -0.9),
    ("F1-planter", 1, "planter", 45.0, 10.5, 47.0, 12.0),
    ("B1-bin", -1, "bin", 22.0, -1.5, 22.6, -1.0),
    ("F1-sign", 1, "sign", -25.0, 1.4, -24.6, 2.0),
)

ROUTES: dict[str, tuple[str, str]] = {
    "route1": ("B1-lockers", "F3-office"),
    "route2": ("F3-office", "F1-info"),
    "route3": ("F1-cafe", "B1-mail"),
}
"""The study's three routes, as (start, goal) node ids."""

BEACON_SPACING_M = 6.0
"""Beacons stand on each wall of each corridor this far apart (staggered across)."""


@cache
def default_building() -> FloorPlan:
    """The embedded default building (built once, then shared: it is immutable)."""
    nodes = [Node(i, x, y, f) for i, x, y, f in _NODES]
    pos = {n.id: n for n in nodes}
    links: list[Link] = []
    for a, b, w in _WALKWAYS:
        pa, pb = pos[a], pos[b]
        coords = ((pa.x, pa.y), (pb.x, pb.y))
        links.append(Link(f"{a}--{b}", a, b, LinkKind.WALKWAY, coords, math.dist(*coords), w))
    for lid, a, b, kind, length in _CONNECTORS:
        pa, pb = pos[a], pos[b]
        links.append(Link(lid, a, b, kind, ((pa.x, pa.y), (pb.x, pb.y)), length, 2.0))
    floors = []
    for level in (-1, 1, 3):
        parts = [
            LineString(lk.coords).buffer(lk.width_m / 2.0, cap_style="square", join_style="mitre")
            for lk in links
            if not lk.is_connector and pos[lk.start].floor == level
        ]
        # elevator lobby and stair landing
        parts.append(shapely.box(-2.0, -2.0, 2.0, 2.0))
        parts.append(shapely.box(-11.5, -1.5, -8.5, 2.0))
        if level == 1:
            parts.append(shapely.box(*ATRIUM))
        free = as_multipolygon(shapely.union_all(parts))
        floors.append(
            Floor(level, free, name={-1: "basement", 1: "first floor", 3: "third floor"}[level])
        )
    landmarks = [Landmark(i, t, x, y, f, name) for i, f, t, x, y, name in _LANDMARKS]
    obstacles = [
        Obstacle(i, f, Point(x, y).buffer(r, quad_segs=4), "pillar") for i, f, x, y, r in _PILLARS
    ]
    landmarks += [Landmark(i, LandmarkType.PILLAR, x, y, f, "pillar") for i, f, x, y, _ in _PILLARS]
    obstacles += [Obstacle(i, f, shapely.box(a, b, c, d), k) for i, f, k, a, b, c, d in _OBSTACLES]
    beacons = _beacons(links, pos)
    return FloorPlan.create(
        NAME,
        floors,
        nodes,
        links,
        landmarks,
        obstacles,
        beacons,
        provenance={
            "format": "embedded",
            "description": "pingnav's embedded default building "
            "(three floors, elevator at the origin)",
            "routes": {k: list(v) for k, v in ROUTES.items()},
        },
        source="<embedded default building>",
    )


def _beacons(links: list[Link], pos: dict[str, Node]) -> list[Beacon]:
    """Beacons by :func:`corridor_beacons`, and a 4 m grid over the atrium."""
    out = corridor_beacons(links, {k: n.floor for k, n in pos.items()}, BEACON_SPACING_M)
    placed: dict[int, list[tuple[float, float]]] = {}
    for b in out:
        placed.setdefault(b.floor, []).append((b.x, b.y))
    minor = len(out)
    minx, miny, maxx, maxy = ATRIUM
    for gx in range(int(minx) + 2, int(maxx), 4):
        for gy in range(int(miny) + 2, int(maxy), 4):
            near = placed.setdefault(1, [])
            if all(math.dist((gx, gy), q) > 3.0 for q in near):
                near.append((gx, gy))
                minor += 1
                out.append(_beacon(minor, float(gx), float(gy), 1))
    return out


def corridor_beacons(
    links: Iterable[Link], floor_of: Mapping[str, int], spacing_m: float
) -> list[Beacon]:
    """The placement rule for maps without beacons (NavCog's deployments put them on the
    corridor walls every 5-10 m): on both walls of every walkway link, every
    ``spacing_m`` along it, the two walls staggered by half that (starting a quarter and
    three quarters of the spacing in), leaving out any within 3 m of one already placed
    on its floor. ``floor_of`` gives each link start node's floor."""
    out: list[Beacon] = []
    placed: dict[int, list[tuple[float, float]]] = {}
    minor = 0
    for lk in links:
        if lk.is_connector:
            continue
        level = floor_of[lk.start]
        (x0, y0), (x1, y1) = lk.coords[0], lk.coords[-1]
        length = math.dist((x0, y0), (x1, y1))
        if length <= 0.0:
            continue
        ux, uy = (x1 - x0) / length, (y1 - y0) / length
        nx_, ny_ = -uy, ux
        off = lk.width_m / 2.0
        for side, start in ((1.0, spacing_m / 4.0), (-1.0, 3.0 * spacing_m / 4.0)):
            s = start
            while s < length:
                bx = x0 + ux * s + side * off * nx_
                by = y0 + uy * s + side * off * ny_
                near = placed.setdefault(level, [])
                if all(math.dist((bx, by), q) > 3.0 for q in near):
                    near.append((bx, by))
                    minor += 1
                    out.append(_beacon(minor, bx, by, level))
                s += spacing_m
    return out


def with_beacons(plan: FloorPlan, spacing_m: float = BEACON_SPACING_M) -> FloorPlan:
    """``plan`` itself when it has beacons, else a copy with beacons placed by
    :func:`corridor_beacons` (recorded in its provenance as ``beacons_placed``)."""
    if plan.beacons:
        return plan
    floor_of = {k: n.floor for k, n in plan.nodes.items()}
    beacons = tuple(corridor_beacons(plan.links.values(), floor_of, spacing_m))
    prov = {
        **plan.provenance,
        "beacons_placed": f"{len(beacons)} by corridor_beacons, "
        f"every {spacing_m:g} m on both walls of every walkway link",
    }
    return dataclasses.replace(plan, beacons=beacons, provenance=prov)


def _beacon(minor: int, x: float, y: float, level: int) -> Beacon:
    return Beacon(
        id=f"beacon-{minor}",
        x=round(x, 3),
        y=round(y, 3),
        floor=level,
        uuid="5A3F1E2C-0000-4000-8000-00000000D1E5",
        major=100 + level,
        minor=minor,
    )
