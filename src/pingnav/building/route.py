"""Routes: the planned path as a polyline across floors, its turns classified as NavCog
speaks them, floor changes, and the waypoints of the paper's reward.

Turn classes (NavCog3, by the absolute heading change): straight up to 22.5 deg,
slight 22.5-60, turn 60-120, big 120-150, u-turn above 150. Left is counter-clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, TypeVar

import numpy as np

from pingnav.building.graph import CorridorGraph, Endpoint, GraphPath
from pingnav.building.model import FloorPlan, Landmark, LinkKind

AngleT = TypeVar("AngleT", float, np.ndarray)


class TurnKind(StrEnum):
    STRAIGHT = "straight"
    SLIGHT = "slight"
    TURN = "turn"
    BIG = "big"
    UTURN = "uturn"


def classify_turn(angle_deg: float) -> TurnKind:
    """NavCog's turn class of a heading change (degrees, either sign)."""
    a = abs(angle_deg)
    if a <= 22.5:
        return TurnKind.STRAIGHT
    if a <= 60.0:
        return TurnKind.SLIGHT
    if a <= 120.0:
        return TurnKind.TURN
    if a <= 150.0:
        return TurnKind.BIG
    return TurnKind.UTURN


def wrap_angle(a: AngleT) -> AngleT:
    """Radians wrapped to [-pi, pi): a number for a number, an array (element-wise) for a
    numpy array. The one angle wrap of pingnav (:func:`pingnav.mdp.reparam.wrap` is it)."""
    wrapped = (a + math.pi) % (2.0 * math.pi) - math.pi
    return np.asarray(wrapped) if isinstance(a, np.ndarray) else wrapped


@dataclass(frozen=True)
class Turn:
    """A turn on the route. ``angle_deg`` is signed: positive left (counter-clockwise)."""

    at_m: float
    x: float
    y: float
    floor: int
    angle_deg: float
    kind: TurnKind
    node: str

    @property
    def direction(self) -> str:
        return "left" if self.angle_deg > 0 else "right"


@dataclass(frozen=True)
class FloorChange:
    """Taking a connector from one floor to another, at distance ``at_m`` along the route."""

    at_m: float
    via: LinkKind
    from_floor: int
    to_floor: int
    links: tuple[str, ...]
    """The connector links ridden (several when a ride passes floors)."""


@dataclass(frozen=True)
class NearbyLandmark:
    """A landmark passed within reach of the route: its distance along and to the side.

    ``side_m`` is positive on the walker's left.
    """

    landmark: Landmark
    at_m: float
    side_m: float


@dataclass(frozen=True)
class Waypoint:
    """A sub-goal of the paper's reward: reach within 1.5 m of it with this heading."""

    at_m: float
    x: float
    y: float
    floor: int
    heading_rad: float
    reason: str


@dataclass(frozen=True)
class RouteOptions:
    """How turns, landmarks and waypoints are derived from a path."""

    turn_merge_m: float = 3.0
    """Bends closer than this along the route, turning the same way, make one turn."""
    turn_simplify_m: float = 0.4
    """Before turns are read, the path is simplified (Douglas-Peucker) with this tolerance
    [m], so that the wiggles of a map's centre lines (skeletons of occupancy grids,
    hand-drawn links) are not read as turns."""
    landmark_reach_m: float = 2.5
    """Landmarks this close to the route (same floor) are 'on the route'."""
    waypoint_after_turn_m: float = 2.0
    """Waypoints stand this far past each turn, floor change and route landmark."""
    waypoint_after_landmark_m: float = 2.0
    min_waypoint_gap_m: float = 1.5
    """Waypoints closer than this to the previous one are dropped."""


@dataclass(frozen=True)
class Route:
    """A planned route.

    ``points`` is N x 2 (x, y) metres, ``point_floors`` N floors, ``cum_m`` N distances
    along the route (a floor change keeps the distance: connector links add their length
    to ``length_m`` but their points coincide in x, y when they are elevators).
    """

    start: Endpoint
    goal: Endpoint
    nodes: tuple[str, ...]
    links: tuple[str, ...]
    link_lengths_m: tuple[float, ...]
    link_kinds: tuple[LinkKind, ...]
    points: np.ndarray
    point_floors: np.ndarray
    cum_m: np.ndarray
    turns: tuple[Turn, ...]
    floor_changes: tuple[FloorChange, ...]
    landmarks: tuple[NearbyLandmark, ...]
    waypoints: tuple[Waypoint, ...]

    @property
    def length_m(self) -> float:
        return float(sum(self.link_lengths_m))

    @property
    def floors(self) -> tuple[int, ...]:
        """Floors the walker walks on, in order (floors an elevator only passes are left out)."""
        out = [self.start.floor]
        for fc in self.floor_changes:
            out.append(fc.to_floor)
        if out[-1] != self.goal.floor:  # pragma: no cover - a path always ends on the goal floor
            out.append(self.goal.floor)
        return tuple(out)

    def pose_at(self, s_m: float) -> tuple[float, float, int, float]:
        """(x, y, floor, heading_rad) at distance ``s_m`` along the route."""
        cum = self.cum_m
        s = float(np.clip(s_m, 0.0, cum[-1]))
        i = int(np.searchsorted(cum, s, side="right")) - 1
        i = min(max(i, 0), len(cum) - 2)
        seg = cum[i + 1] - cum[i]
        t = 0.0 if seg <= 0 else (s - cum[i]) / seg
        p = self.points[i] + t * (self.points[i + 1] - self.points[i])
        return (
            float(p[0]),
            float(p[1]),
            int(self.point_floors[i + 1 if t >= 1 else i]),
            self.heading_at(s),
        )

    def heading_at(self, s_m: float) -> float:
        """Heading of the route (radians) at ``s_m``: of the segment ahead of it."""
        cum = self.cum_m
        n = len(cum)
        i = int(np.searchsorted(cum, float(s_m), side="right")) - 1
        i = min(max(i, 0), n - 2)
        for j in list(range(i, n - 1)) + list(range(i - 1, -1, -1)):
            d = self.points[j + 1] - self.points[j]
            if np.hypot(d[0], d[1]) > 1e-9 and self.point_floors[j] == self.point_floors[j + 1]:
                return float(math.atan2(d[1], d[0]))
        return 0.0

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready description (the CLI's ``route --json``)."""
        return {
            "start": self.start.spec,
            "goal": self.goal.spec,
            "length_m": round(self.length_m, 3),
            "floors": list(self.floors),
            "nodes": [n for n in self.nodes if not n.startswith("@")],
            "links": list(self.links),
            "turns": [
                {
                    "at_m": round(t.at_m, 3),
                    "kind": t.kind.value,
                    "direction": t.direction,
                    "angle_deg": round(t.angle_deg, 2),
                    "node": t.node,
                    "floor": t.floor,
                }
                for t in self.turns
            ],
            "floor_changes": [
                {
                    "at_m": round(fc.at_m, 3),
                    "via": fc.via.value,
                    "from_floor": fc.from_floor,
                    "to_floor": fc.to_floor,
                    "links": list(fc.links),
                }
                for fc in self.floor_changes
            ],
            "landmarks": [
                {
                    "id": nl.landmark.id,
                    "type": nl.landmark.type.value,
                    "name": nl.landmark.name,
                    "at_m": round(nl.at_m, 3),
                    "side": "left" if nl.side_m > 0 else "right",
                }
                for nl in self.landmarks
            ],
            "waypoints": [
                {
                    "at_m": round(w.at_m, 3),
                    "x": round(w.x, 3),
                    "y": round(w.y, 3),
                    "floor": w.floor,
                    "heading_deg": round(math.degrees(w.heading_rad), 2),
                    "reason": w.reason,
                }
                for w in self.waypoints
            ],
        }


def plan_route(
    plan: FloorPlan | CorridorGraph,
    start: str | Endpoint,
    goal: str | Endpoint,
    options: RouteOptions | None = None,
) -> Route:
    """Plan the least-cost route between two ends (node id, landmark, or ``x,y,floor``)."""
    graph = plan if isinstance(plan, CorridorGraph) else CorridorGraph(plan)
    a = graph.resolve(start) if isinstance(start, str) else start
    b = graph.resolve(goal) if isinstance(goal, str) else goal
    path = graph.shortest_path(a, b)
    return route_from_path(graph.plan, a, b, path, options or RouteOptions())


def route_from_path(
    plan: FloorPlan, start: Endpoint, goal: Endpoint, path: GraphPath, options: RouteOptions
) -> Route:
    pts: list[tuple[float, float]] = []
    floors: list[int] = []
    cum: list[float] = []
    vertex_nodes: list[str] = []
    s = 0.0
    floor_changes: list[FloorChange] = []
    if not path.links:
        pts = [(start.x, start.y), (goal.x, goal.y)]
        floors = [start.floor, goal.floor]
        cum = [0.0, 0.0]
        vertex_nodes = [path.nodes[0], path.nodes[0]]
    for k, (coords, length, (fu, fv), kind) in enumerate(
        zip(path.coords, path.lengths_m, path.floors, path.kinds, strict=True)
    ):
        seg = np.asarray(coords, dtype=float)
        geo = np.r_[0.0, np.cumsum(np.hypot(*np.diff(seg, axis=0).T))]
        scale = length / geo[-1] if geo[-1] > 0 else 0.0
        if not pts:
            pts.append((float(seg[0, 0]), float(seg[0, 1])))
            floors.append(fu)
            cum.append(0.0)
            vertex_nodes.append(path.nodes[0])
        if fu != fv:
            prev = floor_changes[-1] if floor_changes else None
            if prev is not None and k > 0 and path.kinds[k - 1] == kind and prev.to_floor == fu:
                # one ride through several floors (an elevator passing floor 1)
                floor_changes[-1] = FloorChange(
                    prev.at_m, kind, prev.from_floor, fv, (*prev.links, path.links[k])
                )
            else:
                floor_changes.append(FloorChange(s, kind, fu, fv, (path.links[k],)))
        for j in range(1, len(seg)):
            pts.append((float(seg[j, 0]), float(seg[j, 1])))
            floors.append(fv if j == len(seg) - 1 else fu)
            cum.append(
                s + (geo[j] * scale if geo[-1] > 0 else (length if j == len(seg) - 1 else 0.0))
            )
            vertex_nodes.append(path.nodes[k + 1] if j == len(seg) - 1 else "")
        s += length
    points = np.asarray(pts, dtype=float)
    point_floors = np.asarray(floors, dtype=int)
    cum_m = np.asarray(cum, dtype=float)
    turns = _find_turns(points, point_floors, cum_m, vertex_nodes, options)
    near = _route_landmarks(plan, points, point_floors, cum_m, options)
    route = Route(
        start=start,
        goal=goal,
        nodes=path.nodes,
        links=path.links,
        link_lengths_m=path.lengths_m,
        link_kinds=path.kinds,
        points=points,
        point_floors=point_floors,
        cum_m=cum_m,
        turns=tuple(turns),
        floor_changes=tuple(floor_changes),
        landmarks=tuple(near),
        waypoints=(),
    )
    return _with_waypoints(route, options)


def _find_turns(
    points: np.ndarray,
    floors: np.ndarray,
    cum: np.ndarray,
    vertex_nodes: list[str],
    options: RouteOptions,
) -> list[Turn]:
    """Heading changes at the route's vertices, bends close together merged into one."""
    n = len(points)
    keep = np.zeros(n, dtype=bool)
    start = 0
    for i in range(1, n + 1):  # simplify each run of points on one floor
        if i == n or floors[i] != floors[start]:
            keep[[start + k for k in _simplify(points[start:i], options.turn_simplify_m)]] = True
            start = i
    idx = np.nonzero(keep)[0]
    bends: list[tuple[int, float]] = []  # (vertex index, signed deflection rad)
    for a, i, c in zip(idx[:-2], idx[1:-1], idx[2:], strict=True):
        if not (floors[a] == floors[i] == floors[c]):
            continue
        d_in = points[i] - points[a]
        d_out = points[c] - points[i]
        if np.hypot(*d_in) < 1e-9 or np.hypot(*d_out) < 1e-9:
            continue
        defl = wrap_angle(math.atan2(d_out[1], d_out[0]) - math.atan2(d_in[1], d_in[0]))
        if abs(defl) > math.radians(1.0):
            bends.append((int(i), defl))
    # merge runs of same-signed bends that lie within turn_merge_m of one another
    groups: list[list[tuple[int, float]]] = []
    for b in bends:
        if (
            groups
            and np.sign(groups[-1][-1][1]) == np.sign(b[1])
            and cum[b[0]] - cum[groups[-1][-1][0]] <= options.turn_merge_m
            and floors[b[0]] == floors[groups[-1][-1][0]]
        ):
            groups[-1].append(b)
        else:
            groups.append([b])
    turns: list[Turn] = []
    for grp in groups:
        total = sum(d for _, d in grp)
        kind = classify_turn(math.degrees(total))
        if kind is TurnKind.STRAIGHT:
            continue
        i = max(grp, key=lambda b: abs(b[1]))[0]
        node = vertex_nodes[i] or next((vertex_nodes[j] for j, _ in grp if vertex_nodes[j]), "")
        turns.append(
            Turn(
                at_m=float(cum[i]),
                x=float(points[i, 0]),
                y=float(points[i, 1]),
                floor=int(floors[i]),
                angle_deg=math.degrees(total),
                kind=kind,
                node=node,
            )
        )
    return turns


def _simplify(points: np.ndarray, tol_m: float) -> list[int]:
    """Indices of the points Douglas-Peucker keeps (always the first and the last)."""
    n = len(points)
    if n <= 2 or tol_m <= 0:
        return list(range(n))
    keep = {0, n - 1}
    stack = [(0, n - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        seg = points[b] - points[a]
        rel = points[a + 1 : b] - points[a]
        norm = math.hypot(seg[0], seg[1])
        if norm < 1e-12:
            dist = np.hypot(rel[:, 0], rel[:, 1])
        else:
            dist = np.abs(seg[0] * rel[:, 1] - seg[1] * rel[:, 0]) / norm
        k = int(np.argmax(dist))
        if dist[k] > tol_m:
            m = a + 1 + k
            keep.add(m)
            stack.extend([(a, m), (m, b)])
    return sorted(keep)


def _route_landmarks(
    plan: FloorPlan,
    points: np.ndarray,
    floors: np.ndarray,
    cum: np.ndarray,
    options: RouteOptions,
) -> list[NearbyLandmark]:
    """Landmarks within reach of the route: their nearest segment, distance along, side."""
    out: list[NearbyLandmark] = []
    reach = options.landmark_reach_m
    same = (floors[:-1] == floors[1:]) & (np.hypot(*np.diff(points, axis=0).T) > 1e-9)
    for level in np.unique(floors).tolist():
        segs = np.nonzero(same & (floors[:-1] == level))[0]
        lms = plan.landmarks_on(int(level))
        if len(segs) == 0 or not lms:
            continue
        a = points[segs]  # S x 2
        d = points[segs + 1] - a
        seg2 = np.einsum("ij,ij->i", d, d)
        lxy = np.array([[lm.x, lm.y] for lm in lms])  # L x 2
        rel = lxy[:, None, :] - a[None, :, :]  # L x S x 2
        t = np.clip(np.einsum("lsk,sk->ls", rel, d) / seg2, 0.0, 1.0)
        foot = a[None] + t[..., None] * d[None]
        dist = np.hypot(*(lxy[:, None, :] - foot).transpose(2, 0, 1))
        best = np.argmin(dist, axis=1)
        rows = np.arange(len(lms))
        for k in np.nonzero(dist[rows, best] <= reach)[0].tolist():
            s_i = int(segs[best[k]])
            tk = float(t[k, best[k]])
            r = rel[k, best[k]]
            dk = d[best[k]]
            side = float(dk[0] * r[1] - dk[1] * r[0]) / math.sqrt(float(seg2[best[k]]))
            along = float(cum[s_i] + tk * (cum[s_i + 1] - cum[s_i]))
            out.append(NearbyLandmark(lms[k], along, side))
    out.sort(key=lambda nl: (nl.at_m, nl.landmark.id))
    return out


def _with_waypoints(route: Route, options: RouteOptions) -> Route:
    marks: list[tuple[float, str]] = []
    for t in route.turns:
        marks.append(
            (t.at_m + options.waypoint_after_turn_m, f"after {t.kind.value} {t.direction}")
        )
    for fc in route.floor_changes:
        marks.append(
            (
                fc.at_m + _ride_len(route, fc) + options.waypoint_after_turn_m,
                f"after {fc.via.value}",
            )
        )
    for nl in route.landmarks:
        marks.append(
            (nl.at_m + options.waypoint_after_landmark_m, f"after {nl.landmark.type.value}")
        )
    total = float(route.cum_m[-1])
    marks = sorted((min(s, total), r) for s, r in marks if s < total - options.min_waypoint_gap_m)
    wps: list[Waypoint] = []
    last = -math.inf
    for s, reason in marks:
        if s - last < options.min_waypoint_gap_m:
            continue
        x, y, f, h = route.pose_at(s)
        wps.append(Waypoint(s, x, y, f, h, reason))
        last = s
    x, y, f, h = route.pose_at(total)
    wps.append(Waypoint(total, x, y, f, route.heading_at(total), "destination"))
    return Route(**{**route.__dict__, "waypoints": tuple(wps)})


def _ride_len(route: Route, fc: FloorChange) -> float:
    """Length the route gives to the connector links of one floor change."""
    return sum(
        length
        for lid, length in zip(route.links, route.link_lengths_m, strict=True)
        if lid in fc.links
    )


def describe(route: Route) -> list[str]:
    """Turn-by-turn lines as NavCog would speak them along the route."""
    events: list[tuple[float, float, str]] = []  # (at_m, length of the event, phrase)
    for t in route.turns:
        events.append((t.at_m, 0.0, _turn_phrase(t)))
    for fc in route.floor_changes:
        events.append(
            (fc.at_m, _ride_len(route, fc), f"take the {fc.via.value} to floor {fc.to_floor}")
        )
    events.sort(key=lambda e: e[0])
    lines: list[str] = []
    s = 0.0
    for at, length, phrase in events:
        gap = at - s
        if gap >= 1.0:
            lines.append(f"Proceed {spoken_distance(gap)} meters, and {phrase}.")
        else:
            lines.append(phrase[0].upper() + phrase[1:] + ".")
        s = at + length
    rest = route.length_m - s
    lines.append(f"Proceed {spoken_distance(max(rest, 0.0))} meters to the destination.")
    return lines


def _turn_phrase(t: Turn) -> str:
    d = t.direction
    return {
        TurnKind.SLIGHT: f"make a slight {d} turn",
        TurnKind.TURN: f"turn {d}",
        TurnKind.BIG: f"make a big {d} turn",
        TurnKind.UTURN: "make a u-turn",
        TurnKind.STRAIGHT: "go straight",
    }[t.kind]


def spoken_distance(d_m: float) -> int:
    """NavCog's rounding: above 50 m down to tens, above 10 m down to fives, else metres."""
    if d_m > 50:
        return int(d_m // 10 * 10)
    if d_m > 10:
        return int(d_m // 5 * 5)
    return round(d_m)
