"""pingnav's native map format: GeoJSON in local metres with typed properties.

A file is a GeoJSON ``FeatureCollection`` with a foreign member ``pingnav`` holding
``{"format": "pingnav-map", "version": 1, "name": ..., "provenance": {...}}``. Every
feature has ``properties.kind``, one of:

========== ================= ==========================================================
kind       geometry          properties
========== ================= ==========================================================
floor      Polygon/Multi...  ``level`` (int), ``name`` (str): the floor's free space
node       Point             ``id``, ``floor``
link       LineString        ``id``, ``start``, ``end`` (node ids), ``link_kind``
                             (walkway, ramp, elevator, escalator, stairs), ``length_m``,
                             ``width_m``; coordinates run from start to end
landmark   Point             ``id``, ``floor``, ``landmark_type`` (see LandmarkType),
                             ``name``
obstacle   Polygon           ``id``, ``floor``, ``obstacle_kind``
beacon     Point             ``id``, ``floor``, ``uuid``, ``major``, ``minor``,
                             ``tx_power_dbm``
========== ================= ==========================================================

Coordinates are metres in the map's local frame (x east, y north). Saving then loading
gives back an equal plan, and saving it again gives the same bytes.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from shapely.geometry import LineString, MultiPolygon, Polygon, mapping, shape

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
from pingnav.errors import MapError
from pingnav.fsio import plain, write_text_atomic

FORMAT = "pingnav-map"
VERSION = 1
KINDS = ("floor", "node", "link", "landmark", "obstacle", "beacon")


def plan_to_geojson(plan: FloorPlan) -> dict[str, Any]:
    """The native GeoJSON object of ``plan``."""
    feats: list[dict[str, Any]] = []
    for f in plan.floors.values():
        feats.append(_feature(mapping(f.free_space), kind="floor", level=f.level, name=f.name))
    for n in plan.nodes.values():
        feats.append(_feature(_point(n.x, n.y), kind="node", id=n.id, floor=n.floor))
    for lk in plan.links.values():
        feats.append(
            _feature(
                {"type": "LineString", "coordinates": [[float(x), float(y)] for x, y in lk.coords]},
                kind="link",
                id=lk.id,
                start=lk.start,
                end=lk.end,
                link_kind=lk.kind.value,
                length_m=float(lk.length_m),
                width_m=float(lk.width_m),
            )
        )
    for lm in plan.landmarks:
        feats.append(
            _feature(
                _point(lm.x, lm.y),
                kind="landmark",
                id=lm.id,
                floor=lm.floor,
                landmark_type=lm.type.value,
                name=lm.name,
            )
        )
    for ob in plan.obstacles:
        feats.append(
            _feature(
                mapping(ob.polygon),
                kind="obstacle",
                id=ob.id,
                floor=ob.floor,
                obstacle_kind=ob.kind,
            )
        )
    for b in plan.beacons:
        feats.append(
            _feature(
                _point(b.x, b.y),
                kind="beacon",
                id=b.id,
                floor=b.floor,
                uuid=b.uuid,
                major=b.major,
                minor=b.minor,
                tx_power_dbm=float(b.tx_power_dbm),
            )
        )
    return {
        "type": "FeatureCollection",
        "pingnav": {
            "format": FORMAT,
            "version": VERSION,
            "name": plan.name,
            "provenance": plain(plan.provenance),
        },
        "features": feats,
    }


def dumps(plan: FloorPlan) -> str:
    """The native file text of ``plan`` (deterministic)."""
    return json.dumps(
        plan_to_geojson(plan), ensure_ascii=False, allow_nan=False, separators=(",", ":")
    )


def save_native(plan: FloorPlan, path: str | Path) -> None:
    """Write ``plan`` to ``path`` in the native format, atomically."""
    write_text_atomic(path, dumps(plan) + "\n")


def load_native(path: str | Path) -> FloorPlan:
    """Read and validate a native map file; raise :class:`MapError` naming what is wrong."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise MapError(f"cannot read: {e.strerror or e}", file=path) from None
    except UnicodeDecodeError:
        raise MapError("is not UTF-8 text", file=path) from None
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as e:
        raise MapError(
            f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}", file=path
        ) from None
    return plan_from_geojson(obj, source=str(path))


def is_native(obj: Any) -> bool:
    return (
        isinstance(obj, dict)
        and isinstance(obj.get("pingnav"), dict)
        and obj["pingnav"].get("format") == FORMAT
    )


def plan_from_geojson(obj: Any, *, source: str | None = None) -> FloorPlan:
    """Build a validated plan from a native GeoJSON object."""
    if not is_native(obj):
        raise MapError(
            f"is not a pingnav map: expected a FeatureCollection with pingnav.format {FORMAT!r}",
            file=source,
        )
    meta = obj["pingnav"]
    if meta.get("version") != VERSION:
        raise MapError(
            f"unsupported version {meta.get('version')!r} (this pingnav reads {VERSION})",
            file=source,
        )
    features = obj.get("features")
    if not isinstance(features, list):
        raise MapError("'features' is not a list", file=source)
    floors: list[Floor] = []
    nodes: list[Node] = []
    links: list[Link] = []
    landmarks: list[Landmark] = []
    obstacles: list[Obstacle] = []
    beacons: list[Beacon] = []
    for i, feat in enumerate(features):
        r = _Reader(feat, i, source)
        kind = r.kind
        if kind == "floor":
            geom = r.polygonal()
            floors.append(
                Floor(
                    level=r.integer("level"),
                    free_space=as_multipolygon(geom),
                    name=r.text("name", ""),
                )
            )
        elif kind == "node":
            x, y = r.point()
            nodes.append(Node(id=r.text("id"), x=x, y=y, floor=r.integer("floor")))
        elif kind == "link":
            coords = r.line()
            length = r.number("length_m")
            lk = Link(
                id=r.text("id"),
                start=r.text("start"),
                end=r.text("end"),
                kind=r.enum("link_kind", LinkKind),
                coords=coords,
                length_m=length,
                width_m=r.number("width_m"),
            )
            geo = LineString(coords).length
            if length + 1e-6 < geo:
                raise r.error(f"length_m {length} is shorter than its line ({geo:.3f} m)")
            links.append(lk)
        elif kind == "landmark":
            x, y = r.point()
            landmarks.append(
                Landmark(
                    id=r.text("id"),
                    type=r.enum("landmark_type", LandmarkType),
                    x=x,
                    y=y,
                    floor=r.integer("floor"),
                    name=r.text("name", ""),
                )
            )
        elif kind == "obstacle":
            geom = r.polygonal()
            if not isinstance(geom, Polygon):
                raise r.error("obstacle geometry must be a single Polygon")
            obstacles.append(
                Obstacle(
                    id=r.text("id"),
                    floor=r.integer("floor"),
                    polygon=geom,
                    kind=r.text("obstacle_kind", "obstacle"),
                )
            )
        elif kind == "beacon":
            x, y = r.point()
            beacons.append(
                Beacon(
                    id=r.text("id"),
                    x=x,
                    y=y,
                    floor=r.integer("floor"),
                    uuid=r.text("uuid", ""),
                    major=r.integer("major", 0),
                    minor=r.integer("minor", 0),
                    tx_power_dbm=r.number("tx_power_dbm", -59.0),
                )
            )
    name = meta.get("name")
    if not isinstance(name, str):
        raise MapError("pingnav.name is not a string", file=source)
    prov = meta.get("provenance", {})
    if not isinstance(prov, dict):
        raise MapError("pingnav.provenance is not an object", file=source)
    return FloorPlan.create(
        name, floors, nodes, links, landmarks, obstacles, beacons, prov, source=source
    )


class _Reader:
    """Typed access to one feature's properties, with errors naming the feature."""

    def __init__(self, feat: Any, index: int, source: str | None):
        self.source = source
        self.index = index
        if not isinstance(feat, dict) or feat.get("type") != "Feature":
            raise MapError("is not a GeoJSON Feature", file=source, item=f"feature {index}")
        props = feat.get("properties")
        if not isinstance(props, dict):
            raise MapError("has no properties object", file=source, item=f"feature {index}")
        self.feat = feat
        self.props = props
        kind = props.get("kind")
        ident = props.get("id")
        self.label = f"feature {index}" + (
            f" ({kind} {ident})" if ident is not None else f" ({kind})"
        )
        if kind not in KINDS:
            raise self.error(f"unknown feature kind {kind!r} (expected one of {', '.join(KINDS)})")
        self.kind: str = kind

    def error(self, problem: str) -> MapError:
        return MapError(problem, file=self.source, item=self.label)

    def _get(self, key: str, default: Any) -> Any:
        if key in self.props:
            return self.props[key]
        if default is _REQUIRED:
            raise self.error(f"property {key!r} is missing")
        return default

    def text(self, key: str, default: Any = None) -> str:
        v = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(v, str):
            raise self.error(f"property {key!r} must be a string, not {v!r}")
        return v

    def integer(self, key: str, default: Any = None) -> int:
        v = self._get(key, _REQUIRED if default is None else default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(f"property {key!r} must be an integer, not {v!r}")
        return v

    def number(self, key: str, default: Any = None) -> float:
        v = self._get(key, _REQUIRED if default is None else default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.error(f"property {key!r} must be a finite number, not {v!r}")
        return float(v)

    def enum(self, key: str, enum: Any) -> Any:
        v = self.text(key)
        try:
            return enum(v)
        except ValueError:
            allowed = ", ".join(e.value for e in enum)
            raise self.error(f"{key} {v!r} is unknown (expected one of {allowed})") from None

    def _geometry(self, expected: tuple[str, ...]) -> Any:
        geom = self.feat.get("geometry")
        if not isinstance(geom, dict) or geom.get("type") not in expected:
            got = geom.get("type") if isinstance(geom, dict) else geom
            raise self.error(f"geometry must be {' or '.join(expected)}, not {got!r}")
        return geom

    def point(self) -> tuple[float, float]:
        c = self._geometry(("Point",)).get("coordinates")
        if not (isinstance(c, list) and len(c) >= 2 and all(_is_num(v) for v in c[:2])):
            raise self.error(f"point coordinates {c!r} are not two finite numbers")
        return float(c[0]), float(c[1])

    def line(self) -> tuple[tuple[float, float], ...]:
        c = self._geometry(("LineString",)).get("coordinates")
        if not isinstance(c, list) or len(c) < 2:
            raise self.error("a LineString needs at least two positions")
        out = []
        for p in c:
            if not (isinstance(p, list) and len(p) >= 2 and _is_num(p[0]) and _is_num(p[1])):
                raise self.error(f"position {p!r} is not two finite numbers")
            out.append((float(p[0]), float(p[1])))
        return tuple(out)

    def polygonal(self) -> Polygon | MultiPolygon:
        g = self._geometry(("Polygon", "MultiPolygon"))
        if not isinstance(g.get("coordinates"), list):
            raise self.error(f"a {g.get('type')} needs a list of coordinates")
        try:
            geom = shape(g)
        except (ValueError, TypeError, AttributeError, IndexError) as e:
            raise self.error(f"bad polygon coordinates: {e}") from None
        if geom.is_empty or not geom.is_valid:
            raise self.error("polygon is empty or invalid (self-intersecting?)")
        return geom


_REQUIRED = object()


def _is_num(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def _point(x: float, y: float) -> dict[str, Any]:
    return {"type": "Point", "coordinates": [float(x), float(y)]}


def _feature(geometry: Any, **props: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": _lists(geometry), "properties": props}


def _lists(obj: Any) -> Any:
    """Tuples (from shapely's mapping) to lists, floats kept exact."""
    if isinstance(obj, dict):
        return {k: _lists(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_lists(v) for v in obj]
    if isinstance(obj, int) and not isinstance(obj, bool):
        return float(obj)
    return obj
