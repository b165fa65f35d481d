"""Occupancy grids in ROS ``map_server`` form (a yaml beside a PGM/PNG image) as a
:class:`~pingnav.building.model.FloorPlan`, with the corridor graph extracted from the
free space automatically.

The yaml names ``image`` (relative to the yaml), ``resolution`` (metres per pixel),
``origin`` ``[x, y, yaw]`` (metres, metres, radians: the pose of the lower-left corner of
the image), ``negate`` (0/1), ``occupied_thresh`` and ``free_thresh`` (occupancy
probabilities, 0-1) and optionally ``mode`` (``trinary``, the default, ``scale`` or
``raw``). A pixel's occupancy is ``p = (255 - value) / 255`` (``value / 255`` when
``negate`` is 1): ``p > occupied_thresh`` is occupied, ``p < free_thresh`` is free and
anything else is unknown. Unknown is never free.

Image row 0 is the top of the map. Pixel ``(row, col)`` of an ``H``-row image has its
centre at ``u = (col + 0.5) * res``, ``v = (H - row - 0.5) * res`` metres from the lower-left
corner, and at ``origin_xy + R(yaw) @ (u, v)`` in the map frame.

Pipeline (:func:`load_occupancy_grid`): read the masks (:func:`read_map_yaml`,
:func:`read_grid`); coarsen images larger than ``max_side_px`` (:func:`coarsen_mask`);
remove free specks and fill pinholes (:func:`clean_free_mask`); trace the free space
outline (:func:`free_space_polygons`); skeletonize the free space kept ``clearance_m``
from walls into the corridor graph (:func:`skeleton_graph`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import yaml
from numpy.typing import NDArray
from PIL import Image, UnidentifiedImageError
from scipy import ndimage
from shapely.geometry import LineString, MultiPolygon, Polygon
from skimage.measure import find_contours
from skimage.morphology import skeletonize

from pingnav.building.model import Floor, FloorPlan, Link, LinkKind, Node, as_multipolygon
from pingnav.errors import MapError, PingnavError

BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]

MODES = ("trinary", "scale", "raw")
"""The ``mode`` values of map_server."""

DEFAULT_OCCUPIED_THRESH = 0.65
"""map_server's usual ``occupied_thresh``, used (and recorded) when the yaml omits it."""
DEFAULT_FREE_THRESH = 0.196
"""map_server's usual ``free_thresh``, used (and recorded) when the yaml omits it."""

MIN_FREE_AREA_M2 = 1.0
"""Free patches smaller than this (square metres) are scan noise and are removed."""
MAX_HOLE_AREA_M2 = 0.05
"""Non-free pinholes inside free space smaller than this (square metres) are filled."""
MIN_WIDTH_M = 0.6
"""Smallest corridor width given to a link (metres)."""

_YAML_SUFFIXES = (".yaml", ".yml")
_EIGHT = np.ones((3, 3), dtype=bool)
_FOUR = ndimage.generate_binary_structure(2, 1)


# ---------------------------------------------------------------------------- yaml


@dataclass(frozen=True)
class GridSpec:
    """A map_server yaml, checked and with defaults filled in.

    ``image`` is resolved relative to the yaml; ``resolution_m`` is metres per pixel;
    ``origin`` is ``(x, y, yaw)`` in metres, metres and radians (counter-clockwise) of the
    image's lower-left corner; thresholds are occupancy probabilities in [0, 1].
    ``assumptions`` lists every default the reader filled in.
    """

    yaml_path: Path
    image: Path
    resolution_m: float
    origin: tuple[float, float, float]
    negate: bool = False
    occupied_thresh: float = DEFAULT_OCCUPIED_THRESH
    free_thresh: float = DEFAULT_FREE_THRESH
    mode: str = "trinary"
    assumptions: tuple[str, ...] = field(default_factory=tuple)


def is_occupancy_yaml(path: str | Path) -> bool:
    """True when ``path`` is a .yaml/.yml file whose mapping has ``image`` and ``resolution``.

    Cheap sniffing: never raises; files over 64 kB are not map_server yamls.
    """
    p = Path(path)
    try:
        if p.suffix.lower() not in _YAML_SUFFIXES or not p.is_file():
            return False
        if p.stat().st_size > 65536:
            return False
        doc = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError, ValueError):
        return False
    return isinstance(doc, Mapping) and "image" in doc and "resolution" in doc


def read_map_yaml(path: str | Path) -> GridSpec:
    """Read and check a map_server yaml; raise :class:`MapError` naming the file and key."""
    p = Path(path)
    src = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MapError("the map yaml does not exist", file=src, item="yaml") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"cannot be read: {_one_line(exc)}", file=src, item="yaml") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or _one_line(exc)
        item = f"line {mark.line + 1}" if mark is not None else "yaml"
        raise MapError(f"is not valid YAML: {problem}", file=src, item=item) from None
    if not isinstance(doc, Mapping):
        raise MapError(
            "is not a map_server yaml: expected a mapping with 'image' and 'resolution', "
            f"got {type(doc).__name__}",
            file=src,
            item="yaml",
        )
    assumptions: list[str] = []

    for key in ("image", "resolution"):
        if key not in doc:
            raise MapError(f"the required key {key!r} is missing", file=src, item=key)
    image = doc["image"]
    if not isinstance(image, str) or not image.strip():
        raise MapError(f"must be an image file name, not {image!r}", file=src, item="image")
    img_path = Path(image.strip()).expanduser()
    if not img_path.is_absolute():
        img_path = p.parent / img_path

    res = _number(doc["resolution"], src, "resolution")
    if not res > 0:
        raise MapError(
            f"must be a positive number of metres per pixel, not {res}", file=src, item="resolution"
        )

    if "origin" in doc:
        raw = doc["origin"]
        if not isinstance(raw, Sequence) or isinstance(raw, str) or len(raw) not in (2, 3):
            raise MapError(f"must be a list [x, y, yaw], not {raw!r}", file=src, item="origin")
        vals = [_number(v, src, "origin") for v in raw]
        if len(vals) == 2:
            vals.append(0.0)
            assumptions.append("origin has no yaw; yaw 0 assumed")
        origin = (vals[0], vals[1], vals[2])
    else:
        origin = (0.0, 0.0, 0.0)
        assumptions.append("origin missing; [0, 0, 0] assumed")

    negate_raw = doc.get("negate", 0)
    if isinstance(negate_raw, bool) or negate_raw in (0, 1):
        negate = bool(negate_raw)
    else:
        raise MapError(f"must be 0 or 1, not {negate_raw!r}", file=src, item="negate")
    if "negate" not in doc:
        assumptions.append("negate missing; 0 assumed")

    thresholds: dict[str, float] = {}
    for key, default in (
        ("occupied_thresh", DEFAULT_OCCUPIED_THRESH),
        ("free_thresh", DEFAULT_FREE_THRESH),
    ):
        if key in doc:
            val = _number(doc[key], src, key)
        else:
            val = default
            assumptions.append(f"{key} missing; {default} assumed")
        if not 0.0 <= val <= 1.0:
            raise MapError(f"must be a probability between 0 and 1, not {val}", file=src, item=key)
        thresholds[key] = val
    occ, free = thresholds["occupied_thresh"], thresholds["free_thresh"]
    if free >= occ:
        raise MapError(
            f"free_thresh {free} must be below occupied_thresh {occ}", file=src, item="free_thresh"
        )

    mode = doc.get("mode", "trinary")
    if not isinstance(mode, str) or mode.strip().lower() not in MODES:
        raise MapError(f"must be one of {', '.join(MODES)}, not {mode!r}", file=src, item="mode")
    mode = mode.strip().lower()
    return GridSpec(
        yaml_path=p,
        image=img_path,
        resolution_m=res,
        origin=origin,
        negate=negate,
        occupied_thresh=occ,
        free_thresh=free,
        mode=mode,
        assumptions=tuple(assumptions),
    )


def _number(value: Any, src: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MapError(f"must be a number, not {value!r}", file=src, item=key)
    out = float(value)
    if not math.isfinite(out):
        raise MapError(f"must be a finite number, not {value!r}", file=src, item=key)
    return out


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


# ---------------------------------------------------------------------------- image


def read_grid(spec: GridSpec) -> tuple[BoolArray, BoolArray]:
    """The ``(free, unknown)`` masks of the map image, H x W, row 0 = top of the image.

    Colour images are averaged over their colour channels (map_server's rule); 16-bit
    images are scaled to 8 bits. In ``scale`` mode a pixel that is not fully opaque is
    unknown. In ``raw`` mode the value is the occupancy in percent (above 100: unknown)
    and ``negate`` is ignored. Raises :class:`MapError` naming the yaml and the image.
    """
    src = str(spec.yaml_path)
    img = spec.image
    if not img.exists():
        raise MapError(f"image file {img} does not exist", file=src, item="image")
    if not img.is_file():
        raise MapError(f"image {img} is not a file", file=src, item="image")
    try:
        with Image.open(img) as im:
            im.load()
            values, alpha = _image_values(im)
    except PingnavError as exc:
        raise exc.with_file(src) from None
    except (
        UnidentifiedImageError,
        OSError,
        ValueError,
        SyntaxError,
        EOFError,
        Image.DecompressionBombError,
    ) as exc:
        raise MapError(
            f"cannot read image {img}: {_one_line(exc)}", file=src, item="image"
        ) from None
    if values.ndim != 2 or values.size == 0:
        raise MapError(f"image {img} is empty", file=src, item="image")

    unknown_extra = np.zeros(values.shape, dtype=bool)
    if spec.mode == "raw":
        p = values / 100.0
        unknown_extra = values > 100.0
    else:
        p = values / 255.0 if spec.negate else (255.0 - values) / 255.0
        if spec.mode == "scale" and alpha is not None:
            unknown_extra = alpha < 255
    occupied = (p > spec.occupied_thresh) & ~unknown_extra
    free = (p < spec.free_thresh) & ~unknown_extra
    unknown = ~(occupied | free)
    return free, unknown


def _image_values(im: Image.Image) -> tuple[FloatArray, NDArray[np.uint8] | None]:
    """Grey values 0-255 (float) and the alpha channel (or None) of a Pillow image."""
    mode = im.mode
    if mode.startswith("I;16"):
        arr = np.asarray(im, dtype=np.float64) * (255.0 / 65535.0)
        return arr, None
    if mode in ("I", "F"):
        raise MapError(
            f"image mode {mode} (32-bit) is not supported; save the map as 8-bit", item="image"
        )
    if mode == "P":
        im = im.convert("RGBA" if "transparency" in im.info else "RGB")
        mode = im.mode
    if mode in ("1", "L"):
        return np.asarray(im.convert("L"), dtype=np.float64), None
    if mode in ("LA", "La"):
        arr = np.asarray(im.convert("LA"))
        return arr[..., 0].astype(np.float64), arr[..., 1].astype(np.uint8)
    if mode in ("RGBA", "RGBa"):
        arr = np.asarray(im.convert("RGBA"))
        return arr[..., :3].astype(np.float64).mean(axis=2), arr[..., 3].astype(np.uint8)
    rgb = np.asarray(im.convert("RGB"))
    return rgb.astype(np.float64).mean(axis=2), None


# ---------------------------------------------------------------------------- masks


def coarsen_mask(free: BoolArray, factor: int) -> BoolArray:
    """Block-reduce ``free`` by an integer ``factor``: a coarse cell is free only when all
    its fine cells are (conservative). Rows are padded (non-free) at the top and columns
    at the right, so the lower-left corner, and with it the map origin, stays put."""
    if factor < 1:
        raise ValueError(f"factor must be a positive integer, not {factor}")
    if factor == 1:
        return free.copy()
    h, w = free.shape
    ph = (-h) % factor
    pw = (-w) % factor
    padded = np.pad(free, ((ph, 0), (0, pw)), constant_values=False)
    hh, ww = padded.shape
    blocks = padded.reshape(hh // factor, factor, ww // factor, factor)
    return np.asarray(blocks.all(axis=(1, 3)), dtype=bool)


def clean_free_mask(
    free: BoolArray,
    resolution_m: float,
    *,
    min_area_m2: float = MIN_FREE_AREA_M2,
    max_hole_m2: float = MAX_HOLE_AREA_M2,
) -> tuple[BoolArray, dict[str, int]]:
    """Remove free specks smaller than ``min_area_m2`` (4-connected free regions) and fill
    non-free pinholes smaller than ``max_hole_m2`` (8-connected, not touching the image
    border); areas in square metres at ``resolution_m`` metres per pixel.

    Returns the cleaned mask and counts ``{"specks_removed", "holes_filled"}``.
    """
    cell = resolution_m * resolution_m
    out = free.copy()
    labels, n = ndimage.label(out, structure=_FOUR)
    specks = 0
    if n:
        sizes = np.bincount(labels.ravel())
        small = sizes * cell < min_area_m2
        small[0] = False
        specks = int(small.sum())
        out[small[labels]] = False
    labels, n = ndimage.label(~out, structure=_EIGHT)
    holes = 0
    if n:
        sizes = np.bincount(labels.ravel())
        small = sizes * cell < max_hole_m2
        small[0] = False
        border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
        small[border] = False
        holes = int(small.sum())
        out[small[labels]] = True
    return out, {"specks_removed": specks, "holes_filled": holes}


# ---------------------------------------------------------------------------- frames


def pixel_to_world(
    rows: NDArray[Any],
    cols: NDArray[Any],
    height: int,
    resolution_m: float,
    origin_xy: tuple[float, float],
    yaw: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """Map-frame ``(x, y)`` metres of (fractional) pixel positions ``(row, col)`` of a grid
    with ``height`` rows; integer positions are pixel centres, row 0 is the top."""
    u = (np.asarray(cols, dtype=np.float64) + 0.5) * resolution_m
    v = (height - np.asarray(rows, dtype=np.float64) - 0.5) * resolution_m
    if yaw == 0.0:
        return origin_xy[0] + u, origin_xy[1] + v
    c, s = math.cos(yaw), math.sin(yaw)
    return origin_xy[0] + c * u - s * v, origin_xy[1] + s * u + c * v


# ---------------------------------------------------------------------------- polygons


def free_space_polygons(
    free: BoolArray,
    resolution_m: float,
    origin_xy: tuple[float, float],
    *,
    yaw: float = 0.0,
    simplify_px: float = 0.5,
) -> MultiPolygon:
    """The free cells of ``free`` as polygons in the map frame (metres).

    Outlines are traced by marching squares halfway between cell centres (free cells are
    4-connected: cells touching only at a corner are not joined), shells and holes are
    told apart by their winding, each hole goes into the smallest shell around it, and the
    result is made valid and simplified by ``simplify_px`` pixels. Empty when nothing is free.
    """
    free = np.asarray(free, dtype=bool)
    if free.ndim != 2 or not free.any():
        return MultiPolygon()
    h = free.shape[0]
    padded = np.pad(free, 1, constant_values=False).astype(np.float64)
    # fully_connected="low": non-free cells are 8-connected, free cells 4-connected.
    contours = find_contours(padded, 0.5, fully_connected="low", positive_orientation="high")
    shells: list[FloatArray] = []
    holes: list[FloatArray] = []
    for rc in contours:
        if len(rc) < 4:
            continue
        rows = rc[:, 0] - 1.0
        cols = rc[:, 1] - 1.0
        # winding in pixel space (x = col, y = -row): > 0 counter-clockwise
        x, y = cols, -rows
        area2 = float(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1]))
        if area2 == 0.0:
            continue
        wx, wy = pixel_to_world(rows, cols, h, resolution_m, origin_xy, yaw)
        ring = np.column_stack([wx, wy])
        # positive_orientation="high": free space lies on the left of every contour, so
        # shells wind counter-clockwise and holes clockwise.
        (shells if area2 > 0 else holes).append(ring)
    if not shells:
        return MultiPolygon()
    shell_polys = [Polygon(r) for r in shells]
    hole_lists: list[list[FloatArray]] = [[] for _ in shells]
    if holes:
        tree = shapely.STRtree(shell_polys)
        pts = shapely.points(np.array([r[0] for r in holes]))
        hole_idx, shell_idx = tree.query(pts, predicate="within")
        areas = shapely.area(np.array(shell_polys, dtype=object))
        best: dict[int, int] = {}
        for hi, si in zip(hole_idx.tolist(), shell_idx.tolist(), strict=True):
            if hi not in best or areas[si] < areas[best[hi]]:
                best[hi] = si
        for hi, si in best.items():
            hole_lists[si].append(holes[hi])
    polys = [
        Polygon(shell, hls) if hls else shell_polys[i]
        for i, (shell, hls) in enumerate(zip(shells, hole_lists, strict=True))
    ]
    geom = MultiPolygon(polys)
    if simplify_px > 0:
        geom = geom.simplify(simplify_px * resolution_m, preserve_topology=True)
    if not geom.is_valid:
        geom = shapely.make_valid(geom)
    return as_multipolygon(geom)


# ---------------------------------------------------------------------------- graph


@dataclass
class GraphStats:
    """What :func:`skeleton_graph` did: pruned spurs and loops, merged junctions."""

    skeleton_px: int = 0
    pruned_spurs: int = 0
    pruned_loops: int = 0
    merged_junctions: int = 0
    dropped_parts: int = 0


@dataclass
class _Edge:
    a: int
    b: int
    pts: list[tuple[float, float]]
    """(row, col) pixel positions from node a to node b, both ends included."""
    pix: list[int]
    """Skeleton pixels along the edge (for widths)."""

    def length_px(self) -> float:
        arr = np.asarray(self.pts)
        return float(np.hypot(*np.diff(arr, axis=0).T).sum()) if len(arr) > 1 else 0.0

    def oriented(self, start: int) -> tuple[list[tuple[float, float]], list[int]]:
        """Points and pixels read from node ``start``."""
        if self.a == start:
            return list(self.pts), list(self.pix)
        return self.pts[::-1], self.pix[::-1]


class _PixGraph:
    """A small multigraph of skeleton nodes (pixel positions) and traced edges."""

    def __init__(self) -> None:
        self.pos: dict[int, tuple[float, float]] = {}
        self.edges: dict[int, _Edge] = {}
        self._next_node = 0
        self._next_edge = 0

    def add_node(self, pos: tuple[float, float]) -> int:
        k = self._next_node
        self._next_node += 1
        self.pos[k] = pos
        return k

    def add_edge(self, e: _Edge) -> int:
        k = self._next_edge
        self._next_edge += 1
        self.edges[k] = e
        return k

    def incidence(self) -> dict[int, list[int]]:
        """Node -> incident edge ids (a self-loop appears twice)."""
        inc: dict[int, list[int]] = {n: [] for n in self.pos}
        for k, e in self.edges.items():
            inc[e.a].append(k)
            inc[e.b].append(k)
        return inc

    def merge_degree_two(self) -> None:
        """Join the two edges at every node of degree 2 (other than a lone self-loop)."""
        inc = self.incidence()
        for n in sorted(inc):
            ks = inc[n]
            if len(ks) != 2 or ks[0] == ks[1]:
                continue
            e1, e2 = self.edges[ks[0]], self.edges[ks[1]]
            u = e1.b if e1.a == n else e1.a
            w = e2.b if e2.a == n else e2.a
            p1, x1 = e1.oriented(u)
            p2, x2 = e2.oriented(n)
            del self.edges[ks[0]], self.edges[ks[1]]
            del self.pos[n], inc[n]
            k = self.add_edge(_Edge(u, w, p1 + p2[1:], x1 + x2))
            inc[u][inc[u].index(ks[0])] = k
            inc[w][inc[w].index(ks[1])] = k

    def components(self) -> list[set[int]]:
        parent = {n: n for n in self.pos}

        def find(x: int) -> int:
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            return x

        for e in self.edges.values():
            ra, rb = find(e.a), find(e.b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
        comps: dict[int, set[int]] = {}
        for n in self.pos:
            comps.setdefault(find(n), set()).add(n)
        return sorted(comps.values(), key=lambda c: (-len(c), min(c)))


def _trace_skeleton(skel: BoolArray) -> _PixGraph:
    """Trace an 8-connected one-pixel skeleton into nodes (ends, junction clusters) and
    edges (pixel chains)."""
    sp = np.pad(skel, 1, constant_values=False)
    idx = np.full(sp.shape, -1, dtype=np.int64)
    rr, cc = np.nonzero(sp)
    n = len(rr)
    idx[rr, cc] = np.arange(n)
    src: list[NDArray[np.int64]] = []
    dst: list[NDArray[np.int64]] = []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        j = idx[rr + dr, cc + dc]
        ok = j >= 0
        if dr and dc:
            # a diagonal step is redundant where an orthogonal two-step path exists
            ok &= ~(sp[rr + dr, cc] | sp[rr, cc + dc])
        src.append(np.nonzero(ok)[0])
        dst.append(j[ok])
    a = np.concatenate(src)
    b = np.concatenate(dst)
    adj: list[list[int]] = [[] for _ in range(n)]
    for i, j in zip(a.tolist(), b.tolist(), strict=True):
        adj[i].append(j)
        adj[j].append(i)
    deg = np.array([len(x) for x in adj], dtype=np.int64)
    prow = (rr - 1).astype(np.float64)
    pcol = (cc - 1).astype(np.float64)

    g = _PixGraph()
    node_of = np.full(n, -1, dtype=np.int64)
    # junction clusters: adjacent pixels of degree >= 3 make one node at their centroid
    junction = deg >= 3
    for start in np.nonzero(junction)[0].tolist():
        if node_of[start] >= 0:
            continue
        members = [start]
        node_of[start] = -2
        stack = [start]
        while stack:
            p = stack.pop()
            for q in adj[p]:
                if junction[q] and node_of[q] == -1:
                    node_of[q] = -2
                    members.append(q)
                    stack.append(q)
        k = g.add_node((float(prow[members].mean()), float(pcol[members].mean())))
        node_of[members] = k
    for p in np.nonzero(deg <= 1)[0].tolist():
        node_of[p] = g.add_node((float(prow[p]), float(pcol[p])))

    visited: set[tuple[int, int]] = set()

    def walk(p: int, q: int) -> None:
        path = [p]
        prev, cur = p, q
        visited.add((min(p, q), max(p, q)))
        while node_of[cur] < 0:
            path.append(cur)
            nb = adj[cur]
            nxt = nb[0] if nb[0] != prev else nb[1]
            visited.add((min(cur, nxt), max(cur, nxt)))
            prev, cur = cur, nxt
        path.append(cur)
        na, nb_ = int(node_of[p]), int(node_of[cur])
        inner = path[1:-1]
        pts = [g.pos[na], *((float(prow[i]), float(pcol[i])) for i in inner), g.pos[nb_]]
        g.add_edge(_Edge(na, nb_, pts, inner or [p, cur]))

    for p in np.nonzero(node_of >= 0)[0].tolist():
        for q in adj[p]:
            if node_of[q] >= 0 and node_of[q] == node_of[p]:
                continue
            if (min(p, q), max(p, q)) in visited:
                continue
            walk(p, q)
    # pure cycles (no end or junction): a node at their first pixel
    for p in range(n):
        if node_of[p] < 0 and (min(p, adj[p][0]), max(p, adj[p][0])) not in visited:
            node_of[p] = g.add_node((float(prow[p]), float(pcol[p])))
            walk(p, adj[p][0])
    return g


def _prune(g: _PixGraph, spur_px: float, merge_px: float, stats: GraphStats) -> None:
    """Remove short spurs and tiny loops and contract short junction-to-junction links,
    until nothing changes."""
    while True:
        changed = False
        inc = g.incidence()
        deg = {n: len(ks) for n, ks in inc.items()}
        # spurs: an edge from a junction (degree >= 3) to an end (degree 1)
        remove: set[int] = set()
        for n in sorted(inc):
            if deg[n] < 3:
                continue
            spurs = []
            for k in inc[n]:
                e = g.edges[k]
                other = e.b if e.a == n else e.a
                if other != n and deg[other] == 1:
                    length = e.length_px()
                    if length < spur_px:
                        spurs.append((length, k))
            if not spurs:
                continue
            spurs.sort()
            if len(spurs) == deg[n]:
                spurs = spurs[:-1]  # never strip a junction bare: keep its longest spur
            remove.update(k for _, k in spurs)
        for k in remove:
            e = g.edges.pop(k)
            end = e.b if deg[e.b] == 1 else e.a
            g.pos.pop(end, None)
        stats.pruned_spurs += len(remove)
        changed |= bool(remove)
        # tiny self-loops hanging off a node with other links
        inc = g.incidence()
        for k, e in list(g.edges.items()):
            if e.a == e.b and len(inc[e.a]) > 2 and e.length_px() < 2.0 * spur_px:
                del g.edges[k]
                inc[e.a] = [x for x in inc[e.a] if x != k]
                stats.pruned_loops += 1
                changed = True
        g.merge_degree_two()
        # short links between two junctions: one junction at their midpoint
        inc = g.incidence()
        for k, e in sorted(g.edges.items(), key=lambda kv: kv[1].length_px()):
            if e.a == e.b or len(inc[e.a]) < 3 or len(inc[e.b]) < 3:
                continue
            if e.length_px() >= merge_px:
                break
            _contract(g, k)
            stats.merged_junctions += 1
            changed = True
            break
        if not changed:
            return


def _contract(g: _PixGraph, k: int) -> None:
    e = g.edges.pop(k)
    u, v = e.a, e.b
    mid = ((g.pos[u][0] + g.pos[v][0]) / 2.0, (g.pos[u][1] + g.pos[v][1]) / 2.0)
    g.pos[u] = mid
    del g.pos[v]
    for other in g.edges.values():
        if other.a == v:
            other.a = u
        if other.b == v:
            other.b = u
        if other.a == u:
            other.pts[0] = mid
        if other.b == u:
            other.pts[-1] = mid


def _split_self_loops(g: _PixGraph) -> None:
    """Links may not start and end at one node: split every self-loop at its middle."""
    for k, e in list(g.edges.items()):
        if e.a != e.b:
            continue
        arr = np.asarray(e.pts)
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(arr, axis=0).T))])
        i = int(np.argmin(np.abs(cum - cum[-1] / 2.0)))
        i = min(max(i, 1), len(e.pts) - 2) if len(e.pts) >= 3 else 0
        if i == 0:
            del g.edges[k]  # a degenerate loop of two points
            continue
        mid = g.add_node(e.pts[i])
        j = max(1, min(len(e.pix) - 1, round(len(e.pix) * i / max(1, len(e.pts) - 1))))
        del g.edges[k]
        g.add_edge(_Edge(e.a, mid, e.pts[: i + 1], e.pix[:j] or e.pix))
        g.add_edge(_Edge(mid, e.b, e.pts[i:], e.pix[j:] or e.pix))


def skeleton_graph(
    free: BoolArray,
    resolution_m: float,
    origin_xy: tuple[float, float],
    *,
    clearance_m: float = 0.3,
    min_spur_m: float = 1.5,
    yaw: float = 0.0,
    floor: int = 1,
) -> tuple[list[Node], list[Link]]:
    """The corridor graph of the free cells of ``free`` (row 0 = top) in the map frame.

    Cells at least ``clearance_m`` metres from the nearest non-free cell (or the image
    edge) are usable; the largest 8-connected usable region is skeletonized and traced;
    end branches shorter than ``min_spur_m`` metres are pruned. Nodes are ``n0, n1, ...``
    sorted by (y, x); links ``l0, ...`` are walkways whose ``width_m`` is twice the median
    wall distance along them (at least 0.6 m). Raises :class:`MapError` (item ``graph``)
    when no cell is usable.
    """
    nodes, links, _ = _skeleton_graph(
        free,
        resolution_m,
        origin_xy,
        clearance_m=clearance_m,
        min_spur_m=min_spur_m,
        yaw=yaw,
        floor=floor,
    )
    return nodes, links


def _skeleton_graph(
    free: BoolArray,
    resolution_m: float,
    origin_xy: tuple[float, float],
    *,
    clearance_m: float,
    min_spur_m: float,
    yaw: float,
    floor: int,
) -> tuple[list[Node], list[Link], GraphStats]:
    free = np.asarray(free, dtype=bool)
    if free.ndim != 2 or not free.any():
        raise MapError("no free space", item="graph")
    h = free.shape[0]
    res = resolution_m
    # distance from each cell centre to the nearest non-free cell's edge, in metres
    edt = ndimage.distance_transform_edt(np.pad(free, 1, constant_values=False))[1:-1, 1:-1]
    wall_m = np.where(free, np.maximum(edt - 0.5, 0.0) * res, 0.0)
    usable = free & (wall_m >= clearance_m - 1e-9)
    if not usable.any():
        widest = 2.0 * float(wall_m.max())
        raise MapError(
            f"no free space is wide enough for the corridor graph: the widest place is "
            f"{widest:.2f} m, walkers keep {clearance_m} m from walls",
            item="graph",
        )
    labels, n = ndimage.label(usable, structure=_EIGHT)
    if n > 1:
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        usable = labels == int(np.argmax(sizes))
    skel = np.asarray(skeletonize(usable), dtype=bool)
    stats = GraphStats(skeleton_px=int(skel.sum()))
    g = _trace_skeleton(skel)
    spur_px = min_spur_m / res
    merge_px = max(2.5, 0.5 * clearance_m / res)
    _prune(g, spur_px, merge_px, stats)
    comps = g.components()
    if len(comps) > 1:
        keep = comps[0]
        stats.dropped_parts = len(comps) - 1
        for k, e in list(g.edges.items()):
            if e.a not in keep:
                del g.edges[k]
        for nid in list(g.pos):
            if nid not in keep:
                del g.pos[nid]
    _split_self_loops(g)

    # world coordinates, deterministic ids
    keys = list(g.pos)
    pr = np.array([g.pos[k][0] for k in keys])
    pc = np.array([g.pos[k][1] for k in keys])
    wx, wy = pixel_to_world(pr, pc, h, res, origin_xy, yaw)
    order = sorted(range(len(keys)), key=lambda i: (round(float(wy[i]), 9), round(float(wx[i]), 9)))
    rank = {keys[i]: r for r, i in enumerate(order)}
    nodes = [Node(f"n{r}", float(wx[i]), float(wy[i]), floor) for r, i in enumerate(order)]
    skel_r, skel_c = np.nonzero(skel)
    wall_at = wall_m[skel_r, skel_c]
    raw_links: list[tuple[int, int, tuple[tuple[float, float], ...], float]] = []
    for e in g.edges.values():
        ra, rb = rank[e.a], rank[e.b]
        pts = e.pts if ra <= rb else e.pts[::-1]
        arr = np.asarray(pts)
        lx, ly = pixel_to_world(arr[:, 0], arr[:, 1], h, res, origin_xy, yaw)
        # keep the end points exactly on their nodes
        na, nb = nodes[min(ra, rb)], nodes[max(ra, rb)]
        lx[0], ly[0], lx[-1], ly[-1] = na.x, na.y, nb.x, nb.y
        line = LineString(np.column_stack([lx, ly])).simplify(res, preserve_topology=False)
        coords = tuple((float(x), float(y)) for x, y in line.coords)
        if len(coords) < 2:
            coords = ((na.x, na.y), (nb.x, nb.y))
        widths = wall_at[np.asarray(e.pix, dtype=np.int64)] if e.pix else np.array([])
        width = max(MIN_WIDTH_M, 2.0 * float(np.median(widths))) if widths.size else MIN_WIDTH_M
        raw_links.append((min(ra, rb), max(ra, rb), coords, width))
    raw_links.sort(key=lambda t: (t[0], t[1], len(t[2]), t[2]))
    links = [
        Link(
            id=f"l{i}",
            start=f"n{a}",
            end=f"n{b}",
            kind=LinkKind.WALKWAY,
            coords=coords,
            length_m=float(LineString(coords).length),
            width_m=round(width, 3),
        )
        for i, (a, b, coords, width) in enumerate(raw_links)
    ]
    return nodes, links, stats


# ---------------------------------------------------------------------------- loader


def load_occupancy_grid(
    yaml_path: str | Path,
    *,
    floor: int = 1,
    max_side_px: int = 2000,
    name: str | None = None,
    clearance_m: float = 0.3,
    min_spur_m: float = 1.5,
) -> FloorPlan:
    """Load a map_server occupancy grid as a one-floor :class:`FloorPlan`.

    Images with a side over ``max_side_px`` pixels are block-reduced by the smallest
    integer factor that brings them within it (a coarse cell is free only when all its
    cells are). Free space is cleaned (specks under 1 m² removed, pinholes under 0.05 m²
    filled), traced into polygons and skeletonized into the corridor graph
    (see :func:`skeleton_graph`; ``clearance_m`` and ``min_spur_m`` in metres). Every
    problem raises :class:`MapError` naming the file, the item and the problem.
    """
    src = str(yaml_path)
    spec = read_map_yaml(yaml_path)
    free, unknown = read_grid(spec)
    h, w = free.shape
    if not free.any():
        raise MapError(
            f"no free space: no pixel of image {spec.image.name} has an occupancy below "
            f"free_thresh {spec.free_thresh}",
            file=src,
            item="image",
        )
    assumptions = list(spec.assumptions)
    assumptions.append("unknown cells (occupancy between the thresholds) are not free")
    if spec.origin[2] != 0.0:
        assumptions.append(f"map rotated by origin yaw {spec.origin[2]} rad about the origin")
    factor = 1
    if max_side_px < 1:
        raise MapError(
            f"max_side_px must be positive, not {max_side_px}", file=src, item="max_side_px"
        )
    if max(h, w) > max_side_px:
        factor = math.ceil(max(h, w) / max_side_px)
        free = coarsen_mask(free, factor)
        assumptions.append(
            f"image {w} x {h} px coarsened by {factor}: a coarse cell is free only when all "
            f"{factor * factor} of its cells are"
        )
    work_res = spec.resolution_m * factor
    free, cleaned = clean_free_mask(free, work_res)
    assumptions.append(
        f"free patches under {MIN_FREE_AREA_M2} m² removed ({cleaned['specks_removed']}), "
        f"pinholes under {MAX_HOLE_AREA_M2} m² filled ({cleaned['holes_filled']})"
    )
    if not free.any():
        raise MapError(
            f"no free space: every free patch is smaller than {MIN_FREE_AREA_M2} m²",
            file=src,
            item="image",
        )
    origin_xy = (spec.origin[0], spec.origin[1])
    yaw = spec.origin[2]
    free_space = free_space_polygons(free, work_res, origin_xy, yaw=yaw)
    if free_space.is_empty:
        raise MapError("no free space: the free cells trace to no polygon", file=src, item="image")
    try:
        nodes, links, stats = _skeleton_graph(
            free,
            work_res,
            origin_xy,
            clearance_m=clearance_m,
            min_spur_m=min_spur_m,
            yaw=yaw,
            floor=floor,
        )
    except PingnavError as exc:
        raise exc.with_file(src) from None
    assumptions.append(
        f"corridor graph: skeleton of the largest region of free space at least "
        f"{clearance_m} m from walls; end branches under {min_spur_m} m pruned; "
        f"widths are twice the median wall distance (at least {MIN_WIDTH_M} m)"
    )
    if stats.dropped_parts:
        assumptions.append(f"{stats.dropped_parts} graph part(s) cut off from the main one dropped")
    total = float(sum(lk.length_m for lk in links))
    provenance: dict[str, Any] = {
        "format": "ros-map-server",
        "source": src,
        "image": str(spec.image),
        "image_size_px": [int(w), int(h)],
        "resolution_m": float(spec.resolution_m),
        "working_resolution_m": float(work_res),
        "coarsen_factor": int(factor),
        "origin": [float(v) for v in spec.origin],
        "negate": bool(spec.negate),
        "occupied_thresh": float(spec.occupied_thresh),
        "free_thresh": float(spec.free_thresh),
        "mode": spec.mode,
        "unknown_fraction": round(float(unknown.mean()), 6),
        "free_area_m2": round(float(free_space.area), 3),
        "assumptions": assumptions,
        "graph": {
            "nodes": len(nodes),
            "links": len(links),
            "pruned_spurs": int(stats.pruned_spurs),
            "pruned_loops": int(stats.pruned_loops),
            "merged_junctions": int(stats.merged_junctions),
            "skeleton_px": int(stats.skeleton_px),
            "total_length_m": round(total, 3),
            "clearance_m": float(clearance_m),
            "min_spur_m": float(min_spur_m),
        },
    }
    return FloorPlan.create(
        name if name is not None else Path(yaml_path).stem,
        [Floor(floor, free_space)],
        nodes,
        links,
        provenance=provenance,
        source=src,
    )
