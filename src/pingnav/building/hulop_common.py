"""What both dialects of the HULOP importer (:mod:`pingnav.building.hulop`) share: the
code tables, reading files, checking values, the raw items parsed from a map, the record
of drops, and the importer's state with the two ways of adding a link and a place."""

from __future__ import annotations

import json
import math
import re
from collections import defaultdict
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

from pingnav.building.model import (
    DEFAULT_WIDTH_M,
    LandmarkType,
    LinkKind,
)
from pingnav.errors import MapError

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


class _ImportState:
    """The state of one load, filled by the dialect parsers and read by the builder."""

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

    def _add_place(self, pl: _RawPlace) -> None:
        base, n = pl.id, 2
        while pl.id in self._place_ids:
            pl.id = f"{base}#{n}"
            n += 1
        self._place_ids.add(pl.id)
        self.places.append(pl)
