"""Small hand-made maps for tests, with known answers."""

from __future__ import annotations

import math

from pingnav.building.model import (
    Floor,
    FloorPlan,
    Landmark,
    LandmarkType,
    Link,
    LinkKind,
    Node,
    corridor_space,
)


def make_plan(
    nodes: list[tuple[str, float, float, int]],
    edges: list[tuple[str, str]],
    *,
    connectors: list[tuple[str, str, LinkKind, float]] = (),  # type: ignore[assignment]
    width: float = 3.0,
    landmarks: list[Landmark] = (),  # type: ignore[assignment]
    name: str = "test",
    require_connected: bool = True,
) -> FloorPlan:
    """A plan whose free space is its walkway links buffered by ``width``."""
    ns = [Node(i, x, y, f) for i, x, y, f in nodes]
    pos = {n.id: n for n in ns}
    links = []
    for a, b in edges:
        c = ((pos[a].x, pos[a].y), (pos[b].x, pos[b].y))
        links.append(Link(f"{a}-{b}", a, b, LinkKind.WALKWAY, c, math.dist(*c), width))
    for a, b, kind, length in connectors:
        c = ((pos[a].x, pos[a].y), (pos[b].x, pos[b].y))
        links.append(Link(f"{a}={b}", a, b, kind, c, length, 2.0))
    floors = []
    for level in sorted({n.floor for n in ns}):
        free = corridor_space(
            (lk.coords, lk.width_m)
            for lk in links
            if not lk.is_connector and pos[lk.start].floor == level
        )
        floors.append(Floor(level, free))
    return FloorPlan.create(name, floors, ns, links, landmarks, require_connected=require_connected)


def l_corridor() -> FloorPlan:
    """a(0,0) -> b(10,0) -> c(10,5): 15 m, a left turn of 90 deg at 10 m."""
    return make_plan([("a", 0, 0, 1), ("b", 10, 0, 1), ("c", 10, 5, 1)], [("a", "b"), ("b", "c")])


def zigzag() -> FloorPlan:
    """A path with every NavCog turn class: slight right, turn right, big left, u-turn.

    s(0,0) -> p(10,0) -> q(20,-10) [45 right] -> r(20,-20) [45 right, total 90 from +x:
    heading -45 -> -90: slight] ...; built from explicit headings below."""
    pts = [("s", 0.0, 0.0)]
    heading = 0.0
    x = y = 0.0
    # (turn before this leg [deg, + left], leg length [m])
    legs = [(0.0, 10.0), (-40.0, 10.0), (-90.0, 10.0), (135.0, 10.0), (170.0, 10.0)]
    for k, (turn, length) in enumerate(legs):
        heading += math.radians(turn)
        x += length * math.cos(heading)
        y += length * math.sin(heading)
        pts.append((f"v{k}", x, y))
    nodes = [(i, px, py, 1) for i, px, py in pts]
    edges = [(pts[k][0], pts[k + 1][0]) for k in range(len(pts) - 1)]
    return make_plan(nodes, edges, width=2.0)


def two_floors() -> FloorPlan:
    """Floor 1: a(0,0)-e1(10,0); floor 2: e2(10,0)-g(10,8); an elevator e1=e2."""
    return make_plan(
        [("a", 0, 0, 1), ("e1", 10, 0, 1), ("e2", 10, 0, 2), ("g", 10, 8, 2)],
        [("a", "e1"), ("e2", "g")],
        connectors=[("e1", "e2", LinkKind.ELEVATOR, 0.0)],
        landmarks=[Landmark("desk", LandmarkType.INFORMATION, 10.0, 8.5, 2, "front desk")],
    )
