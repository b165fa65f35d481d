"""The building a walker is guided through: floors, free space, obstacles, landmarks,
floor connectors, BLE beacons and the corridor network (nodes and links).

Frame: a local metric frame per map, x east and y north in metres; headings are radians
counter-clockwise from +x. Floors are integers (negative below ground, as HULOP numbers
them: -1 is the first basement).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from functools import cached_property
from typing import Any

import shapely
from shapely.geometry import LineString, MultiPolygon, Point, Polygon
from shapely.geometry.base import BaseGeometry

from pingnav.errors import MapError


class LandmarkType(StrEnum):
    """Landmark types, in the fixed order of the one-hot landmark features."""

    DOOR = "door"
    ELEVATOR = "elevator"
    ESCALATOR = "escalator"
    STAIRS = "stairs"
    PILLAR = "pillar"
    TACTILE_PAVING = "tactile_paving"
    INFORMATION = "information"
    POINT_OF_INTEREST = "point_of_interest"
    ENTRANCE = "entrance"
    RESTROOM = "restroom"
    CORNER = "corner"
    RAMP = "ramp"


LANDMARK_TYPES: tuple[LandmarkType, ...] = tuple(LandmarkType)


class LinkKind(StrEnum):
    """What a corridor link is. Elevator, escalator and stairs links may join floors."""

    WALKWAY = "walkway"
    RAMP = "ramp"
    ELEVATOR = "elevator"
    ESCALATOR = "escalator"
    STAIRS = "stairs"


CONNECTOR_KINDS = frozenset({LinkKind.ELEVATOR, LinkKind.ESCALATOR, LinkKind.STAIRS})

DEFAULT_WIDTH_M = 3.0
"""Corridor width assumed where a map does not give one (as NavCog assumes)."""


@dataclass(frozen=True)
class Node:
    """A corridor-graph node: a corridor end, junction or bend, on one floor."""

    id: str
    x: float
    y: float
    floor: int


@dataclass(frozen=True)
class Link:
    """A corridor-graph link along a corridor centre between two nodes.

    ``coords`` is the centre line from ``start`` to ``end`` (at least two points, in
    metres); a connector link joining two floors may have coinciding end points.
    ``length_m`` is the walking (or riding) length the map gives, never less than the
    length of ``coords``.
    """

    id: str
    start: str
    end: str
    kind: LinkKind
    coords: tuple[tuple[float, float], ...]
    length_m: float
    width_m: float = DEFAULT_WIDTH_M

    @property
    def is_connector(self) -> bool:
        return self.kind in CONNECTOR_KINDS


@dataclass(frozen=True)
class Landmark:
    """A typed point a walker can be told about (door, elevator, information, ...)."""

    id: str
    type: LandmarkType
    x: float
    y: float
    floor: int
    name: str = ""


@dataclass(frozen=True)
class Beacon:
    """A BLE beacon: identity (uuid, major, minor) and position."""

    id: str
    x: float
    y: float
    floor: int
    uuid: str = ""
    major: int = 0
    minor: int = 0
    tx_power_dbm: float = -59.0
    """Received power at 1 m, for path-loss models."""


@dataclass(frozen=True)
class Obstacle:
    """An obstacle inside free space (pillar, furniture, a bin): a polygon on one floor."""

    id: str
    floor: int
    polygon: Polygon
    kind: str = "obstacle"


@dataclass(frozen=True)
class Floor:
    """One floor: its walkable free space (before obstacles are taken out)."""

    level: int
    free_space: MultiPolygon
    name: str = ""

    @cached_property
    def walls(self) -> MultiPolygon:
        """Everything around the free space (within a 2 m margin of its bounds), as polygons."""
        if self.free_space.is_empty:
            return MultiPolygon()
        minx, miny, maxx, maxy = self.free_space.bounds
        frame = shapely.box(minx - 2.0, miny - 2.0, maxx + 2.0, maxy + 2.0)
        return as_multipolygon(frame.difference(self.free_space))


def as_multipolygon(geom: BaseGeometry) -> MultiPolygon:
    """Keep the polygonal part of ``geom`` as a MultiPolygon (empty if none)."""
    if geom.is_empty:
        return MultiPolygon()
    if isinstance(geom, MultiPolygon):
        return geom
    if isinstance(geom, Polygon):
        return MultiPolygon([geom])
    polys: list[Polygon] = []
    for part in getattr(geom, "geoms", []):
        if isinstance(part, Polygon):
            polys.append(part)
        elif isinstance(part, MultiPolygon):
            polys.extend(part.geoms)
    return MultiPolygon(polys)


@dataclass(frozen=True)
class FloorPlan:
    """A whole building map. Build one with :meth:`FloorPlan.create`, which validates it.

    ``provenance`` records where the map came from and every assumption an importer made
    (free-form JSON-compatible values).
    """

    name: str
    floors: Mapping[int, Floor]
    nodes: Mapping[str, Node]
    links: Mapping[str, Link]
    landmarks: tuple[Landmark, ...] = ()
    obstacles: tuple[Obstacle, ...] = ()
    beacons: tuple[Beacon, ...] = ()
    provenance: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def create(
        cls,
        name: str,
        floors: Iterable[Floor],
        nodes: Iterable[Node],
        links: Iterable[Link],
        landmarks: Iterable[Landmark] = (),
        obstacles: Iterable[Obstacle] = (),
        beacons: Iterable[Beacon] = (),
        provenance: Mapping[str, Any] | None = None,
        *,
        source: str | None = None,
        require_connected: bool = True,
    ) -> FloorPlan:
        """Assemble and validate a floor plan; raise :class:`MapError` naming ``source``."""
        floor_map: dict[int, Floor] = {}
        for f in floors:
            if f.level in floor_map:
                raise MapError(f"floor {f.level} is defined twice", file=source, item="floors")
            floor_map[f.level] = f
        node_map: dict[str, Node] = {}
        for n in nodes:
            if n.id in node_map:
                raise MapError("node id is used twice", file=source, item=f"node {n.id}")
            node_map[n.id] = n
        link_map: dict[str, Link] = {}
        for lk in links:
            if lk.id in link_map:
                raise MapError("link id is used twice", file=source, item=f"link {lk.id}")
            link_map[lk.id] = lk
        plan = cls(
            name=name,
            floors=dict(sorted(floor_map.items())),
            nodes=node_map,
            links=link_map,
            landmarks=tuple(landmarks),
            obstacles=tuple(obstacles),
            beacons=tuple(beacons),
            provenance=dict(provenance or {}),
        )
        plan.validate(source=source, require_connected=require_connected)
        return plan

    # ------------------------------------------------------------------ validation
    def validate(self, *, source: str | None = None, require_connected: bool = True) -> None:
        """Check references, geometry and connectivity; raise :class:`MapError` if wrong."""
        if not self.floors:
            raise MapError("the map has no floors", file=source, item="floors")
        for n in self.nodes.values():
            _check_finite(source, f"node {n.id}", n.x, n.y)
            if n.floor not in self.floors:
                raise MapError(f"floor {n.floor} is not defined", file=source, item=f"node {n.id}")
        for lk in self.links.values():
            item = f"link {lk.id}"
            for end in (lk.start, lk.end):
                if end not in self.nodes:
                    raise MapError(f"refers to missing node {end!r}", file=source, item=item)
            if lk.start == lk.end:
                raise MapError("starts and ends at the same node", file=source, item=item)
            if len(lk.coords) < 2:
                raise MapError("needs at least two coordinates", file=source, item=item)
            for x, y in lk.coords:
                _check_finite(source, item, x, y)
            if not (math.isfinite(lk.length_m) and lk.length_m >= 0):
                raise MapError(
                    f"length {lk.length_m} is not a non-negative number", file=source, item=item
                )
            if not (math.isfinite(lk.width_m) and lk.width_m > 0):
                raise MapError(
                    f"width {lk.width_m} is not a positive number", file=source, item=item
                )
            a, b = self.nodes[lk.start], self.nodes[lk.end]
            if a.floor != b.floor and not lk.is_connector:
                raise MapError(
                    f"joins floors {a.floor} and {b.floor} but is a {lk.kind.value}, "
                    "not an elevator, escalator or stairs",
                    file=source,
                    item=item,
                )
        for lm in self.landmarks:
            _check_finite(source, f"landmark {lm.id}", lm.x, lm.y)
            if lm.floor not in self.floors:
                raise MapError(
                    f"floor {lm.floor} is not defined", file=source, item=f"landmark {lm.id}"
                )
        for bc in self.beacons:
            _check_finite(source, f"beacon {bc.id}", bc.x, bc.y)
            if bc.floor not in self.floors:
                raise MapError(
                    f"floor {bc.floor} is not defined", file=source, item=f"beacon {bc.id}"
                )
        for ob in self.obstacles:
            if ob.floor not in self.floors:
                raise MapError(
                    f"floor {ob.floor} is not defined", file=source, item=f"obstacle {ob.id}"
                )
            if not ob.polygon.is_valid or ob.polygon.is_empty:
                raise MapError("polygon is empty or invalid", file=source, item=f"obstacle {ob.id}")
        for f in self.floors.values():
            if not f.free_space.is_valid:
                raise MapError(
                    "free space polygon is invalid", file=source, item=f"floor {f.level}"
                )
            if f.free_space.is_empty:
                raise MapError("floor has no free space", file=source, item=f"floor {f.level}")
        if not self.nodes:
            raise MapError("the corridor graph has no nodes", file=source, item="graph")
        if require_connected:
            from pingnav.building.graph import connected_components

            comps = connected_components(self)
            if len(comps) > 1:
                small = comps[1]
                example = sorted(small)[0]
                raise MapError(
                    f"the corridor graph is disconnected: {len(comps)} parts; node {example!r} "
                    f"is in a part of {len(small)} node(s) cut off from the main one "
                    f"of {len(comps[0])}",
                    file=source,
                    item="graph",
                )

    # ------------------------------------------------------------------ queries
    @property
    def levels(self) -> tuple[int, ...]:
        return tuple(self.floors)

    def connectors(self) -> tuple[Link, ...]:
        """Links that join two floors (elevators, escalators, stairs)."""
        return tuple(
            lk
            for lk in self.links.values()
            if lk.is_connector and self.nodes[lk.start].floor != self.nodes[lk.end].floor
        )

    def obstacles_on(self, level: int) -> tuple[Obstacle, ...]:
        return tuple(o for o in self.obstacles if o.floor == level)

    def landmarks_on(self, level: int) -> tuple[Landmark, ...]:
        return tuple(lm for lm in self.landmarks if lm.floor == level)

    def beacons_on(self, level: int) -> tuple[Beacon, ...]:
        return tuple(b for b in self.beacons if b.floor == level)

    def walkable(self, level: int) -> BaseGeometry:
        """Free space of ``level`` less its obstacles."""
        floor = self.floors[level]
        obs = [o.polygon for o in self.obstacles_on(level)]
        if not obs:
            return floor.free_space
        return floor.free_space.difference(shapely.union_all(obs))

    def is_free(self, x: float, y: float, level: int) -> bool:
        """True when (x, y) on ``level`` is walkable (in free space, not in an obstacle)."""
        if level not in self.floors:
            return False
        return bool(self._walkable_prepared(level).covers(Point(x, y)))

    def _walkable_prepared(self, level: int) -> BaseGeometry:
        cache: dict[int, BaseGeometry] = self.__dict__.setdefault("_walk_cache", {})
        if level not in cache:
            geom = self.walkable(level)
            shapely.prepare(geom)
            cache[level] = geom
        return cache[level]

    def landmark(self, name_or_id: str) -> Landmark | None:
        """The landmark with this id, or else the one with this (case-insensitive) name."""
        for lm in self.landmarks:
            if lm.id == name_or_id:
                return lm
        key = name_or_id.casefold()
        for lm in self.landmarks:
            if lm.name and lm.name.casefold() == key:
                return lm
        return None

    def link_line(self, link: Link) -> LineString:
        return LineString(link.coords)


def _check_finite(source: str | None, item: str, *values: float) -> None:
    for v in values:
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            raise MapError(f"coordinate {v!r} is not a finite number", file=source, item=item)


def corridor_space(
    links: Iterable[tuple[tuple[tuple[float, float], ...], float]],
) -> MultiPolygon:
    """Free space derived from corridor centre lines: each buffered by half its width.

    ``links`` yields ``(coords, width_m)``; ends are squared off so that corridors
    meeting at a junction or a bend leave no notch.
    """
    parts = []
    for coords, width in links:
        line = LineString(coords)
        if line.length == 0:
            parts.append(Point(coords[0]).buffer(width / 2.0, quad_segs=4))
        else:
            parts.append(line.buffer(width / 2.0, cap_style="square", join_style="mitre"))
    if not parts:
        return MultiPolygon()
    return as_multipolygon(shapely.union_all(parts))
