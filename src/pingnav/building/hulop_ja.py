"""The Japanese-key dialect of HULOP maps (the open-data format: ``category`` of
ノード情報, リンクの情報, 出入口情報 and facilities), parsed into the importer's state
(:mod:`pingnav.building.hulop`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pingnav.building.hulop_common import (
    _JA_CATEGORIES,
    _JA_ENTRANCE,
    _JA_LINK,
    _JA_NODE,
    _JA_TOILET,
    JA_ROUTE_KINDS,
    JA_WIDTH_CODES_M,
    UNKNOWN_CODES,
    _code,
    _floor,
    _Guard,
    _ident,
    _ImportState,
    _is_blank,
    _name_type,
    _number,
    _point,
    _RawNode,
    _RawPlace,
    _text,
    _width_m,
)
from pingnav.building.model import (
    LandmarkType,
    LinkKind,
)
from pingnav.errors import MapError


class _JapaneseKeys(_ImportState):
    """Parse a map with Japanese keys into the state."""

    def _parse_ja(self, feats: list[dict[str, Any]]) -> None:
        facilities: dict[str, tuple[str, dict[str, Any], str]] = {}
        entrances: list[tuple[dict[str, Any], str]] = []
        for i, f in enumerate(feats):
            p = f["properties"]
            cat = p.get("category")
            if _is_blank(cat):
                if "hulop_area_id" in p:
                    self.skipped["area"] += 1
                    continue
                cat = (
                    _JA_LINK
                    if "リンクID" in p
                    else _JA_NODE
                    if "ノードID" in p
                    else "公共施設の情報"
                    if "施設ID" in p
                    else _JA_ENTRANCE
                    if "出入口ID" in p
                    else None
                )
                if cat is None:
                    raise MapError(
                        "feature has no category (and no HULOP id key)",
                        file=self.path,
                        item=f"feature #{i}",
                    )
            if not isinstance(cat, str) or cat not in _JA_CATEGORIES:
                raise MapError(
                    f"unknown feature category {cat!r} "
                    f"(known: {', '.join(sorted(_JA_CATEGORIES))})",
                    file=self.path,
                    item=f"feature #{i}",
                )
            if cat == _JA_NODE:
                item = f"node {_ident(p.get('ノードID')) or f'#{i}'}"
                with _Guard(self.path, item):
                    self._ja_node(f, item)
            elif cat == _JA_LINK:
                item = f"link {_ident(p.get('リンクID')) or f'#{i}'}"
                with _Guard(self.path, item):
                    self._ja_link(f, item)
            elif cat == _JA_ENTRANCE:
                entrances.append((f, f"entrance {_ident(p.get('出入口ID')) or f'#{i}'}"))
            else:
                fid = _ident(p.get("施設ID"))
                item = f"facility {fid or f'#{i}'}"
                if fid is None:
                    raise MapError("facility has no 施設ID", file=self.path, item=item)
                facilities[fid] = (cat, f, item)
        with_entrance: set[str] = set()
        for f, item in entrances:
            with _Guard(self.path, item):
                self._ja_entrance(f, item, facilities, with_entrance)
        for fid, (cat, f, item) in facilities.items():
            if fid not in with_entrance:
                with _Guard(self.path, item):
                    self._ja_facility(fid, cat, f, item)

    def _ja_node(self, feat: dict[str, Any], item: str) -> None:
        p = feat["properties"]
        nid = _ident(p.get("ノードID"))
        if nid is None:
            raise MapError("node has no ノードID", file=self.path, item=item)
        pos = _point(feat, self.path, item)
        if pos is None:
            raise MapError("node has no Point geometry", file=self.path, item=item)
        if _is_blank(p.get("高さ")):
            raise MapError("node has no 高さ (floor)", file=self.path, item=item)
        fl = _floor(p["高さ"], self.path, item, "高さ (floor)")
        if nid in self.nodes:
            self.drops.add("duplicate_node", self.path, item, "node id is defined twice")
            return
        self.nodes[nid] = _RawNode(nid, pos[0], pos[1], fl)

    def _ja_link(self, feat: dict[str, Any], item: str) -> None:
        p = feat["properties"]
        lid = _ident(p.get("リンクID"))
        if lid is None:
            raise MapError("link has no リンクID", file=self.path, item=item)
        start, end = _ident(p.get("起点ノードID")), _ident(p.get("終点ノードID"))
        if start is None or end is None:
            missing = "起点ノードID (start)" if start is None else "終点ノードID (end)"
            raise MapError(f"link has no {missing}", file=self.path, item=item)
        route = _code(p.get("経路の種類"), self.path, item, "経路の種類 (route type)", 99)
        kind = JA_ROUTE_KINDS.get(route, LinkKind.WALKWAY)
        if route in UNKNOWN_CODES:
            self.notes[f"経路の種類 {route} (unknown): walkway assumed"] += 1
        wcode = _code(p.get("有効幅員"), self.path, item, "有効幅員 (width)", 99)
        width = _width_m(wcode, JA_WIDTH_CODES_M)
        if width is not None and wcode not in JA_WIDTH_CODES_M:
            self.notes["有効幅員 not a class code: taken as metres"] += 1
        distance = (
            None
            if _is_blank(p.get("リンク延長"))
            else _number(p["リンク延長"], self.path, item, "リンク延長 (distance)")
        )
        self._add_link(feat, lid, start, end, kind, route, distance, width, item)

    def _ja_entrance(
        self,
        feat: dict[str, Any],
        item: str,
        facilities: Mapping[str, tuple[str, dict[str, Any], str]],
        with_entrance: set[str],
    ) -> None:
        p = feat["properties"]
        eid = _ident(p.get("出入口ID"))
        if eid is None:
            raise MapError("entrance has no 出入口ID", file=self.path, item=item)
        node = _ident(p.get("対応ノードID"))
        fid = _ident(p.get("対応施設ID"))
        fac = facilities.get(fid) if fid else None
        fprops: Mapping[str, Any] = fac[1]["properties"] if fac else {}
        if fid:
            with_entrance.add(fid)
        fac_name = _text(fprops, "名称:en", "名称", "名称:ja")
        ename = _text(p, "出入口の名称:en", "出入口の名称", "出入口の名称:ja") or fac_name
        restroom = fac is not None and fac[0] == _JA_TOILET
        default = LandmarkType.RESTROOM if restroom else LandmarkType.ENTRANCE
        pos = _point(feat, self.path, item)
        fl = (
            None
            if _is_blank(fprops.get("階層"))
            else _floor(fprops["階層"], self.path, item, "階層 (floor)")
        )
        lon, lat = pos if pos is not None else (None, None)
        self._add_place(
            _RawPlace(eid, item, _name_type(ename, default), lon, lat, fl, node=node, name=ename)
        )

    def _ja_facility(self, fid: str, cat: str, feat: dict[str, Any], item: str) -> None:
        p = feat["properties"]
        name = _text(p, "名称:en", "名称", "名称:ja")
        restroom = cat == _JA_TOILET
        if not name and not restroom:
            self.skipped["unnamed facility without entrance"] += 1
            return
        pos = _point(feat, self.path, item)
        if pos is None:
            raise MapError("facility has no Point geometry", file=self.path, item=item)
        fl = (
            None if _is_blank(p.get("階層")) else _floor(p["階層"], self.path, item, "階層 (floor)")
        )
        ptype = LandmarkType.RESTROOM if restroom else LandmarkType.POINT_OF_INTEREST
        self._add_place(
            _RawPlace(fid, item, _name_type(name, ptype), pos[0], pos[1], fl, name=name)
        )
