"""The English-key dialect of HULOP MapService maps (``link_id``, ``node_id``,
``facil_id``; nodes in ``node_map.json`` or the feature list; names in
``landmarks.json``), parsed into the importer's state (:mod:`pingnav.building.hulop`)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from pingnav.building.hulop_common import (
    _ENT_KEY,
    _NAV_SUB_TYPES,
    _ROBOT_PREFIXES,
    EN_ROUTE_KINDS,
    EN_WIDTH_CODES_M,
    _code,
    _floor,
    _Guard,
    _ident,
    _ImportState,
    _is_blank,
    _name_type,
    _number,
    _point,
    _position,
    _RawNode,
    _RawPlace,
    _read_json,
    _text,
    _width_m,
)
from pingnav.building.model import (
    LandmarkType,
    LinkKind,
)
from pingnav.errors import MapError


class _EnglishKeys(_ImportState):
    """Parse a map with English keys into the state."""

    def _parse_en(self, feats: list[dict[str, Any]]) -> None:
        node_feats: list[tuple[int, dict[str, Any]]] = []
        for i, f in enumerate(feats):
            p = f["properties"]
            if "link_id" in p or "start_id" in p or "end_id" in p:
                item = f"link {_ident(p.get('link_id')) or _ident(f.get('_id')) or f'#{i}'}"
                with _Guard(self.path, item):
                    self._en_link(f, item)
            elif "facil_id" in p:
                item = f"facility {_ident(p.get('facil_id')) or f'#{i}'}"
                with _Guard(self.path, item):
                    self._en_facility(f, item)
            elif "node_id" in p:
                node_feats.append((i, f))
            elif "hulop_area_id" in p:
                self.skipped["area"] += 1
            else:
                self.drops.add(
                    "unknown_feature",
                    self.path,
                    f"feature #{i}",
                    "is neither a link, a facility nor a node of HULOP",
                )
        node_map = self.folder / "node_map.json"
        if node_map.is_file():
            self.files["node_map"] = str(node_map)
            self.node_file = node_map
            self._en_node_map(node_map)
        for i, f in node_feats:
            item = f"node {_ident(f['properties'].get('node_id')) or f'#{i}'}"
            with _Guard(self.path, item):
                self._en_node(f, self.path, item)
        if any(pl.type is not None and not pl.name and pl.id for pl in self.places):
            self._en_landmark_names()

    def _en_node_map(self, p: Path) -> None:
        data = _read_json(p)
        if isinstance(data, dict) and isinstance(data.get("features"), list):
            entries: Iterable[tuple[str | None, Any]] = ((None, f) for f in data["features"])
        elif isinstance(data, dict):
            entries = data.items()
        elif isinstance(data, list):
            entries = ((None, f) for f in data)
        else:
            raise MapError("not a node id -> Point feature map", file=p)
        for key, feat in entries:
            item = f"node {key}" if key is not None else "node"
            if not isinstance(feat, dict):
                raise MapError("is not a GeoJSON Point feature", file=p, item=item)
            props = feat.get("properties")
            if props is None:
                feat["properties"] = {}
            elif not isinstance(props, dict):
                raise MapError("properties is not an object", file=p, item=item)
            if key is None:
                item = f"node {_ident(feat['properties'].get('node_id'))}"
            with _Guard(p, item):
                self._en_node(feat, p, item, key)

    def _en_node(self, feat: dict[str, Any], file: Path, item: str, key: str | None = None) -> None:
        props = feat["properties"]
        nid = _ident(props.get("node_id")) or key or _ident(feat.get("_id"))
        if nid is None:
            raise MapError("node has no node_id", file=file, item=item)
        if nid in self.nodes:
            return  # node_map.json wins over node features of features.json
        pos = _point(feat, file, item)
        if pos is None:
            raise MapError("node has no coordinates", file=file, item=item)
        if _is_blank(props.get("floor")):
            raise MapError("node has no floor", file=file, item=item)
        self.nodes[nid] = _RawNode(nid, pos[0], pos[1], _floor(props["floor"], file, item))

    def _en_link(self, feat: dict[str, Any], item: str) -> None:
        p = feat["properties"]
        lid = _ident(p.get("link_id")) or _ident(feat.get("_id"))
        if lid is None:
            raise MapError("link has no link_id", file=self.path, item=item)
        start, end = _ident(p.get("start_id")), _ident(p.get("end_id"))
        if start is None or end is None:
            missing = "start_id" if start is None else "end_id"
            raise MapError(f"link has no {missing}", file=self.path, item=item)
        route = _code(p.get("route_type"), self.path, item, "route_type", 99)
        kind = EN_ROUTE_KINDS.get(route, LinkKind.WALKWAY)
        if route == 99 or route not in EN_ROUTE_KINDS:
            self.notes[f"route_type {route} (unknown): walkway assumed"] += 1
        width_code = _code(p.get("width"), self.path, item, "width", 99)
        width = _width_m(width_code, EN_WIDTH_CODES_M)
        if width is not None and width_code not in EN_WIDTH_CODES_M:
            self.notes["width not a HULOP class code: taken as metres"] += 1
        distance = (
            None
            if _is_blank(p.get("distance"))
            else _number(p["distance"], self.path, item, "distance")
        )
        self._add_link(feat, lid, start, end, kind, route, distance, width, item)

    def _en_facility(self, feat: dict[str, Any], item: str) -> None:
        p = feat["properties"]
        fid = _ident(p.get("facil_id")) or _ident(feat.get("_id"))
        if fid is None:
            raise MapError("facility has no facil_id", file=self.path, item=item)
        sub = _text(p, "hulop_sub_category")
        if sub.startswith(_ROBOT_PREFIXES):
            self.skipped[f"robot-only POI {sub}"] += 1
            return
        pos = _point(feat, self.path, item)
        height = (
            None
            if _is_blank(p.get("hulop_height"))
            else _floor(p["hulop_height"], self.path, item, "hulop_height")
        )
        name = _text(p, "name_en", "name_ja", "name")
        lon, lat = pos if pos is not None else (None, None)
        if sub == "_nav_obstacle_":
            if pos is None:
                raise MapError("obstacle has no coordinates", file=self.path, item=item)
            kind = _text(p, "hulop_minor_category") or "obstacle"
            self._add_place(_RawPlace(fid, f"obstacle {fid}", None, lon, lat, height, kind=kind))
            return
        if sub.startswith("_nav_"):
            ltype = next((t for pre, t in _NAV_SUB_TYPES if sub.startswith(pre)), None)
            if ltype is None:
                ltype = LandmarkType.POINT_OF_INTEREST
                self.notes[f"POI category {sub}: point of interest assumed"] += 1
            if pos is None:
                raise MapError("POI has no coordinates", file=self.path, item=item)
            self._add_place(_RawPlace(fid, item, ltype, lon, lat, height, name=name))
            return
        if not name:
            building, address = _text(p, "hulop_building"), _text(p, "address")
            name = " ".join(s for s in (building, address) if s)
        restroom = _code(p.get("facil_type"), self.path, item, "facil_type", 99) == 10
        default = LandmarkType.RESTROOM if restroom else LandmarkType.ENTRANCE
        ents = sorted(
            {
                int(m.group(1))
                for k in p
                if k.startswith("ent") and (m := _ENT_KEY.fullmatch(k)) and not _is_blank(p[k])
            }
        )
        for n in ents:
            ent_item = f"{item} entrance {n}"
            node = _ident(p.get(f"ent{n}_node"))
            elon = elat = None
            if not _is_blank(p.get(f"ent{n}_lon")) and not _is_blank(p.get(f"ent{n}_lat")):
                elon, elat = _position(
                    [
                        _number(p[f"ent{n}_lon"], self.path, ent_item, "ent_lon"),
                        _number(p[f"ent{n}_lat"], self.path, ent_item, "ent_lat"),
                    ],
                    self.path,
                    ent_item,
                )
            elif pos is not None:
                elon, elat = pos
            efl = height
            if not _is_blank(p.get(f"ent{n}_fl")):
                efl = _floor(p[f"ent{n}_fl"], self.path, ent_item, f"ent{n}_fl")
            ename = name or _text(p, f"ent{n}_n_en", f"ent{n}_n")
            lid = fid if n == ents[0] else f"{fid}#{n}"
            self._add_place(
                _RawPlace(
                    lid,
                    ent_item,
                    _name_type(ename, default),
                    elon,
                    elat,
                    efl,
                    node=node,
                    name=ename,
                )
            )
        if ents:
            return
        if not name and not restroom:
            self.skipped["unnamed facility without entrance"] += 1
            return
        if pos is None:
            raise MapError("facility has no coordinates", file=self.path, item=item)
        ptype = LandmarkType.RESTROOM if restroom else LandmarkType.POINT_OF_INTEREST
        self._add_place(_RawPlace(fid, item, _name_type(name, ptype), lon, lat, height, name=name))

    def _en_landmark_names(self) -> None:
        """Fill names the features leave empty from ``landmarks.json`` (by facility, node)."""
        p = self.folder / "landmarks.json"
        if not p.is_file():
            return
        data = _read_json(p)
        entries = data.get("landmarks") if isinstance(data, dict) else data
        if not isinstance(entries, list):
            raise MapError("not a {'landmarks': [...]} list", file=p)
        self.files["landmarks"] = str(p)
        names: dict[tuple[str, str], str] = {}
        for e in entries:
            if not isinstance(e, dict):
                continue
            nm = e.get("name")
            props = e.get("properties")
            node = _ident(e.get("node"))
            if isinstance(nm, str) and nm.strip() and isinstance(props, dict) and node:
                fid = _ident(props.get("facil_id"))
                if fid:
                    names[(fid, node)] = nm.strip()
        used = 0
        for pl in self.places:
            if pl.type is not None and not pl.name and pl.node:
                base = pl.id.split("#", 1)[0]
                nm = names.get((base, pl.node))
                if nm:
                    pl.name = nm
                    used += 1
        if used:
            self.notes["landmark names taken from landmarks.json"] += used
