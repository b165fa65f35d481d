"""The corridor graph (nodes and links along corridor centres, across floors) and A*.

Route ends may be node ids, landmark ids or names, or points ``x,y,floor`` (``x,y`` on a
single-floor map), which are snapped to the nearest link of their floor.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import networkx as nx
import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon
from shapely.ops import substring

from pingnav.building.model import FloorPlan, Link, LinkKind
from pingnav.errors import NodeNotFound, NoRoute, RouteError

FLOOR_CHANGE_COST_M: dict[LinkKind, float] = {
    LinkKind.ELEVATOR: 10.0,
    LinkKind.ESCALATOR: 20.0,
    LinkKind.STAIRS: 40.0,
}
"""Extra routing cost, in metres of walking, of changing one floor by each connector
kind. Blind walkers guided by NavCog are routed by elevator by preference (NavCog's
default avoids stairs and escalators); these costs make A* prefer an elevator unless it
is far out of the way. Used only for choosing a route; reported lengths are walking
lengths."""

_MIN_FLOOR_COST = min(FLOOR_CHANGE_COST_M.values())

SNAP_TOLERANCE_M = 0.5
"""A point end may lie this far outside free space (localization noise) and still snap."""

_START, _GOAL = "@start", "@goal"


def connected_components(plan: FloorPlan) -> list[set[str]]:
    """The corridor graph's connected parts, largest first (ties by smallest node id)."""
    g = nx.Graph()
    g.add_nodes_from(plan.nodes)
    g.add_edges_from((lk.start, lk.end) for lk in plan.links.values())
    comps = [set(c) for c in nx.connected_components(g)]
    comps.sort(key=lambda c: (-len(c), min(c)))
    return comps


@dataclass(frozen=True)
class Endpoint:
    """A resolved route end: a graph node, or a point snapped onto a link."""

    spec: str
    x: float
    y: float
    floor: int
    node: str | None = None
    """The graph node, when the end is (or snaps exactly onto) one."""
    link: str | None = None
    """The link a point end was snapped onto."""
    along_m: float = 0.0
    """Distance of the snapped point from the link's start, along its centre line."""


@dataclass(frozen=True)
class GraphPath:
    """An A* result: node ids in order and, per step, the link and its oriented geometry."""

    nodes: tuple[str, ...]
    links: tuple[str, ...]
    coords: tuple[tuple[tuple[float, float], ...], ...]
    lengths_m: tuple[float, ...]
    floors: tuple[tuple[int, int], ...]
    kinds: tuple[LinkKind, ...]


class CorridorGraph:
    """A routable view of a :class:`FloorPlan`'s corridor network.

    Edges carry the link id, its length and a routing cost (length plus the floor-change
    cost of connectors). Build once per plan; queries do not modify it.
    """

    def __init__(self, plan: FloorPlan):
        self.plan = plan
        g = nx.Graph()
        for n in plan.nodes.values():
            g.add_node(n.id, x=n.x, y=n.y, floor=n.floor)
        for lk in plan.links.values():
            a, b = plan.nodes[lk.start], plan.nodes[lk.end]
            cost = max(lk.length_m, math.hypot(a.x - b.x, a.y - b.y))
            if a.floor != b.floor:
                cost += FLOOR_CHANGE_COST_M.get(lk.kind, _MIN_FLOOR_COST) * abs(a.floor - b.floor)
            # keep the cheapest of parallel links
            if g.has_edge(lk.start, lk.end) and g.edges[lk.start, lk.end]["cost"] <= cost:
                continue
            g.add_edge(lk.start, lk.end, link=lk.id, cost=cost)
        self.graph = g
        self._pos = {n.id: (n.x, n.y) for n in plan.nodes.values()}
        self._floor = {n.id: n.floor for n in plan.nodes.values()}
        self._trees: dict[int, tuple[shapely.STRtree, list[Link]]] = {}
        self._parts: dict[int, list[tuple[Polygon, bool]]] = {}
        for level in plan.floors:
            links = [
                lk
                for lk in plan.links.values()
                if not lk.is_connector
                and plan.nodes[lk.start].floor == level
                and plan.nodes[lk.end].floor == level
            ]
            if links:
                self._trees[level] = (
                    shapely.STRtree([LineString(lk.coords) for lk in links]),
                    links,
                )

    # ------------------------------------------------------------------ ends
    def resolve(self, spec: str) -> Endpoint:
        """Turn a node id, landmark id/name or ``x,y[,floor]`` into an :class:`Endpoint`."""
        plan = self.plan
        text = spec.strip()
        if text in plan.nodes:
            n = plan.nodes[text]
            return Endpoint(spec, n.x, n.y, n.floor, node=n.id)
        lm = plan.landmark(text)
        if lm is not None:
            return self.snap(lm.x, lm.y, lm.floor, spec=spec, check_free=False)
        parts = [p.strip() for p in text.split(",")]
        if len(parts) in (2, 3):
            try:
                x, y = float(parts[0]), float(parts[1])
                level = int(parts[2]) if len(parts) == 3 else None
            except ValueError:
                pass
            else:
                if level is None:
                    if len(plan.floors) != 1:
                        raise RouteError(
                            f"point {spec!r} needs a floor (x,y,floor): the map has floors "
                            f"{', '.join(map(str, plan.floors))}"
                        )
                    level = plan.levels[0]
                return self.snap(x, y, level, spec=spec)
        why = plan.provenance.get("dropped_nodes", {}).get(text)
        if why is not None:
            raise NodeNotFound(
                f"node {spec!r} of map {plan.name!r} was dropped by the import: {why}"
            )
        raise NodeNotFound(
            f"{spec!r} is not a node id, a landmark or a point x,y,floor of map {plan.name!r}"
        )

    def snap(
        self, x: float, y: float, level: int, *, spec: str = "", check_free: bool = True
    ) -> Endpoint:
        """Snap a point to the nearest walkway link on its floor."""
        plan = self.plan
        label = spec or f"{x},{y},{level}"
        if not (math.isfinite(x) and math.isfinite(y)):
            raise RouteError(f"point {label!r} is not finite")
        if level not in plan.floors:
            raise RouteError(
                f"point {label!r} is on floor {level}, which the map does not have "
                f"(floors: {', '.join(map(str, plan.floors))})"
            )
        if check_free and not plan.is_free(x, y, level):
            near = plan._walkable_prepared(level)
            if shapely.distance(near, Point(x, y)) > SNAP_TOLERANCE_M:
                raise RouteError(f"point {label!r} is inside a wall or obstacle on floor {level}")
        if check_free:
            self._check_part(x, y, level, label)
        if level not in self._trees:
            raise RouteError(f"point {label!r}: floor {level} has no corridor links")
        tree, links = self._trees[level]
        idx = int(tree.query_nearest(Point(x, y))[0])
        lk = links[idx]
        line = LineString(lk.coords)
        along = float(line.project(Point(x, y)))
        p = line.interpolate(along)
        geo_len = line.length
        if along <= 1e-6:
            n = plan.nodes[lk.start]
            return Endpoint(label, n.x, n.y, level, node=n.id)
        if along >= geo_len - 1e-6:
            n = plan.nodes[lk.end]
            return Endpoint(label, n.x, n.y, level, node=n.id)
        return Endpoint(label, float(p.x), float(p.y), level, link=lk.id, along_m=along)

    def free_parts(self, level: int) -> list[tuple[Polygon, bool]]:
        """The separate parts of floor ``level``'s free space, largest first, each with
        whether the corridor graph reaches it (a node or link inside)."""
        if level not in self._parts:
            geom = self.plan.floors[level].free_space
            polys = sorted(
                getattr(geom, "geoms", [geom]), key=lambda p: (-p.area, p.bounds)
            )  # fmt: skip
            tree = self._trees.get(level)
            self._parts[level] = [
                (
                    p,
                    tree is not None
                    and len(tree[0].query(p, predicate="dwithin", distance=SNAP_TOLERANCE_M)) > 0,
                )
                for p in polys
            ]
        return self._parts[level]

    def _check_part(self, x: float, y: float, level: int, label: str) -> None:
        """Refuse a point in a part of the free space the corridor graph does not reach,
        naming that part and the graph's part."""
        parts = self.free_parts(level)
        if len(parts) < 2:
            return
        pt = Point(x, y)
        k = min(range(len(parts)), key=lambda i: parts[i][0].distance(pt))
        if parts[k][1]:
            return
        reached = [i for i, (_, ok) in enumerate(parts) if ok]
        main = f"part {reached[0] + 1} ({_part_text(parts[reached[0]][0])})" if reached else "none"
        raise NoRoute(
            f"point {label!r} lies in part {k + 1} of floor {level}'s free space "
            f"({_part_text(parts[k][0])}), which does not connect to the corridor graph's "
            f"{main}"
        )

    # ------------------------------------------------------------------ search
    def shortest_path(self, start: Endpoint | str, goal: Endpoint | str) -> GraphPath:
        """The least-cost path between two ends, by A* with a straight-line heuristic."""
        a = self.resolve(start) if isinstance(start, str) else start
        b = self.resolve(goal) if isinstance(goal, str) else goal
        g = self.graph
        added: list[str] = []
        extra: dict[tuple[str, str], tuple[float, tuple[tuple[float, float], ...], str]] = {}
        try:
            src = self._attach(a, _START, added, extra)
            dst = self._attach(b, _GOAL, added, extra)
            if a.link is not None and a.link == b.link:
                # both ends on one link: the direct piece between them is a candidate too
                lk = self.plan.links[a.link]
                piece = _sub_line(lk.coords, a.along_m, b.along_m)
                length = _scale_len(lk, abs(b.along_m - a.along_m))
                g.add_edge(src, dst, link=lk.id, cost=length)
                extra[(src, dst)] = (length, piece, lk.id)
                extra[(dst, src)] = (length, tuple(reversed(piece)), lk.id)
            pos = self._pos
            floor_of = self._floor
            gx, gy = pos[dst]
            gf = b.floor
            per_floor = _MIN_FLOOR_COST

            def heuristic(u: str, _v: str) -> float:
                # straight-line distance plus the cheapest floor changes still to make:
                # a lower bound of the remaining cost, so A* stays optimal
                ux, uy = pos[u]
                return math.hypot(ux - gx, uy - gy) + per_floor * abs(floor_of[u] - gf)

            try:
                nodes = nx.astar_path(g, src, dst, heuristic=heuristic, weight="cost")
            except nx.NetworkXNoPath:
                raise NoRoute(self._no_route_reason(a, b)) from None
            return self._path(nodes, extra)
        finally:
            for n in added:
                g.remove_node(n)
                del self._pos[n]
                del self._floor[n]

    def _attach(
        self,
        end: Endpoint,
        name: str,
        added: list[str],
        extra: dict[tuple[str, str], tuple[float, tuple[tuple[float, float], ...], str]],
    ) -> str:
        if end.node is not None:
            return end.node
        assert end.link is not None
        lk = self.plan.links[end.link]
        g = self.graph
        g.add_node(name, x=end.x, y=end.y, floor=end.floor)
        self._pos[name] = (end.x, end.y)
        self._floor[name] = end.floor
        added.append(name)
        geo_len = LineString(lk.coords).length
        to_start = _sub_line(lk.coords, end.along_m, 0.0)
        to_end = _sub_line(lk.coords, end.along_m, geo_len)
        for other, piece, geo in (
            (lk.start, to_start, end.along_m),
            (lk.end, to_end, geo_len - end.along_m),
        ):
            length = _scale_len(lk, geo)
            g.add_edge(name, other, link=lk.id, cost=length)
            extra[(name, other)] = (length, piece, lk.id)
            extra[(other, name)] = (length, tuple(reversed(piece)), lk.id)
        return name

    def _path(
        self,
        nodes: list[str],
        extra: dict[tuple[str, str], tuple[float, tuple[tuple[float, float], ...], str]],
    ) -> GraphPath:
        plan = self.plan
        links, coords, lengths, floors, kinds = [], [], [], [], []
        for u, v in itertools.pairwise(nodes):
            fu = self.graph.nodes[u]["floor"]
            fv = self.graph.nodes[v]["floor"]
            if (u, v) in extra:
                length, piece, lid = extra[(u, v)]
                lk = plan.links[lid]
            else:
                lid = self.graph.edges[u, v]["link"]
                lk = plan.links[lid]
                piece = lk.coords if lk.start == u else tuple(reversed(lk.coords))
                length = lk.length_m
            links.append(lid)
            coords.append(piece)
            lengths.append(float(length))
            floors.append((fu, fv))
            kinds.append(lk.kind)
        return GraphPath(
            nodes=tuple(nodes),
            links=tuple(links),
            coords=tuple(coords),
            lengths_m=tuple(lengths),
            floors=tuple(floors),
            kinds=tuple(kinds),
        )

    def _no_route_reason(self, a: Endpoint, b: Endpoint) -> str:
        if a.floor != b.floor:
            reach = {a.floor: False, b.floor: False}
            for lk in self.plan.connectors():
                for end in (lk.start, lk.end):
                    f = self.plan.nodes[end].floor
                    if f in reach:
                        reach[f] = True
            for f, ok in reach.items():
                if not ok:
                    return (
                        f"no route from {a.spec!r} to {b.spec!r}: floor {f} has no elevator, "
                        "escalator or stairs to another floor"
                    )
        return (
            f"no route from {a.spec!r} (floor {a.floor}) to {b.spec!r} "
            f"(floor {b.floor}): not connected"
        )

    def nearest_nodes(self, xy: np.ndarray, level: int) -> list[str]:
        """Ids of the graph nodes nearest to each point ``xy`` (N x 2) on ``level``."""
        ids = [n.id for n in self.plan.nodes.values() if n.floor == level]
        if not ids:
            raise RouteError(f"floor {level} has no graph nodes")
        from scipy.spatial import cKDTree

        pts = np.array([self._pos[i] for i in ids])
        _, idx = cKDTree(pts).query(np.asarray(xy, dtype=float).reshape(-1, 2))
        return [ids[int(i)] for i in np.atleast_1d(idx)]


def _part_text(p: Polygon) -> str:
    x0, y0, x1, y1 = p.bounds
    return f"x {x0:.1f}-{x1:.1f} m, y {y0:.1f}-{y1:.1f} m, {p.area:.0f} m²"


def disconnected_parts(plan: FloorPlan) -> list[str]:
    """Every part of the free space the corridor graph does not reach, one line each."""
    g = CorridorGraph(plan)
    return [
        f"floor {level} part {k + 1} ({_part_text(p)}): not reached by the corridor graph"
        for level in plan.floors
        for k, (p, ok) in enumerate(g.free_parts(level))
        if not ok
    ]


def _scale_len(lk: Link, geo_m: float) -> float:
    """A piece of ``lk`` of geometric length ``geo_m``, in the map's link length."""
    total = LineString(lk.coords).length
    if total <= 0:
        return lk.length_m
    return lk.length_m * geo_m / total


def _sub_line(
    coords: tuple[tuple[float, float], ...], from_m: float, to_m: float
) -> tuple[tuple[float, float], ...]:
    """The centre line between two distances along ``coords``, in travel order."""
    line = LineString(coords)
    lo, hi = sorted((from_m, to_m))
    piece = substring(line, lo, hi)
    pts = [(float(x), float(y)) for x, y in piece.coords]
    if len(pts) == 1:
        pts = pts * 2
    if from_m > to_m:
        pts.reverse()
    return tuple(pts)
