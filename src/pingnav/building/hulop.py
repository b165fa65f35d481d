"""Import HULOP MapService GeoJSON maps (NavCog's routing maps) into a :class:`FloorPlan`.

Two forms of the same pedestrian-network data are read:

* ``hulop-en``: the English keys of HULOP MapService (2018 specification): ``features.json``,
  a list (or FeatureCollection) of links (``link_id``, ``start_id``, ``end_id``,
  ``distance`` [m], ``route_type``, ``width``) and facilities (``facil_id``,
  ``hulop_sub_category``, ``ent1_node``, ...); the nodes' positions and floors come from
  ``node_map.json`` beside it (or from node Point features, ``node_id`` + ``floor``).
* ``hulop-ja``: the original Japanese keys (H22 specification), one FeatureCollection
  whose ``category`` tells nodes (ノード情報), links (リンクの情報), facilities
  (公共施設の情報, 公共用トイレの情報, ...) and entrances (出入口情報) apart. Values
  are strings.

Longitude/latitude are projected to a local metric frame (x east, y north, metres) by an
azimuthal equidistant projection centred on the mean of the nodes' longitude/latitude.
HULOP maps have no wall polygons: each floor's free space is its corridor links buffered
by half their width.

Real maps are messy. By default (``strict=False``) links to missing nodes, facilities on
floors without nodes and every part of the corridor graph cut off from its largest part
are dropped, each drop recorded in ``provenance["import_warnings"]`` and counted in
``provenance["dropped"]``; with ``strict=True`` the first such problem raises
:class:`MapError`. Malformed input (not JSON, not a feature list, a link without end
ids, a non-numeric number, ...) always raises :class:`MapError` naming the file, the
feature and the problem.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping
from itertools import pairwise
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
from pyproj import Transformer
from shapely.geometry import Point

from pingnav.building.hulop_common import (
    _JSON_TYPES,
    _KIND_LANDMARK,
    CONNECTOR_NODE_GAP_M,
    EN_ROUTE_KINDS,
    EN_WIDTH_CODES_M,
    JA_ROUTE_KINDS,
    JA_WIDTH_CODES_M,
    OBSTACLE_RADIUS_M,
    UNKNOWN_CODES,
    _RawLink,
    _read_json,
    _resolve,
    _sniff,
)
from pingnav.building.hulop_en import _EnglishKeys
from pingnav.building.hulop_ja import _JapaneseKeys
from pingnav.building.model import (
    CONNECTOR_KINDS,
    DEFAULT_WIDTH_M,
    Floor,
    FloorPlan,
    Landmark,
    LandmarkType,
    Link,
    Node,
    Obstacle,
    corridor_space,
)
from pingnav.errors import MapError

__all__ = [
    "CONNECTOR_NODE_GAP_M",
    "EN_ROUTE_KINDS",
    "EN_WIDTH_CODES_M",
    "JA_ROUTE_KINDS",
    "JA_WIDTH_CODES_M",
    "OBSTACLE_RADIUS_M",
    "UNKNOWN_CODES",
    "is_hulop_file",
    "load_hulop",
]


# --------------------------------------------------------------------------- public API


def is_hulop_file(path: str | Path) -> bool:
    """Cheaply tell whether ``path`` looks like a HULOP map (reads at most 256 KiB).

    True for a folder holding ``features.json``, a folder holding exactly one
    ``*.geojson`` that looks like HULOP, or a ``.json`` / ``.geojson`` file whose
    features carry HULOP keys (``link_id``, ``start_id``, ``route_type``, ``facil_id``,
    or the Japanese keys リンクID, ノードID, 施設ID, 出入口ID, or a HULOP ``category``).
    Never raises.
    """
    try:
        p = Path(path)
        if p.is_dir():
            if (p / "features.json").is_file():
                return True
            geo = sorted(q for q in p.glob("*.geojson") if q.is_file())
            return len(geo) == 1 and _sniff(geo[0])
        if p.is_file() and p.suffix.lower() in (".json", ".geojson"):
            return _sniff(p)
    except (OSError, ValueError):
        return False
    return False


def load_hulop(path: str | Path, *, strict: bool = False, name: str | None = None) -> FloorPlan:
    """Load a HULOP map into a validated, connected :class:`FloorPlan` (metres).

    ``path`` is a features file (``features.json`` or a ``*.geojson``), a folder holding
    ``features.json`` (``node_map.json`` and ``landmarks.json`` beside it are used when
    present) or a folder holding exactly one ``*.geojson``. ``name`` defaults to the
    folder's name (or the ``.geojson`` file's stem).

    Raises :class:`MapError` (one line: file, item, problem) for malformed input and,
    with ``strict=True``, for the first link, facility or graph part that the default
    mode would drop.
    """
    given = Path(path)
    features_path, folder = _resolve(given)
    if name is None:
        use_folder = given.is_dir() or features_path.name == "features.json"
        name = (folder.resolve().name if use_folder else features_path.stem) or "hulop"
    imp = _Importer(features_path, source=str(path), strict=strict)
    return imp.run(name)


class _Importer(_EnglishKeys, _JapaneseKeys):
    """One load: parse (raising on malformed input), drop, project, build."""

    # ------------------------------------------------------------------ parse
    def run(self, name: str) -> FloorPlan:
        data = _read_json(self.path)
        feats = self._feature_list(data)
        if self._is_japanese(feats):
            self.fmt = "hulop-ja"
            self._parse_ja(feats)
        else:
            self._parse_en(feats)
        if not self.nodes:
            if self.fmt == "hulop-ja":
                where = "the file has no ノード情報 features"
            elif "node_map" in self.files:
                where = "node_map.json beside it is empty and the file has no node features"
            else:
                where = "node_map.json is absent beside it and the file has no node features"
            raise MapError(f"the map has no nodes: {where}", file=self.path, item="nodes")
        return self._build(name)

    def _feature_list(self, data: Any) -> list[dict[str, Any]]:
        if isinstance(data, dict):
            if data.get("type") == "Feature":
                feats: Any = [data]
            elif isinstance(data.get("features"), list):
                feats = data["features"]
            else:
                raise MapError(
                    "not a GeoJSON feature list or FeatureCollection (an object without "
                    "a 'features' list)",
                    file=self.path,
                )
        elif isinstance(data, list):
            feats = data
        else:
            raise MapError(
                "not a GeoJSON feature list or FeatureCollection (a JSON "
                f"{_JSON_TYPES.get(type(data), type(data).__name__)})",
                file=self.path,
            )
        if not feats:
            raise MapError("the feature list is empty", file=self.path, item="features")
        for i, f in enumerate(feats):
            if not isinstance(f, dict):
                raise MapError(
                    "is not a GeoJSON Feature object", file=self.path, item=f"feature #{i}"
                )
            props = f.get("properties")
            if props is None:
                f["properties"] = {}
            elif not isinstance(props, dict):
                raise MapError("properties is not an object", file=self.path, item=f"feature #{i}")
        return feats

    @staticmethod
    def _is_japanese(feats: list[dict[str, Any]]) -> bool:
        for f in feats:
            p = f["properties"]
            if "link_id" in p or "facil_id" in p or "node_id" in p:
                return False
            if "category" in p or "リンクID" in p or "ノードID" in p or "施設ID" in p:
                return True
        return False

    # ------------------------------------------------------------------ build
    def _build(self, name: str) -> FloorPlan:
        nodes = self.nodes
        links = self._check_links()
        keep_nodes, links = self._largest_part(links)
        all_floors = {n.floor for n in nodes.values()}
        kept_floors = {nodes[n].floor for n in keep_nodes}

        # one projection for everything, centred on the mean lon/lat of all nodes
        node_ids = list(nodes)
        lon0 = float(np.mean([nodes[i].lon for i in node_ids]))
        lat0 = float(np.mean([nodes[i].lat for i in node_ids]))
        proj = f"+proj=aeqd +lat_0={lat0:.9f} +lon_0={lon0:.9f} +datum=WGS84 +units=m +no_defs"
        lons: list[float] = [nodes[i].lon for i in node_ids]
        lats: list[float] = [nodes[i].lat for i in node_ids]
        spans: list[tuple[int, int]] = []
        for lk in links:
            a = len(lons)
            for lo, la in lk.lonlat or ():
                lons.append(lo)
                lats.append(la)
            spans.append((a, len(lons)))
        place_at: list[int] = []
        for pl in self.places:
            place_at.append(len(lons))
            lons.append(pl.lon if pl.lon is not None else lon0)
            lats.append(pl.lat if pl.lat is not None else lat0)
        tf = Transformer.from_crs("+proj=longlat +datum=WGS84 +no_defs", proj, always_xy=True)
        xs, ys = tf.transform(np.asarray(lons, dtype=float), np.asarray(lats, dtype=float))
        xy = np.column_stack([np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)])
        if not np.isfinite(xy).all():
            raise MapError(
                "projection to metres failed (coordinates far from the nodes?)",
                file=self.path,
                item="coordinates",
            )
        pts: list[tuple[float, float]] = [(float(x), float(y)) for x, y in xy.tolist()]
        node_xy = dict(zip(node_ids, pts[: len(node_ids)], strict=True))

        plan_nodes = [
            Node(i, node_xy[i][0], node_xy[i][1], nodes[i].floor)
            for i in node_ids
            if i in keep_nodes
        ]
        plan_links = [
            self._link(lk, pts[a:b], node_xy) for lk, (a, b) in zip(links, spans, strict=True)
        ]
        landmarks, obstacles = self._places(pts, place_at, node_xy, all_floors, kept_floors)
        landmarks.extend(self._connector_landmarks(plan_links, node_xy))
        floors = self._floors(plan_nodes, plan_links)

        provenance: dict[str, Any] = {
            "format": self.fmt,
            "source": self.source,
            "files": dict(self.files),
            "projection": proj,
            "centre_lon_lat": [lon0, lat0],
            "frame": "x east, y north, metres",
            "assumptions": self._assumptions(),
            "import_warnings": self.drops.warnings(),
            "dropped": dict(self.drops.counts),
            "dropped_nodes": dict(self.dropped_nodes),
            "skipped": dict(self.skipped),
            "counts": {
                "nodes": len(plan_nodes),
                "links": len(plan_links),
                "landmarks": len(landmarks),
                "obstacles": len(obstacles),
                "floors": len(floors),
            },
        }
        return FloorPlan.create(
            name,
            floors,
            plan_nodes,
            plan_links,
            landmarks=landmarks,
            obstacles=obstacles,
            provenance=provenance,
            source=self.source,
            require_connected=True,
        )

    def _check_links(self) -> list[_RawLink]:
        """Links whose nodes exist, that are no loops, and join floors only if connectors."""
        nodes = self.nodes
        where = "node_map.json" if "node_map" in self.files else "the map"
        seen: set[str] = set()
        out: list[_RawLink] = []
        for lk in self.links:
            item = f"link {lk.id}"
            missing = [n for n in (lk.start, lk.end) if n not in nodes]
            if missing:
                self.drops.add(
                    "link_missing_node",
                    self.path,
                    item,
                    f"refers to node {missing[0]!r}, missing from {where}",
                )
                continue
            if lk.id in seen:
                self.drops.add("duplicate_link", self.path, item, "link id is used twice")
                continue
            if lk.start == lk.end:
                self.drops.add(
                    "loop_link", self.path, item, f"starts and ends at the same node {lk.start!r}"
                )
                continue
            fa, fb = nodes[lk.start].floor, nodes[lk.end].floor
            if fa != fb and lk.kind not in CONNECTOR_KINDS:
                self.drops.add(
                    "link_joins_floors",
                    self.path,
                    item,
                    f"joins floors {fa} and {fb} but is a {lk.kind.value} (route type "
                    f"{lk.route_code}), not an elevator, escalator or stairs",
                )
                continue
            seen.add(lk.id)
            out.append(lk)
        return out

    def _largest_part(self, links: list[_RawLink]) -> tuple[set[str], list[_RawLink]]:
        """Keep the largest connected part of the corridor graph (ties: smallest node id)."""
        g = nx.Graph()
        g.add_edges_from((lk.start, lk.end) for lk in links)
        parts = [set(c) for c in nx.connected_components(g)]
        unlinked = [n for n in self.nodes if n not in g]
        if not parts:
            raise MapError(
                "the map has no usable links between its nodes", file=self.path, item="links"
            )
        ordered = sorted(parts, key=lambda c: (-len(c), min(c)))
        main = ordered[0]
        if self.strict and len(ordered) > 1:
            small = ordered[1]
            raise MapError(
                f"the corridor graph is disconnected: {len(ordered)} parts; node "
                f"{min(small)!r} is in a part of {len(small)} node(s) cut off from the main "
                f"one of {len(main)}",
                file=self.path,
                item="graph",
            )
        for n in unlinked:
            self.drops.add("unlinked_node", self.node_file, f"node {n}", "no link reaches it")
            self.dropped_nodes[n] = "no link reaches it"
        if len(ordered) > 1:
            part_of = {n: k for k, comp in enumerate(ordered) for n in comp}
            per_part: dict[int, int] = defaultdict(int)
            for lk in links:
                per_part[part_of[lk.start]] += 1
            for k, comp in enumerate(ordered[1:], start=1):
                nlinks = per_part[k]
                floors = sorted({self.nodes[n].floor for n in comp})
                self.drops.add(
                    "small_component",
                    self.path,
                    f"graph part of node {min(comp)!r}",
                    f"{len(comp)} node(s) and {nlinks} link(s) on floor(s) "
                    f"{', '.join(map(str, floors))} cut off from the main part of "
                    f"{len(main)} nodes",
                )
                for n in sorted(comp):
                    self.dropped_nodes[n] = (
                        f"it is in a part of {len(comp)} node(s) (of node {min(comp)!r}) cut off "
                        f"from the main part of {len(main)} nodes"
                    )
                self.drops.counts["node_in_small_component"] += len(comp)
                self.drops.counts["link_in_small_component"] += nlinks
        return main, [lk for lk in links if lk.start in main]

    def _link(
        self,
        lk: _RawLink,
        coords: list[tuple[float, float]],
        node_xy: Mapping[str, tuple[float, float]],
    ) -> Link:
        s, e = node_xy[lk.start], node_xy[lk.end]
        if lk.lonlat is None or len(coords) < 2:
            line = [s, e]
        else:
            line = list(coords)
            d_start = math.dist(line[0], s) + math.dist(line[-1], e)
            d_rev = math.dist(line[0], e) + math.dist(line[-1], s)
            if d_rev < d_start:
                line.reverse()
                self.notes["LineString drawn end to start: reversed"] += 1
            line[0], line[-1] = s, e
        geo = sum(math.dist(a, b) for a, b in pairwise(line))
        length = max(lk.distance_m if lk.distance_m is not None else 0.0, geo)
        width = lk.width_m if lk.width_m is not None else DEFAULT_WIDTH_M
        return Link(lk.id, lk.start, lk.end, lk.kind, tuple(line), float(length), float(width))

    def _places(
        self,
        pts: list[tuple[float, float]],
        place_at: list[int],
        node_xy: Mapping[str, tuple[float, float]],
        all_floors: set[int],
        kept_floors: set[int],
    ) -> tuple[list[Landmark], list[Obstacle]]:
        landmarks: list[Landmark] = []
        obstacles: list[Obstacle] = []
        for pl, at in zip(self.places, place_at, strict=True):
            floor = pl.floor
            pos: tuple[float, float] | None = pts[at] if pl.lon is not None else None
            if pl.node is not None and pl.node in self.nodes:
                floor = self.nodes[pl.node].floor
                pos = node_xy[pl.node]
            elif pl.node is not None:
                self.notes["entrance node missing: entrance's own position used"] += 1
            if pos is None:
                self.drops.add(
                    "place_no_position",
                    self.path,
                    pl.item,
                    "has no coordinates and no known entrance node",
                )
                continue
            if floor is None and len(all_floors) == 1:
                floor = next(iter(all_floors))
                self.notes["floor missing on a one-floor map: that floor assumed"] += 1
            if floor is None:
                self.drops.add("place_no_floor", self.path, pl.item, "has no floor")
                continue
            if floor not in all_floors:
                self.drops.add(
                    "place_floor_without_nodes",
                    self.path,
                    pl.item,
                    f"is on floor {floor}, which has no nodes",
                )
                continue
            if floor not in kept_floors:
                self.drops.add(
                    "place_floor_vanished",
                    self.path,
                    pl.item,
                    f"is on floor {floor}, all of whose nodes were dropped",
                )
                continue
            if pl.type is None:
                circle = Point(pos).buffer(OBSTACLE_RADIUS_M, quad_segs=8)
                obstacles.append(Obstacle(pl.id, floor, circle, kind=pl.kind))
            else:
                landmarks.append(Landmark(pl.id, pl.type, pos[0], pos[1], floor, pl.name))
        return landmarks, obstacles

    def _connector_landmarks(
        self, links: list[Link], node_xy: Mapping[str, tuple[float, float]]
    ) -> list[Landmark]:
        """An elevator (escalator, stairs) landmark at each node of such links, once per node."""
        out: list[Landmark] = []
        seen: set[tuple[str, LandmarkType]] = set()
        for lk in links:
            ltype = _KIND_LANDMARK.get(lk.kind)
            if ltype is None:
                continue
            for n in (lk.start, lk.end):
                if (n, ltype) in seen:
                    continue
                seen.add((n, ltype))
                x, y = node_xy[n]
                lid = f"{ltype.value}@{n}"
                if lid in self._place_ids:
                    continue
                out.append(Landmark(lid, ltype, x, y, self.nodes[n].floor, ltype.value))
        if out:
            note = "landmarks added at the nodes of elevator/escalator/stairs links"
            self.notes[note] += len(out)
        return out

    def _floors(self, nodes: list[Node], links: list[Link]) -> list[Floor]:
        """Each node floor; free space = its same-floor links buffered by half their width."""
        floor_of = {n.id: n.floor for n in nodes}
        parts: dict[int, list[tuple[tuple[tuple[float, float], ...], float]]] = defaultdict(list)
        touched: set[str] = set()
        for lk in links:
            fa, fb = floor_of[lk.start], floor_of[lk.end]
            if fa == fb:
                parts[fa].append((lk.coords, lk.width_m))
                touched.update((lk.start, lk.end))
        for n in nodes:
            if n.id not in touched:
                parts[n.floor].append((((n.x, n.y), (n.x, n.y)), CONNECTOR_NODE_GAP_M))
                self.notes[
                    "nodes reached only by floor-changing links: a 3 m disk of free "
                    "space around each"
                ] += 1
        return [
            Floor(level, corridor_space(parts[level]), name=f"floor {level}")
            for level in sorted({n.floor for n in nodes})
        ]

    def _assumptions(self) -> list[str]:
        out = [
            "direction field ignored: links are walkable both ways",
            "free space derived from the corridor links buffered by half their width "
            "(HULOP maps have no wall polygons)",
            "link length = max(map distance, length of the projected centre line)",
            f"obstacle POIs are circles of radius {OBSTACLE_RADIUS_M:g} m",
            "entrance landmarks sit at their entrance node (position and floor) when the "
            "map has it",
        ]
        if self.fmt == "hulop-en":
            out.append(
                "width is HULOP's class code (1 <1 m, 2 1-2 m, 3 2-3 m, 4 >=3 m): "
                + ", ".join(f"{k} -> {v:g} m" for k, v in EN_WIDTH_CODES_M.items())
            )
        else:
            out.append(
                "有効幅員 is a class code (0 <1 m, 1 1-1.5 m, 2 1.5-2 m, 3 >=2 m): "
                + ", ".join(f"{k} -> {v:g} m" for k, v in JA_WIDTH_CODES_M.items())
            )
            out.append(
                "entrance names (出入口の名称) name entrance landmarks; else the facility's 名称"
            )
        for note, n in self.notes.items():
            out.append(f"{note} ({n})")
        return out
