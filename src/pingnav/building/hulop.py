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

import json
import math
import re
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path
from types import TracebackType
from typing import Any

import networkx as nx
import numpy as np
from pyproj import Transformer
from shapely.geometry import Point

from pingnav.building.model import (
    CONNECTOR_KINDS,
    DEFAULT_WIDTH_M,
    Floor,
    FloorPlan,
    Landmark,
    LandmarkType,
    Link,
    LinkKind,
    Node,
    Obstacle,
    corridor_space,
)
from pingnav.errors import MapError

__all__ = [
    "EN_ROUTE_KINDS",
    "EN_WIDTH_CODES_M",
    "JA_ROUTE_KINDS",
    "JA_WIDTH_CODES_M",
    "OBSTACLE_RADIUS_M",
    "is_hulop_file",
    "load_hulop",
]

# --------------------------------------------------------------------------- tables

EN_ROUTE_KINDS: dict[int, LinkKind] = {
    1: LinkKind.WALKWAY,  # 歩道 / walkway
    2: LinkKind.WALKWAY,  # 動く歩道 / moving walkway
    3: LinkKind.WALKWAY,  # 踏切 / railroad crossing
    4: LinkKind.ELEVATOR,
    5: LinkKind.ESCALATOR,
    6: LinkKind.STAIRS,
    7: LinkKind.RAMP,  # スロープ / slope
    99: LinkKind.WALKWAY,  # unknown
}
"""``route_type`` of the English-key form -> link kind (unlisted codes: walkway)."""

JA_ROUTE_KINDS: dict[int, LinkKind] = {
    10: LinkKind.ELEVATOR,  # エレベーター
    11: LinkKind.ESCALATOR,  # エスカレーター
    12: LinkKind.STAIRS,  # 階段
    13: LinkKind.RAMP,  # スロープ
}
"""``経路の種類`` of the Japanese-key form -> link kind; every other code (1-9 sidewalks,
pedestrian roads, crossings, moving walkways, 8 indoor passage, 99 unknown) is a walkway."""

EN_WIDTH_CODES_M: dict[int, float] = {1: 0.9, 2: 1.5, 3: 2.5, 4: 3.5}
"""``width`` of the English-key form is a class code, not metres (HULOP 2018: 1 under
1.0 m, 2 1.0-2.0 m, 3 2.0-3.0 m, 4 3.0 m or more, 99 unknown): a width in metres is
assumed inside each class. Other positive values below 99 are taken as metres."""

JA_WIDTH_CODES_M: dict[int, float] = {0: 0.9, 1: 1.25, 2: 1.75, 3: 2.5}
"""``有効幅員`` of the Japanese-key form (H22: 0 under 1.0 m, 1 1.0-1.5 m, 2 1.5-2.0 m,
3 2.0 m or more, 9/99 unknown), as metres."""

UNKNOWN_CODES = frozenset({9, 99})

OBSTACLE_RADIUS_M = 0.3
"""Radius of the circle an ``_nav_obstacle_`` point becomes, in metres."""

CONNECTOR_NODE_GAP_M = DEFAULT_WIDTH_M
"""Diameter (m) of the free-space disk given to a node that only floor-changing links reach."""

_JA_NODE = "ノード情報"
_JA_LINK = "リンクの情報"
_JA_ENTRANCE = "出入口情報"
_JA_TOILET = "公共用トイレの情報"
_JA_FACILITIES = frozenset({"公共施設の情報", _JA_TOILET, "病院の情報", "指定避難場所の情報"})
_JA_CATEGORIES = frozenset({_JA_NODE, _JA_LINK, _JA_ENTRANCE, *_JA_FACILITIES})

_NAV_SUB_TYPES: tuple[tuple[str, LandmarkType], ...] = (
    ("_nav_info_", LandmarkType.INFORMATION),
    ("_nav_door_", LandmarkType.DOOR),
    ("_nav_corner_", LandmarkType.CORNER),
    ("_nav_elevator_", LandmarkType.ELEVATOR),
    ("_nav_escalator_", LandmarkType.ESCALATOR),
    ("_nav_stair", LandmarkType.STAIRS),
    ("_nav_steps_", LandmarkType.STAIRS),
    ("_nav_slope_", LandmarkType.RAMP),
    ("_nav_ramp_", LandmarkType.RAMP),
    ("_nav_pillar_", LandmarkType.PILLAR),
    ("_nav_braille_", LandmarkType.TACTILE_PAVING),
)
"""``hulop_sub_category`` prefix -> landmark type (``_nav_obstacle_`` becomes an obstacle;
other ``_nav_*`` categories a point of interest)."""

_ROBOT_PREFIXES = ("_cabot_", "_robot_")
"""Sub-categories meant for the CaBot robot only (speed limits, ...): skipped."""

_NAME_TYPES: tuple[tuple[re.Pattern[str], LandmarkType], ...] = (
    (re.compile(r"\b(elevators?|lifts?)\b", re.I), LandmarkType.ELEVATOR),
    (re.compile(r"\bescalators?\b", re.I), LandmarkType.ESCALATOR),
    (re.compile(r"\b(stairs?|stairway|stairwell|staircase)\b", re.I), LandmarkType.STAIRS),
    (
        re.compile(r"\b(rest ?rooms?|toilets?|bathrooms?|washrooms?|lavatory)\b", re.I),
        LandmarkType.RESTROOM,
    ),
)
"""Facility names that tell what an entrance or point of interest really is."""

_KIND_LANDMARK: dict[LinkKind, LandmarkType] = {
    LinkKind.ELEVATOR: LandmarkType.ELEVATOR,
    LinkKind.ESCALATOR: LandmarkType.ESCALATOR,
    LinkKind.STAIRS: LandmarkType.STAIRS,
}

_ENT_KEY = re.compile(r"ent(\d+)_(?:node|lat|lon)")
"""Keys of a facility's entrances (``ent1_node``, ``ent2_lat``, ...)."""

_SNIFF_BYTES = 256 * 1024
_SNIFF_KEYS = (
    '"link_id"',
    '"start_id"',
    '"route_type"',
    '"facil_id"',
    '"リンクID"',
    '"ノードID"',
    '"施設ID"',
    '"出入口ID"',
)
_JSON_TYPES: dict[type, str] = {
    str: "string",
    int: "number",
    float: "number",
    bool: "boolean",
    type(None): "null",
}
_MAX_LISTED = 10
"""Drops of one kind listed one per warning line; beyond, one summary line."""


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


# --------------------------------------------------------------------------- files


def _resolve(p: Path) -> tuple[Path, Path]:
    """The features file to read and the folder it sits in."""
    if p.is_dir():
        feats = p / "features.json"
        if feats.is_file():
            return feats, p
        geo = sorted(q for q in p.glob("*.geojson") if q.is_file())
        if len(geo) == 1:
            return geo[0], p
        if geo:
            raise MapError(
                f"folder holds {len(geo)} .geojson files ({', '.join(q.name for q in geo[:4])}"
                f"{', ...' if len(geo) > 4 else ''}) and no features.json: name one of them",
                file=p,
            )
        raise MapError("folder holds neither features.json nor a .geojson file", file=p)
    if not p.exists():
        raise MapError("no such file or folder", file=p)
    return p, p.parent


def _read_json(p: Path) -> Any:
    """Parse a JSON file; any failure is a one-line :class:`MapError` naming ``p``."""
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise MapError(f"not UTF-8 text (byte {e.start})", file=p) from None
    except OSError as e:
        raise MapError(f"cannot read: {e.strerror or e}", file=p) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise MapError(
            f"not valid JSON: {e.msg} at line {e.lineno} column {e.colno}", file=p
        ) from None
    except RecursionError:
        raise MapError("not valid JSON: nested too deeply", file=p) from None


def _sniff(p: Path) -> bool:
    with p.open("rb") as fh:
        head = fh.read(_SNIFF_BYTES)
    text = head.decode("utf-8", errors="ignore").lstrip("\ufeff \t\r\n")
    if not text or text[0] not in "[{":
        return False
    low = text.lower()
    for key in _SNIFF_KEYS:
        if key in text or _ascii_json(key.strip('"')) in low:
            return True
    if '"category"' in text:
        for cat in _JA_CATEGORIES:
            if cat in text or _ascii_json(cat) in low:
                return True
    return False


def _ascii_json(s: str) -> str:
    """``s`` as an ASCII-escaped JSON string would spell it (lower-case hex)."""
    return json.dumps(s, ensure_ascii=True).lower()


# --------------------------------------------------------------------------- values


def _is_blank(v: Any) -> bool:
    return v is None or (isinstance(v, str) and not v.strip())


def _number(v: Any, file: Path, item: str, what: str) -> float:
    """A finite number from a JSON number or a numeric string."""
    if isinstance(v, bool):
        raise MapError(f"{what} {v!r} is not a number", file=file, item=item)
    if isinstance(v, (int, float)):
        x = float(v)
    elif isinstance(v, str):
        try:
            x = float(v.strip())
        except ValueError:
            raise MapError(f"{what} {v!r} is not a number", file=file, item=item) from None
    else:
        raise MapError(f"{what} {v!r} is not a number", file=file, item=item)
    if not math.isfinite(x):
        raise MapError(f"{what} {v!r} is not a finite number", file=file, item=item)
    return x


def _floor(v: Any, file: Path, item: str, what: str = "floor") -> int:
    x = _number(v, file, item, what)
    if x != round(x):
        raise MapError(f"{what} {v!r} is not a whole floor number", file=file, item=item)
    return round(x)


def _code(v: Any, file: Path, item: str, what: str, default: int) -> int:
    if _is_blank(v):
        return default
    x = _number(v, file, item, what)
    if x != round(x):
        raise MapError(f"{what} {v!r} is not a whole code number", file=file, item=item)
    return round(x)


def _ident(v: Any) -> str | None:
    """An id as a string (whole numbers allowed), or None when absent/blank."""
    if isinstance(v, str):
        return v.strip() or None
    if isinstance(v, int) and not isinstance(v, bool):
        return str(v)
    return None


def _text(props: Mapping[str, Any], *keys: str) -> str:
    """The first non-blank string among ``props[key]``."""
    for k in keys:
        v = props.get(k)
        if isinstance(v, str) and v.strip():
            return v.strip()
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return str(v)
    return ""


def _position(v: Any, file: Path, item: str) -> tuple[float, float]:
    """A GeoJSON position ``[lon, lat, (z)]`` (degrees) as two finite floats."""
    if type(v) is list and len(v) >= 2:  # fast path: plain JSON floats in range
        lon, lat = v[0], v[1]
        if (
            type(lon) is float
            and type(lat) is float
            and -180.0 <= lon <= 180.0
            and -90.0 <= lat <= 90.0
        ):
            return lon, lat
    if not isinstance(v, (list, tuple)) or len(v) < 2:
        raise MapError(f"coordinates {_short(v)} are not a [lon, lat] pair", file=file, item=item)
    lon, lat = v[0], v[1]
    for c in (lon, lat):
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c):
            raise MapError(f"coordinates {_short(v)} are not numbers", file=file, item=item)
    if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
        raise MapError(
            f"coordinates {_short(v)} are not longitude/latitude in degrees", file=file, item=item
        )
    return float(lon), float(lat)


def _short(v: Any, n: int = 60) -> str:
    s = json.dumps(v, ensure_ascii=False) if not isinstance(v, str) else repr(v)
    return s if len(s) <= n else s[: n - 3] + "..."


def _geometry(feat: Mapping[str, Any], file: Path, item: str) -> tuple[str, Any] | None:
    g = feat.get("geometry")
    if g is None:
        return None
    if not isinstance(g, dict):
        raise MapError("geometry is not an object", file=file, item=item)
    gtype = g.get("type")
    if not isinstance(gtype, str):
        raise MapError("geometry has no type", file=file, item=item)
    return gtype, g.get("coordinates")


def _point(feat: Mapping[str, Any], file: Path, item: str) -> tuple[float, float] | None:
    """The lon/lat of a Point feature (or of its ``lon``/``lat`` properties), or None."""
    geo = _geometry(feat, file, item)
    if geo is not None:
        gtype, coords = geo
        if gtype != "Point":
            raise MapError(f"geometry is a {gtype}, not a Point", file=file, item=item)
        return _position(coords, file, item)
    props = feat.get("properties") or {}
    if "lon" in props and "lat" in props:
        return _position([props["lon"], props["lat"]], file, item)
    return None


def _width_m(code: int | None, table: Mapping[int, float]) -> float | None:
    """Width in metres from a width code (None: unknown)."""
    if code is None or code in UNKNOWN_CODES or (code <= 0 and code not in table):
        return None
    if code in table:
        return table[code]
    if code < 99:
        return float(code)
    return None


def _name_type(name: str, default: LandmarkType) -> LandmarkType:
    for pattern, t in _NAME_TYPES:
        if pattern.search(name):
            return t
    return default


# --------------------------------------------------------------------------- raw items


@dataclass
class _RawNode:
    id: str
    lon: float
    lat: float
    floor: int


@dataclass
class _RawLink:
    id: str
    start: str
    end: str
    kind: LinkKind
    route_code: int
    lonlat: list[tuple[float, float]] | None
    """Centre line (LineString), or None for a zero-length Point link."""
    distance_m: float | None
    width_m: float | None
    """None when the map does not know it."""


@dataclass
class _RawPlace:
    """A landmark or obstacle before projection."""

    id: str
    item: str
    type: LandmarkType | None
    """None for an obstacle."""
    lon: float | None
    lat: float | None
    floor: int | None
    node: str | None = None
    """The entrance node: position and floor are taken from it when the map has it."""
    name: str = ""
    kind: str = "obstacle"


class _Guard:
    """Context of one feature's parser: unexpected shapes (a list where a number was
    due, ...) become a one-line :class:`MapError` naming the file and the feature."""

    __slots__ = ("file", "item")

    def __init__(self, file: Path, item: str) -> None:
        self.file = file
        self.item = item

    def __enter__(self) -> None:
        return None

    def __exit__(
        self,
        et: type[BaseException] | None,
        e: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if isinstance(e, (KeyError, ValueError, TypeError, AttributeError, IndexError)):
            raise MapError(
                f"malformed feature ({type(e).__name__}: {e})", file=self.file, item=self.item
            ) from None


@dataclass
class _Drops:
    """Everything dropped (or, in strict mode, the first problem raised)."""

    strict: bool
    items: dict[str, list[str]] = field(default_factory=lambda: defaultdict(list))
    counts: dict[str, int] = field(default_factory=lambda: defaultdict(int))

    def add(self, kind: str, file: Path, item: str, problem: str) -> None:
        if self.strict:
            raise MapError(problem, file=file, item=item)
        self.counts[kind] += 1
        self.items[kind].append(f"{item}: {problem}")

    def warnings(self) -> list[str]:
        out: list[str] = []
        for kind, lines in self.items.items():
            out.extend(f"dropped {line}" for line in lines[:_MAX_LISTED])
            if len(lines) > _MAX_LISTED:
                out.append(f"... and {len(lines) - _MAX_LISTED} more dropped ({kind})")
        return out


class _Importer:
    """One load: parse (raising on malformed input), drop, project, build."""

    def __init__(self, features_path: Path, *, source: str, strict: bool):
        self.path = features_path
        self.folder = features_path.parent
        self.source = source
        self.strict = strict
        self.drops = _Drops(strict)
        self.dropped_nodes: dict[str, str] = {}
        """Node id -> why the import dropped it (for route messages)."""
        self.fmt = "hulop-en"
        self.nodes: dict[str, _RawNode] = {}
        self.node_file: Path = features_path
        self.links: list[_RawLink] = []
        self.places: list[_RawPlace] = []
        self.skipped: dict[str, int] = defaultdict(int)
        self.notes: dict[str, int] = defaultdict(int)
        """Counts behind the assumptions list."""
        self.files: dict[str, str] = {"features": str(features_path)}
        self._place_ids: set[str] = set()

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

    # ---------------------------------------------------------------- English keys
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

    def _add_link(
        self,
        feat: dict[str, Any],
        lid: str,
        start: str,
        end: str,
        kind: LinkKind,
        route: int,
        distance: float | None,
        width: float | None,
        item: str,
    ) -> None:
        if distance is not None and distance < 0:
            raise MapError(f"distance {distance} is negative", file=self.path, item=item)
        geo = _geometry(feat, self.path, item)
        lonlat: list[tuple[float, float]] | None
        if geo is None or geo[0] == "Point":
            lonlat = None
            if geo is not None:
                _position(geo[1], self.path, item)  # still must be a valid position
            self.notes["Point (zero-length) links: centre line drawn between their nodes"] += 1
        elif geo[0] == "LineString":
            coords = geo[1]
            if not isinstance(coords, list) or len(coords) < 2:
                raise MapError("LineString needs at least two positions", file=self.path, item=item)
            lonlat = [_position(c, self.path, item) for c in coords]
        else:
            raise MapError(
                f"link geometry is a {geo[0]}, not a LineString or a Point",
                file=self.path,
                item=item,
            )
        if distance is None:
            self.notes["link distance missing: geometric length used"] += 1
        if width is None:
            self.notes[f"link width unknown: {DEFAULT_WIDTH_M:g} m assumed"] += 1
        self.links.append(_RawLink(lid, start, end, kind, route, lonlat, distance, width))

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

    # ---------------------------------------------------------------- Japanese keys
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

    def _add_place(self, pl: _RawPlace) -> None:
        base, n = pl.id, 2
        while pl.id in self._place_ids:
            pl.id = f"{base}#{n}"
            n += 1
        self._place_ids.add(pl.id)
        self.places.append(pl)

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
